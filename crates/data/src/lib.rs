//! cassette-data: datasets on disk and everything that reads or writes them. A dataset is a
//! folder with `manifest.json` and `data/part-NNNNN.parquet` (one row per transition, episodes
//! whole within a part); `dataset` writes, reads, merges, splits and inspects them, `interop`
//! exports and imports D4RL/Minari HDF5, RLlib and LeRobot, `output` is how every output folder
//! is claimed, staged and marked. `record` holds the types all layers share.
//!
//! Reading a dataset, one episode at a time:
//! ```no_run
//! let dataset = cassette_data::dataset::Dataset::open(std::path::Path::new("datasets/speed-only"))?;
//! for episode in dataset.episodes() {
//!     let episode = episode?;
//!     println!("episode {}: {} steps", episode.episode_id, episode.len());
//! }
//! # Ok::<(), cassette_data::Error>(())
//! ```
pub mod dataset;
pub mod error;
pub mod interop;
pub mod log_dir;
pub mod matmul;
pub mod output;
pub mod plot;
pub mod progress;
pub mod record;
pub mod rng;
pub mod score;

pub use error::{Arg, Error, Result};

/// Tool version and git commit, recorded in every manifest.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
pub const GIT_COMMIT: &str = env!("CASSETTE_GIT_COMMIT");

/// Allocator settings for dataset work, applied once at start-up by the CLI (and the benches).
/// Reading and writing Parquet/HDF5 allocates and frees multi-megabyte column buffers per episode;
/// glibc serves each with a fresh mmap by default, and those page faults were a quarter of an
/// import's CPU time. Buffers up to 64 MB now come from the heap, and up to 128 MB of freed heap is
/// kept for reuse instead of being returned to the kernel.
pub fn tune_allocator() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only adjusts glibc's thresholds; it is called before any large allocation.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 64 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 128 << 20);
    }
}
