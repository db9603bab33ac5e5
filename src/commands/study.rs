//! `cassette study`: flags → `cassette::study::run` → the table, with a bar for the whole study
//! and one for each run in progress.
use crate::commands::progress::Bar;
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};

use crate::cli::{Cli, StudyArgs};
use crate::printer::Printer;
use cassette::study::{self, StudyReporter, Unit, UnitReporter};
use cassette::train::run::{Algo, TrainReporter};

struct Bars {
    hidden: bool,
    multi: MultiProgress,
    total: ProgressBar,
    collect: Bar,
}

struct RunBar(ProgressBar);

impl TrainReporter for RunBar {
    fn updates(&self, _algo: Algo, n: u64) {
        self.0.set_position(n);
    }
    fn evaluated(&self, _algo: Algo, step: u64, score: f64) {
        self.0.set_message(format!("score {score:.1} at {step}"));
    }
}

impl UnitReporter for Bars {
    fn started(&self, unit: &Unit) -> Box<dyn TrainReporter + '_> {
        let bar = if self.hidden { ProgressBar::hidden() } else { self.multi.add(ProgressBar::new(unit.steps)) };
        bar.set_style(
            ProgressStyle::with_template("  {prefix:<32} {bar:24} {pos}/{len} updates {msg}")
                .unwrap()
                .progress_chars("=> "),
        );
        bar.set_prefix(unit.id.clone());
        Box::new(RunBar(bar))
    }
    fn finished(&self, unit: &Unit, seconds: f64) {
        self.total.inc(1);
        self.total.set_message(format!("last: {} in {seconds:.0} s", unit.id));
    }
    fn failed(&self, unit: &Unit, error: &cassette::Error) {
        self.total.suspend(|| eprintln!("run {} failed: {error}", unit.id));
    }
}

impl StudyReporter for Bars {
    fn building(&self, what: &str) {
        self.total.suspend(|| {
            if !self.hidden {
                eprintln!("building dataset {what}")
            }
        });
    }
    fn planned(&self, total: usize, todo: usize) {
        self.total.set_length(total as u64);
        self.total.set_position((total - todo) as u64);
    }
    fn collect_reporter(&self) -> &dyn cassette::progress::Reporter {
        &self.collect
    }
}

pub fn run(printer: &Printer, cli: &Cli, args: &StudyArgs) -> anyhow::Result<i32> {
    if args.plan {
        return crate::commands::plan::study(cli, args);
    }
    let hidden = !printer.shows_progress();
    let multi = MultiProgress::new();
    let total = if hidden { ProgressBar::hidden() } else { multi.add(ProgressBar::new(0)) };
    total.set_style(
        ProgressStyle::with_template("study [{elapsed_precise}] {bar:30} {pos}/{len} runs {msg}")
            .unwrap()
            .progress_chars("=> "),
    );
    let bars = Bars { hidden, multi, total, collect: Bar::new(hidden, "collect") };
    let opts = args.options(cli);
    let outcome = if args.report { study::report(&opts) } else { study::run(&opts, &bars) };
    bars.collect.finish();
    bars.total.finish_and_clear();
    let outcome = outcome?;
    printer.summary(&outcome, || {
        print!("{}", study::summary::markdown(&outcome.summary));
        println!(
            "\nwrote {}, {}, {}",
            outcome.results.display(),
            outcome.summary_json.display(),
            outcome.summary_md.display()
        );
        for f in &outcome.figures {
            println!("figure: {}", f.display());
        }
        if let Some(e) = &outcome.figure_error {
            println!("no figures: {e}");
        }
    })?;
    Ok(0)
}
