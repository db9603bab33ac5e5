//! The last step of the data flow: train on a dataset and report whether it can be learned from.
//! `train` runs one algorithm and writes RUN/{metrics.parquet, policy.safetensors, curve.png,
//! train.json}; `validate` (validate.rs) runs all three and gives a verdict.
pub mod checks;
pub mod metrics;
pub mod validate;

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::dataset::Dataset;
use crate::plot;
use crate::error::{Error, IoContext, Result};
use crate::output::Staged;
use crate::evaluate::{CommandResult, EvalTargets, Evaluator, TargetScan};
use crate::train::ReplayBuffer;
use crate::train::run::{self, Algo, Divergence, MetricsRow, RunOptions, RunResult, Score, Scorer, TrainReporter};

pub use validate::{validate, ValidateOptions, ValidateReport, Verdict};

/// Evaluate at most this many commands of a dataset's grid (evenly thinned).
pub const MAX_EVAL_COMMANDS: usize = 16;

/// What `cassette train --json` prints.
#[derive(Debug, Clone, Serialize)]
pub struct TrainSummary {
    pub dataset: PathBuf,
    pub algo: Algo,
    pub steps: u64,
    pub updates_per_s: f64,
    /// Final evaluation (D4RL-style normalised return, 100 = the dataset's expert).
    pub normalized_score: Option<f64>,
    pub best_score: Option<f64>,
    pub speed_error: Option<f64>,
    pub fall_rate: Option<f64>,
    pub divergence: Option<Divergence>,
    pub commands: Vec<CommandResult>,
    pub metrics: PathBuf,
    pub policy: PathBuf,
    pub curve: Option<PathBuf>,
    /// Why the plot is missing, if it is.
    pub curve_error: Option<String>,
    pub seconds: f64,
}

/// The dataset in learner form plus what the evaluator aims at, read in one pass.
pub struct Loaded {
    pub dataset: Dataset,
    pub buffer: ReplayBuffer,
    pub targets: Option<EvalTargets>,
    /// Why there is no evaluation (e.g. an imported non-Cassie dataset).
    pub no_eval_reason: Option<String>,
}

pub fn load(dir: &Path) -> Result<Loaded> {
    let dataset = Dataset::open(dir)?;
    let spec = &dataset.manifest.spec;
    let mut scan = TargetScan::default();
    let buffer = ReplayBuffer::from_results(
        spec.obs_dim(),
        spec.act_dim(),
        dataset.episodes().inspect(|r| {
            if let Ok(ep) = r {
                scan.add(ep)
            }
        }),
    )?;
    let (targets, no_eval_reason) = match EvalTargets::new(&dataset, scan, MAX_EVAL_COMMANDS) {
        Ok(t) => (Some(t), None),
        Err(e) => (None, Some(e.to_string())),
    };
    Ok(Loaded { dataset, buffer, targets, no_eval_reason })
}

/// The output folder of a train or validate run, staged (`output`): refused when it exists
/// without `force`, replaced whole (only if it holds `marker`, i.e. is a run of this kind) once
/// the new run is complete. Files are written into `stage.tmp()`.
pub(crate) fn stage_out(out: &Path, force: bool, looks_right: fn(&Path) -> bool) -> Result<Staged> {
    let stage = Staged::begin(out, force, looks_right)?;
    std::fs::create_dir_all(stage.tmp()).at(stage.tmp())?;
    Ok(stage)
}

/// What `train` and `validate` report of one run, mapped once from its result.
pub(crate) struct RunOutcome {
    pub steps: u64,
    pub updates_per_s: f64,
    pub final_score: Option<f64>,
    pub best_score: Option<f64>,
    pub speed_error: Option<f64>,
    pub fall_rate: Option<f64>,
    pub divergence: Option<Divergence>,
    pub heldout_r2: Option<f64>,
    pub best_heldout_r2: Option<f64>,
}

impl RunOutcome {
    pub fn of(r: &RunResult) -> RunOutcome {
        let sim = match r.final_score {
            Some(Score::Sim { normalized_score, speed_error, fall_rate, .. }) => Some((normalized_score, speed_error, fall_rate)),
            _ => None,
        };
        RunOutcome {
            steps: r.steps_done,
            updates_per_s: r.updates_per_s,
            final_score: sim.map(|s| s.0),
            best_score: r.best_score,
            speed_error: sim.map(|s| s.1),
            fall_rate: sim.map(|s| s.2),
            divergence: r.divergence.clone(),
            heldout_r2: match r.final_score {
                Some(Score::HeldOut { r2 }) => Some(r2),
                _ => None,
            },
            best_heldout_r2: r.best_heldout_r2,
        }
    }
}

pub(crate) fn curve_of(r: &RunResult) -> plot::Curve {
    let loss = |m: &MetricsRow| if r.algo == Algo::Bc { m.bc_loss } else { m.critic_loss };
    plot::Curve {
        name: r.algo.name().to_string(),
        // The simulator score, or (offline) the held-out action R² in percent.
        score: r.rows.iter().filter_map(|m| m.eval_score.or(m.heldout_r2.map(|x| 100.0 * x)).map(|s| (m.step as f64, s))).collect(),
        loss_name: if r.algo == Algo::Bc { "BC loss" } else { "critic loss" },
        loss: r.rows.iter().filter_map(|m| loss(m).map(|l| (m.step as f64, l))).collect(),
    }
}

/// `cassette train`: one algorithm on one dataset, evaluated in the simulator.
pub fn train(dataset_dir: &Path, assets_dir: &Path, out: &Path, opts: &RunOptions, force: bool, reporter: &dyn TrainReporter) -> Result<TrainSummary> {
    let started = std::time::Instant::now();
    let stage = stage_out(out, force, |p| p.join("train.json").exists())?;
    let dir = stage.tmp();
    let loaded = load(dataset_dir)?;
    let mut evaluator = match loaded.targets.clone() {
        Some(t) => Some(Evaluator::new(assets_dir, t, opts.seed)?),
        None => None,
    };
    let spec = &loaded.dataset.manifest.spec;
    let result = run::run(&loaded.buffer, spec, evaluator.as_mut().map(|e| e as &mut dyn Scorer), opts, reporter)?;

    metrics::write_metrics(&dir.join("metrics.parquet"), &[(result.algo.name(), &result.rows)])?;
    crate::output::write_file(&dir.join("policy.safetensors"), &result.checkpoint)?;
    let title = format!("{} on {}", result.algo.name(), loaded.dataset.manifest.name);
    let (curve, curve_error) = match plot::write_curves(&dir.join("curve.png"), &title, "normalised score", None, &[curve_of(&result)]) {
        Ok(()) => (Some(out.join("curve.png")), None),
        Err(e) => (None, Some(e.to_string())),
    };
    // The evaluator keeps the per-command detail of its last evaluation; a diverged run has none.
    let last_eval = evaluator.and_then(|e| e.last).filter(|_| result.final_score.is_some());
    let o = RunOutcome::of(&result);
    let summary = TrainSummary {
        dataset: dataset_dir.to_path_buf(),
        algo: result.algo,
        steps: o.steps,
        updates_per_s: o.updates_per_s,
        normalized_score: o.final_score,
        best_score: o.best_score,
        speed_error: o.speed_error,
        fall_rate: o.fall_rate,
        divergence: o.divergence,
        commands: last_eval.map(|e| e.commands).unwrap_or_default(),
        metrics: out.join("metrics.parquet"),
        policy: out.join("policy.safetensors"),
        curve,
        curve_error: curve_error.or(loaded.no_eval_reason.map(|r| format!("not evaluated: {r}"))),
        seconds: started.elapsed().as_secs_f64(),
    };
    let json = serde_json::to_vec_pretty(&summary).map_err(|e| Error::json(out.join("train.json"), e))?;
    crate::output::write_file(&dir.join("train.json"), &json)?;
    stage.commit()?;
    Ok(summary)
}
