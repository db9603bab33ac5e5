//! cassette: offline-RL datasets for the Cassie biped.
//! Data flow: recipe → collect (sim + policy + reward, through `rollout`) → dataset →
//! convert/merge → train (scored by `evaluate`) → sanity (train and validate runs, verdicts).
//! Low in the graph, used by all: `error`, `output` (how every output is written), `record`,
//! `progress`, `plot`, `matmul`.
pub mod assets;
pub mod matmul;
pub mod output;
pub mod plot;
pub mod progress;
pub mod record;
pub mod rollout;
pub mod collect;
pub mod convert;
pub mod dataset;
pub mod env;
pub mod evaluate;
pub mod error;
pub mod estimate;
pub mod hwlog;
pub mod mcap;
pub mod interop;
pub mod policy;
pub mod sanity;
pub mod study;
pub mod reward;
pub mod rng;
pub mod sim;
pub mod train;

pub use error::{Error, Result};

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
