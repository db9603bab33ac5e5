//! `collect --plan N`, `convert --plan N` and `study --plan`: the job cut into units any engine
//! can run, as JSON lines on stdout.
//!
//! Contract (python/cassette_ray reads it; a study's runs slot in as more `unit` lines):
//! - `{"kind":"unit","job","id","argv","inputs","out"}`: one independent command. `argv[0]` is
//!   `cassette` (an engine puts its own path to the binary there). A unit writes only under `out`,
//!   and the same unit always writes the same bytes, so a unit can be run again after a crash.
//! - `{"kind":"gather","from","into"}`: move every `data/part-*.parquet` of each `from` folder into
//!   `into` (a rename on the shared filesystem). Only renamed parts count: a unit killed mid-run
//!   leaves `.tmp` files only.
//! - `{"kind":"complete","argv","out"}`: run once after every unit: it checks every part, runs any
//!   episode still missing, and writes manifest.json (a study: reads every run and writes the
//!   results table, the summaries and the figures; a convert: takes every batch's episodes
//!   under the ids one run would give them, converting any log whose batch is missing).
use crate::cli::{Cli, CollectArgs, ConvertArgs, StudyArgs};
use cassette::collect::recipe::CollectRecipe;
use serde_json::json;

/// Folder under `--out` that holds the units' own outputs until they are gathered.
pub const UNITS_DIR: &str = ".units";

pub fn collect(cli: &Cli, args: &CollectArgs, shards: usize) -> anyhow::Result<i32> {
    let (recipe, _) = CollectRecipe::load(&args.recipe)?;
    // The units, the gather and the completing `--resume` all write into --out: it is made and
    // marked as cassette's now, and a folder cassette did not make is refused before any unit runs.
    // (An engine may have made the units' folder already, e.g. to check that every node sees it.)
    let out_dir = &args.out;
    let others = std::fs::read_dir(out_dir).map(|rd| rd.flatten().any(|e| e.file_name() != UNITS_DIR)).unwrap_or(false);
    if others && !cassette::output::made_by_cassette(out_dir) {
        return Err(cassette::output::not_ours(out_dir).into());
    }
    std::fs::create_dir_all(out_dir)?;
    cassette::output::mark(out_dir, cassette::output::Kind::Dataset)?;
    let seed = args.seed.unwrap_or(recipe.seed()).to_string();
    let assets = cassette::assets::resolve_dir(cli.assets.as_deref());
    let recipe_path = args.recipe.display().to_string();
    let out = args.out.display().to_string();
    let mut common = vec!["--seed".to_string(), seed];
    if let Some(k) = args.max_episodes {
        common.extend(["--max-episodes".to_string(), k.to_string()]);
    }
    let global = vec!["cassette".to_string(), "--assets".to_string(), assets.display().to_string(), "-q".to_string()];
    let mut from = Vec::new();
    for i in 0..shards {
        let id = format!("shard-{i:04}-of-{shards:04}");
        let unit_out = args.out.join(UNITS_DIR).join(&id).display().to_string();
        let mut argv = global.clone();
        argv.extend([
            "collect".into(),
            recipe_path.clone(),
            "--out".into(),
            unit_out.clone(),
            "--shard".into(),
            format!("{i}/{shards}"),
        ]);
        argv.extend(common.iter().cloned());
        let line = json!({"kind": "unit", "job": "collect", "id": id, "argv": argv,
                          "inputs": [recipe_path, assets], "out": unit_out});
        println!("{line}");
        from.push(unit_out);
    }
    println!("{}", json!({"kind": "gather", "from": from, "into": args.out.join("data")}));
    let mut argv = global;
    argv.extend(["collect".into(), recipe_path, "--out".into(), out.clone(), "--resume".into()]);
    argv.extend(common);
    println!("{}", json!({"kind": "complete", "argv": argv, "out": out}));
    Ok(0)
}

/// `convert --plan N`: the logs cut into N batches in order, each converted into its own dataset
/// beside `--out` (`.NAME.units/batch-I-of-N`); the completion step converts every log with
/// `--reuse` naming the batches, so it reads no log a batch converted.
pub fn convert(cli: &Cli, args: &ConvertArgs, batches: usize) -> anyhow::Result<i32> {
    cassette::convert::recipe::ConvertRecipe::load(&args.recipe)?;
    for log in &args.logs {
        std::fs::metadata(log).map_err(|e| anyhow::anyhow!("{}: cannot read the log: {e}", log.display()))?;
    }
    // Refused now, as the completion step would refuse it after every unit had run.
    cassette::output::check_target(&args.out, args.force, cassette::output::Kind::Dataset)?;
    let assets = cassette::assets::resolve_dir(cli.assets.as_deref()).display().to_string();
    let recipe = args.recipe.display().to_string();
    let global = vec!["cassette".to_string(), "--assets".to_string(), assets.clone(), "-q".to_string()];
    let logs: Vec<String> = args.logs.iter().map(|l| l.display().to_string()).collect();
    let n = batches.min(logs.len());
    let units_dir = cassette::output::tmp_sibling(&args.out, "units");
    let skip_bad: &[&str] = if args.skip_bad { &["--skip-bad"] } else { &[] };
    let mut reuse = Vec::new();
    for i in 0..n {
        let batch = &logs[i * logs.len() / n..(i + 1) * logs.len() / n];
        let id = format!("batch-{i:04}-of-{n:04}");
        let unit_out = units_dir.join(&id).display().to_string();
        let mut argv = global.clone();
        argv.push("convert".into());
        argv.extend(batch.iter().cloned());
        // --force: a retried unit replaces what an earlier attempt of the same unit finished.
        argv.extend(["--recipe".into(), recipe.clone(), "--out".into(), unit_out.clone(), "--force".into()]);
        argv.extend(skip_bad.iter().map(|s| s.to_string()));
        let mut inputs = batch.to_vec();
        inputs.extend([recipe.clone(), assets.clone()]);
        println!(
            "{}",
            json!({"kind": "unit", "job": "convert", "id": id, "argv": argv, "inputs": inputs, "out": unit_out})
        );
        reuse.extend(["--reuse".to_string(), unit_out]);
    }
    let mut argv = global;
    argv.push("convert".into());
    argv.extend(logs);
    argv.extend(["--recipe".into(), recipe, "--out".into(), args.out.display().to_string()]);
    argv.extend(reuse);
    argv.extend(skip_bad.iter().map(|s| s.to_string()));
    if let Some(t) = &args.truth {
        argv.extend(["--truth".into(), t.display().to_string()]);
    }
    if args.force {
        argv.push("--force".into());
    }
    println!("{}", json!({"kind": "complete", "argv": argv, "out": args.out, "units": units_dir}));
    Ok(0)
}

/// `study --plan`: the datasets are built and checked here (as `study` would), then every run
/// left is one `train` unit writing only its run folder; the completion step is `study --resume`,
/// which finds every run finished and writes the table.
pub fn study(cli: &Cli, args: &StudyArgs) -> anyhow::Result<i32> {
    let opts = args.options(cli);
    let assets = opts.assets.clone();
    let p = cassette::study::prepare(&opts, &cassette::progress::Silent)?;
    let global = vec!["cassette".to_string(), "--assets".to_string(), assets.display().to_string(), "-q".to_string()];
    for u in &p.todo {
        let run = cassette::study::schedule::run_dir(&args.out, u).display().to_string();
        let dataset = u.dataset_path.display().to_string();
        let mut argv = global.clone();
        argv.extend([
            "train".into(),
            dataset.clone(),
            "--algo".into(),
            u.algo().name().into(),
            "--steps".into(),
            u.steps.to_string(),
        ]);
        if let Some(alpha) = u.alpha {
            argv.extend(["--alpha".into(), alpha.to_string()]);
        }
        let mut inputs = vec![dataset.clone(), assets.display().to_string()];
        if let Some(on) = &u.eval_on {
            argv.extend(["--eval-on".into(), on.display().to_string()]);
            inputs.insert(1, on.display().to_string());
        }
        argv.extend([
            "--eval-every".into(),
            u.eval_every.to_string(),
            "--seed".into(),
            u.seed.to_string(),
            "--threads".into(),
            "1".into(),
        ]);
        argv.extend(["--out".into(), run.clone()]);
        if args.force {
            argv.push("--force".into());
        }
        println!("{}", json!({"kind": "unit", "job": "study", "id": u.id, "argv": argv, "inputs": inputs, "out": run}));
    }
    let mut argv = global;
    argv.extend([
        "study".into(),
        args.study.display().to_string(),
        "--out".into(),
        args.out.display().to_string(),
        "--resume".into(),
    ]);
    println!("{}", json!({"kind": "complete", "argv": argv, "out": args.out}));
    Ok(0)
}
