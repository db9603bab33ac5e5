//! Writing a dataset: one Parquet part per episode (temp file + rename, so a part on disk is always
//! complete), then `finish` reads every part back once to count, check and gather stats, and writes
//! the manifest. Memory: one episode's record batch per concurrent `write_episode` call.
use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use arrow_array::{Array, UInt64Array};
use arrow_schema::{DataType, Schema, SchemaRef};
use parquet::arrow::{ArrowWriter, ProjectionMask};
use parquet::basic::{Compression, Encoding, ZstdLevel};
use parquet::file::metadata::KeyValue;
use parquet::file::properties::{EnabledStatistics, WriterProperties};
use parquet::schema::types::ColumnPath;
use serde::Serialize;

use super::batch::encode;
use super::manifest::DATA_DIR;
use super::manifest::{Counts, EpisodeEntry, MANIFEST_FILE, Manifest, ManifestMeta};
use super::reader::{list_parts, open_part, part_number, part_path, read_part, spec_difference};
use super::schema::{META_SCHEMA_VERSION, META_SPEC, SCHEMA_VERSION, arrow_schema, col};
use super::stats::StatsAccum;
use crate::error::{Error, IoContext, Result};
use crate::output::WriteMode;
use crate::output::tmp_path;
use crate::record::DatasetSpec;

/// Parquet settings. The default zstd level 3 measured about as fast as level 1 while writing
/// smaller files (see the dataset bench).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParquetOptions {
    pub zstd_level: i32,
}

impl Default for ParquetOptions {
    fn default() -> Self {
        ParquetOptions { zstd_level: 3 }
    }
}

impl ParquetOptions {
    pub fn new() -> Self {
        Self::default()
    }
    pub fn zstd(mut self, level: i32) -> Self {
        self.zstd_level = level;
        self
    }
}

/// What one `write_episode` call wrote.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct PartSummary {
    pub episode_id: u64,
    pub rows: usize,
    pub bytes: u64,
}

/// A part found on resume that could not be opened. It is not counted as finished, so the episode is
/// collected again and its part overwritten.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct DamagedPart {
    pub path: PathBuf,
    pub reason: String,
}

/// Writes episodes of one spec into a dataset directory. `write_episode` takes `&self` and may be
/// called from several threads at once (each episode goes to its own file).
#[derive(Debug)]
pub struct DatasetWriter {
    dir: PathBuf,
    spec: DatasetSpec,
    schema: SchemaRef,
    props: WriterProperties,
    finished: BTreeSet<u64>,
    damaged: Vec<DamagedPart>,
    /// Ids written (or being written) by this writer, so two calls never race on one file.
    claimed: Mutex<BTreeSet<u64>>,
    /// What `finish` needs of each part this writer wrote, so it need not read them back.
    written: Mutex<BTreeMap<u64, Written>>,
}

/// A part written by this writer: the manifest entries of its episodes, counts and stats.
#[derive(Debug)]
struct Written {
    entries: Vec<EpisodeEntry>,
    perturbed: u64,
    bytes: u64,
    /// One per episode, merged in episode order by `finish`.
    stats: Vec<StatsAccum>,
}

impl DatasetWriter {
    pub fn create(dir: &Path, spec: DatasetSpec, mode: WriteMode) -> Result<Self> {
        Self::create_with(dir, spec, mode, ParquetOptions::default())
    }

    pub fn create_with(dir: &Path, spec: DatasetSpec, mode: WriteMode, opts: ParquetOptions) -> Result<Self> {
        check_spec(dir, &spec)?;
        let (mut finished, mut damaged) = (BTreeSet::new(), Vec::new());
        let non_empty = dir.exists() && fs::read_dir(dir).at(dir)?.next().is_some();
        match mode {
            WriteMode::New if non_empty => return Err(Error::OutputExists { path: dir.to_path_buf() }),
            WriteMode::Force if non_empty => {
                crate::output::check_target(dir, true, crate::output::Kind::Dataset)?;
                fs::remove_dir_all(dir).at(dir)?;
            }
            WriteMode::Resume if non_empty => (finished, damaged) = scan_for_resume(dir, &spec)?,
            _ => {}
        }
        let data = dir.join(DATA_DIR);
        fs::create_dir_all(&data).at(&data)?;
        crate::output::mark(dir, crate::output::Kind::Dataset)?;
        let (schema, props) = writer_setup(dir, &spec, opts)?;
        Ok(DatasetWriter {
            dir: dir.to_path_buf(),
            schema,
            spec,
            props,
            finished,
            damaged,
            claimed: Mutex::new(BTreeSet::new()),
            written: Mutex::new(BTreeMap::new()),
        })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    pub fn spec(&self) -> &DatasetSpec {
        &self.spec
    }

    /// Episode ids whose parts were already complete on disk when the writer was created.
    pub fn finished_episodes(&self) -> BTreeSet<u64> {
        self.finished.clone()
    }

    /// Episode ids with a complete part on disk now, including parts other shards wrote since.
    pub fn episodes_on_disk(&self) -> Result<BTreeSet<u64>> {
        Ok(super::reader::list_parts(&self.dir)?.iter().filter_map(|p| super::reader::part_number(p)).collect())
    }

    /// Parts found on resume that failed to open (the caller should report them).
    pub fn damaged_parts(&self) -> &[DamagedPart] {
        &self.damaged
    }

    /// Writes `ep` to `data/part-{episode_id:05}.parquet` through a temp file and a rename.
    pub fn write_episode(&self, ep: &crate::record::Episode) -> Result<PartSummary> {
        self.write_unit(std::slice::from_ref(ep))
    }

    /// Writes consecutive episodes of one run (ids rising) to one part named by the first id, so
    /// a million-step run with thousands of short episodes is a few files, each still atomic.
    pub fn write_unit(&self, eps: &[crate::record::Episode]) -> Result<PartSummary> {
        let Some(first) = eps.first() else {
            return Err(Error::invalid(&self.dir, "episodes", "a part needs at least one episode"));
        };
        let id = first.episode_id;
        let path = part_path(&self.dir, id);
        if let Some(w) = eps.windows(2).find(|w| w[1].episode_id <= w[0].episode_id) {
            return Err(Error::invalid(
                &path,
                "episode_id",
                format!("episode {} follows {} in one part; ids must rise", w[1].episode_id, w[0].episode_id),
            ));
        }
        if self.finished.contains(&id) {
            return Err(Error::invalid(
                &path,
                "episode_id",
                format!("episode {id} is already complete on disk; skip the ids in finished_episodes()"),
            ));
        }
        if !self.claimed.lock().unwrap_or_else(|p| p.into_inner()).insert(id) {
            return Err(Error::invalid(&path, "episode_id", format!("episode {id} was already written by this run")));
        }
        let res = self.write_part(eps, &path);
        if res.is_err() {
            self.claimed.lock().unwrap_or_else(|p| p.into_inner()).remove(&id);
        }
        res
    }

    fn write_part(&self, eps: &[crate::record::Episode], path: &Path) -> Result<PartSummary> {
        let batches = eps.iter().map(|ep| encode(&self.spec, &self.schema, ep, path)).collect::<Result<Vec<_>>>()?;
        let tmp = tmp_path(path);
        let res = (|| {
            let file = fs::File::create(&tmp).at(&tmp)?;
            let pq = |source| Error::Parquet { path: tmp.clone(), source };
            let mut w = ArrowWriter::try_new(BufWriter::new(file), self.schema.clone(), Some(self.props.clone()))
                .map_err(pq)?;
            // One write of the whole part: thousands of short episodes (a random hopper falls
            // within tens of steps) would otherwise each pay the writer's per-batch cost.
            let batch = match batches.as_slice() {
                [one] => one.clone(),
                many => arrow_select::concat::concat_batches(&self.schema, many)
                    .map_err(|source| Error::Arrow { path: tmp.clone(), source })?,
            };
            w.write(&batch).map_err(pq)?;
            // No fsync per part: the rename already protects against a crashed process, and a part
            // lost to a power cut fails to open on resume, where it is reported and re-collected.
            let file = w.into_inner().map_err(pq)?.into_inner().map_err(|e| Error::io(&tmp, e.into_error()))?;
            let bytes = file.metadata().at(&tmp)?.len();
            fs::rename(&tmp, path).at(path)?;
            let rel = format!("{DATA_DIR}/{}", path.file_name().and_then(|n| n.to_str()).unwrap_or_default());
            let entry = |ep: &crate::record::Episode| {
                let (terminal, timeout) = (ep.terminals.last() == Some(&true), ep.timeouts.last() == Some(&true));
                EpisodeEntry { episode_id: ep.episode_id, part: rel.clone(), rows: ep.len() as u64, terminal, timeout }
            };
            let written = Written {
                entries: eps.iter().map(entry).collect(),
                perturbed: eps.iter().flat_map(|ep| &ep.perturbed).filter(|&&p| p).count() as u64,
                bytes,
                stats: eps.iter().map(|ep| StatsAccum::of_episode(&self.spec, ep)).collect(),
            };
            let id = eps[0].episode_id;
            self.written.lock().unwrap_or_else(|p| p.into_inner()).insert(id, written);
            Ok(PartSummary { episode_id: id, rows: eps.iter().map(|ep| ep.len()).sum(), bytes })
        })();
        if res.is_err() {
            let _ = fs::remove_file(&tmp);
        }
        res
    }

    /// Counts episodes and transitions, gathers stats, and writes `manifest.json` atomically. When
    /// every part on disk was written by this writer, that comes from what it recorded while writing;
    /// otherwise (resume, shards) every part is read back once. Stats are merged per episode in id
    /// order either way, so both give the same bits.
    pub fn finish(self, meta: ManifestMeta) -> Result<Manifest> {
        let parts = list_parts(&self.dir)?;
        let written = std::mem::take(&mut *self.written.lock().unwrap_or_else(|p| p.into_inner()));
        let ours = parts.len() == written.len()
            && parts.iter().all(|p| part_number(p).is_some_and(|id| written.contains_key(&id)));
        let (counts, stats, episodes) =
            if ours { Self::tally_written(&self.spec, written) } else { self.tally_parts(&parts)? };
        let manifest = Manifest {
            schema_version: SCHEMA_VERSION,
            name: meta.name,
            created: super::manifest::utc_now_iso(),
            cassette_version: crate::VERSION.to_string(),
            git_commit: crate::GIT_COMMIT.to_string(),
            spec: self.spec.clone(),
            counts,
            stats: stats.finish(),
            episodes,
            recipe: meta.recipe,
            recipe_text: meta.recipe_text,
            seeds: meta.seeds,
            assets: meta.assets,
            parents: Vec::new(),
            extra: meta.extra,
        };
        manifest.write(&self.dir)?;
        Ok(manifest)
    }

    fn tally_written(spec: &DatasetSpec, written: BTreeMap<u64, Written>) -> (Counts, StatsAccum, Vec<EpisodeEntry>) {
        let mut counts = Counts::default();
        let mut stats = StatsAccum::new(spec);
        let mut episodes = Vec::with_capacity(written.len());
        for (_, w) in written {
            for (entry, s) in w.entries.into_iter().zip(&w.stats) {
                counts.episodes += 1;
                counts.transitions += entry.rows;
                counts.terminals += u64::from(entry.terminal);
                counts.timeouts += u64::from(entry.timeout);
                stats.merge(s);
                episodes.push(entry);
            }
            counts.perturbed += w.perturbed;
            counts.bytes += w.bytes;
        }
        (counts, stats, episodes)
    }

    /// Reads every part on disk (from this run and earlier ones) one at a time.
    fn tally_parts(&self, parts: &[PathBuf]) -> Result<(Counts, StatsAccum, Vec<EpisodeEntry>)> {
        let mut counts = Counts::default();
        let mut stats = StatsAccum::new(&self.spec);
        let mut seen: BTreeMap<u64, String> = BTreeMap::new();
        let mut episodes = Vec::new();
        for part in parts {
            let rel = format!("{DATA_DIR}/{}", part.file_name().and_then(|n| n.to_str()).unwrap_or_default());
            for ep in read_part(part, &self.spec)? {
                if let Some(first) = seen.insert(ep.episode_id, rel.clone()) {
                    return Err(Error::invalid(
                        part,
                        "episode_id",
                        format!("episode {} is also in {first}", ep.episode_id),
                    ));
                }
                let (terminal, timeout) = (ep.terminals.last() == Some(&true), ep.timeouts.last() == Some(&true));
                counts.episodes += 1;
                counts.transitions += ep.len() as u64;
                counts.terminals += u64::from(terminal);
                counts.timeouts += u64::from(timeout);
                counts.perturbed += ep.perturbed.iter().filter(|&&p| p).count() as u64;
                stats.merge(&StatsAccum::of_episode(&self.spec, &ep));
                episodes.push(EpisodeEntry {
                    episode_id: ep.episode_id,
                    part: rel.clone(),
                    rows: ep.len() as u64,
                    terminal,
                    timeout,
                });
            }
            counts.bytes += fs::metadata(part).at(part)?.len();
        }
        Ok((counts, stats, episodes))
    }
}

/// Specs Parquet can store and readers can trust.
fn check_spec(dir: &Path, spec: &DatasetSpec) -> Result<()> {
    if spec.obs_dim() == 0 || spec.act_dim() == 0 {
        return Err(Error::invalid(dir, "spec", "observations and actions need at least one dimension each"));
    }
    if spec.reward_terms.is_empty() {
        return Err(Error::invalid(
            dir,
            "spec.reward_terms",
            "is empty; Parquet cannot store an empty struct, name at least one term",
        ));
    }
    let unique: BTreeSet<_> = spec.reward_terms.iter().collect();
    if unique.len() != spec.reward_terms.len() {
        return Err(Error::invalid(dir, "spec.reward_terms", "has a duplicate name"));
    }
    Ok(())
}

/// The writer's Arrow schema and Parquet properties. The schema version and spec go into the
/// Parquet key-value metadata and into the Arrow schema metadata (what pyarrow shows as
/// `schema.metadata`).
fn writer_setup(dir: &Path, spec: &DatasetSpec, opts: ParquetOptions) -> Result<(SchemaRef, WriterProperties)> {
    let level = ZstdLevel::try_new(opts.zstd_level).map_err(|e| Error::invalid(dir, "zstd level", e.to_string()))?;
    let spec_json = serde_json::to_string(spec).map_err(|e| Error::invalid(dir, "spec", e.to_string()))?;
    let meta = [(META_SCHEMA_VERSION.to_string(), SCHEMA_VERSION.to_string()), (META_SPEC.to_string(), spec_json)];
    let schema = Arc::new(Schema::new_with_metadata(
        arrow_schema(spec).fields().clone(),
        meta.iter().cloned().collect::<std::collections::HashMap<String, String>>(),
    ));
    let props = WriterProperties::builder()
        .set_compression(Compression::ZSTD(level))
        // Dictionaries do not help float columns; they do for the repeated `source` string.
        .set_dictionary_enabled(false)
        .set_column_dictionary_enabled(ColumnPath::from(col::SOURCE), true)
        // Min/max per column chunk is what readers prune by; per-page statistics over every list
        // element cost encoding time and buy nothing for whole-episode reads.
        .set_statistics_enabled(EnabledStatistics::Chunk);
    // Byte-stream split stores each float's bytes in separate streams (all exponents together):
    // zstd then compresses the exponents well and passes over the noisy mantissa bytes quickly,
    // which measured ~20% less CPU per import and ~10% smaller files than PLAIN. pyarrow,
    // polars and DuckDB read it.
    let mut props = props;
    for leaf in float_leaves(&schema) {
        // Min/max over all elements of a vector column prunes nothing; skip computing it.
        let vector = leaf.iter().any(|p| p == "list");
        let path = ColumnPath::from(leaf);
        props = props.set_column_encoding(path.clone(), Encoding::BYTE_STREAM_SPLIT);
        if vector {
            props = props.set_column_statistics_enabled(path, EnabledStatistics::None);
        }
    }
    let props =
        props.set_key_value_metadata(Some(meta.into_iter().map(|(k, v)| KeyValue::new(k, v)).collect())).build();
    Ok((schema, props))
}

/// Parquet leaf paths of every f32/f64 column: scalars, fixed-size vectors (`name.list.item`)
/// and struct members (`reward_terms.<term>`).
fn float_leaves(schema: &Schema) -> Vec<Vec<String>> {
    fn walk(path: Vec<String>, dt: &DataType, out: &mut Vec<Vec<String>>) {
        match dt {
            DataType::Float32 | DataType::Float64 => out.push(path),
            DataType::FixedSizeList(item, _) | DataType::List(item) => {
                walk([path, vec!["list".into(), item.name().clone()]].concat(), item.data_type(), out)
            }
            DataType::Struct(fields) => {
                for f in fields {
                    walk([path.clone(), vec![f.name().clone()]].concat(), f.data_type(), out);
                }
            }
            _ => {}
        }
    }
    let mut out = vec![];
    for f in schema.fields() {
        walk(vec![f.name().clone()], f.data_type(), &mut out);
    }
    out
}

/// For `Resume`: checks the manifest (if any) agrees with `spec`, deletes leftover temp files, and
/// sorts the parts into complete ones and damaged ones. A part of another spec is an error.
fn scan_for_resume(dir: &Path, spec: &DatasetSpec) -> Result<(BTreeSet<u64>, Vec<DamagedPart>)> {
    if dir.join(MANIFEST_FILE).exists() {
        let old = Manifest::read(dir)?;
        if let Some(field) = spec_difference(&old.spec, spec) {
            return Err(Error::stale(
                Manifest::path(dir),
                format!("spec.{field}"),
                "differs from the spec of this run",
            ));
        }
    }
    for d in [dir.to_path_buf(), dir.join(DATA_DIR)] {
        if !d.is_dir() {
            continue;
        }
        for entry in fs::read_dir(&d).at(&d)? {
            let p = entry.at(&d)?.path();
            if p.extension().is_some_and(|e| e == "tmp") {
                fs::remove_file(&p).at(&p)?;
            }
        }
    }
    let (mut finished, mut damaged) = (BTreeSet::new(), Vec::new());
    for part in list_parts(dir)? {
        match super::reader::guarded(&part, || check_part(&part, spec)) {
            Ok(id) => {
                finished.insert(id);
            }
            Err(e @ Error::Invalid { .. }) => return Err(e),
            Err(e) => damaged.push(DamagedPart { path: part, reason: e.to_string() }),
        }
    }
    Ok((finished, damaged))
}

/// Opens a part and reads only its `episode_id` column: it must hold exactly the episode its name says.
fn check_part(path: &Path, spec: &DatasetSpec) -> Result<u64> {
    let builder = open_part(path, spec)?;
    let want = part_number(path).ok_or_else(|| Error::invalid(path, "file name", "is not part-NNNNN.parquet"))?;
    let id_col = builder.schema().index_of(col::EPISODE_ID).map_err(|_| Error::missing(path, col::EPISODE_ID, ""))?;
    let mask = ProjectionMask::roots(builder.parquet_schema(), [id_col]);
    let reader =
        builder.with_projection(mask).build().map_err(|source| Error::Parquet { path: path.to_path_buf(), source })?;
    let expected = super::schema::arrow_schema(spec);
    let mut rows = 0;
    for batch in reader {
        let batch = batch.map_err(|source| Error::Arrow { path: path.to_path_buf(), source })?;
        let batch = super::batch::conform(&batch, &expected, path)?;
        let ids =
            batch.column(0).as_any().downcast_ref::<UInt64Array>().map(|a| a.values().to_vec()).unwrap_or_default();
        // A part holds one episode, or a run's consecutive episodes (ids rising), named by its first.
        let mut prev = if rows == 0 { None } else { Some(want) };
        for &id in &ids {
            if prev.map_or(id != want, |p| id < p) {
                return Err(Error::invalid(
                    path,
                    col::EPISODE_ID,
                    format!("holds episode {id}, but the file name says {want}"),
                ));
            }
            prev = Some(id);
        }
        rows += batch.num_rows();
    }
    if rows == 0 {
        return Err(Error::invalid(path, "rows", "part is empty"));
    }
    Ok(want)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::reader::{Dataset, read_part};
    use crate::dataset::synthetic::{synthetic_episode, synthetic_spec};
    use crate::record::Episode;

    fn episodes(spec: &DatasetSpec, ids: impl IntoIterator<Item = u64>) -> Vec<Episode> {
        ids.into_iter().map(|id| synthetic_episode(spec, id, 20 + 7 * id as usize)).collect()
    }

    fn meta() -> ManifestMeta {
        ManifestMeta { name: "test".into(), recipe_text: "x = 1\n".into(), ..Default::default() }
    }

    #[test]
    fn writer_is_send_and_sync() {
        fn check<T: Send + Sync>() {}
        check::<DatasetWriter>();
    }

    #[test]
    fn round_trip_from_two_threads() {
        let dir = tempfile::tempdir().unwrap();
        let spec = synthetic_spec(49, 10, true);
        let eps = episodes(&spec, 0..6);
        let w = DatasetWriter::create(dir.path(), spec.clone(), WriteMode::New).unwrap();
        std::thread::scope(|s| {
            for half in eps.chunks(3) {
                let w = &w;
                s.spawn(move || {
                    for ep in half {
                        let sum = w.write_episode(ep).unwrap();
                        assert_eq!((sum.episode_id, sum.rows), (ep.episode_id, ep.len()));
                        assert!(sum.bytes > 0);
                    }
                });
            }
        });
        let m = w.finish(meta()).unwrap();
        assert_eq!(m.counts.episodes, 6);
        assert_eq!(m.counts.transitions, eps.iter().map(|e| e.len() as u64).sum::<u64>());
        assert_eq!((m.counts.terminals, m.counts.timeouts), (3, 3));
        assert_eq!(m.episodes.iter().map(|e| e.episode_id).collect::<Vec<_>>(), (0..6).collect::<Vec<_>>());
        assert_eq!(m.episodes[2].part, "data/part-00002.parquet");
        // Stats agree with a direct computation.
        let speeds: Vec<f64> = eps.iter().flat_map(|e| e.command_speed.iter().map(|&x| f64::from(x))).collect();
        let mean = speeds.iter().sum::<f64>() / speeds.len() as f64;
        assert!((m.stats.command_speed.mean - mean).abs() < 1e-9);
        assert_eq!(m.stats.observations.mean.len(), 49);
        assert_eq!(m.stats.reward_terms.len(), 3);

        let ds = Dataset::open(dir.path()).unwrap();
        assert_eq!(ds.manifest, m);
        let back: Vec<Episode> = ds.episodes().collect::<Result<_>>().unwrap();
        assert_eq!(back, eps);
        // A manifest survives its own JSON.
        let text = fs::read_to_string(dir.path().join(MANIFEST_FILE)).unwrap();
        assert!(text.contains("\n  \"schema_version\": 1,"), "pretty JSON");
    }

    #[test]
    fn new_refuses_a_non_empty_dir_and_force_wipes_a_dataset() {
        let dir = tempfile::tempdir().unwrap();
        let spec = synthetic_spec(5, 2, false);
        let w = DatasetWriter::create(dir.path(), spec.clone(), WriteMode::New).unwrap();
        for ep in episodes(&spec, 0..2) {
            w.write_episode(&ep).unwrap();
        }
        w.finish(meta()).unwrap();
        let err = DatasetWriter::create(dir.path(), spec.clone(), WriteMode::New).unwrap_err();
        assert!(matches!(err, Error::OutputExists { .. }), "{err}");

        let w = DatasetWriter::create(dir.path(), spec.clone(), WriteMode::Force).unwrap();
        assert!(w.finished_episodes().is_empty());
        assert!(list_parts(dir.path()).unwrap().is_empty());
        assert!(!dir.path().join(MANIFEST_FILE).exists());

        // A directory that is not a dataset is never deleted.
        let other = tempfile::tempdir().unwrap();
        fs::write(other.path().join("notes.txt"), "keep me").unwrap();
        let err = DatasetWriter::create(other.path(), spec, WriteMode::Force).unwrap_err();
        assert!(matches!(err, Error::NotOurs { .. }), "{err}");
        assert!(other.path().join("notes.txt").exists());
    }

    #[test]
    fn finish_from_records_equals_finish_from_reading_back() {
        let dir = tempfile::tempdir().unwrap();
        let spec = synthetic_spec(8, 3, true);
        let w = DatasetWriter::create(dir.path(), spec.clone(), WriteMode::New).unwrap();
        let eps = episodes(&spec, 0..6);
        std::thread::scope(|s| {
            for half in eps.chunks(3) {
                let w = &w;
                s.spawn(move || half.iter().for_each(|ep| assert!(w.write_episode(ep).unwrap().rows > 0)));
            }
        });
        let fast = w.finish(meta()).unwrap();
        // Resuming with every part complete writes nothing, so finish reads every part back.
        let w = DatasetWriter::create(dir.path(), spec, WriteMode::Resume).unwrap();
        assert_eq!(w.finished_episodes().len(), 6);
        let slow = w.finish(meta()).unwrap();
        assert_eq!((&fast.counts, &fast.stats, &fast.episodes), (&slow.counts, &slow.stats, &slow.episodes));
        assert_eq!(fast.counts.transitions, (0..6).map(|id| 20 + 7 * id).sum::<u64>());
    }

    #[test]
    fn resume_keeps_complete_parts_and_reports_damaged_ones() {
        let dir = tempfile::tempdir().unwrap();
        let spec = synthetic_spec(8, 3, false);
        let eps = episodes(&spec, 0..4);
        let w = DatasetWriter::create(dir.path(), spec.clone(), WriteMode::New).unwrap();
        for ep in &eps {
            w.write_episode(ep).unwrap();
        }
        drop(w); // a crash before finish
        let leftover = dir.path().join("data/part-00004.parquet.tmp");
        fs::write(&leftover, b"half a part").unwrap();
        let p2 = part_path(dir.path(), 2);
        let bytes = fs::read(&p2).unwrap();
        fs::write(&p2, &bytes[..bytes.len() / 2]).unwrap();

        let w = DatasetWriter::create(dir.path(), spec.clone(), WriteMode::Resume).unwrap();
        assert_eq!(w.finished_episodes(), BTreeSet::from([0, 1, 3]));
        assert!(!leftover.exists(), "leftover temp file is deleted");
        let damaged = w.damaged_parts();
        assert_eq!(damaged.len(), 1);
        assert_eq!(damaged[0].path, p2);
        assert!(damaged[0].reason.contains("part-00002.parquet"), "{}", damaged[0].reason);
        let err = w.write_episode(&eps[0]).unwrap_err();
        assert!(err.to_string().contains("already complete"), "{err}");
        w.write_episode(&eps[2]).unwrap();
        let extra = synthetic_episode(&spec, 4, 9);
        w.write_episode(&extra).unwrap();
        assert!(w.write_episode(&extra).unwrap_err().to_string().contains("already written"));
        let m = w.finish(meta()).unwrap();
        assert_eq!(m.counts.episodes, 5);
        assert_eq!(read_part(&p2, &spec).unwrap(), vec![eps[2].clone()]);

        // Resuming with another spec is refused, naming the field.
        let err = DatasetWriter::create(dir.path(), synthetic_spec(9, 3, false), WriteMode::Resume).unwrap_err();
        assert!(err.to_string().contains("spec.observation_layout"), "{err}");
    }

    #[test]
    fn truncated_part_fails_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let spec = synthetic_spec(8, 3, false);
        let w = DatasetWriter::create(dir.path(), spec.clone(), WriteMode::New).unwrap();
        for ep in episodes(&spec, 0..3) {
            w.write_episode(&ep).unwrap();
        }
        w.finish(meta()).unwrap();
        let p1 = part_path(dir.path(), 1);
        let len = fs::metadata(&p1).unwrap().len();
        fs::OpenOptions::new().write(true).open(&p1).unwrap().set_len(len - 10).unwrap();
        let msg = read_part(&p1, &spec).unwrap_err().to_string();
        assert!(msg.contains("part-00001.parquet") && msg.contains("parquet:"), "{msg}");
        // The streaming reader reports it and goes on.
        let ds = Dataset::open(dir.path()).unwrap();
        let got: Vec<_> = ds.episodes().collect();
        assert_eq!(got.len(), 3);
        assert!(got[0].is_ok() && got[1].is_err() && got[2].is_ok());
    }

    #[test]
    fn part_of_another_spec_names_the_column() {
        let dir = tempfile::tempdir().unwrap();
        let spec = synthetic_spec(8, 3, false);
        let w = DatasetWriter::create(dir.path(), spec.clone(), WriteMode::New).unwrap();
        w.write_episode(&synthetic_episode(&spec, 0, 5)).unwrap();
        let mut other = spec.clone();
        other.actions.pop();
        let msg = read_part(&part_path(dir.path(), 0), &other).unwrap_err().to_string();
        assert!(msg.contains("part-00000.parquet: actions:"), "{msg}");
        let mut renamed = spec.clone();
        renamed.observations[0].unit = "m".into();
        let msg = read_part(&part_path(dir.path(), 0), &renamed).unwrap_err().to_string();
        assert!(msg.contains("cassette.spec.observations"), "{msg}");
    }

    #[test]
    fn bad_episode_shape_is_rejected_naming_the_field() {
        let dir = tempfile::tempdir().unwrap();
        let spec = synthetic_spec(8, 3, false);
        let w = DatasetWriter::create(dir.path(), spec.clone(), WriteMode::New).unwrap();
        let mut ep = synthetic_episode(&spec, 0, 5);
        ep.actions.pop();
        let msg = w.write_episode(&ep).unwrap_err().to_string();
        assert!(msg.contains("episode 0: actions") && msg.contains("5 rows x 3 = 15"), "{msg}");
        assert!(list_parts(dir.path()).unwrap().is_empty());
        ep.actions.push(0.0);
        w.write_episode(&ep).unwrap(); // the failed id was released
    }
}
