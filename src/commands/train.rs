//! `cassette train` and `cassette validate`: flags → options → `cassette::learnability` → printed summary.
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};

use crate::cli::{Cli, TrainArgs, ValidateArgs};
use crate::commands::progress::show_training;
use crate::printer::Printer;
use cassette::learnability::{self, LearnerProgress, ValidateOptions, Verdict};
use cassette::progress::Reporter;
use cassette::train::run::{Algo, RunOptions, TrainProgress};

/// One bar per learner under a shared MultiProgress.
struct Bars {
    bars: Vec<ProgressBar>,
}

impl Bars {
    fn new(hidden: bool, labels: &[String], steps: u64) -> Self {
        let multi = MultiProgress::new();
        let width = labels.iter().map(|l| l.chars().count()).max().unwrap_or(6);
        let template = format!("{{prefix:>{width}}} [{{elapsed_precise}}] {{bar:30}} {{pos}}/{{len}} updates {{msg}}");
        let style = ProgressStyle::with_template(&template).unwrap().progress_chars("=> ");
        let bars = labels
            .iter()
            .map(|label| {
                let b = if hidden { ProgressBar::hidden() } else { multi.add(ProgressBar::new(steps)) };
                b.set_style(style.clone());
                b.set_prefix(label.clone());
                b
            })
            .collect();
        Bars { bars }
    }
    fn finish(&self) {
        for b in &self.bars {
            b.finish_and_clear();
        }
    }
}

/// `train`'s one run.
impl Reporter<TrainProgress> for Bars {
    fn report(&self, event: TrainProgress) {
        if let Some(b) = self.bars.first() {
            show_training(b, event);
        }
    }
}

/// `validate`'s learners, one bar each.
impl Reporter<LearnerProgress> for Bars {
    fn report(&self, p: LearnerProgress) {
        if let Some(b) = self.bars.get(p.learner) {
            show_training(b, p.event);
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
    let bars = Bars::new(!printer.shows_progress(), &[algo.name().to_string()], args.steps);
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
    for (i, a) in args.alphas.iter().enumerate() {
        if args.alphas[..i].contains(a) {
            return Err(crate::commands::Usage(format!("--alphas: {a} is given twice")).into());
        }
        if *a > cassette::study::plan::MAX_ALPHA {
            let max = cassette::study::plan::MAX_ALPHA;
            return Err(crate::commands::Usage(format!("--alphas: {a} is above {max}")).into());
        }
    }
    let opts = ValidateOptions {
        steps: args.steps,
        eval_every: args.eval_every.unwrap_or((args.steps / 10).max(1)),
        seed: args.seed,
        workers: args.workers,
        alphas: args.alphas.clone(),
        eval_on: args.eval_on.clone(),
    };
    let out = args.out.clone().unwrap_or_else(|| args.dataset.join("validation"));
    let assets = cassette::assets::resolve_dir(cli.assets.as_deref());
    let labels: Vec<String> = learnability::validate::learners(&opts).iter().map(|l| l.label()).collect();
    let bars = Bars::new(!printer.shows_progress(), &labels, args.steps);
    let r = learnability::validate(&args.dataset, &assets, &out, &opts, args.force, &bars)?;
    bars.finish();
    printer.summary(&r, || {
        let on = r.eval_on.as_ref().map_or(String::new(), |p| format!(", scored on the commands of {}", p.display()));
        println!("verdict: {}  ({}{on})", shout(r.verdict), r.dataset.display());
        for (question, answer) in [("behaviour cloning", &r.behaviour_cloning), ("offline RL", &r.offline_rl)] {
            println!("  {question}: {}", shout(answer.verdict));
            for reason in &answer.reasons {
                println!("    - {reason}");
            }
        }
        // The rest: notes on the scoring and the data that neither answer already gives.
        let told = |x: &String| r.behaviour_cloning.reasons.iter().chain(&r.offline_rl.reasons).any(|y| y == x);
        for reason in r.reasons.iter().skip(2).filter(|x| !told(x)) {
            println!("  - {reason}");
        }
        let width = labels.iter().map(|l| l.chars().count()).max().unwrap_or(6);
        for (s, label) in r.scores.iter().zip(&labels) {
            let f = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.1}"));
            println!(
                "  {label:>width$}: final {:>6}  best {:>6}  speed error {:>5} m/s  falls {:>4}  Q ≤ {:>6}  ({:.0} updates/s)",
                f(s.final_score),
                f(s.best_score),
                s.speed_error.map_or("-".into(), |v| format!("{v:.2}")),
                s.fall_rate.map_or("-".into(), |v| format!("{:.0}%", 100.0 * v)),
                s.q_max.map_or("-".into(), |q| format!("{q:.0}")),
                s.updates_per_s
            );
        }
        if let Some(b) = r.return_bound {
            println!("  return bound: mean Q ≤ {b:.0} (max|r| / (1 − γ))");
        }
        println!("  report: {}", r.report.display());
        if let Some(p) = &r.plot {
            println!("  learning curves: {}", p.display());
        }
    })?;
    Ok(if r.verdict == Verdict::Broken { 1 } else { 0 })
}

fn shout(v: Verdict) -> &'static str {
    match v {
        Verdict::Learnable => "LEARNABLE",
        Verdict::Weak => "WEAK",
        Verdict::Broken => "BROKEN",
        Verdict::Unscored => "UNSCORED",
    }
}
