//! Gzip for HDF5 chunks, done by cassette instead of HDF5's filter pipeline: chunks are deflated on
//! worker threads with libdeflate and stored with HDF5's direct chunk write (`H5Dwrite_chunk`);
//! reading fetches a chunk's stored bytes (`H5Dread_chunk`) and inflates them here. The files stay
//! standard: every dataset carries HDF5's deflate filter and each chunk is the zlib stream that
//! filter expects, so h5py, Minari and d4rl read them as usual.
//!
//! Why: HDF5 runs its filters on the calling thread with zlib; libdeflate is faster at the same
//! level and the pool spreads chunks over the cores. The raw calls are the only unsafe code here.
use std::cell::RefCell;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError, sync_channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use hdf5::filters::Filter;
use hdf5::{Dataset, Datatype, H5Type};
use hdf5_sys::h5::hsize_t;
use hdf5_sys::h5p::H5P_DEFAULT;

use crate::error::{Error, Result};

/// Element types whose in-memory bytes are exactly HDF5's native file representation.
pub(crate) trait Plain: H5Type + Copy + Send + 'static {
    fn from_bytes(b: &[u8]) -> Vec<Self>;
}

macro_rules! plain_num {
    ($($t:ty),*) => {$(
        impl Plain for $t {
            fn from_bytes(b: &[u8]) -> Vec<$t> {
                b.chunks_exact(size_of::<$t>()).map(|c| <$t>::from_ne_bytes(c.try_into().unwrap_or_default())).collect()
            }
        }
    )*};
}
plain_num!(f32, f64, u64, u8);

impl Plain for bool {
    fn from_bytes(b: &[u8]) -> Vec<bool> {
        b.iter().map(|&x| x != 0).collect()
    }
}

/// The bytes of a slice of plain values.
pub(crate) fn bytes_of<T: Plain>(v: &[T]) -> &[u8] {
    // SAFETY: every `Plain` type is a primitive without padding; any initialised value is valid bytes.
    unsafe { std::slice::from_raw_parts(v.as_ptr().cast::<u8>(), size_of_val(v)) }
}

struct Job {
    col: usize,
    row: u64,
    raw: Vec<u8>,
}

struct Done {
    col: usize,
    row: u64,
    data: Vec<u8>,
}

struct PoolInner {
    jobs: Option<SyncSender<Job>>,
    done: Receiver<Done>,
    workers: Vec<JoinHandle<()>>,
    /// (dataset, rank, name) per registered column.
    cols: Vec<(Dataset, usize, String)>,
    inflight: usize,
    max_inflight: usize,
    path: PathBuf,
}

/// Deflates chunks on worker threads and writes them into their datasets (on the owner's thread).
/// Memory: at most `2 * threads + 2` chunks in flight.
#[derive(Clone)]
pub(crate) struct ChunkPool(Rc<RefCell<PoolInner>>);

impl ChunkPool {
    /// `level` None stores chunks uncompressed (datasets then get no filter).
    pub fn new(level: Option<u8>, path: &Path) -> ChunkPool {
        let threads = std::thread::available_parallelism().map_or(2, |n| n.get()).clamp(1, 8);
        let (job_tx, job_rx) = sync_channel::<Job>(threads);
        let (done_tx, done_rx) = sync_channel::<Done>(2 * threads + 2);
        let job_rx = Arc::new(Mutex::new(job_rx));
        let workers = (0..threads)
            .map(|_| {
                let (rx, tx) = (job_rx.clone(), done_tx.clone());
                std::thread::spawn(move || deflate_worker(level, &rx, &tx))
            })
            .collect();
        ChunkPool(Rc::new(RefCell::new(PoolInner {
            jobs: Some(job_tx),
            done: done_rx,
            workers,
            cols: Vec::new(),
            inflight: 0,
            max_inflight: 2 * threads + 2,
            path: path.to_path_buf(),
        })))
    }

    fn register(&self, ds: Dataset, rank: usize, name: &str) -> usize {
        let mut p = self.0.borrow_mut();
        p.cols.push((ds, rank, name.to_string()));
        p.cols.len() - 1
    }

    fn submit(&self, col: usize, row: u64, raw: Vec<u8>) -> Result<()> {
        let mut p = self.0.borrow_mut();
        loop {
            match p.done.try_recv() {
                Ok(d) => p.store(d)?,
                Err(TryRecvError::Empty) => break,
                Err(TryRecvError::Disconnected) => return Err(p.lost()),
            }
        }
        while p.inflight >= p.max_inflight {
            let d = p.done.recv().map_err(|_| p.lost())?;
            p.store(d)?;
        }
        let tx = p.jobs.clone().ok_or_else(|| p.lost())?;
        p.inflight += 1;
        drop(p); // the send may block until a worker is free; results are drained next time
        tx.send(Job { col, row, raw }).map_err(|_| self.0.borrow().lost())
    }

    /// Waits for every chunk in flight and writes it; stops the workers.
    pub fn finish(&self) -> Result<()> {
        let mut p = self.0.borrow_mut();
        p.jobs = None;
        while p.inflight > 0 {
            let d = p.done.recv().map_err(|_| p.lost())?;
            p.store(d)?;
        }
        for w in p.workers.drain(..) {
            let _ = w.join();
        }
        Ok(())
    }
}

impl PoolInner {
    fn lost(&self) -> Error {
        Error::WorkerPanicked { path: self.path.clone(), what: "deflate worker" }
    }

    /// Writes one compressed chunk with HDF5's direct chunk write.
    fn store(&mut self, d: Done) -> Result<()> {
        self.inflight -= 1;
        let (ds, rank, name) = &self.cols[d.col];
        let offset: [hsize_t; 2] = [d.row, 0];
        let id = ds.id();
        // SAFETY: `id` is an open dataset, `offset` has `rank` (1 or 2) entries and `data` is a live buffer
        // of the given length. The hdf5 crate's lock serialises this call with its own.
        let (status, stack) = hdf5::sync::sync(|| {
            let status = unsafe {
                hdf5_sys::h5d::H5Dwrite_chunk(
                    id,
                    H5P_DEFAULT,
                    0,
                    offset[..*rank].as_ptr(),
                    d.data.len(),
                    d.data.as_ptr().cast(),
                )
            };
            // The error stack holds the cause (a full disk's errno) until the next HDF5 call.
            (status, if status < 0 { hdf5::Error::query().ok() } else { None })
        });
        if status < 0 {
            let cause = stack
                .as_ref()
                .and_then(|e| crate::error::storage_failure(e))
                .map_or(String::new(), |c| format!(": {c}"));
            return Err(Error::invalid(
                &self.path,
                name.as_str(),
                format!("H5Dwrite_chunk failed for the chunk at row {}{cause}", d.row),
            ));
        }
        Ok(())
    }
}

fn deflate_worker(level: Option<u8>, jobs: &Mutex<Receiver<Job>>, done: &SyncSender<Done>) {
    // libdeflate levels run 1..=12; level 0 (store) is taken as 1.
    let lvl = level.map(|l| libdeflater::CompressionLvl::new(i32::from(l.clamp(1, 12))).unwrap_or_default());
    let mut c = lvl.map(libdeflater::Compressor::new);
    loop {
        let job = jobs.lock().unwrap_or_else(|p| p.into_inner()).recv();
        let Ok(job) = job else { return };
        let data = match c.as_mut() {
            None => job.raw,
            Some(c) => {
                let mut out = vec![0u8; c.zlib_compress_bound(job.raw.len())];
                // The bound guarantees room, so this cannot fail.
                let n = c.zlib_compress(&job.raw, &mut out).unwrap_or(0);
                out.truncate(n);
                out
            }
        };
        if done.send(Done { col: job.col, row: job.row, data }).is_err() {
            return;
        }
    }
}

/// Target bytes per chunk: big enough for gzip to work well, small enough for HDF5's 1 MiB chunk cache.
const CHUNK_BYTES: usize = 256 * 1024;

/// Rows per chunk for rows of `row_bytes` bytes.
pub fn chunk_rows(row_bytes: usize) -> usize {
    (CHUNK_BYTES / row_bytes.max(1)).clamp(256, 65_536)
}

/// A `(N,)` or `(N, width)` dataset of known length, filled by appending rows. Whole chunks go to the
/// pool; the last one is padded with zeros to the chunk shape (HDF5 stores edge chunks whole).
pub struct Appender<T: Plain> {
    pool: ChunkPool,
    col: usize,
    width: usize,
    chunk: usize,
    buf: Vec<u8>,
    rows: usize,
    /// Chunks handed to the pool so far.
    sent: usize,
    total: usize,
    name: String,
    path: PathBuf,
    _t: std::marker::PhantomData<T>,
}

impl<T: Plain> Appender<T> {
    /// `width` None makes a 1-D dataset of `total` rows (resizable, like h5py's appendable datasets).
    pub(crate) fn new(
        group: &hdf5::Group,
        name: &str,
        width: Option<usize>,
        total: usize,
        level: Option<u8>,
        pool: &ChunkPool,
        path: &Path,
    ) -> Result<Self> {
        let w = width.unwrap_or(1);
        let chunk = chunk_rows(w * size_of::<T>());
        let b = group.new_dataset::<T>();
        let b = match level {
            Some(l) => b.deflate(l),
            None => b,
        };
        let ds = match width {
            None => b.chunk(chunk).shape(total..).create(name),
            Some(w) => b.chunk((chunk, w)).shape((total.., w)).create(name),
        }
        .map_err(|e| Error::hdf5(path, e))?;
        let col = pool.register(ds, if width.is_some() { 2 } else { 1 }, name);
        let cap = chunk * w * size_of::<T>();
        Ok(Appender {
            pool: pool.clone(),
            col,
            width: w,
            chunk,
            buf: Vec::with_capacity(cap),
            rows: 0,
            sent: 0,
            total,
            name: name.to_string(),
            path: path.to_path_buf(),
            _t: Default::default(),
        })
    }

    /// Appends rows (flat, row-major).
    pub fn push(&mut self, flat: &[T]) -> Result<()> {
        let cap = self.chunk * self.width * size_of::<T>();
        if self.rows + flat.len() / self.width > self.total {
            return Err(self.overflow(self.rows + flat.len() / self.width));
        }
        let mut rest = bytes_of(flat);
        while !rest.is_empty() {
            let (now, later) = rest.split_at((cap - self.buf.len()).min(rest.len()));
            self.buf.extend_from_slice(now);
            rest = later;
            if self.buf.len() == cap {
                self.flush()?;
            }
        }
        self.rows += flat.len() / self.width;
        Ok(())
    }

    fn overflow(&self, rows: usize) -> Error {
        Error::invalid(
            &self.path,
            self.name.as_str(),
            format!(
                "got {rows} rows, but the dataset was sized for {} (from the manifest counts); run `cassette inspect` on the dataset",
                self.total
            ),
        )
    }

    fn flush(&mut self) -> Result<()> {
        if self.buf.is_empty() {
            return Ok(());
        }
        let cap = self.chunk * self.width * size_of::<T>();
        let start = self.sent * self.chunk;
        self.sent += 1;
        let mut raw = std::mem::replace(&mut self.buf, Vec::with_capacity(cap));
        raw.resize(cap, 0);
        self.pool.submit(self.col, start as u64, raw)
    }

    /// Submits the last partial chunk; the pool's `finish` writes it. Returns the row count.
    pub fn finish(mut self) -> Result<usize> {
        if self.rows != self.total {
            return Err(self.overflow(self.rows));
        }
        self.flush()?;
        Ok(self.rows)
    }
}

/// Reads row ranges of a deflate-compressed (or unfiltered) chunked dataset by inflating its stored
/// chunks with libdeflate, keeping the last chunk decoded (episodes are read in order). `open` says
/// `None` for anything else (other filters, other element types, partial-width chunks); the caller
/// then reads through HDF5.
pub(crate) struct ChunkReader<T: Plain> {
    ds: Dataset,
    rank: usize,
    rows: usize,
    width: usize,
    chunk: usize,
    deflated: bool,
    cache: Option<(usize, Vec<T>)>,
    inflater: libdeflater::Decompressor,
}

impl<T: Plain> ChunkReader<T> {
    pub fn open(ds: &Dataset) -> Option<Self> {
        let shape = ds.shape();
        let chunk = ds.chunk()?;
        let (rows, width) = match (shape.as_slice(), chunk.as_slice()) {
            ([n], [_]) => (*n, 1),
            ([n, w], [_, cw]) if cw == w => (*n, *w),
            _ => return None,
        };
        let deflated = match ds.filters().as_slice() {
            [] => false,
            [Filter::Deflate(_)] => true,
            _ => return None,
        };
        if ds.dtype().ok()? != Datatype::from_type::<T>().ok()? {
            return None;
        }
        Some(ChunkReader {
            ds: ds.clone(),
            rank: shape.len(),
            rows,
            width,
            chunk: chunk[0].max(1),
            deflated,
            cache: None,
            inflater: libdeflater::Decompressor::new(),
        })
    }

    /// Rows `start..end`, flat; `None` if a chunk cannot be read this way (e.g. never written).
    pub fn read(&mut self, start: usize, end: usize) -> Option<Vec<T>> {
        let end = end.min(self.rows);
        let mut out = Vec::with_capacity(end.saturating_sub(start) * self.width);
        let mut row = start;
        while row < end {
            let k = row / self.chunk;
            if self.cache.as_ref().is_none_or(|c| c.0 != k) {
                let decoded = self.decode(k)?;
                self.cache = Some((k, decoded));
            }
            let chunk = &self.cache.as_ref()?.1;
            let (a, b) = (row - k * self.chunk, (end - k * self.chunk).min(self.chunk));
            out.extend_from_slice(&chunk[a * self.width..b * self.width]);
            row = k * self.chunk + b;
        }
        Some(out)
    }

    fn decode(&mut self, k: usize) -> Option<Vec<T>> {
        let offset: [hsize_t; 2] = [(k * self.chunk) as hsize_t, 0];
        let (id, rank) = (self.ds.id(), self.rank);
        let (mut mask, mut addr, mut size) = (0u32, 0u64, 0 as hsize_t);
        // SAFETY: an open dataset; `offset` has `rank` entries; out-pointers are live locals.
        let status = hdf5::sync::sync(|| unsafe {
            hdf5_sys::h5d::H5Dget_chunk_info_by_coord(id, offset[..rank].as_ptr(), &mut mask, &mut addr, &mut size)
        });
        if status < 0 || size == 0 {
            return None;
        }
        let mut stored = vec![0u8; size as usize];
        let mut filters = 0u32;
        // SAFETY: `stored` has the chunk's storage size, which is what H5Dread_chunk writes.
        let status = hdf5::sync::sync(|| unsafe {
            hdf5_sys::h5d::H5Dread_chunk(
                id,
                H5P_DEFAULT,
                offset[..rank].as_ptr(),
                &mut filters,
                stored.as_mut_ptr().cast(),
            )
        });
        if status < 0 {
            return None;
        }
        let want = self.chunk * self.width * size_of::<T>();
        if !self.deflated || filters & 1 != 0 {
            return (stored.len() == want).then(|| T::from_bytes(&stored));
        }
        let mut raw = vec![0u8; want];
        let n = self.inflater.zlib_decompress(&stored, &mut raw).ok()?;
        (n == want).then(|| T::from_bytes(&raw))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn direct_chunks_read_back_through_hdf5_and_through_the_chunk_reader() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.hdf5");
        let (rows, w) = (12_345usize, 7usize);
        let vals: Vec<f32> = (0..rows * w).map(|i| (i as f32 * 0.37).sin()).collect();
        let flags: Vec<bool> = (0..rows).map(|i| i % 3 == 0).collect();
        {
            let f = hdf5::File::create(&path).unwrap();
            let pool = ChunkPool::new(Some(4), &path);
            let mut a = Appender::<f32>::new(&f, "x", Some(w), rows, Some(4), &pool, &path).unwrap();
            let mut b = Appender::<bool>::new(&f, "flags", None, rows, Some(4), &pool, &path).unwrap();
            for (xs, fs) in vals.chunks(w * 1000).zip(flags.chunks(1000)) {
                a.push(xs).unwrap();
                b.push(fs).unwrap();
            }
            assert_eq!(a.finish().unwrap(), rows);
            b.finish().unwrap();
            pool.finish().unwrap();
            // Too many rows for the declared size is an error naming the dataset.
            let pool = ChunkPool::new(None, &path);
            let mut c = Appender::<u8>::new(&f, "small", None, 2, None, &pool, &path).unwrap();
            assert!(c.push(&[1, 2, 3]).unwrap_err().to_string().contains("small"));
            pool.finish().unwrap();
        }
        let f = hdf5::File::open(&path).unwrap();
        let x = f.dataset("x").unwrap();
        assert_eq!(x.shape(), vec![rows, w]);
        assert!(matches!(x.filters().as_slice(), [Filter::Deflate(4)]), "{:?}", x.filters());
        let back: Vec<f32> = x.read_raw().unwrap();
        assert_eq!(back, vals);
        assert_eq!(f.dataset("flags").unwrap().read_raw::<bool>().unwrap(), flags);
        let mut r = ChunkReader::<f32>::open(&x).unwrap();
        assert_eq!(r.read(5000, 9000).unwrap(), vals[5000 * w..9000 * w]);
        assert_eq!(r.read(rows - 3, rows).unwrap(), vals[(rows - 3) * w..]);
        let mut r = ChunkReader::<bool>::open(&f.dataset("flags").unwrap()).unwrap();
        assert_eq!(r.read(10, 20).unwrap(), flags[10..20]);
        // Another element type is not read this way.
        assert!(ChunkReader::<f64>::open(&x).is_none());
    }

    #[test]
    fn other_filter_pipelines_and_unwritten_chunks_fall_back_to_hdf5() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.hdf5");
        let vals: Vec<f32> = (0..3000).map(|i| i as f32).collect();
        let f = hdf5::File::create(&path).unwrap();
        let view = ndarray::ArrayView2::from_shape((1000, 3), &vals[..]).unwrap();
        let shuffled =
            f.new_dataset::<f32>().shuffle().deflate(4).chunk((256, 3)).shape((1000, 3)).create("s").unwrap();
        shuffled.write(view).unwrap();
        assert!(ChunkReader::<f32>::open(&shuffled).is_none());
        let col = super::super::hdf5_io::Column::<f32>::new(shuffled);
        assert_eq!(col.rows(10, 20, "s", &path).unwrap(), vals[30..60]);
        // Chunks never written read as HDF5's fill value (0) through the fallback.
        let sparse = f.new_dataset::<f32>().deflate(4).chunk(100).shape(1000).create("z").unwrap();
        sparse.write_slice(ndarray::ArrayView1::from(&vals[..100]), 0..100).unwrap();
        let col = super::super::hdf5_io::Column::<f32>::new(sparse);
        assert_eq!(col.rows(50, 150, "z", &path).unwrap(), [&vals[50..100], &[0.0; 50][..]].concat());
    }
}
