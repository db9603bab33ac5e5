//! Minari's Arrow and Parquet storage (`data_format` "arrow" or "parquet" in metadata.json): one
//! folder per episode, `data/<id>/part-0.arrow` (Arrow IPC file) or `part-0.parquet`, with T+1 rows:
//! `observations` has all T+1, while `actions`, `rewards`, `terminations` and `truncations` carry
//! one padding row at the end. Box spaces are fixed-size lists (f32 or f64). Infos are not imported.
use std::fs::File;
use std::path::{Path, PathBuf};

use arrow_array::{Array, ArrayRef, BooleanArray, FixedSizeListArray, Float32Array, Float64Array, RecordBatch};
use arrow_schema::DataType;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;

use super::infos;
use crate::error::{Error, Result};

/// One episode as Minari stores it: T+1 observations, T actions / rewards / flags. Made by the
/// readers of both storages (HDF5 in `minari`, Arrow/Parquet here).
pub(crate) struct RawEpisode {
    pub index: u64,
    pub observations: Vec<f32>,
    pub actions: Vec<f32>,
    pub rewards: Vec<f32>,
    pub terminations: Vec<bool>,
    pub truncations: Vec<bool>,
    pub extras: infos::Extras,
}

/// The episode files of one dataset, read in episode order.
pub(crate) struct Columnar {
    files: std::vec::IntoIter<(u64, PathBuf)>,
    first: Option<PathBuf>,
    parquet: bool,
}

/// Lists `data/<id>/part-*.{arrow,parquet}` (numeric ids, ascending).
pub(crate) fn open(data: &Path, format: &str) -> Result<Columnar> {
    let parquet = format == "parquet";
    let ext = if parquet { "parquet" } else { "arrow" };
    let mut files = vec![];
    let entries = std::fs::read_dir(data)
        .map_err(|e| Error::invalid(data, "data", format!("cannot list the episode folders: {e}")))?;
    for entry in entries.flatten() {
        let Some(id) = entry.file_name().to_str().and_then(|n| n.parse::<u64>().ok()) else { continue };
        let mut parts: Vec<PathBuf> = std::fs::read_dir(entry.path())
            .map_err(|e| Error::invalid(entry.path(), "episode folder", e.to_string()))?
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == ext))
            .collect();
        parts.sort();
        match parts.as_slice() {
            [one] => files.push((id, one.clone())),
            [] => {
                return Err(Error::missing(
                    entry.path(),
                    format!("part-0.{ext}"),
                    format!("data_format {format:?} stores each episode in one .{ext} file"),
                ));
            }
            _ => {
                return Err(Error::invalid(
                    entry.path(),
                    "parts",
                    format!("holds {} .{ext} files; cassette reads episodes written as one file", parts.len()),
                ));
            }
        }
    }
    files.sort();
    if files.is_empty() {
        return Err(Error::missing(
            data,
            "data/0",
            format!("a Minari {format} dataset has one folder per episode under data/"),
        ));
    }
    Ok(Columnar { first: Some(files[0].1.clone()), files: files.into_iter(), parquet })
}

impl Columnar {
    /// (observation width, action width) of the first episode.
    pub fn first_dims(&self) -> Result<(usize, usize)> {
        let path = self.first.as_deref().expect("open() found an episode");
        let batch = read_file(path, self.parquet)?;
        Ok((vector(path, &batch, "observations")?.1, vector(path, &batch, "actions")?.1))
    }

    fn episode(&self, index: u64, path: &Path) -> Result<RawEpisode> {
        let b = read_file(path, self.parquet)?;
        let (observations, od) = vector(path, &b, "observations")?;
        let rows = b.num_rows();
        if rows < 2 {
            return Err(Error::invalid(path, "observations", format!("has {rows} rows; an episode needs T+1 ≥ 2")));
        }
        let t = rows - 1;
        let (mut actions, ad) = vector(path, &b, "actions")?;
        actions.truncate(t * ad);
        let mut rewards = floats(path, &b, "rewards")?;
        rewards.truncate(t);
        let flags = |name| -> Result<Vec<bool>> {
            let a = column(path, &b, name)?;
            let a = a
                .as_any()
                .downcast_ref::<BooleanArray>()
                .ok_or_else(|| Error::wrong_type(path, name, a.data_type(), "bool"))?;
            Ok((0..t).map(|i| a.is_valid(i) && a.value(i)).collect())
        };
        let (terminations, truncations) = (flags("terminations")?, flags("truncations")?);
        debug_assert_eq!(observations.len(), rows * od);
        Ok(RawEpisode { index, observations, actions, rewards, terminations, truncations, extras: Default::default() })
    }
}

impl Iterator for Columnar {
    type Item = Result<RawEpisode>;
    fn next(&mut self) -> Option<Self::Item> {
        let (index, path) = self.files.next()?;
        Some(self.episode(index, &path))
    }
}

/// The whole file as one batch.
fn read_file(path: &Path, parquet: bool) -> Result<RecordBatch> {
    let file = File::open(path).map_err(|e| Error::invalid(path, "file", e.to_string()))?;
    let bad = |e: String| Error::invalid(path, "file", e);
    let (schema, batches) = if parquet {
        let b = ParquetRecordBatchReaderBuilder::try_new(file).map_err(|e| bad(e.to_string()))?;
        let schema = b.schema().clone();
        let batches: Vec<RecordBatch> = b
            .build()
            .map_err(|e| bad(e.to_string()))?
            .collect::<std::result::Result<_, _>>()
            .map_err(|e| bad(e.to_string()))?;
        (schema, batches)
    } else {
        let r = arrow_ipc::reader::FileReader::try_new(file, None)
            .map_err(|e| bad(format!("not an Arrow IPC file: {e}")))?;
        let schema = r.schema();
        let batches: Vec<RecordBatch> = r.collect::<std::result::Result<_, _>>().map_err(|e| bad(e.to_string()))?;
        (schema, batches)
    };
    arrow_select::concat::concat_batches(&schema, &batches).map_err(|e| bad(e.to_string()))
}

fn column<'a>(path: &Path, b: &'a RecordBatch, name: &str) -> Result<&'a ArrayRef> {
    b.column_by_name(name).ok_or_else(|| {
        Error::missing(path, name, "a Minari episode has observations, actions, rewards, terminations and truncations")
    })
}

/// A Box-space column as flat f32 values and its width.
fn vector(path: &Path, b: &RecordBatch, name: &str) -> Result<(Vec<f32>, usize)> {
    let a = column(path, b, name)?;
    let Some(list) = a.as_any().downcast_ref::<FixedSizeListArray>() else {
        let why = match a.data_type() {
            DataType::Struct(_) => "is a Dict/Tuple space (a struct column); cassette imports Box spaces",
            DataType::Binary | DataType::LargeBinary => "holds encoded images; cassette imports Box spaces of numbers",
            _ => "is not a Box space (fixed-size list of floats)",
        };
        return Err(Error::invalid(path, name, format!("{why}; found {}", a.data_type())));
    };
    let w = list.value_length() as usize;
    if w == 0 || w > super::hdf5_io::MAX_WIDTH {
        return Err(Error::invalid(
            path,
            name,
            format!("has {w} values per row; cassette reads 1 to {}", super::hdf5_io::MAX_WIDTH),
        ));
    }
    let values = list.values().slice(list.offset() * w, list.len() * w);
    Ok((to_f32(path, name, &values)?, w))
}

fn floats(path: &Path, b: &RecordBatch, name: &str) -> Result<Vec<f32>> {
    to_f32(path, name, column(path, b, name)?)
}

fn to_f32(path: &Path, name: &str, a: &ArrayRef) -> Result<Vec<f32>> {
    if let Some(x) = a.as_any().downcast_ref::<Float32Array>() {
        Ok(x.values().to_vec())
    } else if let Some(x) = a.as_any().downcast_ref::<Float64Array>() {
        Ok(x.values().iter().map(|&v| v as f32).collect())
    } else {
        Err(Error::invalid(path, name, format!("has {} values; cassette reads float32 or float64", a.data_type())))
    }
}
