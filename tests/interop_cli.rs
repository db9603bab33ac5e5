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
    assert!(!topics.is_empty() && topics.iter().all(|t| t["message_encoding"] == "cdr" && t["messages"].as_u64().unwrap() > 0), "{r}");
    let missing = cassette(&["log-info", "/nonexistent.mcap"]);
    assert_eq!(missing.status.code(), Some(1));
    assert!(stderr(&missing).contains("/nonexistent.mcap"), "{}", stderr(&missing));
}
