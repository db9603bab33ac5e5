//! A study's progress events, and how its runs' and dataset builds' events become them.
use super::plan::Unit;
use cassette_data::error::Error;
use cassette_data::progress::{EpisodeProgress, Reporter};
use cassette_learn::learnability::LearnerProgress;
use cassette_learn::train::run::TrainProgress;

/// A study's progress events: its datasets built, then its runs.
#[derive(Debug, Clone, Copy)]
pub enum StudyProgress<'a> {
    /// The dataset of this name is being collected, converted or merged.
    Building(&'a str),
    /// The collector's or converter's progress while a dataset is built.
    Collect(EpisodeProgress),
    /// A built dataset left out `episodes` episodes whose physics diverged.
    Diverged {
        dataset: &'a str,
        episodes: usize,
    },
    /// `todo` of `total` runs are left to train.
    Planned {
        total: usize,
        todo: usize,
    },
    Started(&'a Unit),
    /// A run's training progress.
    Run(&'a Unit, TrainProgress),
    Finished {
        unit: &'a Unit,
        seconds: f64,
    },
    Failed {
        unit: &'a Unit,
        error: &'a Error,
    },
    /// `--calibrate`: validate starts on dataset `index` of `total`, training `learners`.
    Validating {
        dataset: &'a str,
        index: usize,
        total: usize,
        learners: &'a [String],
    },
    /// A validate learner's progress (its index in `learners`).
    Validate(LearnerProgress),
    /// Dataset `index` of `total` has its report (new or kept).
    Validated {
        dataset: &'a str,
        seconds: f64,
        index: usize,
        total: usize,
    },
}

/// What hears a study's progress (the command's bars, or `Silent`).
pub type StudyReporter = dyn for<'a> Reporter<StudyProgress<'a>>;

/// Passes one layer's progress events on as the study's (a run's, a dataset build's).
pub(crate) struct Forward<'r, F> {
    pub to: &'r StudyReporter,
    pub wrap: F,
}

impl<'r, E, F: Fn(E) -> StudyProgress<'r> + Sync> Reporter<E> for Forward<'r, F> {
    fn report(&self, event: E) {
        self.to.report((self.wrap)(event));
    }
}
