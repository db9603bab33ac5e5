//! Runs a study's units over `jobs` worker threads, each unit one `cassette train` run into its
//! own folder (`runs/DATASET/ALGO-seedS`, staged by `learnability::train`, so a killed run leaves no
//! train.json and is run again). A finished run is never trained again unless forced.
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use super::plan::Unit;
use super::progress::{Forward, StudyProgress, StudyReporter};
use cassette_data::error::{Error, IoContext, Result};
use cassette_learn::train::run::RunOptions;

/// Folder of the runs under a study's output.
pub const RUNS_DIR: &str = "runs";
/// The units a study folder was planned with (so `--resume` can refuse a changed budget).
pub const UNITS_FILE: &str = "units.json";

pub fn run_dir(study_out: &Path, unit: &Unit) -> PathBuf {
    study_out.join(RUNS_DIR).join(&unit.id)
}

/// A run is finished when its train.json is there (written last, inside the staged folder).
pub fn is_finished(study_out: &Path, unit: &Unit) -> bool {
    run_dir(study_out, unit).join("train.json").is_file()
}

/// Checks finished runs against the units they were planned as, then records `units` (with any
/// recorded unit the study no longer names, so its record is not lost).
pub fn record_units(study_out: &Path, units: &[Unit], force: bool) -> Result<()> {
    let path = study_out.join(UNITS_FILE);
    let recorded = recorded_units(&path)?;
    if !force {
        check_against(study_out, units, &recorded)?;
    }
    let mut all = units.to_vec();
    all.extend(recorded.into_iter().filter(|r| !units.iter().any(|u| u.id == r.id)));
    let json = serde_json::to_vec_pretty(&all).map_err(|e| Error::json(&path, e))?;
    cassette_data::output::write_file(&path, &json)
}

/// Checks the finished runs against the units recorded in the study folder, recording nothing.
pub fn check_finished(study_out: &Path, units: &[Unit]) -> Result<()> {
    check_against(study_out, units, &recorded_units(&study_out.join(UNITS_FILE))?)
}

fn recorded_units(path: &Path) -> Result<Vec<Unit>> {
    match std::fs::read(path) {
        Ok(bytes) => serde_json::from_slice(&bytes).map_err(|e| Error::json(path, e)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Vec::new()),
        Err(e) => Err(Error::io(path, e)),
    }
}

/// A finished run must have been trained as the unit the study file now plans.
fn check_against(study_out: &Path, units: &[Unit], recorded: &[Unit]) -> Result<()> {
    let path = study_out.join(UNITS_FILE);
    for u in units.iter().filter(|u| is_finished(study_out, u)) {
        match recorded.iter().find(|r| r.id == u.id) {
            Some(r) if r == u => {}
            Some(r) => {
                return Err(Error::invalid(
                    run_dir(study_out, u),
                    "run",
                    format!(
                        "was trained as {}; the study now asks {}. Pass --force to train it again, or use another --out",
                        r.describe(),
                        u.describe()
                    ),
                ));
            }
            None => {
                return Err(Error::invalid(
                    &path,
                    "units",
                    format!("has no record of the finished run {}; pass --force to train it again", u.id),
                ));
            }
        }
    }
    Ok(())
}

pub struct Schedule<'a> {
    pub out: &'a Path,
    pub assets: &'a Path,
    pub jobs: usize,
    /// Threads per update within a run (the cores divided among the jobs).
    pub threads: usize,
    pub force: bool,
}

/// Trains every unit in `todo` (`jobs` at a time, in order). On a failure no new unit starts; the
/// running ones finish, and the first error is returned (every failure reaches `reporter`).
pub fn run(todo: &[Unit], s: &Schedule, reporter: &StudyReporter) -> Result<()> {
    let next = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let errors = Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..s.jobs.clamp(1, todo.len().max(1)) {
            scope.spawn(|| {
                while !stop.load(Ordering::Relaxed) {
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    let Some(unit) = todo.get(k) else { break };
                    if let Err(e) = train_unit(unit, s, reporter) {
                        reporter.report(StudyProgress::Failed { unit, error: &e });
                        stop.store(true, Ordering::Relaxed);
                        errors.lock().unwrap_or_else(|p| p.into_inner()).push((k, e));
                    }
                }
            });
        }
    });
    let mut errors = errors.into_inner().unwrap_or_else(|p| p.into_inner());
    errors.sort_by_key(|(k, _)| *k);
    match errors.into_iter().next() {
        Some((_, e)) => Err(e),
        None => Ok(()),
    }
}

fn train_unit(unit: &Unit, s: &Schedule, reporter: &StudyReporter) -> Result<()> {
    let started = std::time::Instant::now();
    let dir = run_dir(s.out, unit);
    if let Some(parent) = dir.parent() {
        std::fs::create_dir_all(parent).at(parent)?;
    }
    let opts = RunOptions {
        algo: unit.algo(),
        steps: unit.steps,
        eval_every: unit.eval_every,
        log_every: 100,
        seed: unit.seed,
        threads: s.threads,
        alpha: unit.alpha.map(|a| a as f32),
    };
    reporter.report(StudyProgress::Started(unit));
    let run = Forward { to: reporter, wrap: |e| StudyProgress::Run(unit, e) };
    cassette_learn::learnability::train(
        &unit.dataset_path,
        unit.eval_on.as_deref(),
        s.assets,
        &dir,
        &opts,
        s.force,
        &run,
    )?;
    reporter.report(StudyProgress::Finished { unit, seconds: started.elapsed().as_secs_f64() });
    Ok(())
}
