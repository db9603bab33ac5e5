//! The folder of an online run (`cassette train --online ENV --out DIR`):
//! - `checkpoints/step-NNNNNNNNN.safetensors`: the actor at each evaluation, in the policy
//!   checkpoint format (a recipe's `policy` behaviour loads it), listed in `online.json` with its
//!   evaluation return and the replay buffer's length then;
//! - `online.json`: the settings, the summary so far and the checkpoints; rewritten at each
//!   evaluation, `finished` once the last step is done;
//! - `resume.safetensors`: the whole run at the last save point (learner, Adam states, replay
//!   buffer, random streams, counters), so `--resume` continues it exactly;
//! - `policy.safetensors`: the final actor.
//!
//! Every file is written to a temporary name and renamed.
use std::collections::HashMap;
use std::path::{Path, PathBuf};

use safetensors::{Dtype, SafeTensors, tensor::TensorView};
use serde::{Deserialize, Serialize};

use super::online::{Evaluation, OnlineConfig, OnlineHooks, OnlineRun, OnlineSummary, RunProgress, SavedRun};
use super::td3_bc::{LearnerState, Td3Bc};
use crate::train::online_run::{BUFFER_COLUMNS, RESUME_FORMAT, buffer_columns, floats, metadata};
pub use crate::train::online_run::{CHECKPOINTS_DIR, CheckpointEntry, POLICY_FILE, REPORT_FILE, RESUME_FILE};
use crate::train::run::{Algo, TrainProgress};
use crate::train::{ActionScale, Normalizer};
use cassette_data::error::{Error, IoContext, Result};
use cassette_data::progress::Reporter;
use cassette_data::record::DatasetSpec;
use cassette_sim::policy::checkpoint::le_bytes;

/// `online.json`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct OnlineReport {
    pub env: String,
    pub config: OnlineConfig,
    pub summary: OnlineSummary,
    pub checkpoints: Vec<CheckpointEntry>,
    pub finished: bool,
    pub tool_version: String,
}

impl OnlineReport {
    pub fn read(dir: &Path) -> Result<OnlineReport> {
        let path = dir.join(REPORT_FILE);
        let text = std::fs::read_to_string(&path).at(&path)?;
        serde_json::from_str(&text).map_err(|e| Error::invalid(&path, "online run", e.to_string()))
    }

    fn write(&self, dir: &Path) -> Result<()> {
        let path = dir.join(REPORT_FILE);
        let text =
            serde_json::to_string_pretty(self).map_err(|e| Error::invalid(&path, "online run", e.to_string()))?;
        cassette_data::output::write_file(&path, text.as_bytes())
    }
}

/// What the run's folder does at the hooks: checkpoints and the report at each evaluation, the
/// resume file at each save point; `reporter` hears the steps and the evaluations.
pub struct RunFolder<'a> {
    pub dir: PathBuf,
    pub spec: DatasetSpec,
    /// The environment's action bounds (saved with each actor).
    pub scale: ActionScale,
    pub report: OnlineReport,
    pub reporter: &'a dyn Reporter<TrainProgress>,
}

impl<'a> RunFolder<'a> {
    /// `report` is a fresh one or the one a resumed run left.
    pub fn new(
        dir: &Path,
        env: &dyn cassette_sim::env::Env,
        report: OnlineReport,
        reporter: &'a dyn Reporter<TrainProgress>,
    ) -> Result<RunFolder<'a>> {
        let ck = dir.join(CHECKPOINTS_DIR);
        std::fs::create_dir_all(&ck).at(&ck)?;
        let scale = ActionScale::of_env(&env.spec().action);
        Ok(RunFolder {
            dir: dir.to_path_buf(),
            spec: cassette_sim::env::record_spec(env, false),
            scale,
            report,
            reporter,
        })
    }

    fn save_actor(&self, path: &Path, learner: &Td3Bc) -> Result<()> {
        let od = self.spec.obs_dim();
        let identity = Normalizer { mean: vec![0.0; od], std: vec![1.0; od] };
        super::checkpoint::save_checkpoint(path, learner, &identity, &self.scale, &self.spec)
    }

    /// The end of the run: the final actor, and the report marked finished.
    pub fn finish(&mut self, run: &OnlineRun) -> Result<()> {
        self.save_actor(&self.dir.join(POLICY_FILE), &run.learner)?;
        self.report.summary = run.summary().clone();
        self.report.finished = true;
        self.report.write(&self.dir)
    }
}

impl OnlineHooks for RunFolder<'_> {
    fn progress(&mut self, steps: u64, _summary: &OnlineSummary) {
        self.reporter.report(TrainProgress::Updates { algo: Algo::Td3, n: steps });
    }

    fn evaluated(&mut self, ev: &Evaluation, learner: &Td3Bc, buffer_len: usize) -> Result<()> {
        let file = format!("{CHECKPOINTS_DIR}/step-{:09}.safetensors", ev.step);
        self.save_actor(&self.dir.join(&file), learner)?;
        self.report.checkpoints.push(CheckpointEntry {
            step: ev.step,
            mean_return: ev.mean_return,
            normalised: ev.normalised,
            buffer_len,
            file,
        });
        self.report.summary.evaluations.push(*ev);
        self.report.summary.steps = ev.step;
        self.reporter.report(TrainProgress::Returned { step: ev.step, mean_return: ev.mean_return });
        self.report.write(&self.dir)
    }

    fn save(&mut self, run: &OnlineRun) -> Result<()> {
        self.report.summary = run.summary().clone();
        save_state(&self.dir.join(RESUME_FILE), &self.report, &run.state())?;
        self.report.write(&self.dir)
    }
}

/// Writes a run's whole state: every vector as a 1-D f32 tensor, the rest as JSON metadata.
pub fn save_state(path: &Path, report: &OnlineReport, saved: &SavedRun) -> Result<()> {
    let mut owned: Vec<(String, Vec<u8>, usize)> =
        saved.learner.tensors.iter().map(|(n, v)| (format!("learner.{n}"), le_bytes(v), v.len())).collect();
    for (name, col) in BUFFER_COLUMNS.iter().zip(&saved.buffer) {
        owned.push((name.to_string(), le_bytes(col), col.len()));
    }
    let mut views = Vec::new();
    for (name, bytes, n) in &owned {
        let view =
            TensorView::new(Dtype::F32, vec![*n], bytes).map_err(|e| Error::invalid(path, name, e.to_string()))?;
        views.push((name.clone(), view));
    }
    let learner =
        serde_json::json!({"step": saved.learner.step, "adam_t": saved.learner.adam_t, "rngs": saved.learner.rngs});
    let info: HashMap<String, String> = [
        ("format".to_string(), RESUME_FORMAT.to_string()),
        ("env".to_string(), report.env.clone()),
        ("config".to_string(), serde_json::to_string(&report.config).expect("config is JSON")),
        ("progress".to_string(), serde_json::to_string(&saved.progress).expect("progress is JSON")),
        ("learner".to_string(), learner.to_string()),
    ]
    .into_iter()
    .collect();
    let bytes =
        safetensors::serialize(views, Some(info)).map_err(|e| Error::invalid(path, "safetensors", e.to_string()))?;
    cassette_data::output::write_file(path, &bytes)
}

/// Reads a run's state back: the env id and settings it was saved with, and the state.
pub fn load_state(path: &Path) -> Result<(String, OnlineConfig, SavedRun)> {
    let bytes = std::fs::read(path).at(path)?;
    let bad = |field: &str, why: String| Error::invalid(path, field, why);
    let json = |k: &str| -> Result<serde_json::Value> {
        serde_json::from_str(&metadata(path, &bytes, k)?).map_err(|e| bad(&format!("__metadata__.{k}"), e.to_string()))
    };
    let config: OnlineConfig =
        serde_json::from_value(json("config")?).map_err(|e| bad("__metadata__.config", e.to_string()))?;
    let progress: RunProgress =
        serde_json::from_value(json("progress")?).map_err(|e| bad("__metadata__.progress", e.to_string()))?;
    let l = json("learner")?;
    fn parse<T: serde::de::DeserializeOwned>(path: &Path, v: &serde_json::Value, what: &str) -> Result<T> {
        serde_json::from_value(v.clone())
            .map_err(|e| Error::invalid(path, format!("__metadata__.learner.{what}"), e.to_string()))
    }
    let st = SafeTensors::deserialize(&bytes).map_err(|e| bad("safetensors", e.to_string()))?;
    let mut names: Vec<String> =
        st.names().into_iter().filter(|n| n.starts_with("learner.")).map(str::to_string).collect();
    names.sort();
    let mut tensors = Vec::new();
    for n in names {
        tensors.push((n["learner.".len()..].to_string(), floats(path, &st, &n)?));
    }
    let learner = LearnerState {
        step: parse(path, &l["step"], "step")?,
        tensors,
        adam_t: parse(path, &l["adam_t"], "adam_t")?,
        rngs: parse(path, &l["rngs"], "rngs")?,
    };
    let buffer = buffer_columns(path, &st)?;
    Ok((metadata(path, &bytes, "env")?, config, SavedRun { progress, learner, buffer }))
}
