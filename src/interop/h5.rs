//! Small HDF5 helpers shared by the D4RL and Minari code: chunk-aligned appends into resizable,
//! gzip-compressed datasets (memory: one chunk per column), row-range reads, tolerant flag reads,
//! and string/number metadata.
use std::path::{Path, PathBuf};

use hdf5::types::{TypeDescriptor, VarLenUnicode};
use hdf5::{Dataset, Group, H5Type};
use ndarray::{ArrayView1, ArrayView2};

use crate::error::{Error, Result};

/// Target bytes per chunk: big enough for gzip to work well, small enough for HDF5's 1 MiB chunk cache.
const CHUNK_BYTES: usize = 256 * 1024;

/// Rows per chunk for rows of `row_bytes` bytes.
pub fn chunk_rows(row_bytes: usize) -> usize {
    (CHUNK_BYTES / row_bytes.max(1)).clamp(256, 65_536)
}

/// A growing `(N,)` or `(N, width)` dataset. Rows are buffered until a whole chunk is ready, so every
/// chunk is compressed exactly once (appending partial chunks would make HDF5 re-read and re-compress them).
pub struct Appender<T: H5Type + Copy> {
    ds: Dataset,
    width: Option<usize>,
    chunk: usize,
    buf: Vec<T>,
    rows: usize,
    path: PathBuf,
}

impl<T: H5Type + Copy> Appender<T> {
    /// `width` None makes a 1-D dataset. `gzip` None writes it uncompressed.
    pub fn new(group: &Group, name: &str, width: Option<usize>, gzip: Option<u8>, path: &Path) -> Result<Self> {
        let w = width.unwrap_or(1);
        let chunk = chunk_rows(w * size_of::<T>());
        let h5 = |e| Error::hdf5(path, e);
        let b = group.new_dataset::<T>();
        let b = match gzip {
            Some(level) => b.deflate(level),
            None => b,
        };
        let ds = match width {
            None => b.chunk(chunk).shape(0..).create(name),
            Some(w) => b.chunk((chunk, w)).shape((0.., w)).create(name),
        }
        .map_err(h5)?;
        Ok(Appender { ds, width, chunk, buf: Vec::with_capacity(chunk * w), rows: 0, path: path.to_path_buf() })
    }

    /// Appends rows (flat, row-major). Whole chunks go to disk at once.
    pub fn push(&mut self, flat: &[T]) -> Result<()> {
        let w = self.width.unwrap_or(1);
        let mut rest = flat;
        while !rest.is_empty() {
            let room = self.chunk * w - self.buf.len();
            let (now, later) = rest.split_at(room.min(rest.len()));
            self.buf.extend_from_slice(now);
            rest = later;
            if self.buf.len() == self.chunk * w {
                self.flush()?;
            }
        }
        Ok(())
    }

    fn flush(&mut self) -> Result<()> {
        let w = self.width.unwrap_or(1);
        let n = self.buf.len() / w;
        if n == 0 {
            return Ok(());
        }
        let h5 = |e| Error::hdf5(&self.path, e);
        let (start, end) = (self.rows, self.rows + n);
        match self.width {
            None => {
                self.ds.resize(end).map_err(h5)?;
                self.ds.write_slice(ArrayView1::from(&self.buf[..]), start..end).map_err(h5)?;
            }
            Some(w) => {
                self.ds.resize((end, w)).map_err(h5)?;
                let view = ArrayView2::from_shape((n, w), &self.buf[..]).map_err(|e| Error::Other(e.to_string()))?;
                self.ds.write_slice(view, (start..end, ..)).map_err(h5)?;
            }
        }
        self.rows = end;
        self.buf.clear();
        Ok(())
    }

    /// Writes the last partial chunk; returns the row count.
    pub fn finish(mut self) -> Result<usize> {
        self.flush()?;
        Ok(self.rows)
    }
}

/// A fixed-shape, gzip-compressed dataset written in one call (Minari's per-episode arrays).
pub fn write_array<T: H5Type + Copy>(group: &Group, name: &str, flat: &[T], width: Option<usize>, gzip: u8, path: &Path) -> Result<()> {
    let h5 = |e| Error::hdf5(path, e);
    let w = width.unwrap_or(1);
    let n = flat.len() / w;
    let chunk = chunk_rows(w * size_of::<T>()).min(n.max(1));
    let b = group.new_dataset::<T>().deflate(gzip);
    match width {
        None => b.chunk(chunk).shape(n).create(name).map_err(h5)?.write(ArrayView1::from(flat)).map_err(h5),
        Some(w) => {
            let view = ArrayView2::from_shape((n, w), flat).map_err(|e| Error::Other(e.to_string()))?;
            b.chunk((chunk, w)).shape((n, w)).create(name).map_err(h5)?.write(view).map_err(h5)
        }
    }
}

pub fn write_str(group: &Group, name: &str, value: &str, path: &Path) -> Result<()> {
    let v: VarLenUnicode = value.parse().map_err(|e| Error::invalid(path, name, format!("{e:?}")))?;
    group.new_dataset::<VarLenUnicode>().create(name).and_then(|d| d.write_scalar(&v)).map_err(|e| Error::hdf5(path, e))
}

pub fn write_f64(group: &Group, name: &str, value: f64, path: &Path) -> Result<()> {
    group.new_dataset::<f64>().create(name).and_then(|d| d.write_scalar(&value)).map_err(|e| Error::hdf5(path, e))
}

/// A scalar string dataset (variable- or fixed-length, as h5py writes either).
pub fn read_str(group: &Group, name: &str) -> Option<String> {
    let ds = group.dataset(name).ok()?;
    if let Ok(s) = ds.read_scalar::<VarLenUnicode>() {
        return Some(s.as_str().to_string());
    }
    ds.read_scalar::<hdf5::types::VarLenAscii>().ok().map(|s| s.as_str().to_string())
}

pub fn read_f64(group: &Group, name: &str) -> Option<f64> {
    group.dataset(name).ok()?.read_scalar::<f64>().ok()
}

/// The dataset `name` or an error naming it as a missing required key.
pub fn require(group: &Group, name: &str, path: &Path, what_is_required: &str) -> Result<Dataset> {
    if !group.link_exists(name) {
        return Err(Error::invalid(path, name, format!("is missing; {what_is_required}")));
    }
    group.dataset(name).map_err(|_| Error::invalid(path, name, "is not a dataset (a group?); cassette reads array (Box) data only"))
}

/// `(rows, width)` of a 1-D or 2-D dataset; 1-D gives width 1, `(N, 1)` too.
pub fn rows_width(ds: &Dataset, key: &str, path: &Path) -> Result<(usize, usize)> {
    match ds.shape().as_slice() {
        [n] => Ok((*n, 1)),
        [n, w] => Ok((*n, *w)),
        other => Err(Error::invalid(path, key, format!("has shape {other:?}; expected (N,) or (N, dim)"))),
    }
}

/// Rows `start..end` of a 1-D or 2-D dataset, flat. Numeric types convert (e.g. f64 rewards to f32).
pub fn read_rows<T: H5Type>(ds: &Dataset, start: usize, end: usize, key: &str, path: &Path) -> Result<Vec<T>> {
    let err = |e: hdf5::Error| Error::invalid(path, key, format!("rows {start}..{end}: {e}"));
    let v = if ds.ndim() == 1 {
        ds.read_slice_1d::<T, _>(start..end).map_err(err)?.into_raw_vec_and_offset().0
    } else {
        ds.read_slice_2d::<T, _>((start..end, ..)).map_err(err)?.into_raw_vec_and_offset().0
    };
    Ok(v)
}

/// Flags stored as bool (h5py's enum), any integer or float (nonzero = true).
pub fn read_flags(ds: &Dataset, start: usize, end: usize, key: &str, path: &Path) -> Result<Vec<bool>> {
    let is_bool = matches!(ds.dtype().and_then(|t| t.to_descriptor()), Ok(TypeDescriptor::Boolean));
    if is_bool {
        read_rows::<bool>(ds, start, end, key, path)
    } else {
        Ok(read_rows::<f64>(ds, start, end, key, path)?.into_iter().map(|x| x != 0.0).collect())
    }
}
