//! Interop exports checked by the real readers (h5py, minari, pyarrow, polars in the test venv, via
//! tests/py/interop_check.py), round trips back into cassette, imports of h5py-written D4RL files,
//! and the refusals: missing keys, unknown schema versions, existing outputs.
use std::path::{Path, PathBuf};
use std::process::Command;

use cassette::Error;
use cassette::dataset::synthetic::{synthetic_episode, synthetic_spec};
use cassette::dataset::{Dataset, DatasetWriter, Episode, ManifestMeta, WriteMode};
use cassette::interop::{self, EpisodeEnds, ExportOptions, Format, ImportOptions};
use serde_json::Value;

const REPO: &str = env!("CARGO_MANIFEST_DIR");

fn python(args: &[&str], env: &[(&str, &Path)]) -> Value {
    let py = Path::new(REPO).join(".deps/venv/bin/python");
    let mut cmd = Command::new(&py);
    cmd.arg(Path::new(REPO).join("tests/py/interop_check.py")).args(args);
    for (k, v) in env {
        cmd.env(k, v);
    }
    let out = cmd.output().unwrap_or_else(|e| panic!("cannot run {}: {e} (run `make deps`)", py.display()));
    assert!(out.status.success(), "interop_check.py {args:?} failed:\n{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("interop_check.py prints JSON")
}

/// Six episodes of 20..45 rows, obs 7, act 3, with qpos/qvel; odd ids end terminal, even in a timeout.
fn dataset(dir: &Path) -> Vec<Episode> {
    let spec = synthetic_spec(7, 3, true);
    let w = DatasetWriter::create(dir, spec.clone(), WriteMode::New).unwrap();
    let eps: Vec<Episode> = (0..6).map(|id| synthetic_episode(&spec, id, 20 + 5 * id as usize)).collect();
    for ep in &eps {
        w.write_episode(ep).unwrap();
    }
    w.finish(ManifestMeta { name: "interop".into(), ..Default::default() }).unwrap();
    eps
}

fn episodes(dir: &Path) -> Vec<Episode> {
    Dataset::open(dir).unwrap().episodes().map(Result::unwrap).collect()
}

fn floats(v: &Value) -> Vec<f32> {
    fn walk(v: &Value, out: &mut Vec<f32>) {
        match v {
            Value::Array(a) => a.iter().for_each(|x| walk(x, out)),
            x => out.push(x.as_f64().unwrap() as f32),
        }
    }
    let mut out = Vec::new();
    walk(v, &mut out);
    out
}

fn bools(v: &Value) -> Vec<bool> {
    v.as_array().unwrap().iter().map(|x| x.as_bool().unwrap()).collect()
}

#[test]
fn d4rl_export_reads_in_h5py_with_qlearning_transitions_and_round_trips() {
    let tmp = tempfile::tempdir().unwrap();
    let src = tmp.path().join("src");
    let eps = dataset(&src);
    let file = tmp.path().join("out.hdf5");
    let sum = interop::export(&src, Format::D4rl, &file, &ExportOptions::new()).unwrap();
    let n: usize = eps.iter().map(Episode::len).sum();
    assert_eq!((sum.episodes, sum.transitions as usize), (6, n));
    assert!(sum.bytes > 0);

    let v = python(&["d4rl", file.to_str().unwrap()], &[]);
    let key = |k: &str| &v["keys"][k];
    for (k, shape, dtype) in [
        ("observations", vec![n, 7], "float32"),
        ("actions", vec![n, 3], "float32"),
        ("next_observations", vec![n, 7], "float32"),
        ("rewards", vec![n], "float32"),
        ("terminals", vec![n], "bool"),
        ("timeouts", vec![n], "bool"),
        ("infos/qpos", vec![n, 35], "float64"),
        ("infos/qvel", vec![n, 32], "float64"),
    ] {
        let got: Vec<usize> = key(k)["shape"]
            .as_array()
            .unwrap_or_else(|| panic!("no {k}"))
            .iter()
            .map(|x| x.as_u64().unwrap() as usize)
            .collect();
        assert_eq!((got, key(k)["dtype"].as_str().unwrap()), (shape, dtype), "{k}");
        assert_eq!(key(k)["compression"], "gzip", "{k}");
    }
    assert_eq!(v["both_flags"], 0);
    assert_eq!(v["metadata"]["cassette_schema_version"], "1");
    assert_eq!(v["metadata"]["observation_layout"], "synthetic7");

    // Cassette's own view: every transition except timeout rows and the file's last row.
    let q = &v["qlearning"];
    let (mut obs, mut act, mut rew, mut term, mut next, mut rows) = (vec![], vec![], vec![], vec![], vec![], vec![]);
    let mut i = 0usize;
    for ep in &eps {
        for t in 0..ep.len() {
            if !ep.timeouts[t] && i + 1 < n {
                rows.push(i);
                obs.extend_from_slice(&ep.observations[t * 7..(t + 1) * 7]);
                act.extend_from_slice(&ep.actions[t * 3..(t + 1) * 3]);
                next.push((ep.terminals[t], ep.next_observations[t * 7..(t + 1) * 7].to_vec()));
                rew.push(ep.rewards[t]);
                term.push(ep.terminals[t]);
            }
            i += 1;
        }
    }
    let qrows: Vec<usize> = q["rows"].as_array().unwrap().iter().map(|x| x.as_u64().unwrap() as usize).collect();
    assert_eq!(qrows, rows);
    assert_eq!(floats(&q["observations"]), obs);
    assert_eq!(floats(&q["actions"]), act);
    assert_eq!(floats(&q["rewards"]), rew);
    assert_eq!(bools(&q["terminals"]), term);
    // d4rl takes the next row as next_obs; it equals cassette's next observation except on terminal
    // rows, where d4rl's crosses into the next episode and is masked by (1 - terminal).
    let qnext = floats(&q["next_observations"]);
    for (k, (terminal, want)) in next.iter().enumerate() {
        if !terminal {
            assert_eq!(&qnext[k * 7..(k + 1) * 7], &want[..], "transition {k}");
        }
    }

    // Back into cassette: identical episodes (ids, flags, values, infos).
    let back = tmp.path().join("back");
    let s = interop::import(&file, Format::D4rl, &back, &ImportOptions::new()).unwrap();
    assert!(s.spec_from_file);
    assert_eq!((s.episodes, s.episode_ends), (6, EpisodeEnds::Flags));
    assert_eq!(Dataset::open(&back).unwrap().manifest.spec, Dataset::open(&src).unwrap().manifest.spec);
    assert_eq!(episodes(&back), eps);
    assert!(cassette::dataset::inspect(&back).unwrap().is_ok());
}

#[test]
fn minari_export_loads_in_minari_and_round_trips() {
    let tmp = tempfile::tempdir().unwrap();
    let src = tmp.path().join("src");
    let eps = dataset(&src);
    let root = tmp.path().join("minari");
    let out = root.join("cassette/walk-v0");
    let opts = ExportOptions::new().dataset_id("cassette/walk-v0").ref_scores(1.0, 50.0);
    interop::export(&src, Format::Minari, &out, &opts).unwrap();
    let v = python(&["minari", root.to_str().unwrap(), "cassette/walk-v0"], &[]);
    assert_eq!(v["total_episodes"], 6);
    assert_eq!(v["total_steps"].as_u64().unwrap() as usize, eps.iter().map(Episode::len).sum::<usize>());
    assert_eq!((v["observation_shape"][0].as_u64(), v["action_shape"][0].as_u64()), (Some(7), Some(3)));
    assert_eq!((v["ref_min_score"].as_f64(), v["ref_max_score"].as_f64()), (Some(1.0), Some(50.0)));
    let got = v["episodes"].as_array().unwrap();
    assert_eq!(got.len(), 6);
    for (g, ep) in got.iter().zip(&eps) {
        let t = ep.len();
        let mut obs = ep.observations.clone();
        obs.extend_from_slice(&ep.next_observations[(t - 1) * 7..]);
        assert_eq!(floats(&g["observations"]), obs);
        assert_eq!(floats(&g["actions"]), ep.actions);
        assert_eq!(floats(&g["rewards"]), ep.rewards);
        assert_eq!(bools(&g["terminations"]), ep.terminals);
        assert_eq!(bools(&g["truncations"]), ep.timeouts);
        assert_eq!((g["rewards_dtype"].as_str(), g["obs_dtype"].as_str()), (Some("float64"), Some("float32")));
        assert!(g["info_keys"].as_array().unwrap().iter().any(|k| k == "qpos"));
    }
    let back = tmp.path().join("back");
    let s = interop::import(&out, Format::Minari, &back, &ImportOptions::new()).unwrap();
    assert!(s.spec_from_file);
    assert_eq!(episodes(&back), eps);
    // The data/ folder and the HDF5 file itself are accepted too.
    let again = tmp.path().join("again");
    interop::import(&out.join("data/main_data.hdf5"), Format::Minari, &again, &ImportOptions::new()).unwrap();
    assert_eq!(episodes(&again), eps);
}

#[test]
fn minari_arrow_and_parquet_storage_written_by_minari_import() {
    for format in ["arrow", "parquet"] {
        let tmp = tempfile::tempdir().unwrap();
        let root = tmp.path().join("minari");
        let id = format!("test/{format}-v0");
        let v = python(&["write-minari", root.to_str().unwrap(), &id, format], &[]);
        let back = tmp.path().join("back");
        let s = interop::import(&root.join(&id), Format::Minari, &back, &ImportOptions::new()).unwrap();
        assert!(!s.spec_from_file);
        let eps = episodes(&back);
        let want = v["episodes"].as_array().unwrap();
        assert_eq!((eps.len(), s.transitions as usize), (4, v["total_steps"].as_u64().unwrap() as usize), "{format}");
        for (ep, w) in eps.iter().zip(want) {
            let t = ep.len();
            let obs = floats(&w["observations"]); // T+1 rows of 5, float64 in minari, f32 here
            assert_eq!(obs.len(), (t + 1) * 5);
            assert_eq!(ep.observations, obs[..t * 5], "{format} observations");
            assert_eq!(ep.next_observations, obs[5..], "{format} next_observations");
            assert_eq!(ep.actions, floats(&w["actions"]), "{format} actions");
            assert_eq!(ep.rewards, floats(&w["rewards"]), "{format} rewards");
            assert_eq!(ep.terminals, bools(&w["terminations"]), "{format} terminations");
            assert_eq!(ep.timeouts, bools(&w["truncations"]), "{format} truncations");
        }
        // An episode folder without its file is named.
        std::fs::remove_dir_all(root.join(&id).join("data/2")).unwrap();
        std::fs::create_dir(root.join(&id).join("data/2")).unwrap();
        let e = interop::import(&root.join(&id), Format::Minari, &tmp.path().join("x"), &ImportOptions::new())
            .unwrap_err()
            .to_string();
        assert!(e.contains("data/2") && e.contains("part-0"), "{e}");
    }
}

#[test]
fn rllib_parquet_reads_in_pyarrow_and_polars() {
    let tmp = tempfile::tempdir().unwrap();
    let src = tmp.path().join("src");
    let eps = dataset(&src);
    let out = tmp.path().join("rllib");
    interop::export(&src, Format::Rllib, &out, &ExportOptions::new().rows_per_file(100)).unwrap();
    let v = python(&["rllib", out.to_str().unwrap()], &[]);
    let want = ["obs", "actions", "rewards", "new_obs", "terminateds", "truncateds", "eps_id", "t"];
    assert_eq!(v["columns"], serde_json::json!(want));
    assert_eq!(v["polars_columns"], serde_json::json!(want));
    let n: usize = eps.iter().map(Episode::len).sum();
    assert_eq!((v["rows"].as_u64(), v["polars_rows"].as_u64()), (Some(n as u64), Some(n as u64)));
    assert_eq!(v["eps_ids"], serde_json::json!([0, 1, 2, 3, 4, 5]));
    assert_eq!((v["terminateds"].as_u64(), v["truncateds"].as_u64()), (Some(3), Some(3)));
    assert_eq!(v["t_max"].as_u64(), Some(44));
    assert_eq!(floats(&v["obs_first"]), eps[0].observations[..7]);
    assert_eq!(floats(&v["new_obs_first"]), eps[0].next_observations[..7]);
    let sum: f64 = eps.iter().flat_map(|e| &e.rewards).map(|&r| f64::from(r)).sum();
    assert!((v["rewards_sum"].as_f64().unwrap() - sum).abs() < 1e-3);
    assert!(std::fs::read_dir(&out).unwrap().count() >= 2, "rows_per_file splits files");
}

#[test]
fn lerobot_layout_parses() {
    let tmp = tempfile::tempdir().unwrap();
    let src = tmp.path().join("src");
    let eps = dataset(&src);
    let out = tmp.path().join("lerobot");
    interop::export(&src, Format::Lerobot, &out, &ExportOptions::new()).unwrap();
    let v = python(&["lerobot", out.to_str().unwrap()], &[]);
    let info = &v["info"];
    let n: u64 = eps.iter().map(|e| e.len() as u64).sum();
    assert_eq!(info["codebase_version"], "v3.0");
    assert_eq!((info["total_episodes"].as_u64(), info["total_frames"].as_u64()), (Some(6), Some(n)));
    assert_eq!(info["fps"].as_f64(), Some(40.0));
    assert_eq!(info["features"]["observation.state"]["shape"], serde_json::json!([7]));
    assert_eq!(info["features"]["action"]["names"][0], "act0");
    assert_eq!(v["stats_keys"], serde_json::json!(["action", "next.reward", "observation.state"]));
    let data = &v["tables"]["data/chunk-000/file-000.parquet"];
    for c in [
        "observation.state",
        "action",
        "timestamp",
        "frame_index",
        "episode_index",
        "index",
        "task_index",
        "next.reward",
        "next.done",
    ] {
        assert!(data["columns"].as_array().unwrap().iter().any(|x| x == c), "data has no {c}");
    }
    assert!(
        v["tables"]["meta/tasks.parquet"].is_object()
            && v["tables"]["meta/episodes/chunk-000/file-000.parquet"].is_object()
    );
    let index: Vec<u64> = v["index"].as_array().unwrap().iter().map(|x| x.as_u64().unwrap()).collect();
    assert_eq!(index, (0..n).collect::<Vec<_>>());
    assert_eq!(v["done"].as_u64(), Some(6));
    assert_eq!(v["episodes"]["dataset_to_index"][5].as_u64(), Some(n));
    assert_eq!(v["state_width"], 7);
}

fn h5py_file(dir: &Path, variant: &str) -> (PathBuf, Value) {
    let p = dir.join(format!("{variant}.hdf5"));
    let v = python(&["write-d4rl", p.to_str().unwrap(), variant], &[]);
    (p, v)
}

#[test]
fn h5py_written_d4rl_files_import() {
    let tmp = tempfile::tempdir().unwrap();
    for (variant, ends, lens) in [
        ("full", EpisodeEnds::Flags, vec![7, 5, 9, 4]),
        ("floatflags", EpisodeEnds::Flags, vec![7, 5, 9, 4]),
        ("nexttimeouts", EpisodeEnds::TerminalsAndNextObservations, vec![7, 5, 9, 4]),
        // Neither timeouts nor next_observations: terminals and a 6-step limit.
        ("minimal", EpisodeEnds::TerminalsAndMaxEpisodeSteps, vec![6, 6, 6, 6, 1]),
    ] {
        let (file, want) = h5py_file(tmp.path(), variant);
        let out = tmp.path().join(format!("ds-{variant}"));
        let opts = ImportOptions { max_episode_steps: 6, ..ImportOptions::new() };
        let s = interop::import(&file, Format::D4rl, &out, &opts).unwrap();
        assert_eq!(s.episode_ends, ends, "{variant}");
        assert!(!s.spec_from_file);
        let ds = Dataset::open(&out).unwrap();
        assert_eq!(ds.manifest.spec.observation_layout, format!("imported:{variant}.hdf5"));
        assert_eq!(ds.manifest.spec.observations[2].name, "obs_2");
        let eps = episodes(&out);
        assert_eq!(eps.iter().map(Episode::len).collect::<Vec<_>>(), lens, "{variant}");
        let cat = |f: fn(&Episode) -> &Vec<f32>| eps.iter().flat_map(f).copied().collect::<Vec<f32>>();
        assert_eq!(cat(|e| &e.observations), floats(&want["observations"]), "{variant}");
        assert_eq!(cat(|e| &e.actions), floats(&want["actions"]), "{variant}");
        assert_eq!(cat(|e| &e.rewards), floats(&want["rewards"]), "{variant}");
        if variant != "minimal" {
            assert_eq!(cat(|e| &e.next_observations), floats(&want["next_observations"]), "{variant}");
            assert_eq!(
                eps.iter().map(|e| *e.terminals.last().unwrap()).collect::<Vec<_>>(),
                vec![false, true, false, false]
            );
        }
        assert!(cassette::dataset::inspect(&out).unwrap().is_ok(), "{variant}");
    }
}

#[test]
fn missing_key_and_unknown_version_are_named() {
    let tmp = tempfile::tempdir().unwrap();
    let (file, _) = h5py_file(tmp.path(), "noactions");
    let msg =
        interop::import(&file, Format::D4rl, &tmp.path().join("a"), &ImportOptions::new()).unwrap_err().to_string();
    assert!(msg.contains("noactions.hdf5: actions: is missing"), "{msg}");
    assert!(!tmp.path().join("a").exists());
    let (file, _) = h5py_file(tmp.path(), "badversion");
    let msg =
        interop::import(&file, Format::D4rl, &tmp.path().join("b"), &ImportOptions::new()).unwrap_err().to_string();
    assert!(msg.contains("cassette_schema_version: is 99") && msg.contains("reads schema_version 1"), "{msg}");

    // Minari: a metadata.json from another schema version.
    let src = tmp.path().join("src");
    dataset(&src);
    let out = tmp.path().join("m");
    interop::export(&src, Format::Minari, &out, &ExportOptions::new()).unwrap();
    let meta = out.join("data/metadata.json");
    let text = std::fs::read_to_string(&meta)
        .unwrap()
        .replace("\"cassette_schema_version\": 1", "\"cassette_schema_version\": 2");
    std::fs::write(&meta, text).unwrap();
    let msg =
        interop::import(&out, Format::Minari, &tmp.path().join("c"), &ImportOptions::new()).unwrap_err().to_string();
    assert!(msg.contains("is 2") && msg.contains("reads schema_version 1"), "{msg}");
}

#[test]
fn writers_refuse_to_overwrite_without_force_and_leave_no_partial_output() {
    let tmp = tempfile::tempdir().unwrap();
    let src = tmp.path().join("src");
    dataset(&src);
    for (format, name) in
        [(Format::D4rl, "x.hdf5"), (Format::Minari, "m"), (Format::Rllib, "r"), (Format::Lerobot, "l")]
    {
        let out = tmp.path().join(name);
        interop::export(&src, format, &out, &ExportOptions::new()).unwrap();
        let err = interop::export(&src, format, &out, &ExportOptions::new()).unwrap_err();
        assert!(matches!(err, Error::OutputExists { .. }), "{format}: {err}");
        interop::export(&src, format, &out, &ExportOptions::new().force(true)).unwrap();
    }
    // --force never deletes something that is not an output of that format.
    let other = tmp.path().join("notes.txt");
    std::fs::write(&other, "keep me").unwrap();
    let msg = interop::export(&src, Format::D4rl, &other, &ExportOptions::new().force(true)).unwrap_err().to_string();
    assert!(msg.contains("was not made by cassette"), "{msg}");
    assert_eq!(std::fs::read_to_string(&other).unwrap(), "keep me");
    // A failed export (no such dataset) leaves nothing behind, not even a temp file.
    let before: Vec<_> = std::fs::read_dir(tmp.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert!(
        interop::export(&tmp.path().join("missing"), Format::D4rl, &tmp.path().join("y.hdf5"), &ExportOptions::new())
            .is_err()
    );
    let after: Vec<_> = std::fs::read_dir(tmp.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(before.len(), after.len());
    // Import refuses an existing dataset too.
    let file = tmp.path().join("x.hdf5");
    let err = interop::import(&file, Format::D4rl, &src, &ImportOptions::new()).unwrap_err();
    assert!(matches!(err, Error::OutputExists { .. }), "{err}");
}
