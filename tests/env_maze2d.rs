//! Maze2D against a Python re-statement of D4RL's maze_model.py, q_iteration.py and
//! waypoint_controller.py written with the `mujoco` package (tests/py/maze2d_ref.py), for each of
//! the four layouts: the check value of the notes, 4 runs of 1,000 random steps from random states
//! (observations and sparse rewards to 1e-6), the planner's cell paths, and the controller in
//! closed loop (waypoint jitter 0 on both sides).
mod common;

use cassette::env::Env;
use cassette::env::maze2d::{Layout, Maze2d, WaypointController};
use serde_json::Value;
use std::process::Command;

const TOL: f64 = 1e-6;

fn floats(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

fn max_dev(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

fn reference(layout: Layout) -> Value {
    let out = Command::new(common::python())
        .arg(format!("{}/tests/py/maze2d_ref.py", common::ROOT))
        .args([layout.text(), "4", "1000", "3"])
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e} (run `make deps`)", common::python().display()));
    assert!(out.status.success(), "maze2d_ref.py failed:\n{}", common::stderr(&out));
    serde_json::from_slice(&out.stdout).expect("maze2d_ref.py prints JSON")
}

#[test]
fn maze2d_matches_the_python_restatement_in_every_layout() {
    for layout in Layout::ALL {
        let r = reference(layout);
        let mut env = Maze2d::new(layout).unwrap();
        // The check value: qvel after one step from (3, 1) with action (1, 0).
        env.set_state(&[3.0, 1.0], &[0.0, 0.0]).unwrap();
        env.step(&[1.0, 0.0]).unwrap();
        assert!(max_dev(&env.observation()[2..], &floats(&r["check"])) <= TOL, "{layout:?}: check value");

        let mut worst = 0.0f64;
        for (k, run) in r["runs"].as_array().unwrap().iter().enumerate() {
            env.set_state(&floats(&run["qpos"]), &floats(&run["qvel"])).unwrap();
            for (i, a) in run["actions"].as_array().unwrap().iter().enumerate() {
                let out = env.step(&floats(a)).unwrap();
                let dev = max_dev(env.observation(), &floats(&run["obs"][i]));
                assert!(
                    dev <= TOL,
                    "{layout:?} run {k} step {i}: deviation {dev:e}: {:?} vs {}",
                    env.observation(),
                    run["obs"][i]
                );
                assert_eq!(out.reward, run["rewards"][i].as_f64().unwrap(), "{layout:?} run {k} step {i}: reward");
                worst = worst.max(dev);
            }
        }

        let ctl = WaypointController::new(env.maze(), 0);
        let plans = r["plans"].as_array().unwrap();
        for p in plans {
            let cell = |v: &Value| -> [i64; 2] { [v[0].as_i64().unwrap(), v[1].as_i64().unwrap()] };
            let want: Vec<[i64; 2]> = p["path"].as_array().unwrap().iter().map(cell).collect();
            assert_eq!(ctl.plan(cell(&p["start"]), cell(&p["target"])), want, "{layout:?}: plan {p}");
        }

        let goal = env.target();
        for (k, c) in r["closed_loop"].as_array().unwrap().iter().enumerate() {
            env.set_state(&floats(&c["qpos"]), &[0.0, 0.0]).unwrap();
            let mut ctl = WaypointController::new(env.maze(), 0).with_jitter(0.0);
            let mut done_at = None;
            for (i, want) in c["obs"].as_array().unwrap().iter().enumerate() {
                let o = env.observation().to_vec();
                let (act, done) = ctl.action([o[0], o[1]], [o[2], o[3]], goal);
                if done && done_at.is_none() {
                    done_at = Some(i as u64);
                }
                env.step(&act).unwrap();
                let dev = max_dev(env.observation(), &floats(want));
                assert!(dev <= TOL, "{layout:?} closed loop {k} step {i}: deviation {dev:e}");
                worst = worst.max(dev);
            }
            assert_eq!(done_at, c["done_at"].as_u64(), "{layout:?} closed loop {k}: step the controller was done");
        }
        eprintln!("{layout:?}: {} plans equal, largest deviation {worst:e}", plans.len());
    }
}

/// Mean return over 300 evaluation episodes (D4RL's reset distribution, the goal as target, the
/// full episode length, sparse reward) of the waypoint controller (a fresh one per episode) and of
/// uniform random actions.
fn evaluation_returns(layout: Layout) -> (f64, f64) {
    let mut env = Maze2d::new(layout).unwrap();
    let goal = env.target();
    let (mut expert, mut random) = (0.0, 0.0);
    let mut rng = cassette::rng::Rng::new(99);
    for ep in 0..EPISODES {
        let mut ctl = WaypointController::new(env.maze(), ep);
        env.reset(ep);
        for _ in 0..layout.max_episode_steps() {
            let o = env.observation().to_vec();
            let (act, _) = ctl.action([o[0], o[1]], [o[2], o[3]], goal);
            expert += env.step(&act).unwrap().reward;
        }
        env.reset(1000 + ep);
        for _ in 0..layout.max_episode_steps() {
            random += env.step(&[rng.range(-1.0, 1.0), rng.range(-1.0, 1.0)]).unwrap().reward;
        }
    }
    (expert / EPISODES as f64, random / EPISODES as f64)
}

const EPISODES: u64 = 300;

/// The notes' re-run of this protocol gave the controller about 207 / 442 / 558 on umaze / medium /
/// large. Batches of 100 episodes spread by about ±3% here; on umaze both this and the Python
/// re-statement with numpy's streams give about 220 over 500 episodes (batches 217-228), 6% above
/// the notes, so ±10% is asked. Random actions must stay near D4RL's random reference.
#[test]
fn controller_and_random_returns_match_the_reference_runs() {
    for (layout, reference) in [
        (Layout::Open, None),
        (Layout::Umaze, Some(207.0)),
        (Layout::Medium, Some(442.0)),
        (Layout::Large, Some(558.0)),
    ] {
        let (expert, random) = evaluation_returns(layout);
        let score = layout.score();
        eprintln!(
            "{layout:?}: controller {expert:.1} (normalised {:.1}), random {random:.1} (normalised {:.1})",
            score.normalise(expert),
            score.normalise(random)
        );
        assert!(score.normalise(expert) > 100.0, "{layout:?}: the controller scores below D4RL's expert reference");
        if let Some(r) = reference {
            assert!((expert / r - 1.0).abs() < 0.10, "{layout:?}: controller {expert:.1}, reference run {r}");
            assert!(score.normalise(random).abs() < 15.0, "{layout:?}: random {random:.1}");
        }
    }
}
