//! `cassette study`: flags → `cassette::study::run` → the table, with a bar for the whole study
//! and one for each run in progress.
use crate::commands::progress::{Bar, show_training};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use std::collections::HashMap;
use std::sync::Mutex;

use crate::cli::{Cli, StudyArgs};
use crate::printer::Printer;
use cassette::progress::Reporter;
use cassette::study::{self, StudyProgress, Unit};

struct Bars {
    hidden: bool,
    multi: MultiProgress,
    total: ProgressBar,
    collect: Bar,
    /// The bar of each run in progress, by unit id.
    runs: Mutex<HashMap<String, ProgressBar>>,
}

impl Bars {
    fn run_bar(&self, unit: &Unit) -> ProgressBar {
        let bar = if self.hidden { ProgressBar::hidden() } else { self.multi.add(ProgressBar::new(unit.steps)) };
        bar.set_style(
            ProgressStyle::with_template("  {prefix:<32} {bar:24} {pos}/{len} updates {msg}")
                .unwrap()
                .progress_chars("=> "),
        );
        bar.set_prefix(unit.id.clone());
        bar
    }
}

impl<'a> Reporter<StudyProgress<'a>> for Bars {
    fn report(&self, event: StudyProgress<'a>) {
        let mut runs = self.runs.lock().unwrap_or_else(|p| p.into_inner());
        match event {
            StudyProgress::Building(name) => self.note(format!("building dataset {name}")),
            StudyProgress::Diverged { dataset, episodes } => {
                self.note(format!("building dataset {dataset}: {episodes} episode(s) diverged and were left out"))
            }
            StudyProgress::Collect(e) => self.collect.report(e),
            StudyProgress::Planned { total, todo } => {
                self.total.set_length(total as u64);
                self.total.set_position((total - todo) as u64);
            }
            StudyProgress::Started(unit) => {
                runs.insert(unit.id.clone(), self.run_bar(unit));
            }
            StudyProgress::Run(unit, e) => {
                if let Some(bar) = runs.get(&unit.id) {
                    show_training(bar, e);
                }
            }
            StudyProgress::Finished { unit, seconds } => {
                runs.remove(&unit.id);
                self.total.inc(1);
                self.total.set_message(format!("last: {} in {seconds:.0} s", unit.id));
            }
            StudyProgress::Failed { unit, error } => {
                runs.remove(&unit.id);
                self.total.suspend(|| eprintln!("run {} failed: {error}", unit.id));
            }
            StudyProgress::Validating { dataset, index, total, learners } => {
                self.total.set_length(total as u64);
                self.total.set_position(index as u64);
                self.total.set_message(format!("validating {dataset}"));
                for (i, label) in learners.iter().enumerate() {
                    runs.insert(i.to_string(), self.learner_bar(&format!("{dataset}/{label}")));
                }
            }
            StudyProgress::Validate(p) => {
                if let Some(bar) = runs.get(&p.learner.to_string()) {
                    show_training(bar, p.event);
                }
            }
            StudyProgress::Validated { dataset, seconds, index, total } => {
                for (_, bar) in runs.drain() {
                    bar.finish_and_clear();
                }
                self.total.set_length(total as u64);
                self.total.set_position(index as u64 + 1);
                self.total.set_message(format!("last: {dataset} ({seconds:.0} s)"));
            }
        }
    }
}

impl Bars {
    /// A bar for one of validate's learners (`--calibrate`): its count of updates, no length.
    fn learner_bar(&self, name: &str) -> ProgressBar {
        let bar = if self.hidden { ProgressBar::hidden() } else { self.multi.add(ProgressBar::new(0)) };
        bar.set_style(ProgressStyle::with_template("  {prefix:<40} {pos} updates {msg}").unwrap());
        bar.set_prefix(name.to_string());
        bar
    }

    fn note(&self, line: String) {
        if !self.hidden {
            self.total.suspend(|| eprintln!("{line}"));
        }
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
    let bars = Bars { hidden, multi, total, collect: Bar::new(hidden, "collect"), runs: Mutex::default() };
    let opts = args.options(cli);
    if args.calibrate {
        bars.total.set_style(
            ProgressStyle::with_template("calibrate [{elapsed_precise}] {bar:30} {pos}/{len} datasets {msg}")
                .unwrap()
                .progress_chars("=> "),
        );
        let cal = study::calibrate::calibrate(&opts, &bars);
        bars.collect.finish();
        bars.total.finish_and_clear();
        let cal = cal?;
        printer.summary(&cal, || {
            print!("{}", study::calibrate::markdown(&cal));
            println!("\nwrote {}, {}", cal.json.display(), cal.markdown.display());
        })?;
        return Ok(0);
    }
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
