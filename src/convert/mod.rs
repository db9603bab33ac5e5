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
pub mod episode;
pub mod fidelity;
pub mod recipe;
pub mod resample;
pub mod steps;
pub mod synthetic;

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::progress::Reporter;
use crate::dataset::writer::DatasetWriter;
use crate::output::{Staged, WriteMode};
use crate::dataset::{Dataset, DatasetSpec, ManifestMeta, read_part};
use crate::error::{Error, IoContext, Result};
use crate::estimate::Estimator;
use crate::mcap::LogReader;
use crate::policy::control::ControlSpec;
use crate::sim::observe::Layout;
use episode::{EpisodeBuilder, Segmenting};
use fidelity::{Fidelity, FidelityAccum};
use recipe::ConvertRecipe;
use steps::FileSteps;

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
}

/// One input file in the summary and the manifest.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct InputFile {
    pub path: String,
    pub sha256: String,
    pub bytes: u64,
    pub messages: u64,
    pub episodes: Vec<u64>,
    /// "state_estimate" or "estimated" (no state topic: IMU + leg kinematics filter).
    pub pelvis: String,
}

#[derive(Debug, Clone, Serialize)]
pub struct ConvertSummary {
    pub out: PathBuf,
    pub files: usize,
    /// Files already converted by an interrupted run (resume), not read again.
    pub files_kept: usize,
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
    pub inputs: Vec<InputFile>,
    pub fidelity: Option<Fidelity>,
}

impl ConvertSummary {
    /// Data was dropped on the way (exit code 3).
    pub fn dropped_data(&self) -> bool {
        self.skipped_messages > 0 || !self.truncated.is_empty() || self.dropped_stale_episodes > 0
    }
}

#[derive(Debug, Default, Serialize, Deserialize)]
struct State {
    files: Vec<InputFile>,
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
        let bad = |v: &str| Error::invalid(path, format!("metadata cassette.{k}"), format!("{v:?} is not a finite number"));
        get(k).map(|v| v.parse::<f64>().ok().filter(|x| x.is_finite()).ok_or_else(|| bad(v))).transpose()
    };
    let layout_name = recipe.observation_layout.clone().or_else(|| get("observation_layout").cloned()).ok_or_else(|| {
        Error::invalid(path, "observation_layout", "the log has no cassette metadata naming it; set observation_layout in the recipe")
    })?;
    let layout = Layout::parse(&layout_name)?;
    let control = ControlSpec::for_layout(layout);
    let control_hz = match recipe.control_hz {
        Some(hz) => hz,
        None => num("control_hz")?.ok_or_else(|| Error::invalid(path, "control_hz", "the log has no cassette metadata giving it; set control_hz in the recipe"))?,
    };
    let phase_add = recipe.phase_add.map_or_else(|| num("phase_add").map(|v| v.unwrap_or(control.phase_add)), Ok)?;
    let phase_period = recipe.phase_period.map_or_else(|| num("phase_period").map(|v| v.unwrap_or(control.phase_period)), Ok)?;
    let meta_lag = get("noise")
        .and_then(|n| serde_json::from_str::<serde_json::Value>(n).ok())
        .and_then(|n| n.get("estimator_lag_ms").and_then(serde_json::Value::as_f64))
        .map(|ms| ms / 1000.0);
    let state_lag = recipe.topics.state.as_ref().and_then(|s| s.lag_s).or(meta_lag).unwrap_or(0.0);
    // The log's own metadata passes the bounds the recipe keys have.
    if !(control_hz > 0.0 && control_hz <= recipe::MAX_CONTROL_HZ) {
        return Err(Error::invalid(path, "control_hz", format!("is {control_hz}; must be in 0..{} Hz", recipe::MAX_CONTROL_HZ)));
    }
    if !(phase_period > 0.0 && phase_add >= 0.0 && (0.0..=10.0).contains(&state_lag)) {
        return Err(Error::invalid(path, "metadata cassette", format!("phase_period {phase_period}, phase_add {phase_add} or estimator lag {state_lag} s is out of range")));
    }
    Ok(Loop { layout, control, control_hz, phase_add, phase_period, state_lag })
}

fn spec(l: &Loop) -> DatasetSpec {
    let mut s = crate::rollout::dataset_spec(l.layout, &l.control, 0.0005);
    s.qpos_dim = None;
    s.qvel_dim = None;
    s.sim_hz = None;
    s.control_hz = l.control_hz;
    s
}

/// `dir/name` → `dir/.name.partial`: where a run works until it is complete.
pub fn partial_dir(out: &Path) -> PathBuf {
    crate::output::tmp_sibling(out, "partial")
}

pub fn convert(opts: &ConvertOptions, reporter: &dyn Reporter) -> Result<ConvertSummary> {
    if opts.logs.is_empty() {
        return Err(Error::NoData { path: opts.recipe_path.clone(), what: "no log files given to convert".into() });
    }
    let out = &opts.out;
    let resume = opts.mode == WriteMode::Resume;
    if resume && out.exists() && fs::read_dir(out).at(out)?.next().is_some() {
        return Err(Error::invalid(out, "--resume", "is already a complete dataset; use --force to convert again"));
    }
    let is_dataset = |p: &Path| p.join(crate::dataset::manifest::MANIFEST_FILE).exists();
    let stage = Staged::resumable(out, opts.mode == WriteMode::Force, resume, is_dataset)?;
    debug_assert_eq!(stage.tmp(), partial_dir(out));
    let summary = run(opts, stage.tmp(), reporter)?;
    stage.commit()?;
    Ok(summary)
}

fn run(opts: &ConvertOptions, work: &Path, reporter: &dyn Reporter) -> Result<ConvertSummary> {
    let started = std::time::Instant::now();
    let r = &opts.recipe;
    let first = LogReader::open(&opts.logs[0])?;
    let lp = loop_settings(&opts.logs[0], r, first.metadata("cassette")?.as_ref())?;
    drop(first);
    let spec = spec(&lp);
    let mode = if work.join(STATE_FILE).exists() { WriteMode::Resume } else { WriteMode::New };
    let writer = DatasetWriter::create(work, spec.clone(), mode)?;
    let state_path = work.join(STATE_FILE);
    let mut state: State = if mode == WriteMode::Resume {
        let text = fs::read_to_string(&state_path).at(&state_path)?;
        serde_json::from_str(&text).map_err(|e| Error::invalid(&state_path, "state", e.to_string()))?
    } else {
        State::default()
    };
    let on_disk = writer.finished_episodes();
    state.files.retain(|f| f.episodes.iter().all(|id| on_disk.contains(id)));
    let mut used: BTreeSet<u64> = state.files.iter().flat_map(|f| f.episodes.iter().copied()).collect();
    let mut estimator = Estimator::load(&opts.assets.join(crate::assets::MODEL_DIR))?;
    let seg = Segmenting {
        by_command: r.segment.by.iter().any(|b| b == "command"),
        by_fall: r.segment.by.iter().any(|b| b == "fall"),
        fall_height: r.segment.fall_height,
        min_steps: r.segment.min_steps,
        on_stale: r.resample.on_stale(&opts.recipe_path)?,
        recover_margin: 0.1,
        twist_body: r.topics.state.as_ref().is_none_or(|s| s.twist_frame == "body"),
    };
    let truth = opts.truth.as_ref().map(|t| Dataset::open(t).map(|d| (t.clone(), d))).transpose()?;
    let mut fid = FidelityAccum::new();
    let mut summary = ConvertSummary {
        out: opts.out.clone(),
        files: opts.logs.len(),
        files_kept: 0,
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
        inputs: Vec::new(),
        fidelity: None,
    };
    reporter.start(opts.logs.len());
    let mut file_bytes = 0u64;
    for path in &opts.logs {
        if let Some(i) = state.files.iter().position(|f| Path::new(&f.path) == path.as_path()) {
            if state.files[i].sha256 == crate::assets::sha256_file(path)? {
                summary.files_kept += 1;
                summary.inputs.push(state.files[i].clone());
                reporter.episode_done(summary.inputs.len() as u64 - 1, 0);
                continue;
            }
            state.files.remove(i);
        }
        // Hash on a second thread while this one converts.
        let (hash, result) = std::thread::scope(|s| {
            let h = s.spawn(|| crate::assets::sha256_file(path));
            let res = convert_file(path, r, &lp, &mut estimator, &seg, opts.skip_bad);
            (h.join().unwrap_or_else(|_| Err(Error::WorkerPanicked { path: path.to_path_buf(), what: "hashing" })), res)
        });
        let FileResult { built, mut input, steps: fcounts, episodes: bcounts, meta_episode: file_meta_episode } = result?;
        input.sha256 = hash?;
        file_bytes += fs::metadata(path).at(path)?.len();
        // Ids: the log's own episode number for a file that is one episode, else the next free ids.
        let mut ids = Vec::new();
        let single = built.len() == 1;
        for b in built {
            let id = match file_meta_episode {
                Some(e) if single && !used.contains(&e) && !on_disk.contains(&e) => e,
                _ => (used.iter().next_back().map_or(0, |m| m + 1)).max(on_disk.iter().next_back().map_or(0, |m| m + 1)),
            };
            used.insert(id);
            let mut ep = b.episode;
            ep.episode_id = id;
            writer.write_episode(&ep)?;
            summary.transitions += ep.len();
            summary.episodes += 1;
            if let Some((tpath, t)) = &truth {
                let pair = file_meta_episode.and_then(|e| t.manifest.episodes.iter().find(|x| x.episode_id == e));
                match pair {
                    Some(entry) => {
                        let part = tpath.join(&entry.part);
                        let eps = read_part(&part, &t.manifest.spec)?;
                        match eps.iter().find(|x| Some(x.episode_id) == file_meta_episode) {
                            Some(te) => fid.add(&ep, te, b.first_step),
                            None => fid.unpaired += 1,
                        }
                    }
                    None => fid.unpaired += 1,
                }
            }
            ids.push(id);
        }
        reporter.episode_done(summary.inputs.len() as u64, ids.len());
        summary.messages += fcounts.messages;
        summary.bytes += fcounts.bytes;
        summary.skipped_messages += fcounts.skipped;
        summary.problems.extend(fcounts.problems.iter().map(|p| p.to_string()));
        if let Some(t) = &fcounts.truncated {
            summary.truncated.push(format!("{}: {t}", path.display()));
        }
        for (k, v) in &fcounts.stale {
            *summary.stale_steps.entry(k.clone()).or_default() += v;
        }
        summary.reordered_samples += fcounts.reordered;
        summary.late_samples += fcounts.too_late;
        summary.dropped_short_episodes += bcounts.dropped_short;
        summary.dropped_stale_episodes += bcounts.dropped_stale;
        let input = InputFile { episodes: ids, ..input };
        summary.inputs.push(input.clone());
        state.files.push(input);
        let text = serde_json::to_string_pretty(&state).map_err(|e| Error::invalid(&state_path, "state", e.to_string()))?;
        crate::output::write_file(&state_path, text.as_bytes())?;
    }
    summary.problems.truncate(crate::mcap::reader::MAX_PROBLEMS);
    if summary.episodes + summary.inputs.iter().map(|f| f.episodes.len()).sum::<usize>() == 0 {
        return Err(Error::NoData { path: opts.out.clone(), what: "the logs gave no episode (too short, all stale, or all fallen); nothing was written".into() });
    }
    if let Some((tpath, _)) = &truth {
        let f = std::mem::take(&mut fid).finish(tpath, Some(&work.join("fidelity.png")))?;
        let text = serde_json::to_string_pretty(&f).map_err(|e| Error::invalid(work, "fidelity", e.to_string()))?;
        crate::output::write_file(&work.join("fidelity.json"), text.as_bytes())?;
        let mut f = f;
        f.plot = f.plot.map(|p| opts.out.join(p.file_name().expect("file name")));
        summary.fidelity = Some(f);
    }
    let meta = ManifestMeta {
        name: r.name.clone(),
        recipe: serde_json::to_value(r).map_err(|e| Error::invalid(&opts.recipe_path, "recipe", e.to_string()))?,
        recipe_text: opts.recipe_text.clone(),
        seeds: serde_json::Value::Null,
        assets: BTreeMap::new(),
        extra: serde_json::json!({
            "source": "hardware",
            "converter": { "recipe_path": opts.recipe_path.display().to_string(), "tool_version": crate::VERSION },
            "inputs": summary.inputs,
            "stale_steps": summary.stale_steps,
            "skipped_messages": summary.skipped_messages,
        }),
    };
    writer.finish(meta)?;
    let secs = started.elapsed().as_secs_f64();
    summary.seconds = secs;
    summary.messages_per_second = summary.messages as f64 / secs.max(1e-9);
    summary.mb_per_second = file_bytes as f64 / 1e6 / secs.max(1e-9);
    Ok(summary)
}

/// One converted log: its episodes, its provenance entry, what was counted while reading and
/// building, and the episode id its `cassette` metadata names (if any).
struct FileResult {
    built: Vec<episode::Built>,
    input: InputFile,
    steps: steps::FileCounts,
    episodes: episode::BuildCounts,
    meta_episode: Option<u64>,
}

fn convert_file(path: &Path, r: &ConvertRecipe, lp: &Loop, est: &mut Estimator, seg: &Segmenting, skip_bad: bool) -> Result<FileResult> {
    let probe = LogReader::open(path)?;
    let meta = probe.metadata("cassette")?;
    drop(probe);
    let this = loop_settings(path, r, meta.as_ref())?;
    if (this.layout, this.control_hz, this.phase_add, this.phase_period) != (lp.layout, lp.control_hz, lp.phase_add, lp.phase_period) {
        return Err(Error::invalid(path, "metadata cassette", "its layout, control rate or gait clock differs from the first log's; convert such logs separately"));
    }
    let file_episode = meta.as_ref().and_then(|m| m.get("episode")).and_then(|e| e.parse::<u64>().ok());
    let dt = 1.0 / lp.control_hz;
    let mut steps = FileSteps::open(path, r, dt, this.state_lag, skip_bad)?;
    let mut b = EpisodeBuilder::new(est, lp.layout, lp.control.clone(), lp.phase_add, lp.phase_period, dt, seg.clone(), path);
    let mut built = Vec::new();
    while let Some(step) = steps.next_step() {
        if let Some(ep) = b.push(&step?)? {
            built.push(ep);
        }
    }
    if let Some(ep) = b.finish() {
        built.push(ep);
    }
    let counts = steps.counts();
    let pelvis = if steps.has_state() { "state_estimate" } else { "estimated" };
    let input = InputFile {
        path: path.display().to_string(),
        sha256: String::new(),
        bytes: fs::metadata(path).at(path)?.len(),
        messages: counts.messages,
        episodes: Vec::new(),
        pelvis: pelvis.into(),
    };
    Ok(FileResult { built, input, steps: counts, episodes: b.counts.clone(), meta_episode: file_episode })
}
