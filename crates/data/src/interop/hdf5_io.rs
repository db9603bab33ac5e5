//! Small HDF5 helpers shared by the D4RL and Minari code: appends of whole chunks (`hdf5_deflate::Appender`),
//! row-range reads (`Column`, fast path in `gz`), tolerant flag reads, and string/number metadata.
use std::cell::RefCell;
use std::path::Path;

use hdf5::types::{TypeDescriptor, VarLenUnicode};
use hdf5::{Dataset, Group, H5Type};
use ndarray::{ArrayView1, ArrayView2};

use super::hdf5_deflate::{ChunkReader, Plain};
use crate::error::{Error, Result};

pub(crate) use super::hdf5_deflate::{Appender, chunk_rows};

/// A dataset read by row ranges: through `hdf5_deflate::ChunkReader` (stored chunks inflated by cassette) when
/// its layout allows, else through HDF5. Episodes are read in order, so each chunk is inflated once.
pub(crate) struct Column<T: Plain> {
    pub ds: Dataset,
    fast: RefCell<Option<ChunkReader<T>>>,
}

impl<T: Plain> Column<T> {
    pub fn new(ds: Dataset) -> Self {
        let fast = RefCell::new(ChunkReader::open(&ds));
        Column { ds, fast }
    }

    /// Rows `start..end`, flat. Numeric types convert on the HDF5 path (e.g. f64 rewards to f32).
    pub fn rows(&self, start: usize, end: usize, key: &str, path: &Path) -> Result<Vec<T>> {
        if let Some(v) = self.fast.borrow_mut().as_mut().and_then(|r| r.read(start, end)) {
            return Ok(v);
        }
        read_rows(&self.ds, start, end, key, path)
    }
}

impl Column<bool> {
    /// Flags stored as bool, any integer or float (nonzero = true).
    pub fn flags(&self, start: usize, end: usize, key: &str, path: &Path) -> Result<Vec<bool>> {
        if let Some(v) = self.fast.borrow_mut().as_mut().and_then(|r| r.read(start, end)) {
            return Ok(v);
        }
        read_flags(&self.ds, start, end, key, path)
    }
}

/// A fixed-shape, gzip-compressed dataset written in one call (Minari's per-episode arrays).
pub fn write_array<T: H5Type + Copy>(
    group: &Group,
    name: &str,
    flat: &[T],
    width: Option<usize>,
    gzip: u8,
    path: &Path,
) -> Result<()> {
    let h5 = |e| Error::hdf5(path, e);
    let w = width.unwrap_or(1);
    let n = flat.len() / w;
    let chunk = chunk_rows(w * size_of::<T>()).min(n.max(1));
    let b = group.new_dataset::<T>().deflate(gzip);
    match width {
        None => b.chunk(chunk).shape(n).create(name).map_err(h5)?.write(ArrayView1::from(flat)).map_err(h5),
        Some(w) => {
            let view = ArrayView2::from_shape((n, w), flat)
                .map_err(|e| Error::invalid(path, name, format!("{} values are not rows of {w}: {e}", flat.len())))?;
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
        return Err(Error::missing(path, name, what_is_required));
    }
    group
        .dataset(name)
        .map_err(|_| Error::invalid(path, name, "is not a dataset (a group?); cassette reads array (Box) data only"))
}

/// Most rows and most values per row cassette reads from a foreign dataset. A file can declare a
/// huge shape in a few bytes (unwritten chunks read as zeros), so shapes are bounded before
/// anything is allocated for them; real D4RL and Minari files are far below both.
pub const MAX_ROWS: usize = 1 << 28;
pub const MAX_WIDTH: usize = 1 << 16;
/// Most values (rows × width) of one column of one episode held in memory at once (1 GiB of f32).
pub const MAX_EPISODE_VALUES: usize = 1 << 28;

/// `(rows, width)` of a 1-D or 2-D dataset; 1-D gives width 1, `(N, 1)` too.
pub fn rows_width(ds: &Dataset, key: &str, path: &Path) -> Result<(usize, usize)> {
    let (n, w) = match ds.shape().as_slice() {
        [n] => (*n, 1),
        [n, w] => (*n, *w),
        other => return Err(Error::invalid(path, key, format!("has shape {other:?}; expected (N,) or (N, dim)"))),
    };
    if n > MAX_ROWS {
        return Err(Error::invalid(path, key, format!("has {n} rows; cassette reads at most {MAX_ROWS}")));
    }
    if w == 0 || w > MAX_WIDTH {
        return Err(Error::invalid(path, key, format!("has {w} values per row; cassette reads 1 to {MAX_WIDTH}")));
    }
    Ok((n, w))
}

/// Rows of a dataset holding one value per row: shape (N,) or (N, 1) (rewards, flags).
pub fn rows_1d(ds: &Dataset, key: &str, path: &Path) -> Result<usize> {
    match rows_width(ds, key, path)? {
        (n, 1) => Ok(n),
        (_, w) => {
            Err(Error::invalid(path, key, format!("has {w} values per row; expected one (shape (N,) or (N, 1))")))
        }
    }
}

/// Refuses to hold `rows × width` values of `key` at once beyond `MAX_EPISODE_VALUES`.
pub fn check_episode_size(rows: usize, width: usize, key: &str, path: &Path) -> Result<()> {
    match rows.checked_mul(width) {
        Some(v) if v <= MAX_EPISODE_VALUES => Ok(()),
        _ => Err(Error::invalid(
            path,
            key,
            format!(
                "an episode of {rows} rows × {width} values exceeds the {MAX_EPISODE_VALUES}-value limit; split it (timeouts) first"
            ),
        )),
    }
}

/// Checks that a read gave `rows × width` values (a dataset shorter or wider than its peers).
pub fn expect_len<T>(v: Vec<T>, rows: usize, width: usize, key: &str, path: &Path) -> Result<Vec<T>> {
    if v.len() == rows * width {
        return Ok(v);
    }
    Err(Error::invalid(
        path,
        key,
        format!("gave {} values for {rows} rows × {width}; its shape does not match the other datasets", v.len()),
    ))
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

/// Flags stored as bool (h5py's enum), any integer or float (nonzero = true). Read in blocks, so
/// memory is one byte per row whatever the stored type.
pub fn read_flags(ds: &Dataset, start: usize, end: usize, key: &str, path: &Path) -> Result<Vec<bool>> {
    const BLOCK: usize = 1 << 20;
    let is_bool = matches!(ds.dtype().and_then(|t| t.to_descriptor()), Ok(TypeDescriptor::Boolean));
    let mut out = Vec::with_capacity(end.saturating_sub(start));
    let mut a = start;
    while a < end {
        let b = (a + BLOCK).min(end);
        if is_bool {
            out.extend(read_rows::<bool>(ds, a, b, key, path)?);
        } else {
            out.extend(read_rows::<f64>(ds, a, b, key, path)?.into_iter().map(|x| x != 0.0));
        }
        a = b;
    }
    expect_len(out, end.saturating_sub(start), 1, key, path)
}
