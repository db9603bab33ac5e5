//! The layout of a hardware-style log folder (`collect --hardware-log`): one
//! `episode-NNNNNN.mcap` per episode, the run's state file, cassette's marker, and the
//! `.episode-NNNNNN.mcap.partial` temporaries of logs being written. Here, below the writer, so
//! that `output` can tell such a folder from a user's (`output::is_log_dir`).
use std::path::{Path, PathBuf};

/// The run's recipe, seed and noise model, which `--resume` checks.
pub const STATE_FILE: &str = "hardware-log.json";

/// The log of episode `episode` in `dir`.
pub fn log_path(dir: &Path, episode: u64) -> PathBuf {
    dir.join(format!("episode-{episode:06}.mcap"))
}

/// The episode a log's file name is of (`episode-000042.mcap` → 42).
pub fn episode_of(name: &str) -> Option<u64> {
    name.strip_prefix("episode-")?.strip_suffix(".mcap")?.parse().ok()
}

/// Whether `name` is the temporary of a log being written.
pub fn is_partial(name: &str) -> bool {
    name.starts_with(".episode-") && name.ends_with(".partial")
}

/// Whether `name` is one of the files `collect --hardware-log` writes into a log folder, beside
/// cassette's marker file (which `output` names).
pub fn is_log_file(name: &str) -> bool {
    name == STATE_FILE || episode_of(name).is_some() || is_partial(name)
}
