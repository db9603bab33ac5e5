//! The last step of the data flow: train on a dataset and report whether it can be learned from.
//! `train` runs one algorithm and writes RUN/{metrics.parquet, policy.safetensors, curve.png,
//! train.json}; `validate` (validate.rs) runs all three and gives a verdict.
pub mod checks;
pub mod metrics;
pub mod plot;
pub mod validate;

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::dataset::Dataset;
use crate::error::{Error, IoContext, Result};
use crate::evaluate::{CommandResult, EvalTargets, Evaluator, TargetScan};
use crate::train::ReplayBuffer;
use crate::train::run::{self, Algo, Divergence, MetricsRow, RunOptions, RunResult, TrainReporter};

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

/// Refuses to write into an existing non-empty folder unless `force`.
pub(crate) fn prepare_out(out: &Path, force: bool) -> Result<()> {
    if out.exists() && std::fs::read_dir(out).at(out)?.next().is_some() && !force {
        return Err(Error::OutputExists { path: out.to_path_buf() });
    }
    std::fs::create_dir_all(out).at(out)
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
    prepare_out(out, force)?;
    let loaded = load(dataset_dir)?;
    let mut evaluator = match loaded.targets.clone() {
        Some(t) => Some(Evaluator::new(assets_dir, t, opts.seed)?),
        None => None,
    };
    let spec = &loaded.dataset.manifest.spec;
    let result = run::run(&loaded.buffer, spec, evaluator.as_mut(), None, opts, reporter)?;

    let metrics = out.join("metrics.parquet");
    metrics::write_metrics(&metrics, &[(result.algo.name(), &result.rows)])?;
    let policy = out.join("policy.safetensors");
    crate::dataset::manifest::write_atomic(&policy, &result.checkpoint)?;
    let curve_path = out.join("curve.png");
    let title = format!("{} on {}", result.algo.name(), loaded.dataset.manifest.name);
    let (curve, curve_error) = match plot::write_curves(&curve_path, &title, "normalised score", None, &[curve_of(&result)]) {
        Ok(()) => (Some(curve_path), None),
        Err(e) => (None, Some(e.to_string())),
    };
    let fe = result.final_eval.as_ref();
    let summary = TrainSummary {
        dataset: dataset_dir.to_path_buf(),
        algo: result.algo,
        steps: result.steps_done,
        updates_per_s: result.updates_per_s,
        normalized_score: fe.map(|e| e.normalized_score),
        best_score: result.best_score,
        speed_error: fe.map(|e| e.speed_error),
        fall_rate: fe.map(|e| e.fall_rate),
        divergence: result.divergence.clone(),
        commands: fe.map(|e| e.commands.clone()).unwrap_or_default(),
        metrics,
        policy,
        curve,
        curve_error: curve_error.or(loaded.no_eval_reason.map(|r| format!("not evaluated: {r}"))),
        seconds: started.elapsed().as_secs_f64(),
    };
    let json = serde_json::to_vec_pretty(&summary).map_err(|e| Error::Other(e.to_string()))?;
    crate::dataset::manifest::write_atomic(&out.join("train.json"), &json)?;
    Ok(summary)
}
