//! Other tools' formats: export a cassette dataset to D4RL HDF5, Minari, RLlib Parquet or LeRobot v3,
//! and import D4RL or Minari files as cassette datasets.
//!
//! ```no_run
//! use cassette_data::interop::{self, ExportOptions, Format, ImportOptions};
//! # fn main() -> cassette_data::Result<()> {
//! let sum = interop::export("datasets/demo".as_ref(), Format::D4rl, "demo.hdf5".as_ref(), &ExportOptions::new())?;
//! let back = interop::import("demo.hdf5".as_ref(), Format::D4rl, "datasets/back".as_ref(), &ImportOptions::new())?;
//! # Ok(()) }
//! ```
//!
//! Every export streams one episode at a time from the dataset and writes under a temporary name that
//! is renamed into place at the end (`dataset::staging`); an existing output is kept unless `force`.
//! Cassette's own columns that a format has no place for (reward terms, commands, qpos/qvel, ids) go into
//! its `infos` and the spec into its metadata, so cassette → d4rl/minari → cassette gives back the same data.
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use serde::Serialize;

use crate::dataset::{Dataset, DatasetWriter, ManifestMeta, SCHEMA_VERSION, WriteMode};
use crate::error::{Arg, Error, Result};
use crate::output::{Kind, Staged};
use crate::record::{DatasetSpec, Dim, Episode, Source};

pub mod d4rl;
mod hdf5_deflate;
mod hdf5_io;
mod infos;
pub mod lerobot;
pub mod minari;
pub(crate) mod minari_columnar;
mod parquet_files;
pub mod rllib;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    D4rl,
    Minari,
    Rllib,
    Lerobot,
}

impl Format {
    pub fn as_str(self) -> &'static str {
        match self {
            Format::D4rl => "d4rl",
            Format::Minari => "minari",
            Format::Rllib => "rllib",
            Format::Lerobot => "lerobot",
        }
    }
}

impl fmt::Display for Format {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Settings for `export`; each format reads the fields that apply to it.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportOptions {
    /// Replace an existing output (only one that looks like an output of the same format).
    pub force: bool,
    /// gzip level for HDF5 datasets (d4rl, minari); h5py's `compression="gzip"` default is 4.
    pub gzip_level: u8,
    /// Minari dataset id `NS/NAME-vN`; default `cassette/<dataset name>-v0`.
    pub dataset_id: Option<String>,
    /// Minari reference returns for normalised scores; default: the lowest and highest episode return.
    pub ref_min_score: Option<f64>,
    pub ref_max_score: Option<f64>,
    /// Rows per Parquet file (rllib, lerobot).
    pub rows_per_file: usize,
    /// LeRobot task text (every episode gets task 0).
    pub task: String,
}

impl Default for ExportOptions {
    fn default() -> Self {
        ExportOptions {
            force: false,
            gzip_level: 4,
            dataset_id: None,
            ref_min_score: None,
            ref_max_score: None,
            rows_per_file: 1_000_000,
            task: "walk at the commanded speed and turn rate".into(),
        }
    }
}

impl ExportOptions {
    pub fn new() -> Self {
        Self::default()
    }
    pub fn force(mut self, force: bool) -> Self {
        self.force = force;
        self
    }
    pub fn gzip(mut self, level: u8) -> Self {
        self.gzip_level = level;
        self
    }
    pub fn dataset_id(mut self, id: impl Into<String>) -> Self {
        self.dataset_id = Some(id.into());
        self
    }
    pub fn ref_scores(mut self, min: f64, max: f64) -> Self {
        (self.ref_min_score, self.ref_max_score) = (Some(min), Some(max));
        self
    }
    pub fn rows_per_file(mut self, rows: usize) -> Self {
        self.rows_per_file = rows.max(1);
        self
    }
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ExportSummary {
    pub format: Format,
    pub out: PathBuf,
    pub episodes: u64,
    pub transitions: u64,
    /// Bytes of everything written.
    pub bytes: u64,
}

/// Exports the dataset in `dataset_dir` to `out` (a file for d4rl, a folder for the others).
pub fn export(dataset_dir: &Path, format: Format, out: &Path, opts: &ExportOptions) -> Result<ExportSummary> {
    match format {
        Format::D4rl => d4rl::export(dataset_dir, out, opts),
        Format::Minari => minari::export(dataset_dir, out, opts),
        Format::Rllib => rllib::export(dataset_dir, out, opts),
        Format::Lerobot => lerobot::export(dataset_dir, out, opts),
    }
}

/// Settings for `import`.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportOptions {
    /// `New` or `Force` (`Resume` is refused: an import is one atomic step).
    pub mode: WriteMode,
    /// Source of every episode, unless the file says (cassette-written files do).
    pub source: Source,
    /// Manifest name; default: the file's stem.
    pub name: Option<String>,
    /// Control rate when the file does not give one (foreign files); `time` is then step / rate.
    pub control_hz: f64,
    /// D4RL's convention for files without `timeouts`: an episode also ends after this many steps.
    pub max_episode_steps: usize,
    /// The environment the data was recorded in (`import --env`): its dims are checked, and
    /// `train` and `validate` then score the dataset in it.
    pub env: Option<EnvTag>,
    /// Environments a Minari `env_spec` id may name (Hopper-v5 is hopper), taken when the dims agree.
    pub known_envs: Vec<EnvTag>,
}

/// An environment of `cassette envs` as an import needs it (the caller builds it, so interop
/// reads no model files).
#[derive(Debug, Clone, PartialEq)]
pub struct EnvTag {
    pub id: &'static str,
    pub obs_dim: usize,
    pub act_dim: usize,
    pub control_hz: f64,
}

/// Marks a foreign file's spec as data of an environment: `opts.env`, else a known environment
/// that the Minari `env_spec` id `gym_id` names (its version and namespace dropped, lower case)
/// when the dims agree. The observation layout becomes the environment id, which is what makes
/// `train` and `validate` score in it. A note for the summary says which and why.
pub(crate) fn tag_env(
    spec: &mut DatasetSpec,
    gym_id: Option<&str>,
    opts: &ImportOptions,
    file: &Path,
) -> Result<Option<String>> {
    let (od, ad) = (spec.obs_dim(), spec.act_dim());
    let foreign = spec.observation_layout.starts_with("imported:");
    let set = |spec: &mut DatasetSpec, env: &EnvTag| {
        spec.observation_layout = env.id.to_string();
        spec.control_hz = env.control_hz;
    };
    if let Some(env) = &opts.env {
        if (env.obs_dim, env.act_dim) != (od, ad) {
            return Err(Error::argument(
                Some(file),
                Arg::Env,
                format!(
                    "{} has {} observations and {} actions, the file's data {od} and {ad}",
                    env.id, env.obs_dim, env.act_dim
                ),
            ));
        }
        if !foreign && spec.observation_layout != env.id {
            return Err(Error::argument(
                Some(file),
                Arg::Env,
                format!(
                    "the file's cassette metadata says its data is of {:?}, not {}",
                    spec.observation_layout, env.id
                ),
            ));
        }
        set(spec, env);
        return Ok(Some(format!("data of {}, as given: train and validate score in it", env.id)));
    }
    let Some(gym) = gym_id.filter(|_| foreign) else { return Ok(None) };
    let base = gym.rsplit('/').next().unwrap_or(gym).split("-v").next().unwrap_or(gym).to_ascii_lowercase();
    Ok(match opts.known_envs.iter().find(|e| e.id == base) {
        Some(env) if (env.obs_dim, env.act_dim) == (od, ad) => {
            set(spec, env);
            Some(format!("env_spec {gym} is {}: train and validate score in it", env.id))
        }
        Some(env) => Some(format!(
            "env_spec {gym} names {}, but its data has {od} observations and {ad} actions against {} and {}: scored on held-out actions",
            env.id, env.obs_dim, env.act_dim
        )),
        None => None,
    })
}

impl Default for ImportOptions {
    fn default() -> Self {
        ImportOptions {
            mode: WriteMode::New,
            source: Source::Sim,
            name: None,
            control_hz: 1.0,
            max_episode_steps: 1000,
            env: None,
            known_envs: Vec::new(),
        }
    }
}

impl ImportOptions {
    pub fn new() -> Self {
        Self::default()
    }
    pub fn mode(mut self, mode: WriteMode) -> Self {
        self.mode = mode;
        self
    }
    pub fn source(mut self, source: Source) -> Self {
        self.source = source;
        self
    }
}

/// How episode boundaries were found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EpisodeEnds {
    /// At every `terminals` or `timeouts` row.
    Flags,
    /// No `timeouts`: at terminals, and where `next_observations[i] != observations[i + 1]`.
    TerminalsAndNextObservations,
    /// No `timeouts` nor `next_observations`: at terminals and every `max_episode_steps` (D4RL's rule).
    TerminalsAndMaxEpisodeSteps,
    /// Minari stores one group per episode.
    Groups,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ImportSummary {
    pub format: Format,
    pub file: PathBuf,
    pub out: PathBuf,
    pub episodes: u64,
    pub transitions: u64,
    /// The spec came from cassette metadata in the file (else it was built: obs_0.., act_0..).
    pub spec_from_file: bool,
    pub episode_ends: EpisodeEnds,
    /// Rows with both terminal and timeout set; kept as terminal (D4RL: never both).
    pub both_flags_rows: u64,
    /// Optional keys that were absent, and what was used instead.
    pub notes: Vec<String>,
}

/// Imports a D4RL file or a Minari dataset (its folder, its data/ folder or main_data.hdf5) into a new
/// cassette dataset at `out`.
pub fn import(file: &Path, format: Format, out: &Path, opts: &ImportOptions) -> Result<ImportSummary> {
    match format {
        Format::D4rl => d4rl::import(file, out, opts),
        Format::Minari => minari::import(file, out, opts),
        Format::Rllib | Format::Lerobot => {
            Err(Error::argument(Some(file), Arg::Format, format!("import reads d4rl or minari, not {format}")))
        }
    }
}

/// Metadata key (D4RL `metadata/<key>`, Minari `metadata.json`) with the cassette schema version and spec.
pub(crate) const META_VERSION: &str = "cassette_schema_version";
pub(crate) const META_SPEC: &str = "cassette_spec";

/// The spec cassette stored in a file, if any. A file written by a cassette of another schema
/// version is rejected, naming the version this build reads.
pub(crate) fn stored_spec(version: Option<String>, spec: Option<String>, path: &Path) -> Result<Option<DatasetSpec>> {
    let Some(version) = version else { return Ok(None) };
    if version.trim() != SCHEMA_VERSION.to_string() {
        return Err(Error::invalid(
            path,
            META_VERSION,
            format!(
                "is {version}, but this build of cassette ({}) reads schema_version {SCHEMA_VERSION}; \
                 export it again with a matching cassette",
                crate::VERSION
            ),
        ));
    }
    let Some(spec) = spec else { return Ok(None) };
    serde_json::from_str(&spec).map(Some).map_err(|e| Error::invalid(path, META_SPEC, e.to_string()))
}

/// The spec of a file cassette did not write: dims named obs_0.., act_0.., one reward term "reward".
pub(crate) fn foreign_spec(
    file: &Path,
    od: usize,
    ad: usize,
    q: (Option<usize>, Option<usize>),
    control_hz: f64,
) -> DatasetSpec {
    let name = file.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    DatasetSpec {
        observation_layout: format!("imported:{name}"),
        observations: (0..od).map(|i| Dim::new(format!("obs_{i}"), "")).collect(),
        actions: (0..ad).map(|i| Dim::new(format!("act_{i}"), "")).collect(),
        reward_terms: vec!["reward".into()],
        qpos_dim: q.0,
        qvel_dim: q.1,
        control_hz,
        sim_hz: None,
        infos: Vec::new(),
    }
}

/// `WriteMode` of an import as `force`; `Resume` has no meaning for a one-step import.
pub(crate) fn import_force(mode: WriteMode, out: &Path) -> Result<bool> {
    match mode {
        WriteMode::New => Ok(false),
        WriteMode::Force => Ok(true),
        WriteMode::Resume => Err(Error::NoResume { path: out.to_path_buf(), what: "import" }),
    }
}

/// Sum of rewards per episode, for reference scores.
pub(crate) fn episode_return(ep: &Episode) -> f64 {
    ep.rewards.iter().map(|&r| f64::from(r)).sum()
}

/// Size of a file, or of all files under a folder.
pub(crate) fn disk_bytes(p: &Path) -> u64 {
    match std::fs::metadata(p) {
        Ok(m) if m.is_file() => m.len(),
        Ok(m) if m.is_dir() => {
            std::fs::read_dir(p).map(|rd| rd.filter_map(|e| e.ok()).map(|e| disk_bytes(&e.path())).sum()).unwrap_or(0)
        }
        _ => 0,
    }
}

/// Runs `f` on every episode of `ds`, in order, while a second thread decodes the next ones (at most
/// two ahead), so Parquet decoding overlaps the export's compression. Stops at the first error.
pub(crate) fn for_each_episode(ds: &Dataset, mut f: impl FnMut(Episode) -> Result<()>) -> Result<()> {
    std::thread::scope(|s| {
        let (tx, rx) = std::sync::mpsc::sync_channel::<Result<Episode>>(2);
        s.spawn(move || {
            for ep in ds.episodes() {
                if tx.send(ep).is_err() {
                    break;
                }
            }
        });
        // Returning early drops `rx`, which ends the reader at its next send.
        for ep in rx {
            f(ep?)?;
        }
        Ok(())
    })
}

/// Writes imported episodes into a new dataset at `out` through a staged (temporary) folder, with
/// Parquet encoding on up to four threads while the caller's thread reads the source file.
/// Returns (episodes, transitions).
pub(crate) fn write_imported(
    out: &Path,
    force: bool,
    spec: &DatasetSpec,
    episodes: impl Iterator<Item = Result<Episode>>,
    meta: ManifestMeta,
) -> Result<(u64, u64)> {
    let stage = Staged::begin(out, force, Kind::Dataset)?;
    let w = DatasetWriter::create(stage.tmp(), spec.clone(), WriteMode::New)?;
    let writers = std::thread::available_parallelism().map_or(2, |n| n.get()).clamp(1, 4);
    let (mut n, mut rows) = (0u64, 0u64);
    let (tx, rx) = std::sync::mpsc::sync_channel::<Episode>(writers);
    // The first writer to fail drops the receiver, so the reader's next `send` fails instead of
    // blocking forever on a full channel (a full disk used to hang the import here).
    let rx = Mutex::new(Some(rx));
    std::thread::scope(|s| -> Result<()> {
        let (w, rx) = (&w, &rx);
        let handles: Vec<_> = (0..writers)
            .map(|_| {
                s.spawn(move || -> Result<()> {
                    loop {
                        let next = rx.lock().unwrap_or_else(|p| p.into_inner()).as_ref().map(|r| r.recv());
                        let Some(Ok(ep)) = next else { return Ok(()) };
                        if let Err(e) = w.write_episode(&ep) {
                            rx.lock().unwrap_or_else(|p| p.into_inner()).take();
                            return Err(e);
                        }
                    }
                })
            })
            .collect();
        let mut first_err = None;
        for ep in episodes {
            match ep {
                Ok(ep) => {
                    (n, rows) = (n + 1, rows + ep.len() as u64);
                    if tx.send(ep).is_err() {
                        break; // every writer failed; their errors are collected below
                    }
                }
                Err(e) => {
                    first_err = Some(e);
                    break;
                }
            }
        }
        drop(tx);
        for h in handles {
            let res = h
                .join()
                .unwrap_or_else(|_| Err(Error::WorkerPanicked { path: out.to_path_buf(), what: "import writer" }));
            if let Err(e) = res {
                first_err.get_or_insert(e);
            }
        }
        first_err.map_or(Ok(()), Err)
    })?;
    w.finish(meta)?;
    stage.commit()?;
    Ok((n, rows))
}
