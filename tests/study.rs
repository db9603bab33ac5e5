//! `cassette study` at quick.toml size: two datasets built from recipes (Maze2D and Hopper), three
//! algorithms, two seeds, a few hundred updates. Checks every output (results.parquet read by
//! pyarrow, summary.json and .md with the published numbers, the figures), that a study run equals
//! the same `cassette train`, a kill and `--resume` giving the same policies, and bad study files
//! failing before any training with their line.
use common::*;
use std::path::Path;
use std::process::{Command, Stdio};

mod common;

fn study(file: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec!["study", file.to_str().unwrap(), "--out", out.to_str().unwrap(), "-q"];
    args.extend_from_slice(extra);
    cassette(&args)
}

fn policies(out: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v = Vec::new();
    for ds in ["maze2d-umaze", "hopper-random"] {
        for algo in ["bc", "td3", "td3bc"] {
            for seed in [0, 1] {
                let id = format!("{ds}/{algo}-seed{seed}");
                v.push((id.clone(), std::fs::read(out.join("runs").join(&id).join("policy.safetensors")).unwrap()));
            }
        }
    }
    v
}

/// How many runs under `runs` have finished (hold a train.json).
fn walk_train_jsons(runs: &Path) -> usize {
    let Ok(datasets) = std::fs::read_dir(runs) else { return 0 };
    datasets
        .flatten()
        .flat_map(|d| std::fs::read_dir(d.path()).into_iter().flatten().flatten())
        .filter(|r| r.path().join("train.json").is_file())
        .count()
}

#[test]
fn a_quick_study_writes_its_table_summary_and_figures_and_resumes_after_a_kill() {
    let tmp = tempfile::tempdir().unwrap();
    let file = quick_study_file(tmp.path(), &[0, 1]);
    let out = tmp.path().join("study");
    let o = study(&file, &out, &["--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["built"], serde_json::json!(["maze2d-umaze", "hopper-random"]));
    assert!(tmp.path().join("data/maze2d-umaze/manifest.json").is_file(), "a dataset with a path is built there");
    assert!(
        out.join("datasets/hopper-random/manifest.json").is_file(),
        "one without a path is built in the study folder"
    );
    let s = &v["summary"];
    assert_eq!((s["runs"].as_u64(), s["trained"].as_u64(), s["reused"].as_u64()), (Some(12), Some(12), Some(0)));

    // The table: 2 datasets × 3 algorithms, 2 seeds each; the published numbers beside maze2d-umaze.
    let cells = s["cells"].as_array().unwrap();
    assert_eq!(cells.len(), 6);
    for c in cells {
        assert_eq!(c["seeds"], 2);
        // On these datasets and seeds no run diverges: every cell is the mean of two scores.
        assert!(c["final_score"]["mean"].as_f64().is_some_and(f64::is_finite) && c["diverged"] == 0, "{c}");
    }
    assert_eq!(cells[0]["dataset"], "maze2d-umaze");
    assert_eq!(cells[0]["env"], "maze2d-umaze");
    let published = &cells[0]["published"][0];
    assert_eq!((published["source"].as_str(), published["score"].as_f64()), (Some("CORL (v2, final)"), Some(0.4)));
    assert_eq!(cells[3]["env"], "hopper");
    let findings = s["findings"].as_array().unwrap();
    let claims: Vec<&str> = findings.iter().map(|f| f["claim"].as_str().unwrap()).collect();
    assert!(claims.contains(&"Maze2D: TD3 > TD3+BC > BC"), "{claims:?}");
    assert!(claims.contains(&"Gym-MuJoCo random: all three poor (< 30)"), "{claims:?}");
    let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(md.contains("| maze2d-umaze | maze2d-umaze | td3bc | 2 |") && md.contains("CORL (v2, final) 29.4"), "{md}");
    assert!(md.contains("## The seed study's findings"), "{md}");

    // results.parquet, read by pyarrow: one row per run and evaluation (0, 100, 200 on the maze;
    // 0, 200 on hopper), plus one per diverged run.
    let script = r#"
import sys, json, pyarrow.parquet as pq
t = pq.read_table(sys.argv[1]).to_pylist()
print(json.dumps({"columns": list(t[0].keys()), "rows": t}))
"#;
    let py =
        Command::new(python()).args(["-c", script, out.join("results.parquet").to_str().unwrap()]).output().unwrap();
    assert!(py.status.success(), "{}", stderr(&py));
    let t: serde_json::Value = serde_json::from_slice(&py.stdout).unwrap();
    assert_eq!(
        t["columns"],
        serde_json::json!([
            "dataset",
            "env",
            "algo",
            "seed",
            "step",
            "normalized_score",
            "return",
            "seconds",
            "diverged"
        ])
    );
    let rows = t["rows"].as_array().unwrap();
    let diverged_rows = rows.iter().filter(|r| r["normalized_score"].is_null()).count();
    assert_eq!(rows.len() - diverged_rows, 6 * 3 + 6 * 2, "{rows:?}");
    let maze_steps: Vec<u64> = rows
        .iter()
        .filter(|r| r["dataset"] == "maze2d-umaze" && r["algo"] == "bc" && r["seed"] == 1)
        .map(|r| r["step"].as_u64().unwrap())
        .collect();
    assert_eq!(maze_steps, [0, 100, 200]);

    // Figures in the seed's layout: one per figure (Maze2D, Gym-MuJoCo), one panel each here.
    for fig in ["maze2d", "gym-mujoco"] {
        let png = std::fs::read(out.join("figures").join(format!("{fig}.png"))).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        assert_eq!(u32::from_be_bytes(png[16..20].try_into().unwrap()), 360, "one column of panels");
    }

    // A study run is the `cassette train` run of the same unit (the study gives each run 1 thread
    // on 2 jobs; 1 and 2 threads give the same numbers).
    let dataset = tmp.path().join("data/maze2d-umaze");
    let single = tmp.path().join("single");
    let o = cassette(&[
        "train",
        dataset.to_str().unwrap(),
        "--algo",
        "td3bc",
        "--steps",
        "200",
        "--eval-every",
        "100",
        "--seed",
        "1",
        "--out",
        single.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let a = std::fs::read(single.join("policy.safetensors")).unwrap();
    let b = std::fs::read(out.join("runs/maze2d-umaze/td3bc-seed1/policy.safetensors")).unwrap();
    assert!(a == b, "the study's run equals cassette train's");

    // An existing study folder is refused without --resume or --force.
    let o = study(&file, &out, &[]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("already exists"), "{}", stderr(&o));

    // Killed after its first run finished, then resumed: the same policies as the uninterrupted study.
    let killed = tmp.path().join("killed");
    let mut child = Command::new(env!("CARGO_BIN_EXE_cassette"))
        .arg("--assets")
        .arg(assets())
        .args(["study", file.to_str().unwrap(), "--out", killed.to_str().unwrap(), "-q"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let first = killed.join("runs/maze2d-umaze/bc-seed0/train.json");
    let t0 = std::time::Instant::now();
    while !first.exists() {
        assert!(t0.elapsed().as_secs() < 300, "the first run did not finish");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!killed.join("summary.json").exists(), "killed before the end");
    // --report: the table so far, from the finished runs only, training nothing.
    let finished_before = |dir: &Path| walk_train_jsons(&dir.join("runs"));
    let before = finished_before(&killed);
    let o = study(&file, &killed, &["--report", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let s = &v["summary"];
    assert_eq!(finished_before(&killed), before, "--report trains nothing");
    assert_eq!((s["runs"].as_u64(), s["pending"].as_u64()), (Some(12), Some(12 - before as u64)), "{s}");
    let seeds: u64 = s["cells"].as_array().unwrap().iter().map(|c| c["seeds"].as_u64().unwrap()).sum();
    assert_eq!(seeds, before as u64, "the cells count the finished runs");
    let md = std::fs::read_to_string(killed.join("summary.md")).unwrap();
    assert!(md.contains(&format!("**Partial**: {before} of 12 runs finished")), "{md}");
    assert!(killed.join("results.parquet").is_file());
    let o = study(&file, &tmp.path().join("nowhere"), &["--report"]);
    assert!(!o.status.success() && stderr(&o).contains("is not a study folder"), "{}", stderr(&o));
    let o = study(&file, &killed, &["--resume", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let reused = v["summary"]["reused"].as_u64().unwrap();
    assert!((1..12).contains(&reused), "finished runs are kept, the rest trained: {reused} reused");
    assert_eq!(v["built"], serde_json::json!([]), "the datasets were there");
    assert!(policies(&killed) == policies(&out), "a resumed study trains the same policies");

    // --resume with a changed budget is refused, naming the run.
    let changed = tmp.path().join("changed.toml");
    std::fs::write(&changed, std::fs::read_to_string(&file).unwrap().replace("steps = 200", "steps = 300")).unwrap();
    let o = study(&changed, &out, &["--resume"]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains("maze2d-umaze/bc-seed0") && e.contains("was trained as 200 updates") && e.contains("--force"),
        "{e}"
    );
}

#[test]
fn a_study_trains_the_datasets_named_and_resumes_where_its_finished_runs_datasets_are_gone() {
    let tmp = tempfile::tempdir().unwrap();
    let file = quick_study_file(tmp.path(), &[0]);
    let out = tmp.path().join("study");

    // --datasets: only the maze's runs are trained, and only its dataset is built.
    let o = study(&file, &out, &["--datasets", "maze2d-*", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["built"], serde_json::json!(["maze2d-umaze"]));
    let s = &v["summary"];
    assert_eq!((s["runs"].as_u64(), s["trained"].as_u64(), s["pending"].as_u64()), (Some(6), Some(3), Some(3)), "{s}");
    assert!(!out.join("datasets/hopper-random").exists(), "a dataset left out is not built");
    let remembered: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("datasets.json")).unwrap()).unwrap();
    assert_eq!(remembered["maze2d-umaze"]["env"], "maze2d-umaze", "{remembered}");

    // The maze's dataset goes (the folder carried to another machine): its finished runs are still
    // reported, and resuming the rest neither needs it nor builds it.
    std::fs::remove_dir_all(tmp.path().join("data/maze2d-umaze")).unwrap();
    let o = study(&file, &out, &["--report", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let cells = v["summary"]["cells"].as_array().unwrap();
    assert_eq!(cells.len(), 3, "{cells:?}");
    assert!(cells.iter().all(|c| c["dataset"] == "maze2d-umaze" && c["env"] == "maze2d-umaze"), "{cells:?}");
    let table_before = std::fs::read(out.join("results.parquet")).unwrap();
    let o = study(&file, &out, &["--resume", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["built"], serde_json::json!(["hopper-random"]), "the maze is not built again");
    let s = &v["summary"];
    assert_eq!((s["runs"].as_u64(), s["trained"].as_u64(), s["reused"].as_u64()), (Some(6), Some(3), Some(3)), "{s}");
    assert_eq!(s["pending"], 0);
    assert_eq!(s["cells"].as_array().unwrap().len(), 6);
    assert!(!tmp.path().join("data/maze2d-umaze").exists());
    let table_after = std::fs::read(out.join("results.parquet")).unwrap();
    assert!(table_after.len() > table_before.len(), "the hopper's rows are added");

    // A finished run whose dataset is neither there nor remembered is named, with the way out.
    std::fs::remove_file(out.join("datasets.json")).unwrap();
    let o = study(&file, &out, &["--report"]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains("maze2d-umaze/bc-seed0") && e.contains("datasets.json") && e.contains("--datasets maze2d-umaze"),
        "{e}"
    );

    // A pattern that matches nothing is refused before anything runs, naming the flag.
    let o = study(&file, &tmp.path().join("other"), &["--datasets", "walker*"]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains("--datasets") && e.contains("\"walker*\" matches no dataset") && e.contains("hopper-random"),
        "{e}"
    );
    assert!(!tmp.path().join("other").exists());
}

#[test]
fn bad_study_files_fail_before_any_training_naming_the_line() {
    let tmp = tempfile::tempdir().unwrap();
    let file = quick_study_file(tmp.path(), &[0, 1]);
    let text = std::fs::read_to_string(&file).unwrap();
    let missing = tmp.path().join("nowhere");
    let cases = [
        (text.replace(r#""bc", "td3""#, r#""bc", "cql""#), "line 2: algos", "\"cql\" is not an algorithm"),
        (text.replace("steps = 200", "steps = 0"), "line 4: steps", "is 0"),
        (
            text.replace(&format!("recipe = \"{}\"\n", tmp.path().join("maze2d-umaze.toml").display()), "")
                .replace(&tmp.path().join("data/maze2d-umaze").display().to_string(), &missing.display().to_string()),
            "line 8: dataset \"maze2d-umaze\": path",
            "holds no dataset",
        ),
        (
            text.replace("name = \"hopper-random\"\n", "name = \"hopper-random\"\nenv = \"walker2d\"\n"),
            "line 13: dataset \"hopper-random\": env",
            "is evaluated in \"hopper\"",
        ),
        (
            text.replace("name = \"hopper-random\"\n", "name = \"hopper-random\"\nevaluate_on = \"maze2d-umaze\"\n"),
            "line 13: dataset \"hopper-random\": evaluate_on",
            "hopper-random is evaluated in hopper, maze2d-umaze in maze2d-umaze",
        ),
    ];
    for (k, (text, field, reason)) in cases.into_iter().enumerate() {
        let f = tmp.path().join(format!("bad{k}.toml"));
        std::fs::write(&f, text).unwrap();
        let out = tmp.path().join(format!("out{k}"));
        let o = study(&f, &out, &[]);
        assert!(!o.status.success(), "case {k}");
        let e = stderr(&o);
        assert!(e.contains(&format!("{}: {field}", f.display())) && e.contains(reason), "case {k}: {e}");
        assert!(!out.join("runs").exists(), "case {k}: nothing was trained");
    }
}

#[test]
fn a_hardware_dataset_and_its_mix_are_built_then_scored_on_cassie() {
    let tmp = tempfile::tempdir().unwrap();
    let recipe = small_recipe(tmp.path(), 3);
    let text = format!(
        r#"algos = ["bc"]
seeds = [0]
steps = 100
eval_every = 0

[[dataset]]
name = "small"
recipe = "{recipe}"

[[dataset]]
name = "small-hw"
hardware = {{ recipe = "{recipe}", converter = "{ROOT}/converters/cassie-ros2.toml", state_estimate = "noisy-truth" }}
row = "cassie-hardware"

[[dataset]]
name = "mix-hw50"
mix = [{{ dataset = "small", share = 0.5 }}, {{ dataset = "small-hw", share = 0.5 }}]
by = "episodes"
row = "cassie-hardware"
evaluate_on = "small"
"#,
        recipe = recipe.display()
    );
    let file = tmp.path().join("hw.toml");
    std::fs::write(&file, text).unwrap();
    let out = tmp.path().join("study");
    let o = study(&file, &out, &["--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["built"], serde_json::json!(["small", "small-hw", "mix-hw50"]), "recipes, then hardware, then mixes");
    let ds = out.join("datasets");
    assert!(
        ds.join("small-hw-logs").read_dir().unwrap().any(|e| e
            .unwrap()
            .path()
            .extension()
            .is_some_and(|x| x == "mcap")),
        "the hardware-style logs"
    );
    // The converted dataset: from the logs, with its fidelity against the simulation it was logged from.
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(ds.join("small-hw/manifest.json")).unwrap()).unwrap();
    assert_eq!(m["counts"]["episodes"], 6, "{}", m["counts"]);
    assert!(ds.join("small-hw/fidelity.json").is_file());
    let sim = cassette::dataset::Dataset::open(&ds.join("small-hw-sim")).unwrap();
    let plain = cassette::dataset::Dataset::open(&ds.join("small")).unwrap();
    assert_eq!(sim.manifest.counts, plain.manifest.counts, "the logged simulation is the recipe's dataset");
    // The study's estimator, not the default (the on-board filter), published /state_estimate.
    let noise = &sim.manifest.extra["hardware_log"]["noise"];
    assert_eq!(noise["state_estimate"], "noisy-truth", "{noise}");
    let mix: serde_json::Value =
        serde_json::from_slice(&std::fs::read(ds.join("mix-hw50/manifest.json")).unwrap()).unwrap();
    assert_eq!(
        mix["counts"]["episodes"], 12,
        "half of each by episodes: all 6 of both, the largest mix without repeats"
    );
    // All three are scored on Cassie's commands; hardware and mixes share the hardware row.
    let cells = v["summary"]["cells"].as_array().unwrap();
    assert_eq!(cells.len(), 3);
    for c in cells {
        assert_eq!(c["env"], "cassie", "{c}");
        assert!(c["final_score"]["mean"].is_f64(), "{c}");
    }
    // The mix's runs are scored on the simulation dataset's commands (`evaluate_on`).
    let run: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("runs/mix-hw50/bc-seed0/train.json")).unwrap()).unwrap();
    assert_eq!(run["eval_on"].as_str(), Some(ds.join("small").to_str().unwrap()), "{run}");
    let png = std::fs::read(out.join("figures/cassie.png")).unwrap();
    let size = |at: usize| u32::from_be_bytes(png[at..at + 4].try_into().unwrap());
    assert_eq!((size(16), size(20)), (3 * 360, 2 * 260 + 40), "a column per dataset, rows cassie and cassie-hardware");
}

/// `alphas`: TD3+BC once per α beside BC, each run trained as `cassette train --alpha` would,
/// labelled td3bc-aα in the run folders, results.parquet and the table (2.5 stays `td3bc`).
#[test]
fn a_study_with_alphas_trains_td3bc_once_per_alpha() {
    let tmp = tempfile::tempdir().unwrap();
    let maze = one_chunk_recipe(tmp.path(), "maze2d-umaze.toml", 4000);
    let file = tmp.path().join("alphas.toml");
    let data = tmp.path().join("data/maze2d-umaze");
    let text = format!(
        "algos = [\"bc\", \"td3bc\"]\nalphas = [0.5, 2.5, 10]\nseeds = [0]\nsteps = 200\neval_every = 100\n\n[[dataset]]\nname = \"maze2d-umaze\"\npath = \"{}\"\nrecipe = \"{}\"\n",
        data.display(),
        maze.display()
    );
    std::fs::write(&file, text).unwrap();
    let out = tmp.path().join("study");
    let o = study(&file, &out, &["--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let labels: Vec<&str> =
        v["summary"]["cells"].as_array().unwrap().iter().map(|c| c["algo"].as_str().unwrap()).collect();
    assert_eq!(labels, ["bc", "td3bc-a0.5", "td3bc", "td3bc-a10"], "{v}");
    let cells = v["summary"]["cells"].as_array().unwrap();
    assert!(
        cells[2]["published"].as_array().is_some_and(|p| !p.is_empty()),
        "α 2.5 is the paper's td3bc: {}",
        cells[2]
    );
    assert!(
        cells[3]["published"].as_array().is_none_or(|p| p.is_empty()),
        "no published number for another α: {}",
        cells[3]
    );

    let alpha_of = |run: &Path| {
        let bytes = std::fs::read(run.join("policy.safetensors")).unwrap();
        let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
        let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
        let config: serde_json::Value =
            serde_json::from_str(header["__metadata__"]["config"].as_str().unwrap()).unwrap();
        config["alpha"].as_f64()
    };
    let runs = out.join("runs/maze2d-umaze");
    assert_eq!(
        [
            alpha_of(&runs.join("td3bc-a0.5-seed0")),
            alpha_of(&runs.join("td3bc-seed0")),
            alpha_of(&runs.join("td3bc-a10-seed0"))
        ],
        [Some(0.5), Some(2.5), Some(10.0)]
    );

    // The α = 10 run is `cassette train --alpha 10`'s.
    let single = tmp.path().join("single");
    let o = cassette(&[
        "train",
        data.to_str().unwrap(),
        "--alpha",
        "10",
        "--steps",
        "200",
        "--eval-every",
        "100",
        "--out",
        single.to_str().unwrap(),
        "-q",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        std::fs::read(single.join("policy.safetensors")).unwrap()
            == std::fs::read(runs.join("td3bc-a10-seed0/policy.safetensors")).unwrap()
    );

    // `study --plan` (the Ray driver's units) gives the same run as a `train --alpha` unit.
    let planned = tmp.path().join("planned");
    let o = study(&file, &planned, &["--plan"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let units: Vec<serde_json::Value> = stdout(&o).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let unit = units.iter().find(|u| u["id"] == "maze2d-umaze/td3bc-a10-seed0").expect("the α = 10 unit");
    let argv: Vec<&str> = unit["argv"].as_array().unwrap().iter().map(|a| a.as_str().unwrap()).collect();
    assert!(
        argv.windows(2).any(|w| w == ["--algo", "td3bc"]) && argv.windows(2).any(|w| w == ["--alpha", "10"]),
        "{argv:?}"
    );
    let o = Command::new(env!("CARGO_BIN_EXE_cassette")).args(&argv[1..]).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let unit_policy = std::fs::read(Path::new(unit["out"].as_str().unwrap()).join("policy.safetensors")).unwrap();
    assert!(
        unit_policy == std::fs::read(runs.join("td3bc-a10-seed0/policy.safetensors")).unwrap(),
        "the planned unit trains the study's run"
    );

    let script =
        "import sys, pyarrow.parquet as pq; print(sorted(set(pq.read_table(sys.argv[1]).column('algo').to_pylist())))";
    let py =
        Command::new(python()).args(["-c", script, out.join("results.parquet").to_str().unwrap()]).output().unwrap();
    assert!(py.status.success(), "{}", stderr(&py));
    assert_eq!(stdout(&py).trim(), "['bc', 'td3bc', 'td3bc-a0.5', 'td3bc-a10']");
}

#[test]
fn calibrate_holds_validate_s_verdicts_against_the_known_outcomes_and_resumes() {
    let tmp = tempfile::tempdir().unwrap();
    let file = quick_study_file(tmp.path(), &[0]);
    let text = std::fs::read_to_string(&file).unwrap();
    // maze2d-umaze's long run is not learnable by either; hopper-random's is said to be (an outcome
    // the quick budget cannot reach, so its disagreement must be listed).
    let text = text
        .replace("name = \"maze2d-umaze\"\n", "name = \"maze2d-umaze\"\nknown = { bc = 0.4, td3bc = 29.4 }\n")
        .replace(
            "name = \"hopper-random\"\n",
            "name = \"hopper-random\"\nknown = { bc = 90.0, td3bc = 95.0, source = \"a test\" }\n",
        )
        .replace("algos = [\"bc\", \"td3\", \"td3bc\"]", "algos = [\"bc\", \"td3\", \"td3bc\"]\nalphas = [0.25, 2.5]");
    let file = tmp.path().join("calibration.toml");
    std::fs::write(&file, &text).unwrap();
    let out = tmp.path().join("cal");
    let o = study(&file, &out, &["--calibrate", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["built"], serde_json::json!(["maze2d-umaze", "hopper-random"]));
    assert_eq!((v["steps"].as_u64(), v["alphas"].clone()), (Some(200), serde_json::json!([0.25, 2.5])));
    let rows = v["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    let md = std::fs::read_to_string(out.join("calibration.md")).unwrap();
    let mut agreeing = 0;
    for r in rows {
        let name = r["dataset"].as_str().unwrap();
        // Each row is validate's own report, and agrees exactly when verdict and outcome meet.
        let report: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("validate").join(name).join("validate.json")).unwrap())
                .unwrap();
        assert_eq!(r["bc_verdict"], report["behaviour_cloning"]["verdict"], "{r}");
        assert_eq!(r["offline_rl_verdict"], report["offline_rl"]["verdict"], "{r}");
        assert_eq!(report["alphas"], serde_json::json!([0.25, 2.5]));
        let learnable = r["bc_verdict"] == "learnable";
        let known = r["known_bc"].as_f64().unwrap() >= 50.0;
        assert_eq!(r["bc_agrees"].as_bool().unwrap(), learnable == known, "{r}");
        agreeing += r["bc_agrees"].as_bool().unwrap() as usize;
        let listed = md.contains(&format!("- {name}, behaviour cloning: validate says"));
        assert_eq!(listed, !r["bc_agrees"].as_bool().unwrap(), "{md}");
        assert!(md.contains(&format!("| {name} |")), "{md}");
    }
    assert_eq!(rows[1]["known_source"], "a test");
    assert_eq!(rows[1]["bc_agrees"], false, "200 updates of BC on random hopper data do not reach 50: {}", rows[1]);
    let bc = &v["behaviour_cloning"];
    let counted = ["both_learnable", "only_verdict", "only_long_run", "neither"].map(|k| bc[k].as_u64().unwrap());
    assert_eq!(counted.iter().sum::<u64>(), 2, "{bc}");
    assert!((bc["agreement"].as_f64().unwrap() - agreeing as f64 / 2.0).abs() < 1e-12, "{bc}");
    assert!(md.contains("| behaviour cloning |") && md.contains("| offline RL |"), "{md}");

    // --resume keeps the finished reports (same budget): nothing is validated again.
    let report = out.join("validate/maze2d-umaze/validate.json");
    let before = std::fs::read(&report).unwrap();
    let o = study(&file, &out, &["--calibrate", "--resume", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(std::fs::read(&report).unwrap(), before);
    let again: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(again["rows"], v["rows"]);
    // The verdicts are judged again from the kept report's scores by validate's rules: the verdict
    // written in it does not decide.
    let mut doc: serde_json::Value = serde_json::from_slice(&before).unwrap();
    for q in ["behaviour_cloning", "offline_rl"] {
        doc[q]["verdict"] = "broken".into();
    }
    std::fs::write(&report, serde_json::to_vec_pretty(&doc).unwrap()).unwrap();
    let o = study(&file, &out, &["--calibrate", "--resume", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let rejudged: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(rejudged["rows"], v["rows"]);
    std::fs::write(&report, &before).unwrap();
    // A changed budget is validated again, even with --resume.
    let longer = tmp.path().join("longer.toml");
    std::fs::write(&longer, text.replace("eval_every = 100", "eval_every = 50")).unwrap();
    let o = study(&longer, &out, &["--calibrate", "--resume", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report_now: serde_json::Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    assert_eq!(report_now["eval_every"], 50, "the report of the new budget replaced the old one");
    // Without --resume or --force the folder is not reused.
    let o = study(&file, &out, &["--calibrate"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--force"), "{}", stderr(&o));

    // A dataset without its long-run outcome is refused before anything is built or trained.
    let f = tmp.path().join("unknown.toml");
    std::fs::write(&f, text.replace("known = { bc = 0.4, td3bc = 29.4 }\n", "")).unwrap();
    let o = study(&f, &tmp.path().join("cal2"), &["--calibrate"]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(e.contains("dataset \"maze2d-umaze\": known") && e.contains("long-run outcome"), "{e}");
    assert!(!tmp.path().join("cal2/validate").exists());
}
