//! The roadrunner LSTM experts, driven by cassette's port of roadrunner's motor loop (50 Hz, model
//! damping on the motor dofs, speed-dependent torque limit, 6-step torque delay), walk at the
//! commanded speed and yaw rate in the Menagerie model.
use cassette::collect::Expert;
use cassette::dataset::Episode;
use cassette::policy::control::ControlSpec;
use cassette::rollout::EpisodePlan;
use cassette::rollout::{Outcome, run_plan};
use common::{assets, mean_motion};

mod common;

const NO_CLOCK: &str = "policies/roadrunner/LocomotionEnv-10-27-17-03.actor.pt";
const CLOCK: &str = "policies/roadrunner/LocomotionClockEnv-11-06-18-08.actor.pt";
const DT: f64 = 0.02;

fn expert(file: &str) -> Expert {
    let loaded = cassette::policy::load(assets().join(file)).unwrap();
    let control = ControlSpec::for_policy(&loaded.info).unwrap();
    assert_eq!(control.family, "roadrunner");
    let phase_add = control.phase_add;
    Expert { policy: loaded.policy, control, phase_add }
}

fn walk(file: &str, speed: f64, turn: f64, seconds: f64) -> Episode {
    let e = expert(file);
    let layout = e.control.layout;
    let plan = EpisodePlan {
        episode_id: 0,
        command_speed: speed,
        command_turn_rate: turn,
        policy_steps: (seconds / DT).round() as usize,
        push: None,
        acting_speed: None,
        command_change: None,
    };
    let (mut env, mut behaviour) = e.into_env(&assets(), layout).unwrap();
    match run_plan(&mut env, &mut behaviour, &plan, None).unwrap() {
        Outcome::Done(ep) => ep,
        Outcome::Diverged { step } => panic!("diverged at step {step}"),
    }
}

fn check_speeds(file: &str) {
    let mut worst: f64 = 0.0;
    for cmd in [0.0, 0.5, 1.0, 1.5, 2.0] {
        let ep = walk(file, cmd, 0.0, 10.0);
        let fell = ep.terminals.iter().any(|&t| t);
        let (v, _) = mean_motion(&ep, 3.0, DT);
        eprintln!("{file}: command {cmd} m/s -> {v:.3} m/s{}", if fell { " (fell)" } else { "" });
        assert!(!fell, "{file}: fell at {cmd} m/s");
        worst = worst.max((v - cmd).abs());
    }
    assert!(worst <= 0.15, "{file}: worst speed error {worst:.3} m/s");
}

#[test]
fn locomotion_env_tracks_speed_commands() {
    check_speeds(NO_CLOCK);
}

#[test]
fn locomotion_clock_env_tracks_speed_commands() {
    check_speeds(CLOCK);
}

#[test]
fn both_track_yaw_rate_commands() {
    for (file, speed, turn) in [(NO_CLOCK, 0.0, 0.39), (NO_CLOCK, 1.0, 0.39), (NO_CLOCK, 2.0, 0.39), (CLOCK, 1.0, 0.39)]
    {
        let ep = walk(file, speed, turn, 10.0);
        assert!(!ep.terminals.iter().any(|&t| t), "{file}: fell turning {turn} rad/s at {speed} m/s");
        let (v, w) = mean_motion(&ep, 3.0, DT);
        eprintln!("{file}: turn {turn} rad/s at {speed} m/s -> {w:.3} rad/s, {v:.3} m/s");
        assert!((w - turn).abs() <= 0.04, "{file}: {turn} rad/s at {speed} m/s gave {w:.3} rad/s");
        assert!((v - speed).abs() <= 0.15, "{file}: {speed} m/s while turning gave {v:.3} m/s");
    }
}
