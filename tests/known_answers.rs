//! Known answers the trainer and validate's verdict must keep giving, sized for minutes, so a
//! regression fails here rather than in a day-long study. On the speed sweep with executed
//! exploration (collectors/speed-only-explore.toml), the Cassie grid found TD3+BC at α = 0.25
//! walking (90.1 after 20,000 updates) where the paper's α = 2.5 falls (10.1), and BC recovering
//! the expert (docs/results/cassie-offline-rl). After 6,000 updates the same holds: validate must
//! call offline RL learnable at α = 0.25, the paper's α must fall, and BC must walk. On
//! hopper's expert data (the committed expert policy, collectors/d4rl/hopper-expert.toml cut to
//! 100k steps) BC and TD3+BC both recover the expert and offline TD3 fails, as in the seed grid.
mod common;

use common::{cassette, stderr, stdout};

#[test]
fn td3bc_at_a_quarter_learns_the_exploration_sweep_where_the_paper_s_alpha_falls() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = tmp.path().join("speed-only-explore");
    let recipe = format!("{}/collectors/speed-only-explore.toml", common::ROOT);
    let o = cassette(&["collect", &recipe, "--out", ds.to_str().unwrap(), "--workers", "2", "--quiet"]);
    assert!(o.status.success(), "collect failed: {}", stderr(&o));
    let o = cassette(&[
        "validate",
        ds.to_str().unwrap(),
        "--alphas",
        "0.25,2.5",
        "--steps",
        "6000",
        "--eval-every",
        "2000",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_str(stdout(&o).trim()).unwrap();
    let score = |algo: &str, alpha: Option<f64>| {
        let s = v["scores"].as_array().unwrap().iter().find(|s| s["algo"] == algo && s["alpha"].as_f64() == alpha);
        s.and_then(|s| s["final_score"].as_f64()).unwrap_or(f64::NEG_INFINITY)
    };
    let (bc, quarter, paper, td3) =
        (score("bc", None), score("td3bc", Some(0.25)), score("td3bc", Some(2.5)), score("td3", None));
    assert!(bc >= 90.0, "BC recovers the expert: {bc:.1}\n{v}");
    assert!(quarter >= 75.0, "TD3+BC at α = 0.25 walks: {quarter:.1}\n{v}");
    assert!(paper < 20.0, "TD3+BC at the paper's α falls on this data: {paper:.1}\n{v}");
    assert!(quarter > paper + 50.0, "α = 0.25 beats the paper's α by far: {quarter:.1} against {paper:.1}");
    assert!(td3 < 20.0, "offline TD3 without the BC term fails: {td3:.1}\n{v}");
    assert_eq!(v["behaviour_cloning"]["verdict"], "learnable", "{v}");
    assert_eq!(v["offline_rl"]["verdict"], "learnable", "{v}");
    assert_eq!(v["offline_rl_alpha"], 0.25, "{v}");
}

#[test]
fn bc_and_td3bc_recover_hopper_s_expert_where_offline_td3_fails() {
    let tmp = tempfile::tempdir().unwrap();
    let shipped = std::fs::read_to_string(format!("{}/collectors/d4rl/hopper-expert.toml", common::ROOT)).unwrap();
    let recipe = tmp.path().join("hopper-expert.toml");
    std::fs::write(&recipe, shipped.replace("steps = 1000000", "steps = 100000")).unwrap();
    let ds = tmp.path().join("hopper-expert");
    let o = cassette(&["collect", recipe.to_str().unwrap(), "--out", ds.to_str().unwrap(), "--quiet"]);
    assert!(o.status.success(), "collect failed: {}", stderr(&o));
    let o = cassette(&[
        "validate",
        ds.to_str().unwrap(),
        "--alphas",
        "2.5",
        "--steps",
        "12000",
        "--eval-every",
        "2000",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_str(stdout(&o).trim()).unwrap();
    let learner = |algo: &str| v["scores"].as_array().unwrap().iter().find(|s| s["algo"] == algo).unwrap().clone();
    let (bc, td3bc, td3) = (learner("bc"), learner("td3bc"), learner("td3"));
    let f = |s: &serde_json::Value, k: &str| s[k].as_f64().unwrap_or(f64::NAN);
    // TD3+BC swings from one evaluation to the next on hopper (as in the seed grid's long runs),
    // so it must reach 90, not end there.
    assert!(f(&bc, "final_score") >= 90.0, "BC recovers the expert: {bc}");
    assert!(f(&td3bc, "best_score") >= 90.0, "TD3+BC reaches the expert: {td3bc}");
    assert!(f(&td3, "best_score") < 20.0 && f(&td3, "fall_rate") == 1.0, "offline TD3 fails: {td3}");
    assert!(
        f(&td3, "q_max") > 1.4 * f(&td3bc, "q_max"),
        "TD3's critic climbs past TD3+BC's (it diverges over a longer run): {td3} {td3bc}"
    );
    assert_eq!(v["behaviour_cloning"]["verdict"], "learnable", "{v}");
}
