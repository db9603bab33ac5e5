//! indicatif progress bars for the library's `Reporter` callbacks.
use cassette::progress::Reporter;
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

impl Reporter for Bar {
    fn start(&self, n: usize) {
        self.bar.set_length(n as u64);
    }
    fn episode_done(&self, id: u64, steps: usize) {
        self.bar.set_message(format!("episode {id}: {steps} steps"));
        self.bar.inc(1);
    }
}
