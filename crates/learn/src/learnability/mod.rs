//! The last step of the data flow: can a dataset be learned from? Its data checks, training on it,
//! and the report.
//! `train` runs one algorithm and writes RUN/{metrics.parquet, policy.safetensors, curve.png,
//! train.json}; `validate` (validate.rs) runs all three and gives a verdict.
pub mod checks;
pub mod metrics;
pub mod validate;

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::evaluate::{CommandResult, EnvEvaluator, EvalTargets, Evaluator, SimScorer, TargetScan};
use crate::train::ReplayBuffer;
use crate::train::run::{self, Algo, Divergence, MetricsRow, RunOptions, RunResult, Score, Scorer, TrainProgress};
use cassette_data::dataset::Dataset;
use cassette_data::error::{Arg, Error, IoContext, Result};
use cassette_data::output::{Kind, Staged};
use cassette_data::plot;
use cassette_data::progress::Reporter;

pub use validate::{LearnerProgress, ValidateOptions, ValidateReport, Verdict, validate};

/// Evaluate at most this many commands of a dataset's grid (evenly thinned).
pub const MAX_EVAL_COMMANDS: usize = 16;

/// What one training run achieved and where its policy is: `validate` lists one per learner, and
/// `train` reports its one run inside [`TrainSummary`].
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct AlgoReport {
    pub algo: Algo,
    /// TD3+BC's α (validate runs several; `train` leaves it out of train.json).
    pub alpha: Option<f64>,
    pub steps: u64,
    pub updates_per_s: f64,
    /// Final simulator evaluation (D4RL-style normalised return, 100 = the dataset's expert).
    pub final_score: Option<f64>,
    pub best_score: Option<f64>,
    pub speed_error: Option<f64>,
    pub fall_rate: Option<f64>,
    pub divergence: Option<Divergence>,
    /// The largest and smallest window mean of the critic's Q over the run (the critic learners only).
    pub q_max: Option<f64>,
    pub q_min: Option<f64>,
    /// Offline scoring only: held-out action R² at the end and at its best.
    pub heldout_r2: Option<f64>,
    pub best_heldout_r2: Option<f64>,
    pub policy: PathBuf,
}

impl AlgoReport {
    /// The report of run `r`, whose checkpoint is (or will be) at `policy`.
    pub(crate) fn of(r: &RunResult, policy: PathBuf) -> AlgoReport {
        let sim = match r.final_score {
            Some(Score::Sim { normalized_score, speed_error, fall_rate, .. }) => {
                Some((normalized_score, speed_error, fall_rate))
            }
            _ => None,
        };
        AlgoReport {
            algo: r.algo,
            alpha: None,
            steps: r.steps_done,
            updates_per_s: r.updates_per_s,
            final_score: sim.map(|s| s.0),
            best_score: r.best_score,
            speed_error: sim.and_then(|s| s.1),
            fall_rate: sim.map(|s| s.2),
            divergence: r.divergence.clone(),
            q_max: r.rows.iter().filter_map(|m| m.q_mean).reduce(f64::max),
            q_min: r.rows.iter().filter_map(|m| m.q_mean).reduce(f64::min),
            heldout_r2: match r.final_score {
                Some(Score::HeldOut { r2 }) => Some(r2),
                _ => None,
            },
            best_heldout_r2: r.best_heldout_r2,
            policy,
        }
    }
}

/// What `cassette train --json` prints (and train.json holds). Serialised by hand: train.json's
/// keys predate the shared [`AlgoReport`] (`normalized_score` is its `final_score`, no held-out
/// R²) and scripts read them in this order.
#[derive(Debug, Clone)]
pub struct TrainSummary {
    pub dataset: PathBuf,
    /// The Cassie dataset whose commands the scores are on, when not `dataset`'s own.
    pub eval_on: Option<PathBuf>,
    /// The run; `train` scores in the simulator only, so its held-out fields stay `None`.
    pub run: AlgoReport,
    pub commands: Vec<CommandResult>,
    pub metrics: PathBuf,
    pub curve: Option<PathBuf>,
    /// Why the plot is missing, if it is.
    pub curve_error: Option<String>,
    pub seconds: f64,
}

impl Serialize for TrainSummary {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let r = &self.run;
        let mut m = s.serialize_struct("TrainSummary", 16)?;
        m.serialize_field("dataset", &self.dataset)?;
        m.serialize_field("eval_on", &self.eval_on)?;
        m.serialize_field("algo", &r.algo)?;
        m.serialize_field("steps", &r.steps)?;
        m.serialize_field("updates_per_s", &r.updates_per_s)?;
        m.serialize_field("normalized_score", &r.final_score)?;
        m.serialize_field("best_score", &r.best_score)?;
        m.serialize_field("speed_error", &r.speed_error)?;
        m.serialize_field("fall_rate", &r.fall_rate)?;
        m.serialize_field("divergence", &r.divergence)?;
        m.serialize_field("commands", &self.commands)?;
        m.serialize_field("metrics", &self.metrics)?;
        m.serialize_field("policy", &r.policy)?;
        m.serialize_field("curve", &self.curve)?;
        m.serialize_field("curve_error", &self.curve_error)?;
        m.serialize_field("seconds", &self.seconds)?;
        m.end()
    }
}

/// The dataset in learner form plus what the evaluator aims at, read in one pass.
pub struct Loaded {
    pub dataset: Dataset,
    pub buffer: ReplayBuffer,
    pub targets: Option<EvalTargets>,
    /// Why there is no evaluation (e.g. an imported non-Cassie dataset).
    pub no_eval_reason: Option<String>,
}

/// What a Cassie dataset scores policies on: its commands, episode lengths and expert returns
/// (`train --eval-on`: e.g. a turn-only policy scored on the expert sweep's commands).
pub fn targets_of(dir: &Path) -> Result<EvalTargets> {
    let dataset = Dataset::open(dir)?;
    let scan = target_scan(&dataset)?;
    EvalTargets::new(&dataset, scan, MAX_EVAL_COMMANDS)
        .map_err(|why| Error::argument(Some(dir), Arg::EvalOn, format!("cannot score policies on its commands: {why}")))
}

/// The scan of every episode of `dataset` that [`EvalTargets::new`] makes its targets from (a
/// dataset it finds no targets in, such as an imported non-Cassie one, fails there, not here).
pub fn target_scan(dataset: &Dataset) -> Result<TargetScan> {
    let mut scan = TargetScan::for_spec(&dataset.manifest.spec);
    for ep in dataset.episodes() {
        scan.add(&ep?);
    }
    Ok(scan)
}

/// Why a policy trained on a dataset with targets `own` cannot be scored on `other`'s, if it cannot:
/// both must have one observation layout, action size and control loop.
pub fn cannot_score_on(own: &EvalTargets, other: &EvalTargets) -> Option<String> {
    let same =
        other.layout == own.layout && other.action_low.len() == own.action_low.len() && other.control == own.control;
    (!same).then(|| {
        format!(
            "its policies are {:?} with {} actions, the training data's {:?} with {} (or their control loops differ)",
            other.layout,
            other.action_low.len(),
            own.layout,
            own.action_low.len()
        )
    })
}

/// The targets of `eval_on` for a policy trained on the dataset at `dataset_dir`, whose own
/// targets are `own` (`None`, and why: not a Cassie dataset), as `train` and `validate` take them.
pub(crate) fn targets_elsewhere(
    own: Option<&EvalTargets>,
    why_none: Option<&str>,
    dataset_dir: &Path,
    eval_on: &Path,
) -> Result<EvalTargets> {
    let Some(own) = own else {
        let why = why_none.unwrap_or("it is not a Cassie dataset");
        return Err(Error::argument(
            Some(dataset_dir),
            Arg::EvalOn,
            format!(
                "scores Cassie policies on another dataset's commands, and this dataset has none of its own: {why}"
            ),
        ));
    };
    let other = targets_of(eval_on)?;
    match cannot_score_on(own, &other) {
        Some(why) => Err(Error::argument(Some(eval_on), Arg::EvalOn, why)),
        None => Ok(other),
    }
}

pub fn load(dir: &Path) -> Result<Loaded> {
    let dataset = Dataset::open(dir)?;
    let spec = &dataset.manifest.spec;
    let mut scan = TargetScan::for_spec(spec);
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
pub(crate) fn stage_out(out: &Path, force: bool, kind: Kind) -> Result<Staged> {
    let stage = Staged::begin(out, force, kind)?;
    std::fs::create_dir_all(stage.tmp()).at(stage.tmp())?;
    Ok(stage)
}

/// Run `r`'s learning curve and loss, under `name`.
pub(crate) fn curve_of(r: &RunResult, name: &str) -> plot::Curve {
    let loss = |m: &MetricsRow| if r.algo == Algo::Bc { m.bc_loss } else { m.critic_loss };
    plot::Curve {
        name: name.to_string(),
        // The simulator score, or (offline) the held-out action R² in percent.
        score: r
            .rows
            .iter()
            .filter_map(|m| m.eval_score.or(m.heldout_r2.map(|x| 100.0 * x)).map(|s| (m.step as f64, s)))
            .collect(),
        loss_name: if r.algo == Algo::Bc { "BC loss" } else { "critic loss" },
        loss: r.rows.iter().filter_map(|m| loss(m).map(|l| (m.step as f64, l))).collect(),
    }
}

/// `cassette train`: one algorithm on one dataset, evaluated in the simulator.
/// `eval_on`: score on that Cassie dataset's commands instead of the training dataset's.
pub fn train(
    dataset_dir: &Path,
    eval_on: Option<&Path>,
    assets_dir: &Path,
    out: &Path,
    opts: &RunOptions,
    force: bool,
    reporter: &dyn Reporter<TrainProgress>,
) -> Result<TrainSummary> {
    let started = std::time::Instant::now();
    let loaded = load(dataset_dir)?;
    let targets = match eval_on {
        Some(p) => Some(targets_elsewhere(loaded.targets.as_ref(), loaded.no_eval_reason.as_deref(), dataset_dir, p)?),
        None => loaded.targets.clone(),
    };
    let stage = stage_out(out, force, Kind::TrainRun)?;
    let dir = stage.tmp();
    let spec = &loaded.dataset.manifest.spec;
    let in_env = crate::evaluate::in_env::env_of(spec);
    let mut evaluator = match (in_env, targets) {
        (Some(id), _) => Some(SimScorer::Env(EnvEvaluator::new(id, assets_dir, opts.seed)?)),
        (None, Some(t)) => Some(SimScorer::Cassie(Evaluator::new(assets_dir, t, opts.seed)?)),
        (None, None) => None,
    };
    let result = run::run(&loaded.buffer, spec, evaluator.as_mut().map(|e| e as &mut dyn Scorer), opts, reporter)?;

    metrics::write_metrics(&dir.join("metrics.parquet"), &[(result.algo.name(), &result.rows)])?;
    cassette_data::output::write_file(&dir.join("policy.safetensors"), &result.checkpoint)?;
    let title = format!("{} on {}", result.algo.name(), loaded.dataset.manifest.name);
    let (curve, curve_error) = match plot::write_curves(
        &dir.join("curve.png"),
        &title,
        "normalised score",
        None,
        &[curve_of(&result, result.algo.name())],
    ) {
        Ok(()) => (Some(out.join("curve.png")), None),
        Err(e) => (None, Some(e.to_string())),
    };
    // The evaluator keeps the per-command detail of its last evaluation; a diverged run has none.
    let last_eval = evaluator.as_mut().and_then(SimScorer::take_last).filter(|_| result.final_score.is_some());
    let no_eval_reason = if in_env.is_some() { None } else { loaded.no_eval_reason };
    let summary = TrainSummary {
        dataset: dataset_dir.to_path_buf(),
        eval_on: eval_on.map(Path::to_path_buf),
        run: AlgoReport::of(&result, out.join("policy.safetensors")),
        commands: last_eval.map(|e| e.commands).unwrap_or_default(),
        metrics: out.join("metrics.parquet"),
        curve,
        curve_error: curve_error.or(no_eval_reason.map(|r| format!("not evaluated: {r}"))),
        seconds: started.elapsed().as_secs_f64(),
    };
    let json = serde_json::to_vec_pretty(&summary).map_err(|e| Error::json(out.join("train.json"), e))?;
    cassette_data::output::write_file(&dir.join("train.json"), &json)?;
    stage.commit()?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn train_json_keeps_its_keys_in_their_order() {
        let run = AlgoReport {
            algo: Algo::Bc,
            alpha: None,
            steps: 5,
            updates_per_s: 2.0,
            final_score: Some(61.5),
            best_score: Some(70.0),
            speed_error: Some(0.25),
            fall_rate: Some(0.0),
            divergence: None,
            q_max: None,
            q_min: None,
            heldout_r2: None,
            best_heldout_r2: None,
            policy: "run/policy.safetensors".into(),
        };
        let summary = TrainSummary {
            dataset: "ds".into(),
            eval_on: None,
            run: run.clone(),
            commands: vec![],
            metrics: "run/metrics.parquet".into(),
            curve: None,
            curve_error: Some("no font".into()),
            seconds: 1.5,
        };
        let want = concat!(
            r#"{"dataset":"ds","eval_on":null,"algo":"bc","steps":5,"updates_per_s":2.0,"normalized_score":61.5,"best_score":70.0,"#,
            r#""speed_error":0.25,"fall_rate":0.0,"divergence":null,"commands":[],"metrics":"run/metrics.parquet","#,
            r#""policy":"run/policy.safetensors","curve":null,"curve_error":"no font","seconds":1.5}"#
        );
        assert_eq!(serde_json::to_string(&summary).unwrap(), want);
        let want = concat!(
            r#"{"algo":"bc","alpha":null,"steps":5,"updates_per_s":2.0,"final_score":61.5,"best_score":70.0,"#,
            r#""speed_error":0.25,"fall_rate":0.0,"divergence":null,"q_max":null,"q_min":null,"heldout_r2":null,"#,
            r#""best_heldout_r2":null,"policy":"run/policy.safetensors"}"#
        );
        assert_eq!(serde_json::to_string(&run).unwrap(), want, "validate's scores entries");
    }
}
