//! One convert run, step by step: the loop settings from the first readable log, then each log
//! converted (or kept from an interrupted run, or taken from a `--reuse` batch, or skipped as bad
//! with `--skip-bad`) and its episodes written, then the manifest.
use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

use super::episode::{self, EpisodeBuilder, Segmenting};
use super::fidelity::FidelityAccum;
use super::recipe::{ConvertRecipe, PelvisSource, SegmentBy, TwistFrame};
use super::steps::{self, FileSteps};
use super::{
    ConvertOptions, ConvertSummary, FileRecord, InputFile, Loop, STATE_FILE, Shaping, State, loop_settings, spec,
};
use cassette_data::dataset::writer::DatasetWriter;
use cassette_data::dataset::{Dataset, Episode, Manifest, ManifestMeta, read_part};
use cassette_data::error::{Error, IoContext, Result};
use cassette_data::output::WriteMode;
use cassette_data::progress::{EpisodeProgress, Reporter};
use cassette_mcap::LogReader;
use cassette_sim::estimate::onboard::OnboardInEkf;
use cassette_sim::estimate::{Estimator, PelvisFilter};

pub(super) fn run(
    opts: &ConvertOptions,
    work: &Path,
    reporter: &dyn Reporter<EpisodeProgress>,
) -> Result<ConvertSummary> {
    let started = std::time::Instant::now();
    let (lp, mut unreadable) = first_loop(opts)?;
    let mut job = Job::start(opts, work, lp)?;
    reporter.report(EpisodeProgress::Planned(opts.logs.len()));
    for path in &opts.logs {
        if let Some(i) = unreadable.iter().position(|(p, _)| p == path) {
            let (_, e) = unreadable.swap_remove(i);
            job.summary.bad_files.push(e.to_string());
        } else if !job.keep_resumed(path)? && !job.take_reused(path)? {
            job.convert_log(path)?;
        }
        reporter.report(EpisodeProgress::Done { id: job.done as u64, steps: job.last_episodes });
        job.done += 1;
    }
    job.finish(started)
}

/// The loop settings from the first log that opens. With `skip_bad`, the logs before it that
/// failed are returned with their errors (to report); without, the first failure is the error.
fn first_loop(opts: &ConvertOptions) -> Result<(Loop, Vec<(PathBuf, Error)>)> {
    let mut bad = Vec::new();
    for path in &opts.logs {
        let tried = LogReader::open(path)
            .map_err(Error::from)
            .and_then(|log| loop_settings(path, &opts.recipe, log.metadata("cassette")?.as_ref()));
        match tried {
            Ok(lp) => return Ok((lp, bad)),
            Err(e) if opts.skip_bad && names_file(&e, path) => bad.push((path.clone(), e)),
            Err(e) => return Err(e),
        }
    }
    let reasons: Vec<String> = bad.iter().map(|(_, e)| e.to_string()).collect();
    Err(Error::NoData {
        path: opts.out.clone(),
        what: format!("no log could be read ({}); nothing was written", reasons.join("; ")),
    })
}

/// The error is about that log itself (not the output, the recipe or the assets).
fn names_file(e: &Error, path: &Path) -> bool {
    e.path() == Some(path)
}

/// One run's state between logs: the dataset being written, what resume kept, the ids in use.
struct Job<'a> {
    opts: &'a ConvertOptions,
    work: &'a Path,
    lp: Loop,
    writer: DatasetWriter,
    state: State,
    state_path: PathBuf,
    on_disk: BTreeSet<u64>,
    used: BTreeSet<u64>,
    estimator: Estimator,
    seg: Segmenting,
    truth: Option<(PathBuf, Dataset)>,
    /// Logs converted by `--reuse` batches: the batch folder and the log's record there.
    reusable: Vec<(PathBuf, FileRecord)>,
    fid: FidelityAccum,
    summary: ConvertSummary,
    file_bytes: u64,
    /// Logs handled so far, and the episodes the last one gave (for the reporter).
    done: usize,
    last_episodes: usize,
}

impl<'a> Job<'a> {
    /// Opens (or, after an interruption, reopens) the dataset in `work` and loads what every log needs.
    fn start(opts: &'a ConvertOptions, work: &'a Path, lp: Loop) -> Result<Job<'a>> {
        let mode = if work.join(STATE_FILE).exists() { WriteMode::Resume } else { WriteMode::New };
        let writer = DatasetWriter::create(work, spec(&lp), mode)?;
        let state_path = work.join(STATE_FILE);
        let shaping = Shaping::of(opts)?;
        let mut state: State = if mode == WriteMode::Resume {
            let text = fs::read_to_string(&state_path).at(&state_path)?;
            let old: State =
                serde_json::from_str(&text).map_err(|e| Error::invalid(&state_path, "state", e.to_string()))?;
            check_shaping(&state_path, old.shaping.as_ref(), &shaping)?;
            old
        } else {
            State::default()
        };
        state.shaping = Some(shaping);
        let on_disk = writer.finished_episodes();
        state.files.retain(|f| f.input.episodes.iter().all(|id| on_disk.contains(id)));
        let used = state.files.iter().flat_map(|f| f.input.episodes.iter().copied()).collect();
        let filter = if recipe_inekf(&opts.recipe) { PelvisFilter::InEkf } else { PelvisFilter::Complementary };
        let estimator = Estimator::load(&opts.assets.join(cassette_sim::assets::MODEL_DIR))?.with_pelvis_filter(filter);
        let seg = segmenting(opts)?;
        let truth = opts.truth.as_ref().map(|t| Dataset::open(t).map(|d| (t.clone(), d))).transpose()?;
        let mut summary = ConvertSummary::empty(opts);
        let reusable = reusable_batches(opts, &writer, &mut summary)?;
        let fid = FidelityAccum::new();
        Ok(Job {
            opts,
            work,
            lp,
            writer,
            state,
            state_path,
            on_disk,
            used,
            estimator,
            seg,
            truth,
            reusable,
            fid,
            summary,
            file_bytes: 0,
            done: 0,
            last_episodes: 0,
        })
    }

    /// A log the interrupted run already converted, unchanged since (same sha256), is kept as is.
    fn keep_resumed(&mut self, path: &Path) -> Result<bool> {
        self.last_episodes = 0;
        let Some(i) = self.state.files.iter().position(|f| Path::new(&f.input.path) == path) else { return Ok(false) };
        if self.state.files[i].input.sha256 != cassette_sim::assets::sha256_file(path)? {
            self.state.files.remove(i);
            return Ok(false);
        }
        let record = self.state.files[i].clone();
        self.summary.files_kept += 1;
        self.summary.tally(path, &record.read, &record.built, false);
        // Its episodes are on disk already; with --truth they are scored as if converted now.
        if self.truth.is_some() {
            for (&id, &first) in record.input.episodes.iter().zip(&record.first_steps) {
                let ep = read_one(self.work, id, self.writer.spec())?;
                self.score_against_truth(&ep, first, record.meta_episode)?;
            }
        }
        self.summary.inputs.push(record.input);
        Ok(true)
    }

    /// A log a `--reuse` batch converted, unchanged since: its episodes are copied from the batch
    /// under the ids this run gives them, as if it had been converted here.
    fn take_reused(&mut self, path: &Path) -> Result<bool> {
        let Some(i) = self.reusable.iter().position(|(_, r)| Path::new(&r.input.path) == path) else {
            return Ok(false);
        };
        let (batch, record) = self.reusable.swap_remove(i);
        // A record from before first_steps were kept cannot be placed: convert the log again.
        if record.first_steps.len() != record.input.episodes.len()
            || record.input.sha256 != cassette_sim::assets::sha256_file(path)?
        {
            return Ok(false);
        }
        let mut episodes = Vec::new();
        for (&id, &first) in record.input.episodes.iter().zip(&record.first_steps) {
            episodes.push((read_one(&batch, id, self.writer.spec())?, first));
        }
        self.summary.files_reused += 1;
        self.record_file(path, episodes, record, false)?;
        Ok(true)
    }

    /// Converts one log and writes its episodes; with `skip_bad` a log that cannot be converted
    /// is reported and nothing of it is written.
    fn convert_log(&mut self, path: &Path) -> Result<()> {
        // Hash on a second thread while this one converts.
        let (hash, result) = std::thread::scope(|s| {
            let h = s.spawn(|| cassette_sim::assets::sha256_file(path));
            let res =
                convert_file(path, &self.opts.recipe, &self.lp, &mut self.estimator, &self.seg, self.opts.skip_bad);
            (h.join().unwrap_or_else(|_| Err(Error::WorkerPanicked { path: path.to_path_buf(), what: "hashing" })), res)
        });
        let converted = match (result, hash) {
            (Ok(Outcome::Converted(f)), Ok(h)) => FileResult { input: InputFile { sha256: h, ..f.input }, ..f },
            (Ok(Outcome::Bad(e)), _) | (Ok(_), Err(e)) if self.opts.skip_bad && names_file(&e, path) => {
                self.summary.bad_files.push(e.to_string());
                return Ok(());
            }
            (Ok(Outcome::Bad(e)), _) | (Err(e), _) | (Ok(_), Err(e)) => return Err(e),
        };
        self.file_bytes += converted.input.bytes;
        let episodes = converted.built.into_iter().map(|b| (b.episode, b.first_step)).collect();
        let record = FileRecord {
            input: converted.input,
            read: converted.steps,
            built: converted.episodes,
            meta_episode: converted.meta_episode,
            first_steps: Vec::new(),
        };
        self.record_file(path, episodes, record, true)
    }

    /// Writes a converted log's episodes, counts them and adds the log to the state file.
    fn record_file(
        &mut self,
        path: &Path,
        episodes: Vec<(Episode, usize)>,
        mut record: FileRecord,
        read_here: bool,
    ) -> Result<()> {
        record.first_steps = episodes.iter().map(|(_, first)| *first).collect();
        record.input.episodes = self.write_episodes(episodes, record.meta_episode)?;
        self.last_episodes = record.input.episodes.len();
        self.summary.tally(path, &record.read, &record.built, read_here);
        self.summary.inputs.push(record.input.clone());
        self.state.files.push(record);
        let text = serde_json::to_string_pretty(&self.state)
            .map_err(|e| Error::invalid(&self.state_path, "state", e.to_string()))?;
        cassette_data::output::write_file(&self.state_path, text.as_bytes())
    }

    /// Writes a log's episodes under fresh ids: the log's own episode number for a log that is
    /// one episode (when free), else the next free id.
    fn write_episodes(&mut self, episodes: Vec<(Episode, usize)>, meta_episode: Option<u64>) -> Result<Vec<u64>> {
        let mut ids = Vec::new();
        let single = episodes.len() == 1;
        for (mut ep, first_step) in episodes {
            let id = match meta_episode {
                Some(e) if single && !self.used.contains(&e) && !self.on_disk.contains(&e) => e,
                _ => (self.used.iter().next_back().map_or(0, |m| m + 1))
                    .max(self.on_disk.iter().next_back().map_or(0, |m| m + 1)),
            };
            self.used.insert(id);
            ep.episode_id = id;
            self.writer.write_episode(&ep)?;
            self.summary.transitions += ep.len();
            self.summary.episodes += 1;
            self.score_against_truth(&ep, first_step, meta_episode)?;
            ids.push(id);
        }
        Ok(ids)
    }

    /// With `--truth`: pairs the episode with the simulated one the log's metadata names.
    fn score_against_truth(
        &mut self,
        ep: &cassette_data::dataset::Episode,
        first_step: usize,
        meta_episode: Option<u64>,
    ) -> Result<()> {
        let Some((tpath, t)) = &self.truth else { return Ok(()) };
        let Some(entry) = meta_episode.and_then(|e| t.manifest.episodes.iter().find(|x| x.episode_id == e)) else {
            self.fid.unpaired += 1;
            return Ok(());
        };
        let eps = read_part(&tpath.join(&entry.part), &t.manifest.spec)?;
        match eps.iter().find(|x| Some(x.episode_id) == meta_episode) {
            Some(te) => self.fid.add(ep, te, first_step),
            None => self.fid.unpaired += 1,
        }
        Ok(())
    }

    /// After the last log: fidelity files, the manifest, the rates.
    fn finish(mut self, started: std::time::Instant) -> Result<ConvertSummary> {
        let (opts, work) = (self.opts, self.work);
        self.summary.problems.truncate(cassette_mcap::reader::MAX_PROBLEMS);
        if self.summary.episodes + self.summary.inputs.iter().map(|f| f.episodes.len()).sum::<usize>() == 0 {
            return Err(Error::NoData {
                path: opts.out.clone(),
                what: "the logs gave no episode (too short, all stale, or all fallen); nothing was written".into(),
            });
        }
        if let Some((tpath, _)) = &self.truth {
            let mut f = std::mem::take(&mut self.fid).finish(tpath, Some(&work.join("fidelity.png")))?;
            // The file names the plot beside it (the folder is renamed, and may be moved).
            f.plot = f.plot.map(|p| PathBuf::from(p.file_name().expect("file name")));
            let text = serde_json::to_string_pretty(&f).map_err(|e| Error::invalid(work, "fidelity", e.to_string()))?;
            cassette_data::output::write_file(&work.join("fidelity.json"), text.as_bytes())?;
            f.plot = f.plot.map(|p| opts.out.join(p));
            self.summary.fidelity = Some(f);
        }
        let assets = self.state.shaping.as_ref().map(|s| s.assets.clone()).unwrap_or_default();
        self.writer.finish(manifest_meta(opts, &self.summary, assets)?)?;
        let secs = started.elapsed().as_secs_f64().max(1e-9);
        let s = &mut self.summary;
        s.seconds = secs;
        s.messages_per_second = s.messages as f64 / secs;
        s.mb_per_second = self.file_bytes as f64 / 1e6 / secs;
        Ok(self.summary)
    }
}

/// One episode of a dataset folder, by id.
fn read_one(dir: &Path, id: u64, spec: &cassette_data::dataset::DatasetSpec) -> Result<Episode> {
    let path = cassette_data::dataset::reader::part_path(dir, id);
    read_part(&path, spec)?
        .into_iter()
        .find(|e| e.episode_id == id)
        .ok_or_else(|| Error::invalid(&path, "episode_id", format!("holds no episode {id}")))
}

/// The `--reuse` batches' records. A batch folder without a finished dataset is noted (its logs
/// are converted here); one converted by another recipe, or into another spec, is refused.
fn reusable_batches(
    opts: &ConvertOptions,
    writer: &DatasetWriter,
    summary: &mut ConvertSummary,
) -> Result<Vec<(PathBuf, FileRecord)>> {
    let mut records = Vec::new();
    for batch in &opts.reuse {
        if !batch.join(cassette_data::dataset::manifest::MANIFEST_FILE).is_file() {
            summary.reuse_missing.push(batch.display().to_string());
            continue;
        }
        let m = Manifest::read(batch)?;
        if m.recipe_text != opts.recipe_text {
            let why = format!(
                "was converted by another converter recipe than {}; drop it from --reuse or convert its logs again",
                opts.recipe_path.display()
            );
            return Err(Error::invalid(batch, "manifest recipe_text", why));
        }
        if let Some(field) = cassette_data::dataset::reader::spec_difference(&m.spec, writer.spec()) {
            return Err(Error::invalid(
                batch,
                format!("manifest spec.{field}"),
                "differs from the logs being converted",
            ));
        }
        let path = batch.join(STATE_FILE);
        let text = fs::read_to_string(&path).at(&path)?;
        let state: State = serde_json::from_str(&text).map_err(|e| Error::invalid(&path, "files", e.to_string()))?;
        records.extend(state.files.into_iter().map(|r| (batch.clone(), r)));
    }
    Ok(records)
}

/// The recipe's segmentation rules.
fn segmenting(opts: &ConvertOptions) -> Result<Segmenting> {
    let r = &opts.recipe;
    let t = &r.topics;
    let state_topic = t.state.as_ref().map_or_else(String::new, |s| s.topic.clone());
    Ok(Segmenting {
        by_command: r.segment.by.contains(&SegmentBy::Command),
        by_fall: r.segment.by.contains(&SegmentBy::Fall),
        fall_height: r.segment.fall_height,
        min_steps: r.segment.min_steps,
        on_stale: r.resample.on_stale,
        recover_margin: 0.1,
        twist_body: t.state.as_ref().is_none_or(|s| s.twist_frame == TwistFrame::Body),
        max_gap_s: r.resample.max_gap_s,
        topics: [
            t.imu.topic.clone(),
            t.joints.topic.clone(),
            state_topic,
            t.command.topic.clone(),
            t.action.topic.clone(),
        ],
    })
}

/// The manifest's provenance: recipe, inputs with their sha256, what was stale or skipped.
/// `assets`: the model files' sha256, hashed once when the run started (its `Shaping`).
fn manifest_meta(opts: &ConvertOptions, s: &ConvertSummary, assets: BTreeMap<String, String>) -> Result<ManifestMeta> {
    let r = &opts.recipe;
    Ok(ManifestMeta {
        name: r.name.clone(),
        recipe: serde_json::to_value(r).map_err(|e| Error::invalid(&opts.recipe_path, "recipe", e.to_string()))?,
        recipe_text: opts.recipe_text.clone(),
        seeds: serde_json::Value::Null,
        assets,
        extra: serde_json::json!({
            "source": "hardware",
            "converter": { "recipe_path": opts.recipe_path.display().to_string(), "tool_version": cassette_data::VERSION },
            "inputs": s.inputs,
            "stale_steps": s.stale_steps,
            "skipped_messages": s.skipped_messages,
            "non_finite_gaps": s.non_finite_gaps,
            "bad_files": s.bad_files,
        }),
    })
}

/// Refuses to continue an interrupted run made under other inputs than this one's, naming them:
/// its episodes would be kept under a manifest that names the new inputs.
fn check_shaping(state_path: &Path, then: Option<&Shaping>, now: &Shaping) -> Result<()> {
    let why = match then {
        None => "records no recipe hash (an older cassette made it), so what it kept cannot be checked".to_string(),
        Some(then) => match then.difference(now) {
            None => return Ok(()),
            Some(d) => format!("was made under other inputs than this run: {d}"),
        },
    };
    Err(Error::invalid(
        state_path,
        "shaping",
        format!(
            "the interrupted conversion {why}; convert again with --force, or resume with the inputs it was made with"
        ),
    ))
}

/// A log converted, or the error that makes it a bad file (kept apart from errors that stop the
/// run whatever `--skip-bad` says, such as `resample.on_stale = "error"`).
enum Outcome {
    Converted(FileResult),
    Bad(Error),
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

fn convert_file(
    path: &Path,
    r: &ConvertRecipe,
    lp: &Loop,
    est: &mut Estimator,
    seg: &Segmenting,
    skip_bad: bool,
) -> Result<Outcome> {
    let (mut steps, meta_episode) = match open_log(path, r, lp, skip_bad, est.onboard()) {
        Ok(opened) => opened,
        Err(e) => return Ok(Outcome::Bad(e)),
    };
    let dt = 1.0 / lp.control_hz;
    let mut b =
        EpisodeBuilder::new(est, lp.layout, lp.control.clone(), lp.phase_add, lp.phase_period, dt, seg.clone(), path);
    let mut built = Vec::new();
    while let Some(step) = steps.next_step() {
        let step = match step {
            Ok(s) => s,
            Err(e) => return Ok(Outcome::Bad(e)),
        };
        // The builder's errors are the recipe's own policy (on_stale = "error"): never skipped.
        if let Some(ep) = b.push(&step)? {
            built.push(ep);
        }
    }
    if let Some(ep) = b.finish() {
        built.push(ep);
    }
    let counts = steps.counts();
    let bytes = match fs::metadata(path).at(path) {
        Ok(m) => m.len(),
        Err(e) => return Ok(Outcome::Bad(e)),
    };
    let pelvis = match (steps.has_state(), recipe_inekf(r)) {
        (true, _) => "state_estimate",
        (false, true) => "inekf",
        (false, false) => "estimated",
    };
    let input = InputFile {
        path: path.display().to_string(),
        sha256: String::new(),
        bytes,
        messages: counts.messages,
        episodes: Vec::new(),
        pelvis: pelvis.into(),
    };
    Ok(Outcome::Converted(FileResult { built, input, steps: counts, episodes: b.counts.clone(), meta_episode }))
}

/// Opens a log's control steps after checking its metadata agrees with the first log's; also
/// the episode id that metadata names.
fn open_log(
    path: &Path,
    r: &ConvertRecipe,
    lp: &Loop,
    skip_bad: bool,
    onboard: Option<OnboardInEkf>,
) -> Result<(FileSteps, Option<u64>)> {
    let meta = LogReader::open(path)?.metadata("cassette")?;
    let this = loop_settings(path, r, meta.as_ref())?;
    if (this.layout, this.control_hz, this.phase_add, this.phase_period)
        != (lp.layout, lp.control_hz, lp.phase_add, lp.phase_period)
    {
        return Err(Error::invalid(
            path,
            "metadata cassette",
            "its layout, control rate or gait clock differs from the first log's; convert such logs separately",
        ));
    }
    let meta_episode = meta.as_ref().and_then(|m| m.get("episode")).and_then(|e| e.parse::<u64>().ok());
    let steps = FileSteps::open(path, r, 1.0 / lp.control_hz, this.state_lag, skip_bad, onboard)?;
    Ok((steps, meta_episode))
}

/// Whether the recipe asks for the invariant EKF on logs without a state estimate.
fn recipe_inekf(r: &ConvertRecipe) -> bool {
    r.estimate.pelvis == PelvisSource::Inekf
}
