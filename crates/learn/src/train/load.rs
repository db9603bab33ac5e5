//! Dataset on disk → replay buffer, fast: only the five columns a learner needs are decoded
//! (Parquet projection), straight from Arrow's value buffers into the contiguous f32 arrays, with
//! the part files read on parallel threads and appended in episode order.
use std::path::{Path, PathBuf};

use arrow_array::{Array, BooleanArray, FixedSizeListArray, Float32Array, RecordBatch, UInt32Array, UInt64Array};
use parquet::arrow::ProjectionMask;

use crate::train::buffer::{Columns, ReplayBuffer};
use cassette_data::dataset::batch::{RowOrder, conform};
use cassette_data::dataset::reader::{check_listed, guarded, open_part, open_part_from};
use cassette_data::dataset::schema::arrow_schema;
use cassette_data::dataset::schema::col;
use cassette_data::dataset::{Dataset, DatasetSpec};
use cassette_data::error::{Error, Result};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::file::reader::ChunkReader;

/// The columns read, in this order (`step` only for the row-order check).
const COLUMNS: [&str; 7] =
    [col::EPISODE_ID, col::STEP, col::OBSERVATIONS, col::ACTIONS, col::NEXT_OBSERVATIONS, col::REWARDS, col::TERMINALS];

impl ReplayBuffer {
    /// Loads every transition of `ds` using up to `threads` reader threads.
    pub fn from_dataset(ds: &Dataset, threads: usize) -> Result<ReplayBuffer> {
        let spec = &ds.manifest.spec;
        // The parts must be the manifest's, each with the episodes and rows it promises.
        let parts = ds.listed_parts()?;
        let threads = threads.clamp(1, parts.len().max(1));
        let chunk = parts.len().div_ceil(threads).max(1);
        let loaded: Vec<Result<Columns>> = std::thread::scope(|s| {
            let handles: Vec<_> = parts.chunks(chunk).map(|paths| s.spawn(move || read_parts(paths, spec))).collect();
            handles
                .into_iter()
                .map(|h| {
                    h.join()
                        .unwrap_or_else(|_| Err(Error::WorkerPanicked { path: ds.dir.clone(), what: "part reader" }))
                })
                .collect()
        });
        let mut loaded = loaded.into_iter();
        let mut all = loaded.next().unwrap_or_else(|| Ok(Columns::new(spec.obs_dim(), spec.act_dim())))?;
        for c in loaded {
            all.append(c?);
        }
        all.finish().map_err(|e| e.in_dataset(&ds.dir))
    }

    /// Loads one part held in memory through the same projection and decoder (`name` is what
    /// errors call it): for fuzzing the loader without a disk write per input.
    pub fn from_part_bytes(bytes: bytes::Bytes, name: &Path, spec: &DatasetSpec) -> Result<ReplayBuffer> {
        let mut c = Columns::new(spec.obs_dim(), spec.act_dim());
        guarded(name, || read_columns(open_part_from(bytes, name, spec)?, name, spec, &mut c))?;
        c.finish()
    }
}

fn read_parts(paths: &[(PathBuf, Vec<(u64, u64)>)], spec: &DatasetSpec) -> Result<Columns> {
    let mut c = Columns::new(spec.obs_dim(), spec.act_dim());
    for (p, want) in paths {
        let got = guarded(p, || read_part_columns(p, spec, &mut c))?;
        check_listed(p, got, want.clone())?;
    }
    Ok(c)
}

/// Appends a part's rows and returns the (episode, rows) it held.
fn read_part_columns(path: &Path, spec: &DatasetSpec, out: &mut Columns) -> Result<Vec<(u64, u64)>> {
    read_columns(open_part(path, spec)?, path, spec, out)
}

/// The learner's columns of one opened part appended to `out`; the (episode, rows) it held.
fn read_columns<R: ChunkReader + 'static>(
    builder: ParquetRecordBatchReaderBuilder<R>,
    path: &Path,
    spec: &DatasetSpec,
    out: &mut Columns,
) -> Result<Vec<(u64, u64)>> {
    let schema = builder.parquet_schema();
    let roots: Vec<usize> = COLUMNS
        .iter()
        .map(|name| builder.schema().index_of(name).map_err(|_| Error::missing(path, *name, "")))
        .collect::<Result<_>>()?;
    let mask = ProjectionMask::roots(schema, roots);
    let reader =
        builder.with_projection(mask).build().map_err(|source| Error::Parquet { path: path.to_path_buf(), source })?;
    let expected = arrow_schema(spec);
    let (mut held, mut order): (Vec<(u64, u64)>, RowOrder) = (Vec::new(), RowOrder::default());
    for batch in reader {
        let batch = batch.map_err(|source| Error::Arrow { path: path.to_path_buf(), source })?;
        let batch = conform(&batch, &expected, path)?;
        let ids = column::<UInt64Array>(path, &batch, col::EPISODE_ID)?.values();
        order.check(path, ids, column::<UInt32Array>(path, &batch, col::STEP)?.values())?;
        for &id in ids {
            match held.last_mut() {
                Some((last, rows)) if *last == id => *rows += 1,
                _ => held.push((id, 1)),
            }
        }
        append_batch(path, &batch, out)?;
    }
    Ok(held)
}

fn column<'a, T: 'static>(path: &Path, batch: &'a RecordBatch, name: &str) -> Result<&'a T> {
    batch
        .column_by_name(name)
        .and_then(|c| c.as_any().downcast_ref::<T>())
        .ok_or_else(|| Error::invalid(path, name, "column has an unexpected type"))
}

/// The f32 values of a fixed-size-list column, as one flat slice.
fn flat<'a>(path: &Path, batch: &'a RecordBatch, name: &str) -> Result<&'a [f32]> {
    let list: &FixedSizeListArray = column(path, batch, name)?;
    let values = list
        .values()
        .as_any()
        .downcast_ref::<Float32Array>()
        .ok_or_else(|| Error::invalid(path, name, "items are not float32"))?;
    let w = list.value_length() as usize;
    let start = list.offset() * w;
    Ok(&values.values()[start..start + list.len() * w])
}

fn append_batch(path: &Path, batch: &RecordBatch, out: &mut Columns) -> Result<()> {
    let ids: &UInt64Array = column(path, batch, col::EPISODE_ID)?;
    let rewards: &Float32Array = column(path, batch, col::REWARDS)?;
    let terminals: &BooleanArray = column(path, batch, col::TERMINALS)?;
    out.push_rows(
        ids.values(),
        flat(path, batch, col::OBSERVATIONS)?,
        flat(path, batch, col::NEXT_OBSERVATIONS)?,
        flat(path, batch, col::ACTIONS)?,
        rewards.values(),
        terminals.values().iter(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use cassette_data::dataset::synthetic::{synthetic_episode, synthetic_spec};
    use cassette_data::dataset::{DatasetWriter, ManifestMeta, WriteMode};

    #[test]
    fn projected_load_equals_the_episode_path() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("ds");
        let spec = synthetic_spec(5, 2, true);
        let w = DatasetWriter::create(&path, spec.clone(), WriteMode::New).unwrap();
        for id in 0..7 {
            let mut ep = synthetic_episode(&spec, id, 30 + id as usize);
            if id == 3 {
                *ep.terminals.last_mut().unwrap() = true;
                *ep.timeouts.last_mut().unwrap() = false;
            }
            w.write_episode(&ep).unwrap();
        }
        w.finish(ManifestMeta { name: "t".into(), ..Default::default() }).unwrap();
        let ds = Dataset::open(&path).unwrap();
        let slow = ReplayBuffer::from_results(5, 2, ds.episodes()).unwrap();
        for threads in [1, 2, 3] {
            let fast = ReplayBuffer::from_dataset(&ds, threads).unwrap();
            assert_eq!(fast.obs, slow.obs);
            assert_eq!(fast.next_obs, slow.next_obs);
            assert_eq!(fast.act, slow.act);
            assert_eq!(fast.reward, slow.reward);
            assert_eq!(fast.not_done, slow.not_done);
            assert_eq!(fast.normalizer.mean, slow.normalizer.mean);
        }
        assert!(slow.not_done.contains(&0.0), "a terminal row masks bootstrapping");
    }

    #[test]
    fn nan_is_reported_with_its_episode() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("ds");
        let spec = synthetic_spec(3, 1, false);
        let w = DatasetWriter::create(&path, spec.clone(), WriteMode::New).unwrap();
        let mut ep = synthetic_episode(&spec, 4, 10);
        ep.actions[6] = f32::NAN;
        w.write_episode(&ep).unwrap();
        w.finish(ManifestMeta { name: "t".into(), ..Default::default() }).unwrap();
        let e = ReplayBuffer::from_dataset(&Dataset::open(&path).unwrap(), 2).unwrap_err();
        assert!(e.to_string().contains("actions") && e.to_string().contains("episode 4"), "{e}");
    }
}
