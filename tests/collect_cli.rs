//! `cassette collect` end to end: determinism, resume after a kill, shards, flags, and errors.
use common::*;
use std::process::Command;
use std::time::{Duration, Instant};

mod common;

fn collect(recipe: &std::path::Path, out: &std::path::Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec!["collect", recipe.to_str().unwrap(), "--out", out.to_str().unwrap(), "-q"];
    args.extend_from_slice(extra);
    cassette(&args)
}

/// The small recipe (seed `seed`) in `dir`, and `dir/ds` collected from its first two episodes.
fn two_episode_dataset(dir: &std::path::Path, seed: u64) -> (std::path::PathBuf, std::path::PathBuf) {
    let (recipe, out) = (small_recipe(dir, seed), dir.join("ds"));
    let o = collect(&recipe, &out, &["--max-episodes", "2"]);
    assert!(o.status.success(), "{}", stderr(&o));
    (recipe, out)
}

#[test]
fn same_seed_gives_identical_dataset_whatever_the_workers() {
    let tmp = tempfile::tempdir().unwrap();
    let recipe = small_recipe(tmp.path(), 11);
    let (a, b, c) = (tmp.path().join("a"), tmp.path().join("b"), tmp.path().join("c"));
    for (out, workers) in [(&a, "1"), (&b, "2")] {
        let o = collect(&recipe, out, &["--workers", workers]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    assert_eq!(parts(&a).len(), 6);
    assert_eq!(parts(&a), parts(&b), "1 and 2 workers must write the same bytes");
    let o = collect(&recipe, &c, &["--seed", "12"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_ne!(parts(&a), parts(&c), "another seed draws other pushes");

    let manifest: serde_json::Value = serde_json::from_slice(&std::fs::read(a.join("manifest.json")).unwrap()).unwrap();
    let text = manifest.to_string();
    for key in ["recipe", "recipe_text", "seeds", "assets", "git_commit"] {
        assert!(text.contains(key), "manifest lacks {key}: {text:.400}");
    }
    assert!(
        text.contains("65be0ad611e37419e4fb1e9ef4c5de87052cda033c5d35a8bb707019275fbb22"),
        "policy sha256 recorded"
    );
    let inspect = cassette(&["inspect", a.to_str().unwrap(), "--json"]);
    assert!(inspect.status.success(), "{}", stdout(&inspect));
    let report: serde_json::Value = serde_json::from_slice(&inspect.stdout).unwrap();
    assert_eq!(report["summary"]["episodes"], 6);
}

#[test]
fn a_killed_run_resumes_to_the_same_dataset() {
    let tmp = tempfile::tempdir().unwrap();
    let recipe = small_recipe(tmp.path(), 3);
    let (full, killed) = (tmp.path().join("full"), tmp.path().join("killed"));
    assert!(collect(&recipe, &full, &[]).status.success());

    let kept = collect_killed_after(&recipe, &killed, &[], &killed, 2);
    assert!((2..6).contains(&kept), "killed after {kept} episodes");
    assert!(!killed.join("manifest.json").exists(), "an interrupted run has no manifest");

    let again = collect(&recipe, &killed, &[]);
    assert!(!again.status.success() && stderr(&again).contains("--resume"), "{}", stderr(&again));
    let resumed = collect(&recipe, &killed, &["--resume", "--json"]);
    assert!(resumed.status.success(), "{}", stderr(&resumed));
    let summary: serde_json::Value = serde_json::from_slice(&resumed.stdout).unwrap();
    assert_eq!(summary["skipped_existing"], kept as u64);
    assert_eq!(summary["complete"], true);
    assert_eq!(parts(&full), parts(&killed), "resumed dataset equals the uninterrupted one");
}

#[test]
fn a_killed_force_run_leaves_the_old_dataset_in_place() {
    let tmp = tempfile::tempdir().unwrap();
    let (recipe, out) = two_episode_dataset(tmp.path(), 3);
    let (old_manifest, old_parts) = (std::fs::read(out.join("manifest.json")).unwrap(), parts(&out));

    // Another seed, so every part of the new run differs from the old one under its name.
    let staged = tmp.path().join(".ds.tmp");
    let landed = collect_killed_after(&recipe, &out, &["--force", "--seed", "4", "--workers", "1"], &staged, 1);
    assert!((1..6).contains(&landed), "killed after {landed} new episodes were written");
    assert_eq!(std::fs::read(out.join("manifest.json")).unwrap(), old_manifest, "the old manifest is untouched");
    assert_eq!(parts(&out), old_parts, "the old parts are untouched");
    let inspect = cassette(&["inspect", out.to_str().unwrap(), "--json"]);
    assert!(inspect.status.success(), "{}", stdout(&inspect));
    let report: serde_json::Value = serde_json::from_slice(&inspect.stdout).unwrap();
    assert_eq!(report["summary"]["episodes"], 2);

    // The next --force run clears the stale stage and replaces the dataset whole.
    let o = collect(&recipe, &out, &["--force", "--seed", "4", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let summary: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!((summary["complete"].as_bool(), summary["skipped_existing"].as_u64()), (Some(true), Some(0)));
    assert_eq!(parts(&out).len(), 6);
    assert!(!staged.exists(), "no stage left behind");
    assert_ne!(std::fs::read(out.join("manifest.json")).unwrap(), old_manifest);
    assert!(cassette(&["inspect", out.to_str().unwrap()]).status.success());
}

/// Starts `collect`, kills it (SIGKILL: no cleanup runs) once `watch` holds `parts` part files,
/// and returns how many it held by then.
fn collect_killed_after(
    recipe: &std::path::Path,
    out: &std::path::Path,
    extra: &[&str],
    watch: &std::path::Path,
    parts: usize,
) -> usize {
    let mut child = Command::new(env!("CARGO_BIN_EXE_cassette"))
        .args([
            "--assets",
            assets().to_str().unwrap(),
            "collect",
            recipe.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "-q",
        ])
        .args(extra)
        .spawn()
        .unwrap();
    let start = Instant::now();
    while parts_or_empty(watch) < parts && start.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    parts_or_empty(watch)
}

fn parts_or_empty(dir: &std::path::Path) -> usize {
    std::fs::read_dir(dir.join("data"))
        .map(|d| d.filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "parquet")).count())
        .unwrap_or(0)
}

#[test]
fn shards_form_one_dataset() {
    let tmp = tempfile::tempdir().unwrap();
    let recipe = small_recipe(tmp.path(), 5);
    let (whole, sharded) = (tmp.path().join("whole"), tmp.path().join("sharded"));
    assert!(collect(&recipe, &whole, &[]).status.success());
    let first = collect(&recipe, &sharded, &["--shard", "0/2", "--json"]);
    let s: serde_json::Value = serde_json::from_slice(&first.stdout).unwrap();
    assert_eq!((s["shard_units"].as_u64(), s["complete"].as_bool()), (Some(3), Some(false)));
    let second = collect(&recipe, &sharded, &["--shard", "1/2", "--json"]);
    let s: serde_json::Value = serde_json::from_slice(&second.stdout).unwrap();
    assert_eq!(s["complete"], true, "{}", stderr(&second));
    assert_eq!(parts(&whole), parts(&sharded));
    assert!(cassette(&["inspect", sharded.to_str().unwrap()]).status.success());
    let bad = collect(&recipe, &sharded, &["--shard", "2/2"]);
    assert!(stderr(&bad).contains("--shard"), "{}", stderr(&bad));
}

#[test]
fn pyarrow_reads_every_column_with_the_documented_types() {
    let tmp = tempfile::tempdir().unwrap();
    let (_, out) = two_episode_dataset(tmp.path(), 1);
    let script = r#"
import sys, json, pyarrow.dataset as ds, pyarrow as pa
t = ds.dataset(sys.argv[1] + "/data", format="parquet").to_table()
want = {
  "episode_id": pa.uint64(), "step": pa.uint32(), "time": pa.float64(),
  "observations": pa.list_(pa.field("item", pa.float32(), nullable=False), 49), "actions": pa.list_(pa.field("item", pa.float32(), nullable=False), 10),
  "next_observations": pa.list_(pa.field("item", pa.float32(), nullable=False), 49), "rewards": pa.float32(),
  "terminals": pa.bool_(), "timeouts": pa.bool_(), "command_speed": pa.float32(), "command_turn_rate": pa.float32(),
  "perturbed": pa.bool_(), "source": pa.string(),
  "qpos": pa.list_(pa.field("item", pa.float64(), nullable=False), 35), "qvel": pa.list_(pa.field("item", pa.float64(), nullable=False), 32),
}
bad = {k: str(t.schema.field(k).type) for k, v in want.items() if not t.schema.field(k).type.equals(v, check_metadata=False)}
rt = t.schema.field("reward_terms").type
terms = [rt.field(i).name for i in range(rt.num_fields)] if pa.types.is_struct(rt) else None
ok_terms = terms is not None and all(pa.types.is_float32(rt.field(i).type) for i in range(rt.num_fields))
obs = t["observations"].combine_chunks().flatten().to_numpy().reshape(len(t), 49)
print(json.dumps({"columns": t.schema.names, "bad": bad, "terms": terms, "ok_terms": ok_terms, "rows": len(t),
                  "height0": float(obs[0, 0]), "sources": sorted(set(t["source"].to_pylist()))}))
"#;
    let o = Command::new(python()).args(["-c", script, out.to_str().unwrap()]).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["bad"], serde_json::json!({}), "column types differ: {r}");
    assert_eq!(r["ok_terms"], true);
    assert_eq!(r["terms"][0], "forward_velocity");
    assert_eq!(r["sources"], serde_json::json!(["sim"]));
    assert!((r["height0"].as_f64().unwrap() - 1.01).abs() < 1e-6, "first observation is the standing pelvis height");
    let cols: Vec<String> = serde_json::from_value(r["columns"].clone()).unwrap();
    assert_eq!(cols[..4], ["episode_id", "step", "time", "observations"]);
}

#[test]
fn bad_inputs_fail_with_the_file_and_the_reason() {
    let tmp = tempfile::tempdir().unwrap();
    let recipe = small_recipe(tmp.path(), 1);
    // Unknown key.
    let text = std::fs::read_to_string(&recipe).unwrap();
    let typo = tmp.path().join("typo.toml");
    std::fs::write(&typo, text.replace("gait_cycles = 2", "gait_cycles = 2\ngait_cylces = 3")).unwrap();
    let o = collect(&typo, &tmp.path().join("x"), &[]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("typo.toml") && stderr(&o).contains("gait_cylces"), "{}", stderr(&o));
    // Negative speed.
    let neg = tmp.path().join("neg.toml");
    std::fs::write(&neg, text.replace("speeds = [0.0, 1.0, 2.0]", "speeds = [-0.5, 1.0]")).unwrap();
    let o = collect(&neg, &tmp.path().join("y"), &[]);
    assert!(
        stderr(&o).contains("neg.toml") && stderr(&o).contains("grid.speeds") && stderr(&o).contains("-0.5"),
        "{}",
        stderr(&o)
    );
    // Missing asset directory.
    let o = Command::new(env!("CARGO_BIN_EXE_cassette"))
        .args([
            "--assets",
            "/nonexistent/assets",
            "collect",
            recipe.to_str().unwrap(),
            "--out",
            tmp.path().join("z").to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("scene.xml")
            && stderr(&o).contains("/nonexistent/assets")
            && stderr(&o).contains("assets fetch"),
        "{}",
        stderr(&o)
    );
    // A corrupt part file.
    let out = tmp.path().join("ds");
    assert!(collect(&recipe, &out, &["--max-episodes", "2"]).status.success());
    let part = out.join("data/part-00001.parquet");
    let bytes = std::fs::read(&part).unwrap();
    std::fs::write(&part, &bytes[..bytes.len() / 2]).unwrap();
    let o = cassette(&["inspect", out.to_str().unwrap()]);
    assert_ne!(o.status.code(), Some(0));
    let all = format!("{}{}", stdout(&o), stderr(&o));
    assert!(all.contains("part-00001.parquet"), "{all}");
    // No overwrite without --force; --force replaces.
    let o = collect(&recipe, &out, &["--max-episodes", "2"]);
    assert!(!o.status.success() && stderr(&o).contains("--force"), "{}", stderr(&o));
    assert!(collect(&recipe, &out, &["--max-episodes", "2", "--force"]).status.success());
    assert!(cassette(&["inspect", out.to_str().unwrap()]).status.success());
}
