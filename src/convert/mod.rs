//! Robot logs → dataset: MCAP reader → decode → resample → estimate → relabel → segment → dataset.
//!
//! `convert(&opts, &reporter)` streams each log message by message (`steps`: memory is one chunk
//! plus a window of samples per stream), turns control steps into episodes (`episode`), and writes
//! a standard cassette dataset with `source = "hardware"` and provenance (inputs with sha256,
//! recipe, tool version) in the manifest. With a truth dataset it also writes `fidelity.json` and
//! `fidelity.png` (`fidelity`).
//!
//! Atomic (the `output` policy): everything is written into a hidden `.NAME.partial` folder beside
//! `--out` and renamed into place at the end, so a failed run never leaves a partial dataset under
//! the asked name. An existing output is replaced only with `force`, once the new one is complete.
//! With `resume`, an interrupted run's partial folder is kept (also when the run fails), and files
//! already converted there (matched by sha256, see `convert-state.json`) are skipped.
//!
//! Batches (`convert --plan`): each batch of logs is converted into its own dataset, then one run
//! over every log with `reuse` naming those datasets takes each log's episodes from its batch
//! (matched by path and sha256) instead of reading it again. Ids are given by the same rule as in
//! a single run, so the dataset equals one `convert` of all the logs.
pub mod episode;
pub mod fidelity;
pub mod recipe;
pub mod resample;
mod run;
pub mod steps;
pub mod synthetic;

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use cassette_data::dataset::DatasetSpec;
use cassette_data::error::{Error, IoContext, Result};
use cassette_data::output::{Kind, Staged, WriteMode};
use cassette_data::progress::{EpisodeProgress, Reporter};
use cassette_sim::estimate::inekf::InEkfCounts;
use cassette_sim::policy::control::ControlSpec;
use cassette_sim::sim::observe::Layout;
use fidelity::Fidelity;
use recipe::ConvertRecipe;

pub const STATE_FILE: &str = "convert-state.json";

#[derive(Debug, Clone)]
pub struct ConvertOptions {
    pub logs: Vec<PathBuf>,
    pub recipe: ConvertRecipe,
    pub recipe_text: String,
    pub recipe_path: PathBuf,
    pub out: PathBuf,
    /// Asset directory (the Cassie model for leg kinematics).
    pub assets: PathBuf,
    pub mode: WriteMode,
    /// Skip and count bad chunks and undecodable messages instead of failing.
    pub skip_bad: bool,
    /// A simulated dataset to score the relabelled rewards against (`--truth`).
    pub truth: Option<PathBuf>,
    /// Datasets converted from batches of these logs by the same recipe (`--reuse`).
    pub reuse: Vec<PathBuf>,
}

/// One input file in the summary and the manifest.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct InputFile {
    pub path: String,
    pub sha256: String,
    pub bytes: u64,
    pub messages: u64,
    pub episodes: Vec<u64>,
    /// "state_estimate", "estimated" (no state topic: the complementary filter) or "inekf" (no
    /// state topic, `estimate.pelvis = "inekf"`: the invariant EKF).
    pub pelvis: String,
}

#[derive(Debug, Clone, Serialize)]
pub struct ConvertSummary {
    pub out: PathBuf,
    pub files: usize,
    /// Files already converted by an interrupted run (resume), not read again.
    pub files_kept: usize,
    /// Files whose episodes were taken from a `--reuse` batch, and the batches that held no
    /// finished dataset (their logs were converted here).
    pub files_reused: usize,
    pub reuse_missing: Vec<String>,
    pub episodes: usize,
    pub transitions: usize,
    pub messages: u64,
    pub bytes: u64,
    pub seconds: f64,
    pub messages_per_second: f64,
    pub mb_per_second: f64,
    /// Messages skipped with --skip-bad, and the first reasons.
    pub skipped_messages: u64,
    pub problems: Vec<String>,
    /// Files whose data ended early (with --skip-bad), with the reason.
    pub truncated: Vec<String>,
    /// Control steps with a stale or missing value, per stream.
    pub stale_steps: BTreeMap<String, u64>,
    pub reordered_samples: u64,
    pub late_samples: u64,
    pub dropped_short_episodes: u64,
    pub dropped_stale_episodes: u64,
    /// Per stream: samples holding NaN or an infinity (never used as values).
    pub non_finite_samples: BTreeMap<String, u64>,
    /// Control steps dropped inside gaps of non-finite samples longer than `max_gap_s` (each
    /// gap ends an episode), and the gaps ("file: topic …: from … to … s").
    pub non_finite_steps: u64,
    pub non_finite_gaps: Vec<String>,
    /// Logs skipped with --skip-bad because they could not be converted, with the reason.
    pub bad_files: Vec<String>,
    /// What the on-board filter met, over the logs it ran on (NaN samples carried over, gaps,
    /// covariance resets): counted and reported, the data kept.
    pub filter: InEkfCounts,
    pub inputs: Vec<InputFile>,
    pub fidelity: Option<Fidelity>,
}

impl ConvertSummary {
    fn empty(opts: &ConvertOptions) -> ConvertSummary {
        ConvertSummary {
            out: opts.out.clone(),
            files: opts.logs.len(),
            files_kept: 0,
            files_reused: 0,
            reuse_missing: Vec::new(),
            episodes: 0,
            transitions: 0,
            messages: 0,
            bytes: 0,
            seconds: 0.0,
            messages_per_second: 0.0,
            mb_per_second: 0.0,
            skipped_messages: 0,
            problems: Vec::new(),
            truncated: Vec::new(),
            stale_steps: BTreeMap::new(),
            reordered_samples: 0,
            late_samples: 0,
            dropped_short_episodes: 0,
            dropped_stale_episodes: 0,
            non_finite_samples: BTreeMap::new(),
            non_finite_steps: 0,
            non_finite_gaps: Vec::new(),
            bad_files: Vec::new(),
            filter: InEkfCounts::default(),
            inputs: Vec::new(),
            fidelity: None,
        }
    }

    /// Data was dropped on the way (exit code 3).
    pub fn dropped_data(&self) -> bool {
        self.skipped_messages > 0
            || !self.truncated.is_empty()
            || self.dropped_stale_episodes > 0
            || self.non_finite_steps > 0
            || !self.bad_files.is_empty()
    }

    /// Adds what reading and segmenting one log counted. Messages and bytes count only logs read
    /// by this run (`read_here`), so the rates say what this run did.
    fn tally(&mut self, path: &Path, read: &steps::FileCounts, built: &episode::BuildCounts, read_here: bool) {
        if read_here {
            self.messages += read.messages;
            self.bytes += read.bytes;
        }
        self.skipped_messages += read.skipped;
        self.problems.extend(read.problems.iter().cloned());
        if let Some(t) = &read.truncated {
            self.truncated.push(format!("{}: {t}", path.display()));
        }
        for (k, v) in &read.stale {
            *self.stale_steps.entry(k.clone()).or_default() += v;
        }
        for (k, v) in &read.non_finite_samples {
            *self.non_finite_samples.entry(k.clone()).or_default() += v;
        }
        self.reordered_samples += read.reordered;
        self.late_samples += read.too_late;
        self.filter.add(&read.filter);
        self.dropped_short_episodes += built.dropped_short;
        self.dropped_stale_episodes += built.dropped_stale;
        self.non_finite_steps += built.steps_non_finite;
        for g in &built.non_finite_gaps {
            let what = format!(
                "{}: topic {}: NaN or infinite from {:.3} s to {:.3} s, {} control steps dropped",
                path.display(),
                g.topic,
                g.from,
                g.to,
                g.steps
            );
            self.non_finite_gaps.push(what);
        }
    }
}

/// `convert-state.json`: one record per converted log, written after each log, kept in the dataset.
#[derive(Debug, Default, Serialize, Deserialize)]
struct State {
    /// What the records were made under (missing in states of versions that did not record it).
    #[serde(default)]
    shaping: Option<Shaping>,
    files: Vec<FileRecord>,
}

/// Everything besides the logs themselves that shapes a conversion's output: a resumed run keeps
/// only work made under the same (each log is matched by its own sha256).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Shaping {
    /// sha256 of the converter recipe's text.
    recipe_sha256: String,
    /// Model files the leg kinematics read (name → sha256).
    assets: BTreeMap<String, String>,
    skip_bad: bool,
    tool_version: String,
}

impl Shaping {
    fn of(opts: &ConvertOptions) -> Result<Shaping> {
        use sha2::Digest;
        Ok(Shaping {
            recipe_sha256: format!("{:x}", sha2::Sha256::digest(opts.recipe_text.as_bytes())),
            assets: model_hashes(&opts.assets)?,
            skip_bad: opts.skip_bad,
            tool_version: cassette_data::VERSION.to_string(),
        })
    }

    /// What differs from `now`, as a sentence naming each input, or None.
    fn difference(&self, now: &Shaping) -> Option<String> {
        let mut d = Vec::new();
        if self.recipe_sha256 != now.recipe_sha256 {
            d.push(format!(
                "the converter recipe (sha256 {} then, {} now)",
                short(&self.recipe_sha256),
                short(&now.recipe_sha256)
            ));
        }
        for (name, sha) in &now.assets {
            if self.assets.get(name) != Some(sha) {
                d.push(format!("the asset {name}"));
            }
        }
        if self.skip_bad != now.skip_bad {
            d.push(format!("--skip-bad ({} then)", if self.skip_bad { "on" } else { "off" }));
        }
        if self.tool_version != now.tool_version {
            d.push(format!("the cassette version ({} then, {} now)", self.tool_version, now.tool_version));
        }
        (!d.is_empty()).then(|| d.join(", "))
    }
}

fn short(sha: &str) -> &str {
    &sha[..sha.len().min(12)]
}

/// The Cassie model files convert reads (the leg kinematics), name → sha256.
fn model_hashes(assets: &Path) -> Result<BTreeMap<String, String>> {
    let dir = assets.join(cassette_sim::assets::MODEL_DIR);
    let files: Vec<PathBuf> = ["scene.xml", "cassie.xml"].iter().map(|f| dir.join(f)).filter(|p| p.is_file()).collect();
    cassette_sim::assets::hashes(assets, &files.iter().map(PathBuf::as_path).collect::<Vec<_>>())
}

/// What converting one log left behind, so that a resumed run or a `reuse` run can take the log
/// as converted and still count what it counted. (Older states hold only `input`.)
#[derive(Debug, Clone, Serialize, Deserialize)]
struct FileRecord {
    #[serde(flatten)]
    input: InputFile,
    #[serde(default)]
    read: steps::FileCounts,
    #[serde(default)]
    built: episode::BuildCounts,
    /// The episode id the log's `cassette` metadata names.
    #[serde(default)]
    meta_episode: Option<u64>,
    /// Per episode of `input.episodes`: the control step of the log it starts at (for `--truth`).
    #[serde(default)]
    first_steps: Vec<usize>,
}

/// What a log's `cassette` metadata and the recipe say about the control loop.
#[derive(Debug, Clone, PartialEq)]
struct Loop {
    layout: Layout,
    control: ControlSpec,
    control_hz: f64,
    phase_add: f64,
    phase_period: f64,
    state_lag: f64,
}

fn loop_settings(path: &Path, recipe: &ConvertRecipe, meta: Option<&BTreeMap<String, String>>) -> Result<Loop> {
    let get = |k: &str| meta.and_then(|m| m.get(k));
    let num = |k: &str| -> Result<Option<f64>> {
        let bad =
            |v: &str| Error::invalid(path, format!("metadata cassette.{k}"), format!("{v:?} is not a finite number"));
        get(k).map(|v| v.parse::<f64>().ok().filter(|x| x.is_finite()).ok_or_else(|| bad(v))).transpose()
    };
    let layout_name =
        recipe.observation_layout.clone().or_else(|| get("observation_layout").cloned()).ok_or_else(|| {
            Error::invalid(
                path,
                "observation_layout",
                "the log has no cassette metadata naming it; set observation_layout in the recipe",
            )
        })?;
    let layout = Layout::parse(&layout_name)?;
    let control = ControlSpec::for_layout(layout);
    let control_hz = match recipe.control_hz {
        Some(hz) => hz,
        None => num("control_hz")?.ok_or_else(|| {
            Error::invalid(
                path,
                "control_hz",
                "the log has no cassette metadata giving it; set control_hz in the recipe",
            )
        })?,
    };
    let phase_add = recipe.phase_add.map_or_else(|| num("phase_add").map(|v| v.unwrap_or(control.phase_add)), Ok)?;
    let phase_period =
        recipe.phase_period.map_or_else(|| num("phase_period").map(|v| v.unwrap_or(control.phase_period)), Ok)?;
    // The noisy-truth estimate lags by the model's estimator_lag_ms; an on-board filter's does not.
    let meta_lag = get("noise").and_then(|n| serde_json::from_str::<serde_json::Value>(n).ok()).and_then(|n| {
        match n.get("state_estimate").and_then(serde_json::Value::as_str) {
            Some("inekf") => Some(0.0),
            _ => n.get("estimator_lag_ms").and_then(serde_json::Value::as_f64).map(|ms| ms / 1000.0),
        }
    });
    let state_lag = recipe.topics.state.as_ref().and_then(|s| s.lag_s).or(meta_lag).unwrap_or(0.0);
    // The log's own metadata passes the bounds the recipe keys have.
    if !(control_hz > 0.0 && control_hz <= recipe::MAX_CONTROL_HZ) {
        return Err(Error::invalid(
            path,
            "control_hz",
            format!("is {control_hz}; must be in 0..{} Hz", recipe::MAX_CONTROL_HZ),
        ));
    }
    if !(phase_period > 0.0 && phase_add >= 0.0 && (0.0..=10.0).contains(&state_lag)) {
        return Err(Error::invalid(
            path,
            "metadata cassette",
            format!(
                "phase_period {phase_period}, phase_add {phase_add} or estimator lag {state_lag} s is out of range"
            ),
        ));
    }
    Ok(Loop { layout, control, control_hz, phase_add, phase_period, state_lag })
}

fn spec(l: &Loop) -> DatasetSpec {
    let mut s = cassette_sim::rollout::dataset_spec(l.layout, &l.control, 0.0005);
    s.qpos_dim = None;
    s.qvel_dim = None;
    s.sim_hz = None;
    s.control_hz = l.control_hz;
    s
}

/// `dir/name` → `dir/.name.partial`: where a run works until it is complete.
pub fn partial_dir(out: &Path) -> PathBuf {
    cassette_data::output::tmp_sibling(out, "partial")
}

pub fn convert(opts: &ConvertOptions, reporter: &dyn Reporter<EpisodeProgress>) -> Result<ConvertSummary> {
    if opts.logs.is_empty() {
        return Err(Error::NoData { path: opts.recipe_path.clone(), what: "no log files given to convert".into() });
    }
    let out = &opts.out;
    let resume = opts.mode == WriteMode::Resume;
    if resume && out.exists() && fs::read_dir(out).at(out)?.next().is_some() {
        return Err(Error::invalid(out, "--resume", "is already a complete dataset; use --force to convert again"));
    }
    let stage = Staged::resumable(out, opts.mode == WriteMode::Force, resume, Kind::Dataset)?;
    debug_assert_eq!(stage.tmp(), partial_dir(out));
    let summary = run::run(opts, stage.tmp(), reporter)?;
    stage.commit()?;
    Ok(summary)
}
