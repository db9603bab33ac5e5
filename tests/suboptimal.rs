//! A Cassie recipe's sub-optimal data of known quality: `[relabel]` (the expert commanded another
//! speed than the one recorded, so it earns less for the recorded command) and `[degrade]` (an
//! expert observing with noise and acting late). Recorded per episode in `infos`, deterministic,
//! excluded from the evaluator's R_expert; out-of-range values named.
use cassette::dataset::Dataset;
use cassette::record::Episode;
use common::*;
use std::path::{Path, PathBuf};

mod common;

/// The common small recipe on two speeds (1.5, 2.5 m/s) × 4 episodes, longer and without
/// pushes, plus `sections`.
fn recipe(dir: &Path, sections: &str) -> PathBuf {
    let mut text = std::fs::read_to_string(small_recipe(dir, 7)).unwrap();
    for (from, to) in [
        ("speeds = [0.0, 1.0, 2.0]", "speeds = [1.5, 2.5]"),
        ("turn_rates = [0.0, 0.2]", "turn_rates = [0.0]"),
        ("episodes_per_command = 1", "episodes_per_command = 4"),
        ("warmup_seconds = 0.5", "warmup_seconds = 1.0"),
        ("gait_cycles = 2", "gait_cycles = 3"),
        ("probability = 0.5", "probability = 0.0"),
    ] {
        assert!(text.contains(from), "{from}");
        text = text.replace(from, to);
    }
    let path = dir.join("suboptimal.toml");
    std::fs::write(&path, format!("{text}\n{sections}\n")).unwrap();
    path
}

fn collect(recipe: &Path, out: &Path, workers: &str) -> Vec<Episode> {
    let o =
        cassette(&["collect", recipe.to_str().unwrap(), "--out", out.to_str().unwrap(), "-q", "--workers", workers]);
    assert!(o.status.success(), "{}", stderr(&o));
    Dataset::open(out).unwrap().episodes().collect::<cassette::Result<Vec<_>>>().unwrap()
}

fn mean_reward(ep: &Episode) -> f64 {
    ep.rewards.iter().map(|&r| r as f64).sum::<f64>() / ep.len() as f64
}

#[test]
fn relabelled_episodes_keep_the_recorded_command_and_earn_less_for_it() {
    let tmp = tempfile::tempdir().unwrap();
    let r = recipe(tmp.path(), "[relabel]\nshare = 0.5\nspeed_offset = [-1.0, -0.8]");
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    let eps = collect(&r, &a, "1");
    collect(&r, &b, "2");
    assert_eq!(parts(&a), parts(&b), "deterministic whatever the workers");
    let m: serde_json::Value = serde_json::from_slice(&std::fs::read(a.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(m["spec"]["infos"][0]["name"], "command_offset", "{}", m["spec"]["infos"]);
    assert_eq!(m["extra"]["relabel"]["share"], 0.5);

    let (mut clean, mut relabelled) = (vec![], vec![]);
    for ep in &eps {
        let offset = ep.infos[0][0];
        assert!(ep.infos[0].iter().all(|&o| o == offset), "one offset per episode");
        let recorded = ep.command_speed[0];
        assert!(
            ep.command_speed.iter().all(|&c| c == recorded) && (recorded == 1.5 || recorded == 2.5),
            "the grid's command is recorded"
        );
        // apex49's last value is the command the observation carries: the recorded one.
        assert!(
            ep.observations.chunks(49).all(|o| o[48] == recorded),
            "episode {}: the observation carries the recorded command",
            ep.episode_id
        );
        if offset == 0.0 {
            clean.push(ep)
        } else {
            assert!((-1.0..=-0.8).contains(&offset), "{offset}");
            relabelled.push(ep)
        }
    }
    assert!(!clean.is_empty() && !relabelled.is_empty(), "{} clean, {} relabelled", clean.len(), relabelled.len());
    for ep in &relabelled {
        let peers: Vec<f64> =
            clean.iter().filter(|c| c.command_speed[0] == ep.command_speed[0]).map(|c| mean_reward(c)).collect();
        if let Some(best) = peers.iter().copied().reduce(f64::min) {
            assert!(
                mean_reward(ep) < best,
                "episode {}: walking {} m/s slower earns less ({} vs {best})",
                ep.episode_id,
                -ep.infos[0][0],
                mean_reward(ep)
            );
        }
    }

    // validate's R_expert comes from the clean episodes only.
    let o = cassette(&["inspect", a.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn a_degraded_expert_acts_late_on_noisy_observations() {
    let tmp = tempfile::tempdir().unwrap();
    let plain = collect(&recipe(tmp.path(), ""), &tmp.path().join("plain"), "2");
    let r = recipe(tmp.path(), "[degrade]\nobservation_noise = 0.05\naction_delay = 3");
    let eps = collect(&r, &tmp.path().join("d"), "2");
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(tmp.path().join("d/manifest.json")).unwrap()).unwrap();
    assert_eq!(m["spec"]["infos"][0]["name"], "degraded");
    for (ep, clean) in eps.iter().zip(&plain) {
        assert!(ep.infos[0].iter().all(|&d| d == 1.0), "share 1: every episode degraded");
        let a = |t: usize| &ep.actions[t * 10..t * 10 + 10];
        // Step t executes decision t − 3; before that, decision 0 stands in.
        assert!(
            a(0) == a(1) && a(1) == a(2) && a(2) == a(3),
            "episode {}: the first decision stands in for the delay",
            ep.episode_id
        );
        assert!(a(4) != a(3), "episode {}: the second decision acts at step 4", ep.episode_id);
        assert!(
            a(0) != &clean.actions[..10],
            "episode {}: the noisy observation changes the first decision",
            ep.episode_id
        );
    }
    let d = recipe(tmp.path(), "[degrade]\naction_delay = 3\nshare = 0.0");
    let none = collect(&d, &tmp.path().join("none"), "2");
    assert!(
        none.iter().zip(&plain).all(|(e, c)| e.actions == c.actions && e.infos[0].iter().all(|&x| x == 0.0)),
        "share 0 is the expert"
    );
}

/// The shipped cassie-delay2-mix recipe (docs/results/cassie-offline-rl.md: TD3+BC beats BC on it): its late episodes mostly
/// fall (111 of 114 in the whole set), its expert episodes never. The first 24 of its 186 episodes
/// (speeds 0-0.3 m/s, where the late expert falls least).
#[test]
fn the_shipped_delay2_mix_falls_when_late_and_walks_when_not() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("mix");
    let recipe = format!("{ROOT}/collectors/cassie-delay2-mix.toml");
    let o =
        cassette(&["collect", &recipe, "--out", out.to_str().unwrap(), "-q", "--workers", "2", "--max-episodes", "24"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let eps = Dataset::open(&out).unwrap().episodes().collect::<cassette::Result<Vec<_>>>().unwrap();
    let fell = |ep: &Episode| ep.terminals.last() == Some(&true);
    // infos: action_noise, random_action, degraded.
    let late: Vec<&Episode> = eps.iter().filter(|e| e.infos[2][0] == 1.0).collect();
    let expert: Vec<&Episode> = eps.iter().filter(|e| e.infos[2][0] == 0.0).collect();
    assert!(late.len() >= 10 && expert.len() >= 6, "{} late, {} expert episodes", late.len(), expert.len());
    let late_falls = late.iter().filter(|e| fell(e)).count();
    assert!(3 * late_falls >= 2 * late.len(), "{late_falls} of {} late episodes fall", late.len());
    assert!(expert.iter().all(|e| !fell(e)), "the expert walks, noise or not");
}

#[test]
fn bad_suboptimal_values_are_named() {
    let tmp = tempfile::tempdir().unwrap();
    for (section, field, reason) in [
        ("[relabel]\nspeed_offset = [0.2, 0.8]", "relabel.speed_offset", "outside its range"),
        ("[relabel]\nspeed_offset = [-2.0, -0.5]", "relabel.speed_offset", "outside its range"),
        ("[relabel]\nspeed_offset = [0.5, -0.5]", "relabel.speed_offset", "range [low, high]"),
        ("[relabel]\nshare = 1.5", "relabel.share", "0..1"),
        ("[degrade]\naction_delay = 100", "degrade.action_delay", "more than 40"),
        ("[degrade]\nobservation_noise = -1", "degrade.observation_noise", "0..10"),
        ("[degrade]\ndelay = 2", "unknown field", "delay"),
    ] {
        let r = recipe(tmp.path(), section);
        let o = cassette(&["collect", r.to_str().unwrap(), "--out", tmp.path().join("x").to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(1), "{section}");
        let e = stderr(&o);
        assert!(e.contains("suboptimal.toml") && e.contains(field) && e.contains(reason), "{section}: {e}");
    }
}

/// `[command_change]`: a step and a ramp inside the episode, followed by the command columns and
/// the observation; the expert tracks the new speed.
#[test]
fn commands_change_inside_an_episode_in_a_step_or_a_ramp() {
    let tmp = tempfile::tempdir().unwrap();
    let step = collect(
        &recipe(tmp.path(), "[command_change]\nat = [1.0, 1.0]\nspeed = [0.5, 0.5]"),
        &tmp.path().join("step"),
        "2",
    );
    let control_dt = 1.0 / 33.333333333333336;
    let at = (1.0f64 / control_dt).round() as usize;
    for ep in &step {
        let first = ep.command_speed[0];
        assert!(
            ep.command_speed[..at].iter().all(|&c| c == first) && ep.command_speed[at..].iter().all(|&c| c == 0.5),
            "episode {}: a step at {at}",
            ep.episode_id
        );
        assert!(ep.observations.chunks(49).skip(at).all(|o| o[48] == 0.5), "the observation carries the new command");
        // The expert slows down toward 0.5 m/s by the end (pelvis x velocity, the recorded qvel).
        let qvel = ep.qvel.as_ref().unwrap();
        let tail: Vec<f64> = (ep.len() - 10..ep.len()).map(|t| qvel[t * 32]).collect();
        let mean = tail.iter().sum::<f64>() / tail.len() as f64;
        assert!((mean - 0.5).abs() < 0.35, "episode {}: walks {mean} m/s after the change to 0.5", ep.episode_id);
    }
    let ramp = collect(
        &recipe(tmp.path(), "[command_change]\nat = [1.0, 1.0]\nspeed = [0.5, 0.5]\nramp_seconds = 0.5"),
        &tmp.path().join("ramp"),
        "2",
    );
    let steps = (0.5f64 / control_dt).round() as usize;
    for ep in &ramp {
        let c = &ep.command_speed;
        assert!(
            c[at] < c[at - 1] && c[at] > 0.5 && c[at + steps - 1] == 0.5,
            "episode {}: a ramp of {steps} steps",
            ep.episode_id
        );
        assert!(c[at..at + steps].windows(2).all(|w| w[1] < w[0]), "monotone");
    }
    for (section, field) in [
        ("[command_change]\nspeed = [0.0, 3.5]", "command_change.speed"),
        ("[command_change]\nat = [3.0, 1.0]", "command_change.at"),
    ] {
        let r = recipe(tmp.path(), section);
        let o = cassette(&["collect", r.to_str().unwrap(), "--out", tmp.path().join("x").to_str().unwrap()]);
        assert!(o.status.code() == Some(1) && stderr(&o).contains(field), "{section}: {}", stderr(&o));
    }
}

/// Where some commands have clean episodes, a command whose episodes are all relabelled is not
/// scored (its R_expert would be the sub-optimal behaviour's).
#[test]
fn commands_without_a_clean_episode_are_not_scored() {
    let tmp = tempfile::tempdir().unwrap();
    let r = recipe(tmp.path(), "[relabel]\nshare = 0.8\nspeed_offset = [-1.0, -0.8]");
    let out = tmp.path().join("a");
    let eps = collect(&r, &out, "2");
    let clean: std::collections::BTreeSet<String> =
        eps.iter().filter(|e| e.infos[0][0] == 0.0).map(|e| format!("{:.1}", e.command_speed[0])).collect();
    let all: std::collections::BTreeSet<String> = eps.iter().map(|e| format!("{:.1}", e.command_speed[0])).collect();
    assert!(
        clean.len() == 1 && all.len() == 2,
        "the seed gives one command without a clean episode: clean {clean:?} of {all:?}"
    );
    let expert = assets().join("policies/apex/nodelta_neutral_StateEst_symmetry_speed0-3_freq1-2.actor.pt");
    let o = cassette(&[
        "evaluate",
        expert.to_str().unwrap(),
        "--dataset",
        out.to_str().unwrap(),
        "--conditions",
        "clean",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let scored: std::collections::BTreeSet<String> = v["results"][0]["commands"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| format!("{:.1}", c["speed"].as_f64().unwrap()))
        .collect();
    assert_eq!(scored, clean, "{v}");
}
