//! Reading a dataset: the manifest, then the parts one at a time. Every part is checked against the
//! manifest's spec before its rows are decoded, so a wrong or damaged file fails with its name.
use std::collections::{BTreeMap, BTreeSet};
use std::fs::File;
use std::path::{Path, PathBuf};

use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::file::reader::ChunkReader;

use super::batch::{PartEpisode, RowOrder, conform, decode_into};
use super::manifest::{MANIFEST_FILE, Manifest};
use super::schema::{META_SCHEMA_VERSION, META_SPEC, SCHEMA_VERSION, arrow_schema, schema_mismatch};
use crate::error::{Error, IoContext, Result};
use crate::record::{DatasetSpec, Episode};

pub use super::manifest::DATA_DIR;
const BATCH_ROWS: usize = 64 * 1024;

/// An opened dataset directory. Opening reads only the manifest.
#[derive(Debug, Clone)]
pub struct Dataset {
    pub dir: PathBuf,
    pub manifest: Manifest,
}

impl Dataset {
    pub fn open(dir: &Path) -> Result<Dataset> {
        let manifest = Manifest::read(dir)?;
        Ok(Dataset { dir: dir.to_path_buf(), manifest })
    }

    /// The part files on disk, in episode-id order.
    pub fn parts(&self) -> Result<Vec<PathBuf>> {
        list_parts(&self.dir)
    }

    /// All episodes, part by part; only the current part is held in memory. The parts must be
    /// the ones the manifest lists and hold the episodes and rows it promises, so a missing,
    /// empty, extra or swapped part is an error, never a smaller dataset. A part that cannot be
    /// read (or breaks that promise) yields one `Err` and the iteration goes on with the next part.
    pub fn episodes(&self) -> impl Iterator<Item = Result<Episode>> + '_ {
        let (parts, listing_error) = match self.listed_parts() {
            Ok(p) => (p, None),
            Err(e) => (Vec::new(), Some(e)),
        };
        listing_error.map(Err).into_iter().chain(parts.into_iter().flat_map(move |(p, want)| {
            let eps = read_part(&p, &self.manifest.spec).and_then(|eps| {
                let got = eps.iter().map(|e| (e.episode_id, e.len() as u64)).collect();
                check_listed(&p, got, want).map(|()| eps)
            });
            match eps {
                Ok(eps) => eps.into_iter().map(Ok).collect::<Vec<_>>(),
                Err(e) => vec![Err(e)],
            }
        }))
    }

    /// The parts on disk, each with the (episode, rows) the manifest says it holds, after checking
    /// that they are exactly the parts the manifest lists.
    pub fn listed_parts(&self) -> Result<Vec<(PathBuf, Vec<(u64, u64)>)>> {
        let mut listed: BTreeMap<PathBuf, Vec<(u64, u64)>> = BTreeMap::new();
        for e in &self.manifest.episodes {
            listed.entry(self.dir.join(&e.part)).or_default().push((e.episode_id, e.rows));
        }
        let on_disk = self.parts()?;
        if let Some(extra) = on_disk.iter().find(|p| !listed.contains_key(*p)) {
            return Err(Error::invalid(
                extra,
                "part",
                format!(
                    "is not listed in {MANIFEST_FILE} (left by another run?); move it away or re-create the dataset"
                ),
            ));
        }
        let disk: BTreeSet<&PathBuf> = on_disk.iter().collect();
        if let Some(missing) = listed.keys().find(|p| !disk.contains(p)) {
            let (n, m) = (self.manifest.episodes.len(), listed.len());
            return Err(Error::missing(missing, "part", format!("{MANIFEST_FILE} lists {n} episodes in {m} parts")));
        }
        Ok(on_disk
            .into_iter()
            .map(|p| {
                let want = listed.remove(&p).unwrap_or_default();
                (p, want)
            })
            .collect())
    }
}

/// Checks that a part holds the (episode, rows) the manifest lists for it, naming the first difference.
pub fn check_listed(path: &Path, mut got: Vec<(u64, u64)>, mut want: Vec<(u64, u64)>) -> Result<()> {
    got.sort_unstable();
    want.sort_unstable();
    if got == want {
        return Ok(());
    }
    let reason = match got.iter().zip(&want).find(|(g, w)| g != w) {
        Some((g, w)) if g.0 == w.0 => format!("episode {} has {} rows, {MANIFEST_FILE} says {}", g.0, g.1, w.1),
        Some((g, w)) => format!("holds episode {} where {MANIFEST_FILE} lists episode {}", g.0, w.0),
        None if got.len() < want.len() => format!(
            "lacks episode {} that {MANIFEST_FILE} lists (the part holds {} of {})",
            want[got.len()].0,
            got.len(),
            want.len()
        ),
        None => format!("holds episode {} that {MANIFEST_FILE} does not list", got[want.len()].0),
    };
    Err(Error::invalid(path, "episodes", reason))
}

/// `dir/data/part-{episode_id:05}.parquet`.
pub fn part_path(dir: &Path, episode_id: u64) -> PathBuf {
    dir.join(DATA_DIR).join(format!("part-{episode_id:05}.parquet"))
}

/// The number in `part-NNNNN.parquet`, if the name has that form.
pub(crate) fn part_number(path: &Path) -> Option<u64> {
    let name = path.file_name()?.to_str()?;
    name.strip_prefix("part-")?.strip_suffix(".parquet")?.parse().ok()
}

/// Whether a dataset is at `p` (a manifest or a `data/` folder), built or being built. What
/// `--force` may replace is decided by `output::check_target`, not by this.
pub fn is_dataset_dir(p: &Path) -> bool {
    p.join(MANIFEST_FILE).exists() || p.join(DATA_DIR).is_dir()
}

/// `dir/data/part-*.parquet` (not temp files), sorted by number then name. A missing `data/` is empty.
pub fn list_parts(dir: &Path) -> Result<Vec<PathBuf>> {
    let data = dir.join(DATA_DIR);
    if !data.exists() {
        return Ok(Vec::new());
    }
    let mut parts = Vec::new();
    for entry in std::fs::read_dir(&data).at(&data)? {
        let path = entry.at(&data)?.path();
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if name.starts_with("part-") && name.ends_with(".parquet") {
            parts.push(path);
        }
    }
    parts.sort_by_key(|p| (part_number(p).unwrap_or(u64::MAX), p.clone()));
    Ok(parts)
}

/// Opens a part and checks its footer, Arrow schema and cassette metadata against `spec`.
pub fn open_part(path: &Path, spec: &DatasetSpec) -> Result<ParquetRecordBatchReaderBuilder<File>> {
    open_part_from(File::open(path).at(path)?, path, spec)
}

/// [`open_part`] on a part's bytes from anywhere (`path` names it in errors).
pub fn open_part_from<R: ChunkReader + 'static>(
    source: R,
    path: &Path,
    spec: &DatasetSpec,
) -> Result<ParquetRecordBatchReaderBuilder<R>> {
    let builder = ParquetRecordBatchReaderBuilder::try_new(source)
        .map_err(|source| Error::Parquet { path: path.to_path_buf(), source })?;
    if let Some((column, reason)) = schema_mismatch(&arrow_schema(spec), builder.schema()) {
        return Err(Error::invalid(path, column, reason));
    }
    let kv = builder.metadata().file_metadata().key_value_metadata();
    let get = |key: &str| kv.and_then(|kv| kv.iter().find(|e| e.key == key)).and_then(|e| e.value.clone());
    let version = get(META_SCHEMA_VERSION);
    if version.as_deref() != Some(SCHEMA_VERSION.to_string().as_str()) {
        return Err(Error::invalid(
            path,
            META_SCHEMA_VERSION,
            format!(
                "is {}, but this build reads schema_version {SCHEMA_VERSION}",
                version.as_deref().unwrap_or("missing")
            ),
        ));
    }
    let part_spec: DatasetSpec = get(META_SPEC)
        .ok_or_else(|| Error::invalid(path, META_SPEC, "key-value metadata is missing"))
        .and_then(|s| serde_json::from_str(&s).map_err(|e| Error::invalid(path, META_SPEC, e.to_string())))?;
    if let Some(field) = spec_difference(spec, &part_spec) {
        return Err(Error::invalid(path, format!("{META_SPEC}.{field}"), "differs from the manifest spec"));
    }
    Ok(builder.with_batch_size(BATCH_ROWS))
}

/// The first spec field in which `a` and `b` differ.
pub fn spec_difference(a: &DatasetSpec, b: &DatasetSpec) -> Option<&'static str> {
    [
        ("observation_layout", a.observation_layout == b.observation_layout),
        ("observations", a.observations == b.observations),
        ("actions", a.actions == b.actions),
        ("reward_terms", a.reward_terms == b.reward_terms),
        ("qpos_dim", a.qpos_dim == b.qpos_dim),
        ("qvel_dim", a.qvel_dim == b.qvel_dim),
        ("control_hz", a.control_hz == b.control_hz),
        ("sim_hz", a.sim_hz == b.sim_hz),
        ("infos", a.infos == b.infos),
    ]
    .into_iter()
    .find(|(_, same)| !same)
    .map(|(f, _)| f)
}

/// Runs `f`, which decodes the part at `path`, turning a panic inside the Parquet decoder into an
/// error naming the part: parquet 60 can panic on some corrupt pages (found by fuzz/part_read), and
/// a damaged file must be an error (exit 1), not a crash.
pub fn guarded<T>(path: &Path, f: impl FnOnce() -> Result<T>) -> Result<T> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).unwrap_or_else(|panic| {
        let why = panic
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| panic.downcast_ref::<&str>().copied())
            .unwrap_or("unknown");
        Err(Error::invalid(path, "parquet", format!("the decoder failed on corrupt data ({why}); the part is damaged")))
    })
}

/// Reads a whole part (one or more episodes, rows of an episode contiguous) with its `step` column.
pub(crate) fn read_part_steps(path: &Path, spec: &DatasetSpec) -> Result<Vec<PartEpisode>> {
    guarded(path, || read_part_steps_unguarded(path, spec))
}

fn read_part_steps_unguarded(path: &Path, spec: &DatasetSpec) -> Result<Vec<PartEpisode>> {
    decode_part(open_part(path, spec)?, path, spec)
}

fn decode_part<R: ChunkReader + 'static>(
    builder: ParquetRecordBatchReaderBuilder<R>,
    path: &Path,
    spec: &DatasetSpec,
) -> Result<Vec<PartEpisode>> {
    let reader = builder.build().map_err(|source| Error::Parquet { path: path.to_path_buf(), source })?;
    let expected = arrow_schema(spec);
    let (mut out, mut order) = (Vec::new(), RowOrder::default());
    for batch in reader {
        let batch = batch.map_err(|source| Error::Arrow { path: path.to_path_buf(), source })?;
        decode_into(spec, &conform(&batch, &expected, path)?, path, &mut order, &mut out)?;
    }
    Ok(out)
}

/// [`read_part`] on a part held in memory, through the same checks and decoder (`name` is what
/// errors call it): for parts that are not files yet, and for fuzzing without a disk write per input.
pub fn read_part_bytes(bytes: bytes::Bytes, name: &Path, spec: &DatasetSpec) -> Result<Vec<Episode>> {
    let steps = guarded(name, || decode_part(open_part_from(bytes, name, spec)?, name, spec))?;
    Ok(steps.into_iter().map(|p| p.episode).collect())
}

/// Reads the episodes of one part file, checked against `spec`.
pub fn read_part(path: &Path, spec: &DatasetSpec) -> Result<Vec<Episode>> {
    Ok(read_part_steps(path, spec)?.into_iter().map(|p| p.episode).collect())
}
