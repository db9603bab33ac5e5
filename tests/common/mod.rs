//! Helpers shared by the process-level tests.
#![allow(dead_code)]
use cassette::dataset::Episode;
use cassette::sim::math::{rotate_into_yaw, yaw_of};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// The asset directory the tests read: $CASSETTE_ASSETS, else ../shared/assets.
pub fn assets() -> PathBuf {
    std::env::var_os("CASSETTE_ASSETS").map(PathBuf::from).unwrap_or_else(|| format!("{ROOT}/../shared/assets").into())
}

/// The test venv's Python (created by `make deps`).
pub fn python() -> PathBuf {
    Path::new(ROOT).join(".deps/venv/bin/python")
}

/// Runs the cassette binary with the test asset directory.
pub fn cassette(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cassette"))
        .arg("--assets")
        .arg(assets())
        .args(args)
        .output()
        .expect("cassette binary runs")
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// A small recipe: 3 speeds × 2 turn rates, short episodes, half of them pushed.
pub fn small_recipe(dir: &Path, seed: u64) -> PathBuf {
    let path = dir.join("small.toml");
    std::fs::write(
        &path,
        format!(
            r#"name = "small"
seed = {seed}
[expert]
policy = "policies/apex/nodelta_neutral_StateEst_symmetry_speed0-3_freq1-2.actor.pt"
phase_add = 2.0
[observation]
layout = "apex49"
[grid]
speeds = [0.0, 1.0, 2.0]
turn_rates = [0.0, 0.2]
episodes_per_command = 1
[episode]
warmup_seconds = 0.5
gait_cycles = 2
[push]
probability = 0.5
force = [40.0, 90.0]
duration = 0.2
start = [0.3, 0.6]
"#
        ),
    )
    .unwrap();
    path
}

/// The bytes of every part file of a dataset, by file name.
pub fn parts(dir: &Path) -> Vec<(String, Vec<u8>)> {
    files_with_extension(&dir.join("data"), "parquet")
}

/// The bytes of every `*.EXT` file in `dir`, sorted by file name.
pub fn files_with_extension(dir: &Path, ext: &str) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == ext))
        .map(|p| (p.file_name().unwrap().to_string_lossy().into_owned(), std::fs::read(&p).unwrap()))
        .collect();
    v.sort();
    v
}

/// Mean forward speed in the commanded-heading frame, and mean yaw rate, after `after` seconds
/// of an episode whose policy runs every `control_dt` seconds.
pub fn mean_motion(ep: &Episode, after: f64, control_dt: f64) -> (f64, f64) {
    let (qpos, qvel) = (ep.qpos.as_ref().unwrap(), ep.qvel.as_ref().unwrap());
    let rows: Vec<usize> = (0..ep.len()).filter(|&t| ep.time[t] > after).collect();
    let turn = ep.command_turn_rate[0] as f64;
    let speed = rows
        .iter()
        .map(|&t| {
            let v = &qvel[t * 32..t * 32 + 3];
            rotate_into_yaw([v[0], v[1], v[2]], turn * control_dt * t as f64)[0]
        })
        .sum::<f64>()
        / rows.len() as f64;
    // Yaw rate from the unwrapped heading change over the window.
    let yaw = |t: usize| yaw_of([qpos[t * 35 + 3], qpos[t * 35 + 4], qpos[t * 35 + 5], qpos[t * 35 + 6]]);
    let mut total = 0.0;
    for w in rows.windows(2) {
        total +=
            (yaw(w[1]) - yaw(w[0]) + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    }
    let dt = ep.time[*rows.last().unwrap()] - ep.time[rows[0]];
    (speed, total / dt)
}

/// Runs a Python oracle script from tests/py with the test venv and returns its per-step
/// `obs`, `action` and `qpos` rows.
pub fn run_oracle(script: &str, args: &[String]) -> (Vec<Vec<f64>>, Vec<Vec<f64>>, Vec<Vec<f64>>) {
    let out = Command::new(python())
        .arg(format!("{ROOT}/tests/py/{script}"))
        .args(args)
        .output()
        .expect("run `make deps` to create the test venv");
    assert!(out.status.success(), "oracle failed: {}", String::from_utf8_lossy(&out.stderr));
    let oracle: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let rows = |k: &str| -> Vec<Vec<f64>> { serde_json::from_value(oracle[k].clone()).unwrap() };
    (rows("obs"), rows("action"), rows("qpos"))
}

/// A shipped run recipe cut to `steps` transitions in one chunk.
pub fn one_chunk_recipe(dir: &Path, shipped: &str, steps: usize) -> PathBuf {
    let text = std::fs::read_to_string(Path::new(ROOT).join("collectors/d4rl").join(shipped)).unwrap();
    let text: Vec<String> = text
        .lines()
        .map(|l| match l.split_whitespace().next() {
            Some("steps") | Some("chunk_steps") => format!("{} = {steps}", l.split_whitespace().next().unwrap()),
            _ => l.to_string(),
        })
        .collect();
    let path = dir.join(shipped);
    std::fs::write(&path, text.join("\n")).unwrap();
    path
}

/// A quick.toml-sized study in `dir`: maze2d-umaze (4,000 steps, built into dir/data) and
/// hopper-random (3,000 steps, built into the study folder), bc/td3/td3bc, 200 updates.
pub fn quick_study_file(dir: &Path, seeds: &[u64]) -> PathBuf {
    let maze = one_chunk_recipe(dir, "maze2d-umaze.toml", 4000);
    let hopper = one_chunk_recipe(dir, "hopper-random.toml", 3000);
    let text = format!(
        r#"name = "quick-test"
algos = ["bc", "td3", "td3bc"]
seeds = {seeds:?}
steps = 200
eval_every = 100

[[dataset]]
name = "maze2d-umaze"
path = "{}"
recipe = "{}"

[[dataset]]
name = "hopper-random"
recipe = "{}"
eval_every = 200
"#,
        dir.join("data/maze2d-umaze").display(),
        maze.display(),
        hopper.display(),
    );
    let path = dir.join("quick.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// The shipped converter recipe with the loop settings a log without `cassette` metadata needs
/// (the synthetic logs of `cassette::convert::synthetic`), plus `extra`, written to dir/recipe.toml.
pub fn synthetic_log_recipe(dir: &Path, extra: &str) -> PathBuf {
    let text = std::fs::read_to_string(format!("{ROOT}/converters/cassie-ros2.toml")).unwrap();
    let p = dir.join("recipe.toml");
    std::fs::write(&p, format!("observation_layout = \"apex49\"\ncontrol_hz = 33.333333333333336\n{text}{extra}"))
        .unwrap();
    p
}

/// What a converted dataset holds, to compare two: every part, the manifest without its clock
/// and commit fields, and convert-state.json.
pub fn converted_files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files = parts(dir);
    let mut m: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("manifest.json")).unwrap()).unwrap();
    for k in ["created", "git_commit"] {
        m.as_object_mut().unwrap().remove(k);
    }
    files.push(("manifest.json".into(), m.to_string().into_bytes()));
    files.push(("convert-state.json".into(), std::fs::read(dir.join("convert-state.json")).unwrap()));
    files
}
