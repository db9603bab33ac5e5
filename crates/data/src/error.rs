//! The library's one error type. Each variant carries the context a user needs to fix the input:
//! the file, the field (or episode/row) and the reason. `anyhow` is used only in `commands/`.
use std::path::{Path, PathBuf};

pub type Result<T, E = Error> = std::result::Result<T, E>;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{path}: {}", describe(.source))]
    Io { path: PathBuf, source: std::io::Error },

    #[error("{path}: {field}: {reason}")]
    Invalid { path: PathBuf, field: String, reason: String },

    /// A field, column, key or dataset the file does not have; `hint` says what it needs.
    #[error("{path}: {field}: is missing{}", hint_suffix(.hint))]
    Missing { path: PathBuf, field: String, hint: String },

    /// A column or value of the wrong type, e.g. a list column where a number is stored.
    #[error("{path}: {field}: has type {got}, expected {want}")]
    WrongType { path: PathBuf, field: String, got: String, want: String },

    /// A count that disagrees with the one `basis` (the file's spec, a sibling field) gives.
    #[error("{path}: {field}: has {got} {unit}; {basis} has {want}")]
    Count { path: PathBuf, field: String, got: u64, unit: &'static str, basis: &'static str, want: u64 },

    /// A value passed to a library call that cannot be used; `path` is the input it is about.
    /// The CLI names the flag the value came from.
    #[error("{}{arg}: {reason}", path_prefix(.path.as_deref()))]
    Argument { path: Option<PathBuf>, arg: Arg, reason: String },

    /// A resume asked of an operation that runs in one step (the CLI says to start it over).
    #[error("{path}: {what} runs in one step and has nothing to resume")]
    NoResume { path: PathBuf, what: &'static str },

    /// An unfinished output that another recipe, seed or input made: a resume would mix the two.
    #[error("{path}: {field}: {reason}")]
    Stale { path: PathBuf, field: String, reason: String },

    /// A recipe's field path that the log's schema for `topic` cannot serve.
    #[error("{path}: recipe topic {topic}: {source}")]
    FieldPath { path: PathBuf, topic: String, source: Box<cassette_mcap::FieldPathError> },

    #[error("{path}: episode {episode}, row {row}: {reason}")]
    BadRow { path: PathBuf, episode: u64, row: u64, reason: String },

    /// An asset file that is not in the asset folder (the CLI says how to point at one).
    #[error("asset {name} not found in {dir}")]
    MissingAsset { name: String, dir: PathBuf },

    #[error("asset {name}: sha256 is {got}, expected {want} (file {path})")]
    AssetHash { name: String, path: PathBuf, got: String, want: String },

    #[error("{path}: parquet: {}", describe(.source))]
    Parquet { path: PathBuf, source: parquet::errors::ParquetError },

    #[error("{path}: arrow: {}", describe(.source))]
    Arrow { path: PathBuf, source: arrow_schema::ArrowError },

    /// An MCAP file that cannot be read further (truncated, bad CRC, not MCAP).
    #[error("{path}: {reason}")]
    Mcap { path: PathBuf, reason: String },

    /// A damaged chunk or a truncated file; a reader told to skip damage keeps what came before.
    #[error("{path}: {reason}")]
    Damaged { path: PathBuf, reason: String },

    /// One message that could not be decoded.
    #[error("{path}: topic {topic}: message {index} (log time {log_time_ns} ns): {reason}")]
    BadMessage { path: PathBuf, topic: String, index: u64, log_time_ns: u64, reason: String },

    /// A channel whose encoding or schema cassette cannot decode.
    #[error("{path}: topic {topic}: {what} is not supported: {hint}")]
    Unsupported { path: PathBuf, topic: String, what: String, hint: String },

    #[error("episode {episode}, row {row}: {field} is not finite ({value}); repair or drop that row before training")]
    NonFinite { field: &'static str, episode: u64, row: u64, value: f32 },

    #[error("episode {episode}: {field} has {got} values, expected {want} (steps × width)")]
    ColumnLength { field: &'static str, episode: u64, got: usize, want: usize },

    /// An output that is there already: every writer refuses to replace one unless told to (the
    /// CLI names its flags).
    #[error("{path} already exists")]
    OutputExists { path: PathBuf },

    /// Another process is writing this output (it holds the output's lock).
    #[error(
        "{path} is being written by another cassette ({holder}); wait for it to end, or stop it, before writing there"
    )]
    Busy { path: PathBuf, holder: String },

    /// A replacement asked for onto something cassette did not make: never deleted.
    #[error("{path} {why}")]
    NotOurs { path: PathBuf, why: String },

    #[error("{path}: hdf5: {}", describe(.source))]
    Hdf5 { path: PathBuf, source: hdf5::Error },

    /// Two datasets whose specs cannot be merged; `fields` lists each difference ("field: theirs vs ours").
    #[error(
        "{path} cannot be merged with {other}: {}; merge only datasets with the same observation layout, actions, reward terms and control rate",
        fields.join("; ")
    )]
    SpecMismatch { path: PathBuf, other: PathBuf, fields: Vec<String> },

    #[error("unknown observation layout {name:?}; known layouts: apex49, roadrunner38, roadrunner-clock44")]
    UnknownLayout { name: String },

    #[error("could not download {url}: {reason}")]
    Download { url: String, reason: String },

    #[error("{path}: JSON: {source}")]
    Json { path: PathBuf, source: serde_json::Error },

    /// A helper thread of a parallel read or write died; what it was doing names the file.
    #[error("{path}: the {what} thread panicked")]
    WorkerPanicked { path: PathBuf, what: &'static str },

    /// An input with nothing in it to work on.
    #[error("{path}: {what}")]
    NoData { path: PathBuf, what: String },

    /// A learner's input with nothing to learn from, found where no path is known; the caller that
    /// knows the dataset turns it into `NoData` with [`Error::in_dataset`].
    #[error("{what}; collect or import episodes first")]
    NothingToTrain { what: &'static str },

    /// An environment id that `EnvId::parse` does not know; `known` lists the ids it does.
    #[error("unknown environment '{id}'; known environments: {known}")]
    UnknownEnv { id: String, known: String },

    /// A vector of the wrong length given to an environment (an action, a state).
    #[error("{env}: {field} has {got} values, the environment takes {want}")]
    EnvDim { env: String, field: &'static str, got: usize, want: usize },

    /// The physics blew up (NaN or MuJoCo instability) at this step of an episode: the episode
    /// is dropped and counted, never written.
    #[error("{env}: the physics diverged at step {step} of the episode")]
    Diverged { env: String, step: usize },
}

/// A library call's argument, named in the library's words; the CLI maps each to its flag.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arg {
    /// The environment an import's data is of.
    Env,
    /// The file format an import reads.
    Format,
    /// The share of episodes a split sends to its first output.
    TrainShare,
    /// The two output folders of a split.
    Outputs,
    /// The mixture weights of a merge.
    Weights,
    /// The size a merge is asked for.
    Size,
    /// The dataset whose commands a policy is scored on.
    EvalOn,
}

impl std::fmt::Display for Arg {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Arg::Env => "the environment",
            Arg::Format => "the format",
            Arg::TrainShare => "the train share",
            Arg::Outputs => "the output folders",
            Arg::Weights => "the weights",
            Arg::Size => "the size",
            Arg::EvalOn => "the dataset to score on",
        })
    }
}

fn path_prefix(path: Option<&Path>) -> String {
    path.map(|p| format!("{}: ", p.display())).unwrap_or_default()
}

fn hint_suffix(hint: &str) -> String {
    if hint.is_empty() { String::new() } else { format!("; {hint}") }
}

impl Error {
    pub fn invalid(path: impl AsRef<Path>, field: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::Invalid { path: path.as_ref().to_path_buf(), field: field.into(), reason: reason.into() }
    }
    pub fn missing(path: impl AsRef<Path>, field: impl Into<String>, hint: impl Into<String>) -> Self {
        Error::Missing { path: path.as_ref().to_path_buf(), field: field.into(), hint: hint.into() }
    }
    pub fn wrong_type(
        path: impl AsRef<Path>,
        field: impl Into<String>,
        got: impl std::fmt::Display,
        want: impl Into<String>,
    ) -> Self {
        Error::WrongType {
            path: path.as_ref().to_path_buf(),
            field: field.into(),
            got: got.to_string(),
            want: want.into(),
        }
    }
    /// `field` has `got` `unit` where `basis` has `want`.
    pub fn count(
        path: impl AsRef<Path>,
        field: impl Into<String>,
        got: usize,
        unit: &'static str,
        (basis, want): (&'static str, usize),
    ) -> Self {
        let (got, want) = (got as u64, want as u64);
        Error::Count { path: path.as_ref().to_path_buf(), field: field.into(), got, unit, basis, want }
    }
    pub fn argument(path: Option<&Path>, arg: Arg, reason: impl Into<String>) -> Self {
        Error::Argument { path: path.map(Path::to_path_buf), arg, reason: reason.into() }
    }
    pub fn stale(path: impl AsRef<Path>, field: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::Stale { path: path.as_ref().to_path_buf(), field: field.into(), reason: reason.into() }
    }
    pub fn io(path: impl AsRef<Path>, source: std::io::Error) -> Self {
        Error::Io { path: path.as_ref().to_path_buf(), source }
    }
    pub fn json(path: impl AsRef<Path>, source: serde_json::Error) -> Self {
        Error::Json { path: path.as_ref().to_path_buf(), source }
    }
    pub fn hdf5(path: impl AsRef<Path>, source: hdf5::Error) -> Self {
        Error::Hdf5 { path: path.as_ref().to_path_buf(), source }
    }
    /// Names the dataset folder in a `NothingToTrain`; other errors carry their own path already.
    pub fn in_dataset(self, dir: impl AsRef<Path>) -> Self {
        match self {
            Error::NothingToTrain { what } => Error::NoData { path: dir.as_ref().to_path_buf(), what: what.into() },
            e => e,
        }
    }

    /// A stable name for the kind of failure, for `--json` error objects (scripts branch on it).
    pub fn kind(&self) -> &'static str {
        match self {
            Error::Io { .. } => "io",
            Error::Invalid { .. }
            | Error::Missing { .. }
            | Error::WrongType { .. }
            | Error::Count { .. }
            | Error::Argument { .. }
            | Error::NoResume { .. }
            | Error::Stale { .. }
            | Error::FieldPath { .. }
            | Error::BadRow { .. }
            | Error::ColumnLength { .. }
            | Error::NonFinite { .. }
            | Error::EnvDim { .. } => "invalid",
            Error::OutputExists { .. } => "exists",
            Error::Busy { .. } => "busy",
            Error::NotOurs { .. } => "not_ours",
            Error::MissingAsset { .. } | Error::AssetHash { .. } | Error::Download { .. } => "asset",
            Error::Parquet { .. } | Error::Arrow { .. } => "parquet",
            Error::Mcap { .. } | Error::Damaged { .. } | Error::BadMessage { .. } => "mcap",
            Error::Unsupported { .. } | Error::UnknownLayout { .. } | Error::UnknownEnv { .. } => "unsupported",
            Error::Diverged { .. } => "diverged",
            Error::Hdf5 { .. } => "hdf5",
            Error::Json { .. } => "json",
            Error::SpecMismatch { .. } => "spec_mismatch",
            Error::NoData { .. } | Error::NothingToTrain { .. } => "no_data",
            Error::WorkerPanicked { .. } => "panic",
        }
    }

    /// The file or folder the error is about, when it names one.
    pub fn path(&self) -> Option<&Path> {
        match self {
            Error::Io { path, .. }
            | Error::Invalid { path, .. }
            | Error::Missing { path, .. }
            | Error::WrongType { path, .. }
            | Error::Count { path, .. }
            | Error::NoResume { path, .. }
            | Error::Stale { path, .. }
            | Error::Damaged { path, .. }
            | Error::FieldPath { path, .. }
            | Error::BadRow { path, .. }
            | Error::OutputExists { path }
            | Error::Busy { path, .. }
            | Error::NotOurs { path, .. }
            | Error::AssetHash { path, .. }
            | Error::Parquet { path, .. }
            | Error::Arrow { path, .. }
            | Error::Mcap { path, .. }
            | Error::BadMessage { path, .. }
            | Error::Unsupported { path, .. }
            | Error::Hdf5 { path, .. }
            | Error::Json { path, .. }
            | Error::WorkerPanicked { path, .. }
            | Error::NoData { path, .. }
            | Error::SpecMismatch { path, .. } => Some(path),
            Error::MissingAsset { dir, .. } => Some(dir),
            Error::Argument { path, .. } => path.as_deref(),
            Error::ColumnLength { .. }
            | Error::NonFinite { .. }
            | Error::UnknownLayout { .. }
            | Error::UnknownEnv { .. }
            | Error::EnvDim { .. }
            | Error::Diverged { .. }
            | Error::Download { .. }
            | Error::NothingToTrain { .. } => None,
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

/// A log's error, as the same variant here (so `matches!(e, Error::BadMessage { .. })` holds
/// after a `?`).
impl From<cassette_mcap::Error> for Error {
    fn from(e: cassette_mcap::Error) -> Self {
        use cassette_mcap::Error as E;
        match e {
            E::Io { path, source } => Error::Io { path, source },
            E::Invalid { path, field, reason } => Error::Invalid { path, field, reason },
            E::Mcap { path, reason } => Error::Mcap { path, reason },
            E::Damaged { path, reason } => Error::Damaged { path, reason },
            E::BadMessage { path, topic, index, log_time_ns, reason } => {
                Error::BadMessage { path, topic, index, log_time_ns, reason }
            }
            E::Unsupported { path, topic, what, hint } => Error::Unsupported { path, topic, what, hint },
        }
    }
}

/// The storage failure behind `err`, named: an `std::io::Error` anywhere in its `source()` chain
/// (by errno, else by kind), or an errno in HDF5's error stack ("errno = 28"), which HDF5 does
/// not put in its message ("file write failed").
pub fn storage_failure(err: &(dyn std::error::Error + 'static)) -> Option<&'static str> {
    use cassette_mcap::error::{io_storage_failure, storage_errno};
    let mut cur = Some(err);
    while let Some(e) = cur {
        if let Some(name) = e.downcast_ref::<std::io::Error>().and_then(io_storage_failure) {
            return Some(name);
        }
        if let Some(stack) = e.downcast_ref::<hdf5::Error>().and_then(hdf5::Error::stack) {
            let errno =
                |desc: &str| desc.split("errno = ").nth(1)?.split(|c: char| !c.is_ascii_digit()).next()?.parse().ok();
            if let Some(name) = stack.iter().find_map(|f| errno(f.desc()).and_then(storage_errno)) {
                return Some(name);
            }
        }
        cur = e.source();
    }
    None
}

/// `err`'s message, with the storage failure behind it named when the message does not say it.
pub fn describe(err: &(dyn std::error::Error + 'static)) -> String {
    cassette_mcap::error::describe_with(err, storage_failure)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn storage_failures_are_found_behind_parquet_errors() {
        // io errors and the mcap crate's are cassette-mcap's tests; here the chain through parquet.
        let os = |n| std::io::Error::from_raw_os_error(n);
        let pq = parquet::errors::ParquetError::External(Box::new(os(libc::EDQUOT)));
        assert_eq!(storage_failure(&pq), Some("disk quota exceeded"));
        assert_eq!(describe(&pq), "External: Disk quota exceeded (os error 122)", "said once");
        assert_eq!(Error::io("/d/x", os(libc::ENOSPC)).to_string(), "/d/x: No space left on device (os error 28)");
    }
}
