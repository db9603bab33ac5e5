//! export / import / split / inspect --deep from the command line, on a collected dataset.
use common::*;

mod common;

#[test]
fn export_import_split_and_deep_inspect_from_the_cli() {
    let tmp = tempfile::tempdir().unwrap();
    let recipe = small_recipe(tmp.path(), 2);
    let ds = tmp.path().join("ds");
    let p = |x: &std::path::Path| x.to_str().unwrap().to_string();
    assert!(cassette(&["collect", &p(&recipe), "--out", &p(&ds), "-q"]).status.success());

    let h5 = tmp.path().join("ds.hdf5");
    let o = cassette(&["export", &p(&ds), "--format", "d4rl", "--out", &p(&h5), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(s["episodes"], 6);
    let again = cassette(&["export", &p(&ds), "--format", "d4rl", "--out", &p(&h5)]);
    assert!(!again.status.success() && stderr(&again).contains("--force"), "{}", stderr(&again));

    let back = tmp.path().join("back");
    let o = cassette(&["import", &p(&h5), "--format", "d4rl", "--out", &p(&back), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(cassette(&["inspect", &p(&back)]).status.success());

    let png = tmp.path().join("coverage.png");
    let o = cassette(&["inspect", &p(&ds), "--deep", "--heatmap", &p(&png), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(r["deep"].is_object(), "{r}");
    assert_eq!(&std::fs::read(&png).unwrap()[..4], b"\x89PNG");
    // An existing heat map is kept without --force and replaced with it.
    std::fs::write(&png, b"mine").unwrap();
    let again = cassette(&["inspect", &p(&ds), "--deep", "--heatmap", &p(&png)]);
    assert!(!again.status.success() && stderr(&again).contains("--force"), "{}", stderr(&again));
    assert_eq!(std::fs::read(&png).unwrap(), b"mine");
    let o = cassette(&["inspect", &p(&ds), "--deep", "--heatmap", &p(&png), "--force"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(&std::fs::read(&png).unwrap()[..4], b"\x89PNG");

    let (a, b) = (tmp.path().join("train"), tmp.path().join("held"));
    let o = cassette(&["split", &p(&ds), "--train", "0.5", "--out", &format!("{},{}", p(&a), p(&b)), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(s["a"]["episodes"].as_u64().unwrap() + s["b"]["episodes"].as_u64().unwrap(), 6);
    assert!(cassette(&["inspect", &p(&a)]).status.success() && cassette(&["inspect", &p(&b)]).status.success());

    let bad = cassette(&["export", &p(&ds), "--format", "csv", "--out", &p(&tmp.path().join("x"))]);
    // An unknown format is a usage error now (clap checks the value): exit code 2.
    assert_eq!(bad.status.code(), Some(2));
    assert!(stderr(&bad).contains("csv"), "{}", stderr(&bad));
}

#[test]
fn log_info_lists_the_topics_of_real_ros2_bags() {
    let bag = format!("{ROOT}/../shared/testdata/rosbag2/rosbag2_tests/resources/mcap/cdr_test/cdr_test_0.mcap");
    let o = cassette(&["log-info", &bag, "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["info"]["profile"], "ros2");
    let topics = r["info"]["topics"].as_array().unwrap();
    assert!(
        !topics.is_empty()
            && topics.iter().all(|t| t["message_encoding"] == "cdr" && t["messages"].as_u64().unwrap() > 0),
        "{r}"
    );
    let missing = cassette(&["log-info", "/nonexistent.mcap"]);
    assert_eq!(missing.status.code(), Some(1));
    assert!(stderr(&missing).contains("/nonexistent.mcap"), "{}", stderr(&missing));
}

/// Runs tests/py/interop_check.py with the peer venv (MINARI_DATASETS_PATH set by the script).
fn interop_check(args: &[&str]) {
    let o = std::process::Command::new(python())
        .arg(format!("{ROOT}/tests/py/interop_check.py"))
        .args(args)
        .output()
        .expect("the peer venv runs (make deps)");
    assert!(o.status.success(), "interop_check.py {args:?}: {}", stderr(&o));
}

fn validate_scoring(ds: &std::path::Path) -> serde_json::Value {
    let out = ds.with_extension("report");
    let o = cassette(&[
        "validate",
        ds.to_str().unwrap(),
        "--steps",
        "200",
        "--eval-every",
        "200",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    serde_json::from_slice(&o.stdout).unwrap()
}

/// Files of a task cassette simulates, written by other tools: a D4RL file (h5py, no cassette
/// metadata) imported with `--env hopper`, and a Minari dataset whose env_spec is Hopper-v5
/// (recognised without the flag). Both become hopper data, scored by validate in the environment
/// instead of by held-out actions; the same D4RL file without `--env` stays foreign. A wrong
/// `--env` is refused naming the file, the field and both dims.
#[test]
fn imported_files_of_a_known_task_are_scored_in_its_environment() {
    let tmp = tempfile::tempdir().unwrap();
    let h5 = tmp.path().join("hopper-random.hdf5");
    interop_check(&["write-d4rl-hopper", h5.to_str().unwrap()]);
    let (h5s, d4rl) = (h5.to_str().unwrap(), tmp.path().join("d4rl"));
    let o = cassette(&["import", h5s, "--format", "d4rl", "--env", "hopper", "--out", d4rl.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("data of hopper, as given"), "{}", stdout(&o));
    let m: serde_json::Value = serde_json::from_slice(&std::fs::read(d4rl.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(
        (m["spec"]["observation_layout"].as_str(), m["spec"]["control_hz"].as_f64()),
        (Some("hopper"), Some(125.0)),
        "{m}"
    );
    let v = validate_scoring(&d4rl);
    assert_eq!(v["scoring"], "environment", "{v}");
    assert!(v["scores"][0]["final_score"].as_f64().is_some(), "{v}");

    let plain = tmp.path().join("plain");
    assert!(cassette(&["import", h5s, "--format", "d4rl", "--out", plain.to_str().unwrap()]).status.success());
    assert_eq!(validate_scoring(&plain)["scoring"], "held-out actions");

    let o = cassette(&[
        "import",
        h5s,
        "--format",
        "d4rl",
        "--env",
        "walker2d",
        "--out",
        tmp.path().join("w").to_str().unwrap(),
    ]);
    let e = stderr(&o);
    assert!(
        !o.status.success()
            && e.contains("hopper-random.hdf5")
            && e.contains("--env")
            && e.contains("walker2d has 17 observations and 6 actions")
            && e.contains("11 and 3"),
        "{e}"
    );
    assert!(!tmp.path().join("w").exists());
    let o = cassette(&[
        "import",
        h5s,
        "--format",
        "d4rl",
        "--env",
        "cassie",
        "--out",
        tmp.path().join("c").to_str().unwrap(),
    ]);
    assert!(!o.status.success() && stderr(&o).contains("--env: \"cassie\" is not an environment"), "{}", stderr(&o));

    let root = tmp.path().join("minari");
    interop_check(&["write-minari-hopper", root.to_str().unwrap(), "cassette/hopper-random-v0"]);
    let (src, minari) = (root.join("cassette/hopper-random-v0"), tmp.path().join("from-minari"));
    let o = cassette(&["import", src.to_str().unwrap(), "--format", "minari", "--out", minari.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("env_spec Hopper-v5 is hopper"), "{}", stdout(&o));
    assert_eq!(validate_scoring(&minari)["scoring"], "environment");
}
