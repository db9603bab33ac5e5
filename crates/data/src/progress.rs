//! Progress, one shape for every long call: the library sends events of its own kind to a
//! [`Reporter`], and only the command draws them (indicatif); a library never prints.

/// Receives a long call's progress events `E`: [`EpisodeProgress`] (collect, convert),
/// `cassette_learn::train::run::TrainProgress` (training, validation, online TD3) and the study's
/// `StudyProgress`.
pub trait Reporter<E>: Sync {
    fn report(&self, event: E);
}

/// Reports nothing (scripts, `--plan`, tests and benches).
pub struct Silent;

impl<E> Reporter<E> for Silent {
    fn report(&self, _event: E) {}
}

/// A collect's episodes, or a convert's log files.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EpisodeProgress {
    /// This many episodes (collect) or log files (convert) are left to run.
    Planned(usize),
    /// Episode `id` (convert: the `id`th log file) is done, with `steps` steps (convert: the
    /// episodes cut from the file).
    Done { id: u64, steps: usize },
}
