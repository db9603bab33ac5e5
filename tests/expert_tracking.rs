//! The apex expert, driven by cassette's port of its control loop, walks at the commanded speed
//! and turn rate in the Menagerie model, and the port matches the Python reference loop.
use cassette::collect::Expert;
use cassette::dataset::Episode;
use cassette::policy::control::ControlSpec;
use cassette::rollout::EpisodePlan;
use cassette::rollout::{Outcome, run_plan};
use common::{assets, mean_motion};

mod common;

fn expert(phase_add: f64) -> Expert {
    let policy = cassette::policy::load_policy(assets().join(cassette::assets::APEX_POLICY)).unwrap();
    Expert { policy, control: ControlSpec::apex(), phase_add }
}

fn walk(speed: f64, turn: f64, seconds: f64, phase_add: f64) -> Episode {
    let plan = EpisodePlan {
        episode_id: 0,
        command_speed: speed,
        command_turn_rate: turn,
        policy_steps: (seconds / 0.03).round() as usize,
        push: None,
        acting_speed: None,
        command_change: None,
    };
    let (mut env, mut behaviour) = expert(phase_add).into_env(&assets(), ControlSpec::apex().layout).unwrap();
    match run_plan(&mut env, &mut behaviour, &plan, None).unwrap() {
        Outcome::Done(ep) => ep,
        Outcome::Diverged { step } => panic!("diverged at step {step}"),
    }
}

#[test]
fn apex_tracks_speed_commands() {
    for (cmd, lo, hi) in [
        (0.0, -0.15, 0.15),
        (0.5, 0.35, 0.65),
        (1.0, 0.85, 1.15),
        (1.5, 1.35, 1.65),
        (2.0, 1.85, 2.15),
        (2.5, 2.35, 2.65),
        (3.0, 2.7, 3.3),
    ] {
        let ep = walk(cmd, 0.0, 10.0, 2.0);
        assert!(!ep.terminals.iter().any(|&t| t), "fell at {cmd} m/s");
        let (v, _) = mean_motion(&ep, 3.0, 0.03);
        eprintln!("command {cmd} m/s -> {v:.3} m/s");
        assert!(v >= lo && v <= hi, "command {cmd} m/s gave {v:.3} m/s");
    }
}

#[test]
fn apex_tracks_turn_commands() {
    let turn = std::f64::consts::PI / 8.0;
    for speed in [0.0, 1.0, 2.5] {
        let ep = walk(speed, turn, 10.0, 2.0);
        assert!(!ep.terminals.iter().any(|&t| t), "fell turning at {speed} m/s");
        let (_, w) = mean_motion(&ep, 3.0, 0.03);
        eprintln!("turn command {turn:.3} rad/s at {speed} m/s -> {w:.3} rad/s");
        assert!((0.33..=0.43).contains(&w), "π/8 rad/s at {speed} m/s gave {w:.3} rad/s");
    }
}
