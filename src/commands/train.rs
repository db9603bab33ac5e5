//! `cassette train` and `cassette validate`: flags → options → `cassette::learnability` → printed summary.
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};

use crate::cli::{Cli, TrainArgs, ValidateArgs};
use crate::commands::progress::show_training;
use crate::printer::Printer;
use cassette::learnability::{self, ValidateOptions, Verdict};
use cassette::progress::Reporter;
use cassette::train::run::{Algo, RunOptions, TrainProgress};

/// One bar per algorithm under a shared MultiProgress.
struct Bars {
    bars: Vec<(Algo, ProgressBar)>,
}

impl Bars {
    fn new(hidden: bool, algos: &[Algo], steps: u64) -> Self {
        let multi = MultiProgress::new();
        let style = ProgressStyle::with_template("{prefix:>6} [{elapsed_precise}] {bar:30} {pos}/{len} updates {msg}")
            .unwrap()
            .progress_chars("=> ");
        let bars = algos
            .iter()
            .map(|&a| {
                let b = if hidden { ProgressBar::hidden() } else { multi.add(ProgressBar::new(steps)) };
                b.set_style(style.clone());
                b.set_prefix(a.name());
                (a, b)
            })
            .collect();
        Bars { bars }
    }
    fn bar(&self, algo: Algo) -> Option<&ProgressBar> {
        self.bars.iter().find(|(a, _)| *a == algo).map(|(_, b)| b)
    }
    fn finish(&self) {
        for (_, b) in &self.bars {
            b.finish_and_clear();
        }
    }
}

impl Reporter<TrainProgress> for Bars {
    fn report(&self, event: TrainProgress) {
        if let Some(b) = self.bar(event.algo()) {
            show_training(b, event);
        }
    }
}

pub fn train(printer: &Printer, cli: &Cli, args: &TrainArgs) -> anyhow::Result<i32> {
    let Some(dataset) = &args.dataset else {
        return crate::commands::online::run(printer, cli, args);
    };
    let algo = cassette::train::run::Algo::from(args.algo);
    if args.alpha.is_some() && algo != Algo::Td3Bc {
        return Err(crate::commands::Usage(format!("--alpha is TD3+BC's; --algo {} has none", algo.name())).into());
    }
    let opts = RunOptions {
        algo,
        steps: args.steps,
        eval_every: args.eval_every,
        log_every: 100,
        seed: args.seed,
        threads: args.threads,
        alpha: args.alpha,
    };
    let assets = cassette::assets::resolve_dir(cli.assets.as_deref());
    let bars = Bars::new(!printer.shows_progress(), &[algo], args.steps);
    let s = learnability::train(dataset, args.eval_on.as_deref(), &assets, &args.out, &opts, args.force, &bars)?;
    bars.finish();
    printer.summary(&s, || {
        let score = s.run.final_score.map_or("not evaluated".to_string(), |v| format!("{v:.1}"));
        let on = s.eval_on.as_ref().map_or(String::new(), |p| format!(" on the commands of {}", p.display()));
        println!(
            "{} on {}: {} updates at {:.0} updates/s; normalised score {score}{on}",
            algo.name(),
            s.dataset.display(),
            s.run.steps,
            s.run.updates_per_s
        );
        if let (Some(e), Some(f)) = (s.run.speed_error, s.run.fall_rate) {
            println!("  speed-tracking error {e:.3} m/s, fall rate {:.0}%", 100.0 * f);
        }
        if let Some(d) = &s.run.divergence {
            println!("  stopped: diverged at update {}: {}", d.step, d.what);
        }
        println!("  wrote {}, {}", s.metrics.display(), s.run.policy.display());
        match (&s.curve, &s.curve_error) {
            (Some(c), _) => println!("  learning curve: {}", c.display()),
            (None, Some(e)) => println!("  no learning curve: {e}"),
            _ => {}
        }
    })?;
    Ok(if s.run.divergence.is_some() { 3 } else { 0 })
}

pub fn validate(printer: &Printer, cli: &Cli, args: &ValidateArgs) -> anyhow::Result<i32> {
    let opts = ValidateOptions {
        steps: args.steps,
        eval_every: args.eval_every.unwrap_or((args.steps / 10).max(1)),
        seed: args.seed,
        workers: args.workers,
    };
    let out = args.out.clone().unwrap_or_else(|| args.dataset.join("validation"));
    let assets = cassette::assets::resolve_dir(cli.assets.as_deref());
    let bars = Bars::new(!printer.shows_progress(), &Algo::ALL, args.steps);
    let r = learnability::validate(&args.dataset, &assets, &out, &opts, args.force, &bars)?;
    bars.finish();
    printer.summary(&r, || {
        let verdict = match r.verdict {
            Verdict::Learnable => "LEARNABLE",
            Verdict::Weak => "WEAK",
            Verdict::Broken => "BROKEN",
        };
        println!("verdict: {verdict}  ({})", r.dataset.display());
        for reason in &r.reasons {
            println!("  - {reason}");
        }
        for s in &r.scores {
            let f = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.1}"));
            println!(
                "  {:>6}: final {:>6}  best {:>6}  speed error {:>5} m/s  falls {:>4}  ({:.0} updates/s)",
                s.algo.name(),
                f(s.final_score),
                f(s.best_score),
                s.speed_error.map_or("-".into(), |v| format!("{v:.2}")),
                s.fall_rate.map_or("-".into(), |v| format!("{:.0}%", 100.0 * v)),
                s.updates_per_s
            );
        }
        println!("  report: {}", r.report.display());
        if let Some(p) = &r.plot {
            println!("  learning curves: {}", p.display());
        }
    })?;
    Ok(if r.verdict == Verdict::Broken { 1 } else { 0 })
}
