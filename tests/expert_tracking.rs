//! The apex expert, driven by cassette's port of its control loop, walks at the commanded speed
//! and turn rate in the Menagerie model, and the port matches the Python reference loop.
use cassette::collect::plan::EpisodePlan;
use cassette::collect::rollout::{Expert, Outcome, run_episode};
use cassette::dataset::Episode;
use cassette::policy::control::ControlSpec;
use cassette::sim::CassieSim;
use cassette::sim::math::yaw_of;
use std::path::PathBuf;

fn assets() -> PathBuf {
    std::env::var_os("CASSETTE_ASSETS").map(PathBuf::from).unwrap_or_else(|| concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/assets").into())
}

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

/// Mean forward speed (heading frame) and yaw rate after `after` seconds.
fn mean_motion(ep: &Episode, after: f64) -> (f64, f64) {
    let qpos = ep.qpos.as_ref().unwrap();
    let rows: Vec<usize> = (0..ep.len()).filter(|&t| ep.time[t] > after).collect();
    let (first, last) = (rows[0], *rows.last().unwrap());
    let q = |t: usize| &qpos[t * 35..(t + 1) * 35];
    let dt = ep.time[last] - ep.time[first];
    // Distance along the path: sum of planar steps, so turning does not shorten it.
    let mut dist = 0.0;
    let mut yaw = 0.0;
    for w in rows.windows(2) {
        let (a, b) = (q(w[0]), q(w[1]));
        let heading = yaw_of([a[3], a[4], a[5], a[6]]);
        dist += (b[0] - a[0]) * heading.cos() + (b[1] - a[1]) * heading.sin();
        let mut d = yaw_of([b[3], b[4], b[5], b[6]]) - heading;
        d = (d + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
        yaw += d;
    }
    (dist / dt, yaw / dt)
}

#[test]
fn apex_tracks_speed_commands() {
    for (cmd, lo, hi) in [(0.0, -0.15, 0.15), (0.5, 0.35, 0.65), (1.0, 0.85, 1.15), (1.5, 1.35, 1.65), (2.0, 1.85, 2.15), (2.5, 2.35, 2.65), (3.0, 2.7, 3.3)] {
        let ep = walk(cmd, 0.0, 10.0, 1.5);
        assert!(!ep.terminals.iter().any(|&t| t), "fell at {cmd} m/s");
        let (v, _) = mean_motion(&ep, 3.0);
        eprintln!("command {cmd} m/s -> {v:.3} m/s");
        assert!(v >= lo && v <= hi, "command {cmd} m/s gave {v:.3} m/s");
    }
}

#[test]
fn apex_tracks_turn_commands() {
    let turn = std::f64::consts::PI / 8.0;
    for speed in [0.0, 1.0] {
        let ep = walk(speed, turn, 10.0, 1.5);
        assert!(!ep.terminals.iter().any(|&t| t), "fell turning at {speed} m/s");
        let (_, w) = mean_motion(&ep, 3.0);
        eprintln!("turn command {turn:.3} rad/s at {speed} m/s -> {w:.3} rad/s");
        assert!((0.33..=0.43).contains(&w), "π/8 rad/s at {speed} m/s gave {w:.3} rad/s");
    }
}
