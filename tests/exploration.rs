//! A Cassie recipe's `[exploration]`: noise levels per episode or per transition, and random actions, executed and
//! recorded with `infos.action_noise` / `infos.random_action`; deterministic; bad values named.
use cassette::dataset::Dataset;
use cassette::record::Episode;
use common::*;
use std::path::{Path, PathBuf};

mod common;

fn with_exploration(dir: &Path, section: &str) -> PathBuf {
    let base = std::fs::read_to_string(small_recipe(dir, 5)).unwrap();
    let path = dir.join("explore.toml");
    std::fs::write(&path, format!("{base}\n[exploration]\n{section}\n")).unwrap();
    path
}

fn collect(recipe: &Path, out: &Path, extra: &[&str]) -> Vec<Episode> {
    let mut args =
        vec!["collect", recipe.to_str().unwrap(), "--out", out.to_str().unwrap(), "-q", "--max-episodes", "4"];
    args.extend_from_slice(extra);
    let o = cassette(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    Dataset::open(out).unwrap().episodes().collect::<cassette::Result<Vec<_>>>().unwrap()
}

/// Collects `recipe` with one worker and with two; asserts the parts agree; returns the episodes
/// and the manifest.
fn collect_deterministic(tmp: &Path, plain: &[Episode], recipe: &Path) -> (Vec<Episode>, serde_json::Value, PathBuf) {
    let (a, b) = (tmp.join("a"), tmp.join("b"));
    let explored = collect(recipe, &a, &["--workers", "1"]);
    collect(recipe, &b, &["--workers", "2"]);
    assert_eq!(parts(&a), parts(&b), "deterministic whatever the workers");
    assert_eq!(explored.len(), plain.len());
    let m = serde_json::from_slice(&std::fs::read(a.join("manifest.json")).unwrap()).unwrap();
    (explored, m, a)
}

#[test]
fn noise_levels_and_random_actions_are_executed_and_recorded() {
    let tmp = tempfile::tempdir().unwrap();
    let plain = collect(&small_recipe(tmp.path(), 5), &tmp.path().join("plain"), &[]);
    let recipe = with_exploration(tmp.path(), "action_noise = [0.0, 0.1]\nepsilon = 0.05");
    let (explored, m, a) = collect_deterministic(tmp.path(), &plain, &recipe);
    assert_eq!(m["spec"]["infos"][0]["name"], "action_noise");
    assert_eq!(m["extra"]["exploration"]["epsilon"], 0.05);

    let mut random_steps = 0;
    for (ep, clean) in explored.iter().zip(&plain) {
        let n = ep.len();
        let level = [0.0, 0.1][ep.episode_id as usize % 2];
        assert!(ep.infos[0].iter().all(|&l| l == level), "episode {}: one level per episode", ep.episode_id);
        let random: Vec<bool> = ep.infos[1].iter().map(|&r| r == 1.0).collect();
        assert_eq!(random.len(), n);
        random_steps += random.iter().filter(|&&r| r).count();
        // Until the first random action, a level-0 episode is the expert's own; noise changes it at once.
        let first_random = random.iter().position(|&r| r).unwrap_or(n);
        let same = |t: usize| ep.actions[t * 10..t * 10 + 10] == clean.actions[t * 10..t * 10 + 10];
        if level == 0.0 {
            assert!(
                (0..first_random.min(clean.len())).all(same),
                "episode {}: a level-0 episode follows the expert",
                ep.episode_id
            );
        } else {
            assert!(!same(0), "episode {}: noise on the first action", ep.episode_id);
        }
        if first_random < n.min(clean.len()) {
            assert!(!same(first_random), "episode {}: the random action is executed and recorded", ep.episode_id);
        }
    }
    let total: usize = explored.iter().map(Episode::len).sum();
    let share = random_steps as f64 / total as f64;
    assert!((0.02..0.09).contains(&share), "epsilon 0.05 gave {share:.3} random actions");

    // The validator reads the data as clean: noisy actions stay inside the PD-target envelope.
    let o = cassette(&["inspect", a.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", stdout(&o));

    // inspect --deep on 180 transitions: too sparse for the action-coverage verdict, and it says so.
    let o = cassette(&["inspect", a.to_str().unwrap(), "--deep", "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let c = &v["deep"]["action_coverage"];
    assert_eq!((c["too_sparse"].as_bool(), c["one_action_per_state"].as_bool()), (Some(true), Some(false)), "{c}");
    assert_eq!(c["by_noise_level"].as_array().unwrap().len(), 2, "{c}");
    let text = stdout(&cassette(&["inspect", a.to_str().unwrap(), "--deep"]));
    assert!(text.contains("too few transitions to tell how many actions a state holds"), "{text}");
}

/// `level_per = "transition"`: every step draws one of the levels, and the column says which.
#[test]
fn noise_levels_drawn_per_transition_are_recorded_per_transition() {
    let tmp = tempfile::tempdir().unwrap();
    let plain = collect(&small_recipe(tmp.path(), 5), &tmp.path().join("plain"), &[]);
    let recipe = with_exploration(tmp.path(), "action_noise = [0.0, 0.1]\nlevel_per = \"transition\"");
    let (explored, m, _) = collect_deterministic(tmp.path(), &plain, &recipe);
    assert_eq!(m["extra"]["exploration"]["level_per"], "transition");
    let (mut noisy, mut total) = (0, 0);
    for (ep, clean) in explored.iter().zip(&plain) {
        let levels = &ep.infos[0];
        assert_eq!(levels.len(), ep.len());
        assert!(levels.iter().all(|&l| l == 0.0 || l == 0.1), "episode {}: {levels:?}", ep.episode_id);
        assert!(
            levels.contains(&0.0) && levels.contains(&0.1),
            "episode {}: both levels inside one episode",
            ep.episode_id
        );
        noisy += levels.iter().filter(|&&l| l == 0.1).count();
        total += levels.len();
        // The first action is the expert's own exactly when its level is 0.
        let first_is_experts = ep.actions[..10] == clean.actions[..10];
        assert_eq!(first_is_experts, levels[0] == 0.0, "episode {}", ep.episode_id);
    }
    let share = noisy as f64 / total as f64;
    assert!((0.35..0.65).contains(&share), "two levels drawn uniformly gave {share:.3} at 0.1");
}

/// The shipped speed-only-explore recipe (noise 0 / 5 / 10% by episode): inspect --deep finds one
/// action per state in its noiseless episodes and more in its noisy ones, as the table in docs/inspect-merge-split.md.
#[test]
fn inspect_deep_tells_explored_states_from_the_experts_own() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("explore");
    let recipe = format!("{}/collectors/speed-only-explore.toml", ROOT);
    let o = cassette(&["collect", &recipe, "--out", out.to_str().unwrap(), "--workers", "2", "-q"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = cassette(&["inspect", out.to_str().unwrap(), "--deep", "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let c = &v["deep"]["action_coverage"];
    let levels = c["by_noise_level"].as_array().unwrap();
    let share = |i: usize| levels[i]["multi_action_share"].as_f64().unwrap();
    let spread = |i: usize| levels[i]["spread_median"].as_f64().unwrap();
    assert_eq!(levels.len(), 3, "{c}");
    assert_eq!(c["too_sparse"], false, "{c}");
    assert!(share(0) < 0.3 && share(1) > 0.5 && share(2) > 0.6, "{c}");
    assert!(spread(0) < 0.005 && spread(1) > 0.015 && spread(2) > spread(1), "{c}");
    assert_eq!(c["one_action_per_state"], false, "{c}");
}

#[test]
fn bad_exploration_values_are_named() {
    let tmp = tempfile::tempdir().unwrap();
    for (section, field) in [
        ("action_noise = [1.5]", "exploration.action_noise"),
        ("action_noise = []", "exploration.action_noise"),
        ("epsilon = -0.1", "exploration.epsilon"),
        ("epsilon = nan", "exploration.epsilon"),
        ("sigma = 0.1", "unknown field"),
        ("level_per = \"step\"", "level_per"),
    ] {
        let recipe = with_exploration(tmp.path(), section);
        let o = cassette(&["collect", recipe.to_str().unwrap(), "--out", tmp.path().join("x").to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(1), "{section}");
        assert!(stderr(&o).contains("explore.toml") && stderr(&o).contains(field), "{section}: {}", stderr(&o));
    }
}
