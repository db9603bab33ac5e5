//! `cassette train` and `cassette validate`: flags → options → `cassette::report` → printed summary.
use std::path::PathBuf;

use clap::Args;
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};

use crate::cli::Cli;
use crate::commands::print_json;
use cassette::report::{self, ValidateOptions, Verdict};
use cassette::train::run::{Algo, RunOptions, TrainReporter};

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Dataset folder.
    pub dataset: PathBuf,
    /// td3bc | td3 | bc.
    #[arg(long, default_value = "td3bc")]
    pub algo: String,
    /// Gradient updates.
    #[arg(long, default_value_t = 100_000)]
    pub steps: u64,
    /// Output folder: metrics.parquet, policy.safetensors, curve.png, train.json.
    #[arg(long)]
    pub out: PathBuf,
    /// Evaluate in the simulator every K updates (and at the end); 0 = only at the end.
    #[arg(long, default_value_t = 5_000)]
    pub eval_every: u64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Threads per update: 2 splits every update over two threads (same numbers as 1); use 1
    /// when several trainings share the cores.
    #[arg(long, default_value_t = 2, value_parser = crate::cli::at_least_one)]
    pub threads: usize,
    /// Replace the contents of an existing --out folder.
    #[arg(long)]
    pub force: bool,
}

#[derive(Debug, Args)]
pub struct ValidateArgs {
    /// Dataset folder.
    pub dataset: PathBuf,
    /// Updates per algorithm (the default takes ~1.5 minutes on a quiet 2-core machine, ≤ 10 loaded).
    #[arg(long, default_value_t = report::validate::DEFAULT_STEPS)]
    pub steps: u64,
    /// Evaluate every K updates (default: steps / 10).
    #[arg(long)]
    pub eval_every: Option<u64>,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Training runs side by side.
    #[arg(long, default_value_t = 2, value_parser = crate::cli::at_least_one)]
    pub workers: usize,
    /// Report folder (default DATASET/validation): validate.json, curves.png, metrics.parquet, policies.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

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

impl TrainReporter for Bars {
    fn updates(&self, algo: Algo, n: u64) {
        if let Some(b) = self.bar(algo) {
            b.set_position(n);
        }
    }
    fn evaluated(&self, algo: Algo, step: u64, score: f64) {
        if let Some(b) = self.bar(algo) {
            b.set_message(format!("score {score:.1} at {step}"));
        }
    }
    fn fitted(&self, algo: Algo, step: u64, r2: f64) {
        if let Some(b) = self.bar(algo) {
            b.set_message(format!("held-out R² {r2:.2} at {step}"));
        }
    }
}

pub fn train(cli: &Cli, args: &TrainArgs) -> anyhow::Result<i32> {
    let algo = Algo::parse(&args.algo)?;
    let opts = RunOptions { algo, steps: args.steps, eval_every: args.eval_every, log_every: 100, seed: args.seed, threads: args.threads };
    let assets = cassette::assets::resolve_dir(cli.assets.as_deref());
    let bars = Bars::new(cli.quiet || cli.json, &[algo], args.steps);
    let s = report::train(&args.dataset, &assets, &args.out, &opts, args.force, &bars)?;
    bars.finish();
    if cli.json {
        print_json(&s)?;
    } else {
        let score = s.normalized_score.map_or("not evaluated".to_string(), |v| format!("{v:.1}"));
        println!("{} on {}: {} updates at {:.0} updates/s; normalised score {score}", algo.name(), s.dataset.display(), s.steps, s.updates_per_s);
        if let (Some(e), Some(f)) = (s.speed_error, s.fall_rate) {
            println!("  speed-tracking error {e:.3} m/s, fall rate {:.0}%", 100.0 * f);
        }
        if let Some(d) = &s.divergence {
            println!("  stopped: diverged at update {}: {}", d.step, d.what);
        }
        println!("  wrote {}, {}", s.metrics.display(), s.policy.display());
        match (&s.curve, &s.curve_error) {
            (Some(c), _) => println!("  learning curve: {}", c.display()),
            (None, Some(e)) => println!("  no learning curve: {e}"),
            _ => {}
        }
    }
    Ok(if s.divergence.is_some() { 3 } else { 0 })
}

pub fn validate(cli: &Cli, args: &ValidateArgs) -> anyhow::Result<i32> {
    let opts = ValidateOptions {
        steps: args.steps,
        eval_every: args.eval_every.unwrap_or((args.steps / 10).max(1)),
        seed: args.seed,
        workers: args.workers,
    };
    let out = args.out.clone().unwrap_or_else(|| args.dataset.join("validation"));
    let assets = cassette::assets::resolve_dir(cli.assets.as_deref());
    let bars = Bars::new(cli.quiet || cli.json, &Algo::ALL, args.steps);
    let r = report::validate(&args.dataset, &assets, &out, &opts, &bars)?;
    bars.finish();
    if cli.json {
        print_json(&r)?;
    } else {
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
    }
    Ok(if r.verdict == Verdict::Broken { 1 } else { 0 })
}
