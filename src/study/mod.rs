//! `cassette study`: the seed's experiments in one command, on top of the whole data flow.
//!
//! study file (`plan`) → datasets checked, built from recipes or mixes (`build`) → one unit per
//! dataset × algorithm × seed, each a `train` run in its own folder (`schedule`) → the runs read
//! back (`results`) → results.parquet, summary.json / summary.md with the published numbers and
//! the seed's findings (`summary`) and figures in the seed's layout (`figure`).
//!
//! The study folder:
//! ```text
//! OUT/study.toml           the study file as run
//! OUT/units.json           every unit (run) and its budget
//! OUT/datasets.json        each dataset's path and environment (a finished run is reported without its dataset)
//! OUT/runs/DATASET/ALGO-seedS/   train's outputs: train.json, metrics.parquet, policy, curve.png
//! OUT/datasets/NAME        datasets the study built (those without a `path`)
//! OUT/results.parquet, OUT/summary.json, OUT/summary.md, OUT/figures/FIGURE.png
//! ```
//! A killed study resumes with `--resume`: finished runs are kept, an interrupted one is run again.
//! `--calibrate` runs validate on each dataset instead of training units (`calibrate`).
pub mod build;
pub mod calibrate;
pub mod figure;
pub mod plan;
pub mod progress;
pub mod results;
pub mod schedule;
pub mod stats;
pub mod summary;

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use serde::Serialize;

use cassette_data::error::{Error, IoContext, Result};
use cassette_data::output::{Claim, Kind};
pub use plan::{Study, Unit};
pub use progress::{StudyProgress, StudyReporter};
use schedule::run_dir;
pub use summary::Summary;

#[derive(Debug, Clone)]
pub struct StudyOptions {
    pub file: PathBuf,
    pub out: PathBuf,
    pub assets: PathBuf,
    /// Runs trained at the same time.
    pub jobs: usize,
    /// Keep the finished runs of an earlier, interrupted (or extended) study in `out`.
    pub resume: bool,
    /// Train every run again, each replacing its old folder once it is complete.
    pub force: bool,
    /// Train only these datasets' runs now (names, `*` for any characters); empty: all of them.
    /// The others stay as they are: finished ones are reported, the rest are pending.
    pub datasets: Vec<String>,
}

#[derive(Debug, Clone, Serialize)]
pub struct StudyOutcome {
    pub out: PathBuf,
    pub results: PathBuf,
    pub summary_json: PathBuf,
    pub summary_md: PathBuf,
    pub figures: Vec<PathBuf>,
    /// Why there are no figures, if there are none (e.g. no font).
    pub figure_error: Option<String>,
    pub built: Vec<String>,
    pub summary: Summary,
    pub seconds: f64,
}

/// A folder a study wrote (so `--resume` and `--force` never adopt an unrelated one).
fn is_study_dir(p: &Path) -> bool {
    p.join(schedule::UNITS_FILE).is_file()
}

/// Checks `opts.out` for the mode asked: new (missing or empty), or a study folder to continue.
/// Claims it: one study writes a folder at a time.
fn prepare_out(opts: &StudyOptions) -> Result<Claim> {
    let out = &opts.out;
    let claim = Claim::take(out)?;
    if !cassette_data::output::is_empty_or_missing(out)? {
        if !opts.resume && !opts.force {
            return Err(Error::OutputExists { path: out.clone() });
        }
        // A study folder of a version before markers is known by its units.json.
        if !cassette_data::output::made_by_cassette(out) && !is_study_dir(out) {
            return Err(cassette_data::output::not_ours(out));
        }
    }
    std::fs::create_dir_all(out).at(out)?;
    cassette_data::output::mark(out, Kind::Study)?;
    Ok(claim)
}

/// A study ready to train: its datasets there and checked, its units recorded in `units.json`.
pub struct Prepared {
    pub study: Study,
    /// The datasets known: those there, and those the study folder remembers (`datasets.json`).
    pub ready: Vec<build::Ready>,
    pub units: Vec<Unit>,
    /// The units to train now (every selected unit with `force`).
    pub todo: Vec<Unit>,
    /// Datasets built for this study now.
    pub built: Vec<String>,
    /// The study folder's lock, held while the study trains (`--report` takes none: it may run
    /// beside a training study).
    _claim: Option<Claim>,
}

/// Everything before training: the study file read and checked, the output folder prepared, the
/// datasets the runs to train need built, every dataset there checked, the units recorded. A
/// dataset none of whose runs is left to train is neither needed nor built: its finished runs are
/// reported from the environment the study folder recorded for it.
pub fn prepare(opts: &StudyOptions, reporter: &StudyReporter) -> Result<Prepared> {
    let study = Study::load(&opts.file, &opts.out.join("datasets"))?;
    let selected = study.select(&opts.datasets)?;
    let units = study.units();
    let todo: Vec<Unit> = units
        .iter()
        .filter(|u| selected.contains(&u.dataset) && (opts.force || !schedule::is_finished(&opts.out, u)))
        .cloned()
        .collect();
    let training: BTreeSet<String> = todo.iter().map(|u| u.dataset.clone()).collect();
    let needed = study.needed_for(&training);
    build::check_sources(&study, &needed)?;
    let claim = prepare_out(opts)?;
    let out = &opts.out;
    cassette_data::output::write_file(&out.join("study.toml"), &std::fs::read(&opts.file).at(&opts.file)?)?;
    schedule::record_units(out, &units, opts.force)?;

    // Datasets already there are checked before anything is built, the rest once built.
    let mut ready: Vec<Option<build::Ready>> = Vec::new();
    for d in &study.datasets {
        ready.push(if cassette_data::dataset::reader::is_dataset_dir(&d.path) {
            Some(build::ready(&study, d)?)
        } else {
            None
        });
    }
    let built = build::build_missing(&study, &needed, &opts.assets, opts.jobs, reporter)?;
    let recorded = recorded_datasets(out)?;
    let mut known = Vec::new();
    for (d, r) in study.datasets.iter().zip(ready) {
        // The needed datasets are there now; the others are there, remembered or not known.
        known.extend(match r {
            Some(r) => Some(r),
            None => known_dataset(&study, d, &recorded)?,
        });
    }
    build::check_evaluate_on(&study, &known, &training)?;
    record_datasets(out, &study, &known, recorded)?;
    let todo = study.seed_by_seed(todo);
    Ok(Prepared { study, ready: known, units, todo, built, _claim: Some(claim) })
}

/// What a study folder remembers of each dataset it checked (`datasets.json`): its path and the
/// environment its runs are scored in. That is all a finished run's report needs of its dataset,
/// so a study folder carried to another machine resumes and reports without rebuilding them.
pub const DATASETS_FILE: &str = "datasets.json";

#[derive(Debug, Clone, Serialize, serde::Deserialize)]
struct Remembered {
    path: PathBuf,
    env: String,
}

fn recorded_datasets(out: &Path) -> Result<BTreeMap<String, Remembered>> {
    let path = out.join(DATASETS_FILE);
    match std::fs::read(&path) {
        Ok(bytes) => serde_json::from_slice(&bytes).map_err(|e| Error::json(&path, e)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(BTreeMap::new()),
        Err(e) => Err(Error::io(&path, e)),
    }
}

/// The dataset checked where it is there, else as the folder remembers it (that name at that
/// path), else unknown.
fn known_dataset(
    study: &Study,
    d: &plan::StudyDataset,
    recorded: &BTreeMap<String, Remembered>,
) -> Result<Option<build::Ready>> {
    if cassette_data::dataset::reader::is_dataset_dir(&d.path) {
        return build::ready(study, d).map(Some);
    }
    Ok(recorded.get(&d.name).filter(|r| r.path == d.path).map(|r| build::placed(d, r.env.clone())))
}

/// Records the datasets known now, keeping what was remembered of the others.
fn record_datasets(
    out: &Path,
    study: &Study,
    known: &[build::Ready],
    mut recorded: BTreeMap<String, Remembered>,
) -> Result<()> {
    for r in known {
        let path = study.dataset(&r.name).expect("known datasets are the study's").path.clone();
        recorded.insert(r.name.clone(), Remembered { path, env: r.env.clone() });
    }
    let file = out.join(DATASETS_FILE);
    let json = serde_json::to_vec_pretty(&recorded).map_err(|e| Error::json(&file, e))?;
    cassette_data::output::write_file(&file, &json)
}

/// `--report`: the table so far. Reads the study folder's finished runs (checked against the
/// study file like `--resume` does), builds and trains nothing.
pub fn report(opts: &StudyOptions) -> Result<StudyOutcome> {
    let started = std::time::Instant::now();
    let study = Study::load(&opts.file, &opts.out.join("datasets"))?;
    if !is_study_dir(&opts.out) {
        return Err(Error::invalid(
            &opts.out,
            "--report",
            "is not a study folder (no units.json): run the study first",
        ));
    }
    let recorded = recorded_datasets(&opts.out)?;
    let mut ready = Vec::new();
    for d in &study.datasets {
        ready.extend(known_dataset(&study, d, &recorded)?);
    }
    let units = study.units();
    schedule::check_finished(&opts.out, &units)?;
    let prepared = Prepared { study, ready, units, todo: Vec::new(), built: Vec::new(), _claim: None };
    finish(&opts.out, prepared, (0, 0), started)
}

/// `prepare`, train what is left over `opts.jobs`, then `finish`.
pub fn run(opts: &StudyOptions, reporter: &StudyReporter) -> Result<StudyOutcome> {
    let started = std::time::Instant::now();
    let prepared = prepare(opts, reporter)?;
    // The runs kept (finished, not trained again) and the runs to train now; runs of datasets left
    // out by --datasets are neither.
    let kept = prepared.units.iter().filter(|u| schedule::is_finished(&opts.out, u)).count()
        - prepared.todo.iter().filter(|u| schedule::is_finished(&opts.out, u)).count();
    reporter.report(StudyProgress::Planned { total: kept + prepared.todo.len(), todo: prepared.todo.len() });
    let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
    let jobs = opts.jobs.clamp(1, prepared.todo.len().max(1));
    let threads = (cores / jobs).max(1);
    let sched = schedule::Schedule { out: &opts.out, assets: &opts.assets, jobs, threads, force: opts.force };
    schedule::run(&prepared.todo, &sched, reporter)?;
    finish(&opts.out, prepared, (jobs, threads), started)
}

/// Reads the finished runs of `p.units` and writes results.parquet, the summaries and the
/// figures; the other units are counted as pending.
fn finish(
    out: &Path,
    p: Prepared,
    (jobs, threads): (usize, usize),
    started: std::time::Instant,
) -> Result<StudyOutcome> {
    let finished: Vec<&Unit> = p.units.iter().filter(|u| schedule::is_finished(out, u)).collect();
    let pending = p.units.len() - finished.len();
    let mut runs: Vec<results::RunRecord> = Vec::new();
    for u in finished.iter().copied() {
        let Some(ready) = p.ready.iter().find(|r| r.name == u.dataset) else {
            return Err(Error::invalid(
                run_dir(out, u),
                "dataset",
                format!(
                    "the run is finished, but {} is not there and {} does not remember it: build it again (study --resume --datasets {})",
                    u.dataset_path.display(),
                    out.join(DATASETS_FILE).display(),
                    u.dataset
                ),
            ));
        };
        runs.push(results::read_run(out, u, &ready.env)?);
    }
    let results_path = out.join("results.parquet");
    results::write_results(&results_path, &runs)?;

    let labels: Vec<String> = p.study.algos.iter().map(|a| a.label()).collect();
    let algos: Vec<&str> = labels.iter().map(String::as_str).collect();
    let (cells, findings) = summary::summarise(&p.ready, &algos, &runs);
    let summary = Summary {
        study: p.study.name.clone(),
        runs: p.units.len(),
        trained: p.todo.len(),
        reused: finished.len().saturating_sub(p.todo.len()),
        pending,
        jobs,
        threads_per_run: threads,
        cells,
        findings,
    };
    let summary_json = out.join("summary.json");
    let json = serde_json::to_vec_pretty(&summary).map_err(|e| Error::json(&summary_json, e))?;
    cassette_data::output::write_file(&summary_json, &json)?;
    let summary_md = out.join("summary.md");
    cassette_data::output::write_file(&summary_md, summary::markdown(&summary).as_bytes())?;
    let (figures, figure_error) = match figure::write_figures(&out.join("figures"), &p.study.name, &p.ready, &runs) {
        Ok(f) => (f, None),
        Err(e) => (Vec::new(), Some(e.to_string())),
    };
    Ok(StudyOutcome {
        out: out.to_path_buf(),
        results: results_path,
        summary_json,
        summary_md,
        figures,
        figure_error,
        built: p.built,
        summary,
        seconds: started.elapsed().as_secs_f64(),
    })
}
