//! Collectors: recipe → command grid → episodes run by an expert in MuJoCo → dataset.
//! Workers run in parallel threads, each with its own simulator and policy; every episode is a
//! pure function of (recipe, seed, episode id), so the result does not depend on the number of
//! workers, on sharding (`--shard I/N`) or on resuming an interrupted run.
pub mod plan;
pub mod recipe;

use crate::assets;
use crate::dataset::ManifestMeta;
use crate::dataset::reader::is_dataset_dir;
use crate::dataset::writer::{DatasetWriter, check_replaceable};
use crate::error::{Error, Result};
use crate::hwlog::{self, HardwareLogOptions, HardwareLogSummary, LogContext, Recorder};
use crate::policy::control::ControlSpec;
use crate::sim::CassieSim;
use crate::sim::observe::Layout;
use crate::output::{Staged, WriteMode};
use crate::progress::Reporter;
use crate::rollout::{self, EpisodeObserver, EpisodePlan, Expert, Outcome, dataset_spec};
use plan::Timing;
use recipe::Recipe;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Everything `collect` needs, resolved from flags and the recipe.
#[derive(Debug, Clone)]
pub struct CollectOptions {
    pub recipe: Recipe,
    pub recipe_text: String,
    pub recipe_path: PathBuf,
    pub out: PathBuf,
    pub assets: PathBuf,
    pub workers: usize,
    pub max_episodes: Option<usize>,
    pub shard: Option<(usize, usize)>,
    pub mode: WriteMode,
    /// `--hardware-log DIR`: also write one hardware-style MCAP log per episode.
    pub hardware_log: Option<HardwareLogOptions>,
}

#[derive(Debug, Clone, Serialize)]
pub struct CollectSummary {
    pub out: PathBuf,
    pub planned_episodes: usize,
    pub shard_episodes: usize,
    pub skipped_existing: usize,
    /// Part files found damaged on resume (e.g. cut short by a power loss); collected again.
    pub damaged_parts: Vec<String>,
    pub collected_episodes: usize,
    pub collected_steps: usize,
    pub fallen_episodes: usize,
    /// Episodes whose physics diverged (NaN / instability): counted, reported, never written.
    pub diverged_episodes: Vec<u64>,
    /// True when every planned episode is on disk and manifest.json was written.
    pub complete: bool,
    pub seconds: f64,
    pub sim_steps_per_second: f64,
    /// With `--hardware-log`: the logs written (and kept) in its folder.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hardware_log: Option<HardwareLogSummary>,
}

/// Resolves the expert policy named by a recipe against the asset directory.
pub fn policy_path(recipe: &Recipe, assets_dir: &Path) -> Result<PathBuf> {
    let p = Path::new(&recipe.expert.policy);
    if p.is_absolute() || p.exists() { Ok(p.to_path_buf()) } else { assets::require(assets_dir, &recipe.expert.policy) }
}

/// Loads the expert of a recipe: its policy and the control loop of its family.
pub fn load_expert(recipe: &Recipe, assets_dir: &Path) -> Result<Expert> {
    let path = policy_path(recipe, assets_dir)?;
    let loaded = crate::policy::load(&path)?;
    let control = ControlSpec::for_policy(&loaded.info)?;
    let phase_add = recipe.expert.phase_add.unwrap_or(control.phase_add);
    Ok(Expert { policy: loaded.policy, control, phase_add })
}

/// The episode plans of a recipe, for the loaded expert. An episode longer than
/// `plan::MAX_EPISODE_STEPS` policy steps (a tiny `phase_add` makes gait cycles long) is refused
/// before anything is allocated for it; `path` names the recipe.
pub fn recipe_plans(recipe: &Recipe, control: &ControlSpec, phase_add: f64, sim_dt: f64, path: &Path) -> Result<Vec<EpisodePlan>> {
    let timing = Timing {
        control_dt: sim_dt * control.sim_steps as f64,
        sim_dt,
        cycle_steps: control.cycle_steps(phase_add),
    };
    let steps = plan::episode_steps(recipe, timing);
    if steps > plan::MAX_EPISODE_STEPS {
        return Err(Error::invalid(
            path,
            "episode.gait_cycles",
            format!(
                "{} gait cycles of {} policy steps (phase_add {phase_add}) make {steps} steps per episode; at most {}",
                recipe.episode.gait_cycles,
                timing.cycle_steps,
                plan::MAX_EPISODE_STEPS
            ),
        ));
    }
    Ok(plan::plans(recipe, timing))
}

pub fn collect(opts: &CollectOptions, reporter: &dyn Reporter) -> Result<CollectSummary> {
    let started = std::time::Instant::now();
    let recipe = &opts.recipe;
    let layout = Layout::parse(&recipe.observation.layout)
        .map_err(|e| Error::invalid(&opts.recipe_path, "observation.layout", e.to_string()))?;
    let model_dir = opts.assets.join(assets::MODEL_DIR);
    let probe_sim = CassieSim::load(&model_dir)?;
    let sim_dt = probe_sim.timestep();
    drop(probe_sim);
    let probe = load_expert(recipe, &opts.assets)?;
    let spec = dataset_spec(layout, &probe.control, sim_dt);
    let mut all = recipe_plans(recipe, &probe.control, probe.phase_add, sim_dt, &opts.recipe_path)?;
    if let Some(k) = opts.max_episodes {
        all.truncate(k);
    }
    let planned_episodes = all.len();
    let mine: Vec<EpisodePlan> = match opts.shard {
        Some((i, n)) => all.iter().filter(|p| p.episode_id as usize % n == i).cloned().collect(),
        None => all.clone(),
    };

    // Shards share one output folder, so a shard run continues whatever the folder holds.
    let mode = if opts.shard.is_some() && opts.out.exists() && opts.mode == WriteMode::New { WriteMode::Resume } else { opts.mode };
    let state = RunState::new(opts, planned_episodes);
    if mode == WriteMode::Resume {
        state.check_matches(&opts.out)?;
    }
    if let Some(h) = &opts.hardware_log {
        // Refuse bad log rates before anything is written.
        h.noise.validate(&opts.recipe_path)?;
        h.noise.decimations(1.0 / sim_dt, &opts.recipe_path)?;
    }
    // `--force` writes the new dataset beside the old one, which it replaces only once this run
    // has finished: a failed or killed run leaves the old dataset as it was.
    let stage = match mode {
        WriteMode::Force => Some(check_replaceable(&opts.out).and_then(|()| Staged::begin(&opts.out, true, is_dataset_dir))?),
        _ => None,
    };
    let dir = stage.as_ref().map_or(opts.out.as_path(), |s| s.tmp());
    let writer = DatasetWriter::create(dir, spec, if stage.is_some() { WriteMode::New } else { mode })?;
    state.write(dir)?;
    let done = writer.finished_episodes();
    let damaged_parts = writer.damaged_parts().iter().map(|d| format!("{}: {}", d.path.display(), d.reason)).collect();
    let hw = opts.hardware_log.as_ref();
    let logged = match hw {
        Some(h) => hwlog::prepare_dir(h, mode, &state.recipe_sha256, recipe.seed)?,
        None => Default::default(),
    };
    // An episode runs again when its dataset part or its log is missing (the same episode, so
    // only the missing half is written).
    let todo: Vec<&EpisodePlan> =
        mine.iter().filter(|p| !done.contains(&p.episode_id) || (hw.is_some() && !logged.contains(&p.episode_id))).collect();
    let skipped_existing = mine.iter().filter(|p| done.contains(&p.episode_id)).count();
    let log_ctx = |episode: u64| LogContext {
        episode,
        seed: recipe.seed,
        recipe: recipe.name.clone(),
        observation_layout: recipe.observation.layout.clone(),
        control_hz: probe.control.control_hz(sim_dt),
        sim_hz: 1.0 / sim_dt,
        phase_add: probe.phase_add,
        phase_period: probe.control.phase_period,
    };
    let log_stats: Mutex<HardwareLogSummary> = Mutex::new(HardwareLogSummary {
        dir: hw.map(|h| h.dir.clone()).unwrap_or_default(),
        kept: mine.iter().filter(|p| logged.contains(&p.episode_id)).count(),
        ..Default::default()
    });
    reporter.start(todo.len());

    let next = AtomicUsize::new(0);
    let results: Mutex<Tally> = Mutex::new(Tally::default());
    let first_error: Mutex<Option<Error>> = Mutex::new(None);
    let workers = opts.workers.max(1).min(todo.len().max(1));
    std::thread::scope(|scope| {
        for _ in 0..workers {
            scope.spawn(|| {
                let run = || -> Result<()> {
                    let mut sim = CassieSim::load(&model_dir)?;
                    let mut expert = load_expert(recipe, &opts.assets)?;
                    loop {
                        if first_error.lock().unwrap().is_some() {
                            return Ok(());
                        }
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some(plan) = todo.get(i) else { return Ok(()) };
                        let mut recorder = match hw {
                            Some(h) => {
                                let path = hwlog::log_path(&h.dir, plan.episode_id);
                                Some(Recorder::create(&path, &h.noise, &log_ctx(plan.episode_id), &sim, &opts.recipe_path)?)
                            }
                            None => None,
                        };
                        let observer = recorder.as_mut().map(|r| r as &mut dyn EpisodeObserver);
                        // A diverged episode drops its recorder, which deletes the unfinished log.
                        match rollout::run_episode_observed(&mut sim, &mut expert, plan, layout, observer) {
                            Outcome::Done(ep) => {
                                if let Some(r) = recorder {
                                    let log = r.finish()?;
                                    let mut s = log_stats.lock().unwrap();
                                    s.files += 1;
                                    s.bytes += log.bytes;
                                    s.messages += log.messages;
                                }
                                if done.contains(&plan.episode_id) {
                                    reporter.episode_done(plan.episode_id, ep.len());
                                    continue;
                                }
                                let fell = ep.terminals.last().copied().unwrap_or(false);
                                writer.write_episode(&ep)?;
                                let mut r = results.lock().unwrap();
                                r.episodes += 1;
                                r.steps += ep.len();
                                r.fallen += fell as usize;
                                drop(r);
                                reporter.episode_done(plan.episode_id, ep.len());
                            }
                            Outcome::Diverged { .. } => {
                                results.lock().unwrap().diverged.push(plan.episode_id);
                                reporter.episode_done(plan.episode_id, 0);
                            }
                        }
                    }
                };
                if let Err(e) = run() {
                    first_error.lock().unwrap().get_or_insert(e);
                }
            });
        }
    });
    if let Some(e) = first_error.into_inner().unwrap() {
        return Err(e);
    }
    let Tally { episodes: collected_episodes, steps: collected_steps, fallen: fallen_episodes, mut diverged } = results.into_inner().unwrap();
    diverged.sort_unstable();

    let on_disk = writer.episodes_on_disk()?;
    let complete = all.iter().all(|p| on_disk.contains(&p.episode_id));
    if complete {
        let meta = manifest_meta(opts, &probe, planned_episodes, &diverged)?;
        writer.finish(meta)?;
    }
    if let Some(stage) = stage {
        stage.commit()?;
    }
    let seconds = started.elapsed().as_secs_f64();
    let sim_steps = collected_steps as f64 * probe.control.sim_steps as f64;
    Ok(CollectSummary {
        out: opts.out.clone(),
        planned_episodes,
        shard_episodes: mine.len(),
        skipped_existing,
        damaged_parts,
        collected_episodes,
        collected_steps,
        fallen_episodes,
        diverged_episodes: diverged,
        complete,
        seconds,
        sim_steps_per_second: sim_steps / seconds.max(1e-9),
        hardware_log: hw.map(|_| log_stats.into_inner().unwrap()),
    })
}

/// What the workers of one `collect` run wrote.
#[derive(Default)]
struct Tally {
    episodes: usize,
    steps: usize,
    fallen: usize,
    /// Episodes whose physics diverged (not written).
    diverged: Vec<u64>,
}

fn manifest_meta(opts: &CollectOptions, expert: &Expert, planned: usize, diverged: &[u64]) -> Result<ManifestMeta> {
    let model_dir = opts.assets.join(assets::MODEL_DIR);
    let policy = policy_path(&opts.recipe, &opts.assets)?;
    let mut files: Vec<PathBuf> = vec![model_dir.join("scene.xml"), model_dir.join("cassie.xml"), policy];
    files.retain(|f| f.exists());
    let refs: Vec<&Path> = files.iter().map(|p| p.as_path()).collect();
    let mut extra = serde_json::json!({
        "expert": { "family": expert.control.family, "policy": opts.recipe.expert.policy, "phase_add": expert.phase_add,
                    "kp": expert.control.kp, "kd": expert.control.kd, "sim_steps_per_action": expert.control.sim_steps },
        "planned_episodes": planned,
        "diverged_episodes": diverged,
        "mujoco_version": "3.17.0",
    });
    if let Some(h) = &opts.hardware_log {
        extra["hardware_log"] = serde_json::json!({
            "dir": h.dir,
            "files": "episode-NNNNNN.mcap (NNNNNN = episode_id)",
            "contract": "schemas/hardware-log.md",
            "noise_stream": "xoshiro256++ from (seed ^ salt, episode_id), forked per topic",
            "noise": h.noise.to_json(),
        });
    }
    Ok(ManifestMeta {
        name: opts.recipe.name.clone(),
        recipe: opts.recipe.to_json(),
        recipe_text: opts.recipe_text.clone(),
        seeds: serde_json::json!({
            "recipe_seed": opts.recipe.seed,
            "episode_stream": "xoshiro256++ seeded from (seed, episode_id) via splitmix64",
        }),
        assets: assets::hashes(&opts.assets, &refs)?,
        extra,
    })
}

/// `collect-state.json`: what a run in this folder was started with, so `--resume` and shards
/// refuse to mix recipes or seeds.
#[derive(Debug, Serialize, serde::Deserialize, PartialEq)]
struct RunState {
    recipe_sha256: String,
    seed: u64,
    planned_episodes: usize,
}

const STATE_FILE: &str = "collect-state.json";

impl RunState {
    fn new(opts: &CollectOptions, planned_episodes: usize) -> Self {
        use sha2::Digest;
        let hash = format!("{:x}", sha2::Sha256::digest(serde_json::to_vec(&opts.recipe).unwrap()));
        RunState { recipe_sha256: hash, seed: opts.recipe.seed, planned_episodes }
    }

    fn check_matches(&self, dir: &Path) -> Result<()> {
        let path = dir.join(STATE_FILE);
        let Ok(text) = std::fs::read_to_string(&path) else { return Ok(()) };
        let old: RunState = serde_json::from_str(&text).map_err(|e| Error::invalid(&path, "state", e.to_string()))?;
        if old != *self {
            return Err(Error::invalid(
                &path,
                "recipe",
                format!(
                    "this folder was collected with another recipe, seed or episode count ({} episodes, seed {}); use a new --out or --force",
                    old.planned_episodes, old.seed
                ),
            ));
        }
        Ok(())
    }

    fn write(&self, dir: &Path) -> Result<()> {
        crate::output::write_file(&dir.join(STATE_FILE), &serde_json::to_vec_pretty(self).expect("state serialises"))
    }
}
