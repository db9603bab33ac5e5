//! `cassette envs`: the listing of every environment (text and --json), and a missing model file
//! listed as an error naming it, with exit code 1.
mod common;

use serde_json::Value;

#[test]
fn lists_every_environment_with_dims_rates_and_score_references() {
    let out = common::cassette(&["envs", "--json"]);
    assert!(out.status.success(), "{}", common::stderr(&out));
    let v: Value = serde_json::from_str(&common::stdout(&out)).unwrap();
    assert_eq!(v["ok"], true);
    let envs = v["envs"].as_array().unwrap();
    let ids: Vec<&str> = envs.iter().map(|e| e["id"].as_str().unwrap()).collect();
    let known: Vec<&str> = cassette::env::EnvId::ALL.iter().map(|e| e.as_str()).collect();
    assert_eq!(ids, known);
    let hopper = &envs[4];
    assert_eq!((hopper["obs_dim"].as_u64(), hopper["action_dim"].as_u64()), (Some(11), Some(3)));
    assert_eq!((hopper["control_hz"].as_f64(), hopper["max_episode_steps"].as_u64()), (Some(125.0), Some(1000)));
    assert_eq!((hopper["score_random"].as_f64(), hopper["score_expert"].as_f64()), (Some(-20.272305), Some(3234.3)));
    assert!(hopper["model"].as_str().unwrap().ends_with("gymnasium/hopper.xml"));
    let umaze = &envs[1];
    assert_eq!(
        (umaze["obs_dim"].as_u64(), umaze["control_hz"].as_f64(), umaze["model"].as_str()),
        (Some(4), Some(100.0), Some("generated MJCF"))
    );
    assert_eq!(envs[6]["control_hz"].as_f64(), Some(20.0), "halfcheetah: 0.01 s x 5 frames");
    let cassie = &envs[7];
    assert_eq!(
        (cassie["obs_dim"].as_u64(), cassie["action_dim"].as_u64()),
        (Some(49), Some(10)),
        "apex49, ten motor targets"
    );
    assert!(cassie["score_random"].is_null(), "D4RL has no Cassie references");

    let text = common::stdout(&common::cassette(&["envs"]));
    assert!(text.contains("maze2d-large") && text.contains("Walker2d-v5 (gymnasium 1.4.0)"), "{text}");
}

#[test]
fn a_missing_model_is_listed_as_an_error_and_fails_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_cassette"))
        .arg("--assets")
        .arg(dir.path())
        .args(["envs", "--json"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let v: Value = serde_json::from_str(&common::stdout(&out)).unwrap();
    assert_eq!(v["ok"], false);
    assert_eq!(v["envs"][0]["obs_dim"].as_u64(), Some(4), "the mazes need no files");
    let err = v["envs"][4]["error"].as_str().unwrap();
    assert!(err.contains("asset gymnasium/hopper.xml not found"), "{err}");
}
