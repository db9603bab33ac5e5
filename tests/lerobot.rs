//! The LeRobot export loaded by LeRobot itself (`LeRobotDataset`, offline, tests/py/lerobot_check.py):
//! every frame's values, the task string, the episode table and a DataLoader batch. LeRobot pulls
//! torch (several GB), so this test is not in `make test`: `make test-lerobot` installs lerobot
//! into .deps/bench-venv and runs it.
use std::path::Path;
use std::process::Command;

use cassette::dataset::synthetic::{synthetic_episode, synthetic_spec};
use cassette::dataset::{DatasetWriter, Episode, ManifestMeta, WriteMode};
use cassette::interop::{self, ExportOptions, Format};

#[test]
#[ignore = "needs lerobot (and torch) in .deps/bench-venv: run `make test-lerobot`"]
fn lerobot_loads_the_export_frame_for_frame() {
    let tmp = tempfile::tempdir().unwrap();
    let src = tmp.path().join("src");
    let spec = synthetic_spec(7, 3, true);
    let w = DatasetWriter::create(&src, spec.clone(), WriteMode::New).unwrap();
    let eps: Vec<Episode> = (0..4).map(|id| synthetic_episode(&spec, id, 12 + 4 * id as usize)).collect();
    for e in &eps {
        w.write_episode(e).unwrap();
    }
    w.finish(ManifestMeta { name: "lerobot".into(), ..Default::default() }).unwrap();
    let root = tmp.path().join("cassette/walk");
    interop::export(&src, Format::Lerobot, &root, &ExportOptions::new()).unwrap();

    let repo = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = Command::new(repo.join(".deps/bench-venv/bin/python"))
        .arg(repo.join("tests/py/lerobot_check.py"))
        .args([root.to_str().unwrap(), "cassette/walk"])
        .output()
        .expect("run .deps/bench-venv/bin/python (make test-lerobot creates it)");
    assert!(out.status.success(), "LeRobotDataset failed:\n{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let n: usize = eps.iter().map(Episode::len).sum();
    assert_eq!((v["num_episodes"].as_u64(), v["num_frames"].as_u64()), (Some(4), Some(n as u64)));
    assert_eq!(v["fps"].as_f64(), Some(spec.control_hz));
    let lengths: Vec<usize> = eps.iter().map(Episode::len).collect();
    assert_eq!(v["episode_lengths"], serde_json::json!(lengths));
    let floats =
        |x: &serde_json::Value| x.as_array().unwrap().iter().map(|f| f.as_f64().unwrap() as f32).collect::<Vec<f32>>();
    let frames = v["frames"].as_array().unwrap();
    let mut i = 0;
    for (e, ep) in eps.iter().enumerate() {
        for t in 0..ep.len() {
            let f = &frames[i];
            assert_eq!(floats(&f["state"]), ep.observations[t * 7..(t + 1) * 7], "frame {i} state");
            assert_eq!(floats(&f["action"]), ep.actions[t * 3..(t + 1) * 3], "frame {i} action");
            assert_eq!(f["reward"].as_f64().unwrap() as f32, ep.rewards[t], "frame {i} reward");
            assert_eq!(f["done"].as_bool(), Some(t + 1 == ep.len()), "frame {i} done");
            assert_eq!(
                (f["episode_index"].as_u64(), f["frame_index"].as_u64(), f["index"].as_u64()),
                (Some(e as u64), Some(t as u64), Some(i as u64))
            );
            assert!(
                (f["timestamp"].as_f64().unwrap() - t as f64 / spec.control_hz).abs() < 1e-4,
                "frame {i} timestamp"
            );
            assert!(f["task"].as_str().is_some_and(|s| !s.is_empty() && s != "0"), "the task string: {}", f["task"]);
            i += 1;
        }
    }
    assert_eq!(v["batch_shapes"]["observation.state"], serde_json::json!([16, 7]));
    assert_eq!(v["batch_shapes"]["action"], serde_json::json!([16, 3]));
}
