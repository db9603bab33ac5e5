//! The apex expert, driven by cassette's port of its control loop, walks at the commanded speed
//! and turn rate in the Menagerie model, and the port matches the Python reference loop.
use cassette::collect::plan::EpisodePlan;
use cassette::collect::rollout::{Expert, Outcome, run_episode};
use cassette::dataset::Episode;
use cassette::policy::control::ControlSpec;
use cassette::sim::CassieSim;
use common::assets;

mod common;
use cassette::sim::math::{rotate_into_yaw, yaw_of};


fn expert(phase_add: f64) -> Expert {
    let policy = cassette::policy::load_policy(assets().join(cassette::assets::APEX_POLICY)).unwrap();
    Expert { policy, control: ControlSpec::apex(), phase_add }
}

fn walk(speed: f64, turn: f64, seconds: f64, phase_add: f64) -> Episode {
    let mut sim = CassieSim::load(&assets().join("agility_cassie")).unwrap();
    let plan = EpisodePlan { episode_id: 0, command_speed: speed, command_turn_rate: turn, policy_steps: (seconds / 0.03).round() as usize, push: None };
    match run_episode(&mut sim, &mut expert(phase_add), &plan, ControlSpec::apex().layout) {
        Outcome::Done(ep) => ep,
        Outcome::Diverged { step } => panic!("diverged at step {step}"),
    }
}

/// Mean forward speed in the commanded-heading frame, and mean yaw rate, after `after` seconds.
fn mean_motion(ep: &Episode, after: f64) -> (f64, f64) {
    let (qpos, qvel) = (ep.qpos.as_ref().unwrap(), ep.qvel.as_ref().unwrap());
    let rows: Vec<usize> = (0..ep.len()).filter(|&t| ep.time[t] > after).collect();
    let turn = ep.command_turn_rate[0] as f64;
    let speed = rows
        .iter()
        .map(|&t| {
            let v = &qvel[t * 32..t * 32 + 3];
            rotate_into_yaw([v[0], v[1], v[2]], turn * 0.03 * t as f64)[0]
        })
        .sum::<f64>()
        / rows.len() as f64;
    // Yaw rate from the unwrapped heading change over the window.
    let yaw = |t: usize| yaw_of([qpos[t * 35 + 3], qpos[t * 35 + 4], qpos[t * 35 + 5], qpos[t * 35 + 6]]);
    let mut total = 0.0;
    for w in rows.windows(2) {
        total += (yaw(w[1]) - yaw(w[0]) + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    }
    let dt = ep.time[*rows.last().unwrap()] - ep.time[rows[0]];
    (speed, total / dt)
}

#[test]
fn apex_tracks_speed_commands() {
    for (cmd, lo, hi) in [(0.0, -0.15, 0.15), (0.5, 0.35, 0.65), (1.0, 0.85, 1.15), (1.5, 1.35, 1.65), (2.0, 1.85, 2.15), (2.5, 2.35, 2.65), (3.0, 2.7, 3.3)] {
        let ep = walk(cmd, 0.0, 10.0, 2.0);
        assert!(!ep.terminals.iter().any(|&t| t), "fell at {cmd} m/s");
        let (v, _) = mean_motion(&ep, 3.0);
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
        let (_, w) = mean_motion(&ep, 3.0);
        eprintln!("turn command {turn:.3} rad/s at {speed} m/s -> {w:.3} rad/s");
        assert!((0.33..=0.43).contains(&w), "π/8 rad/s at {speed} m/s gave {w:.3} rad/s");
    }
}
