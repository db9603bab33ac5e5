//! indicatif bars drawn from the libraries' progress events.
use cassette::progress::{EpisodeProgress, Reporter};
use cassette::train::run::TrainProgress;
use indicatif::{ProgressBar, ProgressStyle};

pub struct Bar {
    bar: ProgressBar,
}

impl Bar {
    pub fn new(hidden: bool, what: &str) -> Self {
        let bar = if hidden { ProgressBar::hidden() } else { ProgressBar::new(0) };
        bar.set_style(
            ProgressStyle::with_template("{prefix} [{elapsed_precise}] {bar:30} {pos}/{len} {msg} (eta {eta})")
                .unwrap()
                .progress_chars("=> "),
        );
        bar.set_prefix(what.to_string());
        Bar { bar }
    }

    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

impl Reporter<EpisodeProgress> for Bar {
    fn report(&self, event: EpisodeProgress) {
        match event {
            EpisodeProgress::Planned(n) => self.bar.set_length(n as u64),
            EpisodeProgress::Done { id, steps } => {
                self.bar.set_message(format!("episode {id}: {steps} steps"));
                self.bar.inc(1);
            }
        }
    }
}

/// A training run's events on its bar: the updates as the position, the last score as the message.
pub fn show_training(bar: &ProgressBar, event: TrainProgress) {
    match event {
        TrainProgress::Updates { n, .. } => bar.set_position(n),
        TrainProgress::Evaluated { step, score, .. } => bar.set_message(format!("score {score:.1} at {step}")),
        TrainProgress::Fitted { step, heldout_r2, .. } => {
            bar.set_message(format!("held-out R² {heldout_r2:.2} at {step}"))
        }
        TrainProgress::Returned { step, mean_return } => {
            bar.set_message(format!("last return {mean_return:.0} at {step}"))
        }
    }
}

/// One training run's bar (online TD3).
pub struct TrainBar(pub ProgressBar);

impl Reporter<TrainProgress> for TrainBar {
    fn report(&self, event: TrainProgress) {
        show_training(&self.0, event);
    }
}
