//! `cassette convert` end to end: a synthetic hardware-style log becomes a hardware dataset with
//! provenance; a bag written by Python's rosbags converts; the CLI prints its summary as JSON.
mod common;

use std::path::Path;
use std::process::Command;

use cassette::dataset::{Dataset, Source};
use cassette::mcap::Compression;
use cassette::convert::synthetic;
use common::{ROOT, cassette, python, stderr, stdout};

/// The shipped recipe with the loop settings a log without `cassette` metadata needs.
fn recipe_file(dir: &Path, extra: &str) -> std::path::PathBuf {
    let text = std::fs::read_to_string(format!("{ROOT}/converters/cassie-ros2.toml")).unwrap();
    let p = dir.join("recipe.toml");
    std::fs::write(&p, format!("observation_layout = \"apex49\"\ncontrol_hz = 33.333333333333336\n{text}{extra}")).unwrap();
    p
}

#[test]
fn a_log_becomes_a_hardware_dataset_with_provenance() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("run.mcap");
    let w = synthetic::write_log(&log, 3.0, Compression::Zstd).unwrap();
    let recipe = recipe_file(dir.path(), "");
    let out = dir.path().join("ds");
    let o = cassette(&["--json", "convert", log.to_str().unwrap(), "--recipe", recipe.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let s: serde_json::Value = serde_json::from_str(stdout(&o).trim()).unwrap();
    assert_eq!(s["messages"].as_u64(), Some(w.messages));
    assert_eq!(s["episodes"].as_u64(), Some(1));
    // 3 s at 2000/60 Hz: 100 actions, each with the state it led to.
    assert_eq!(s["transitions"].as_u64(), Some(100));
    assert!(s["messages_per_second"].as_f64().unwrap() > 0.0);

    let ds = Dataset::open(&out).unwrap();
    let m = &ds.manifest;
    assert_eq!(m.spec.observation_layout, "apex49");
    assert_eq!(m.spec.qpos_dim, None);
    assert_eq!(m.extra["source"], "hardware");
    let input = &m.extra["inputs"][0];
    assert_eq!(input["sha256"].as_str().unwrap().len(), 64);
    assert_eq!(input["pelvis"], "state_estimate");
    assert!(m.recipe_text.contains("[topics.imu]"));
    let ep = ds.episodes().next().unwrap().unwrap();
    assert_eq!(ep.source, Some(Source::Hardware));
    assert!(ep.timeouts[ep.len() - 1] && !ep.terminals.iter().any(|&t| t));
    // Observations follow the apex49 layout: height from the estimate, actions as logged.
    assert!((ep.observations[0] - 1.0).abs() < 0.03, "height {}", ep.observations[0]);
    assert_eq!(ep.actions[0], 0.0);
    assert!(ep.rewards.iter().all(|r| (0.0..=1.0).contains(r)));
    // The next observation of step t is the observation of step t + 1.
    assert_eq!(&ep.next_observations[..49], &ep.observations[49..98]);

    // Without --force the dataset is not replaced.
    let o = cassette(&["convert", log.to_str().unwrap(), "--recipe", recipe.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("--force"), "{}", stderr(&o));
}

#[test]
fn a_rosbags_written_bag_converts_with_the_pelvis_estimated() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("bag");
    let o = Command::new(python())
        .arg(format!("{ROOT}/tests/py/rosbags_cassie.py"))
        .arg(&bag)
        .arg("2.0")
        .arg(format!("{ROOT}/schemas/msg"))
        .output()
        .expect("python runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let log = std::fs::read_dir(&bag).unwrap().map(|e| e.unwrap().path()).find(|p| p.extension().is_some_and(|e| e == "mcap")).unwrap();
    let recipe = recipe_file(dir.path(), "");
    let out = dir.path().join("ds");
    let o = cassette(&["--json", "convert", log.to_str().unwrap(), "--recipe", recipe.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let ds = Dataset::open(&out).unwrap();
    assert_eq!(ds.manifest.extra["inputs"][0]["pelvis"], "estimated");
    let ep = ds.episodes().next().unwrap().unwrap();
    // 2 s: 67 actions (k = 0, 60, ..., 3960), each scored on the next state.
    assert_eq!(ep.len(), 67);
    for k in [0usize, 10, 66] {
        for i in 0..10 {
            let want = 0.01 * i as f32 + 0.001 * k as f32;
            assert!((ep.actions[k * 10 + i] - want).abs() < 1e-6, "step {k} action {i}");
        }
        assert_eq!(ep.command_speed[k], 0.5);
    }
    // The robot barely moves in this bag, so the estimated pelvis velocity stays small.
    let vx_at = 1 + 4 + 10; // apex49: pelvis_lin_vel_heading_x
    assert!(ep.observations.chunks(49).all(|o| o[vx_at].abs() < 0.5), "estimated vx");
}
