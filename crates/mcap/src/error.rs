//! The errors of reading and writing logs: each names the file, and a message's error its topic,
//! index and log time, so a user can find the bad record.
use std::path::{Path, PathBuf};

pub type Result<T, E = Error> = std::result::Result<T, E>;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{path}: {}", describe(.source))]
    Io { path: PathBuf, source: std::io::Error },

    #[error("{path}: {field}: {reason}")]
    Invalid { path: PathBuf, field: String, reason: String },

    /// The container is bad (a record, chunk or index), or the writer failed.
    #[error("{path}: {reason}")]
    Mcap { path: PathBuf, reason: String },

    /// A chunk that fails its CRC or does not decompress, or a file that ends early. A reader
    /// opened with `ReadOptions::skip_bad` records it and keeps the messages before it instead.
    #[error("{path}: {reason}")]
    Damaged { path: PathBuf, reason: String },

    /// One message does not decode by its channel's schema.
    #[error("{path}: topic {topic}: message {index} (log time {log_time_ns} ns): {reason}")]
    BadMessage { path: PathBuf, topic: String, index: u64, log_time_ns: u64, reason: String },

    /// A channel's encoding or schema encoding that cassette cannot decode.
    #[error("{path}: topic {topic}: {what} is not supported: {hint}")]
    Unsupported { path: PathBuf, topic: String, what: String, hint: String },
}

impl Error {
    pub fn invalid(path: impl AsRef<Path>, field: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::Invalid { path: path.as_ref().to_path_buf(), field: field.into(), reason: reason.into() }
    }
    pub fn io(path: impl AsRef<Path>, source: std::io::Error) -> Self {
        Error::Io { path: path.as_ref().to_path_buf(), source }
    }

    /// A stable name for the kind of failure (the same names as cassette's errors).
    pub fn kind(&self) -> &'static str {
        match self {
            Error::Io { .. } => "io",
            Error::Invalid { .. } => "invalid",
            Error::Mcap { .. } | Error::Damaged { .. } | Error::BadMessage { .. } => "mcap",
            Error::Unsupported { .. } => "unsupported",
        }
    }

    /// The log the error is about.
    pub fn path(&self) -> &Path {
        match self {
            Error::Io { path, .. }
            | Error::Invalid { path, .. }
            | Error::Mcap { path, .. }
            | Error::Damaged { path, .. }
            | Error::BadMessage { path, .. }
            | Error::Unsupported { path, .. } => path,
        }
    }
}

/// `.at(path)` on io results, so call sites read `fs::read(p).at(p)?`.
pub trait IoContext<T> {
    fn at(self, path: impl AsRef<Path>) -> Result<T>;
}

impl<T> IoContext<T> for std::result::Result<T, std::io::Error> {
    fn at(self, path: impl AsRef<Path>) -> Result<T> {
        self.map_err(|e| Error::io(path, e))
    }
}

/// The storage failures a user can act on, in words. Libraries often hide them: the mcap crate
/// says "I/O error from writing, or reading a compression stream".
pub fn storage_errno(errno: i32) -> Option<&'static str> {
    match errno {
        libc::ENOSPC => Some("no space left on device"),
        libc::EDQUOT => Some("disk quota exceeded"),
        libc::EROFS => Some("read-only file system"),
        libc::EACCES => Some("permission denied"),
        _ => None,
    }
}

/// The storage failure behind one `std::io::Error`: by errno, else by kind.
pub fn io_storage_failure(io: &std::io::Error) -> Option<&'static str> {
    use std::io::ErrorKind as K;
    let by_kind = match io.kind() {
        K::StorageFull => Some("no space left on device"),
        K::QuotaExceeded => Some("disk quota exceeded"),
        K::ReadOnlyFilesystem => Some("read-only file system"),
        K::PermissionDenied => Some("permission denied"),
        _ => None,
    };
    io.raw_os_error().and_then(storage_errno).or(by_kind)
}

/// The storage failure behind `err`: an `std::io::Error` anywhere in its `source()` chain.
pub fn storage_failure(err: &(dyn std::error::Error + 'static)) -> Option<&'static str> {
    let mut cur = Some(err);
    while let Some(e) = cur {
        if let Some(name) = e.downcast_ref::<std::io::Error>().and_then(io_storage_failure) {
            return Some(name);
        }
        cur = e.source();
    }
    None
}

/// `err`'s message, with the storage failure behind it named when the message does not say it.
pub fn describe(err: &(dyn std::error::Error + 'static)) -> String {
    describe_with(err, storage_failure)
}

/// `describe` with another finder of storage failures (cassette-data's also reads HDF5's stack).
pub fn describe_with(
    err: &(dyn std::error::Error + 'static),
    find: impl Fn(&(dyn std::error::Error + 'static)) -> Option<&'static str>,
) -> String {
    let text = err.to_string();
    match find(err) {
        Some(name) if !text.to_lowercase().contains(name) => format!("{text}: {name}"),
        _ => text,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn storage_failures_are_found_behind_the_mcap_crates_errors() {
        let os = |n| std::io::Error::from_raw_os_error(n);
        let mcap = mcap::McapError::Io(os(libc::ENOSPC));
        assert_eq!(mcap.to_string(), "I/O error from writing, or reading a compression stream");
        assert_eq!(describe(&mcap), "I/O error from writing, or reading a compression stream: no space left on device");
        let kind_only = std::io::Error::new(std::io::ErrorKind::PermissionDenied, "no");
        assert_eq!(describe(&kind_only), "no: permission denied");
        // Said once: std's own text already names it.
        assert_eq!(Error::io("/d/x", os(libc::ENOSPC)).to_string(), "/d/x: No space left on device (os error 28)");
        assert_eq!(storage_failure(&os(libc::EINVAL)), None);
    }
}
