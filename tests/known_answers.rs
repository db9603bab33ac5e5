//! Known answers the trainer and validate's verdict must keep giving, sized for minutes, so a
//! regression fails here rather than in a day-long study. On the speed sweep with executed
//! exploration (collectors/speed-only-explore.toml), the Cassie grid found TD3+BC at α = 0.25
//! walking (90.1 after 20,000 updates) where the paper's α = 2.5 falls (10.1), and BC recovering
//! the expert (docs/results/cassie-offline-rl). After 6,000 updates the same holds: validate must
//! call offline RL learnable at α = 0.25, the paper's α must fall, and BC must walk.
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
