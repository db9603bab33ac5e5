//! `cassette study FILE --calibrate`: does validate's quick verdict predict what a long training
//! run finds? Each dataset of the file names its long-run outcome (`known`: BC's and TD3+BC's
//! final scores from a committed study); validate runs on each at the file's budget, and each of
//! its two questions gets a confusion table of verdict against outcome.
//!
//! A long run counts as learnable when its final score is ≥ 50, validate's own threshold. The
//! verdicts are judged again from each report's scores with validate's rules as they are now, so
//! a kept report answers by the current rules without training again. The
//! study folder holds `validate/NAME/` (validate's report on each dataset), `calibration.json`
//! and `calibration.md`.
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::plan::{PAPER_ALPHA, Study, StudyDataset};
use super::progress::{Forward, StudyProgress, StudyReporter};
use super::{StudyOptions, build, prepare_out};
use cassette_data::error::{Error, IoContext, Result};
use cassette_learn::learnability::AlgoReport;
use cassette_learn::learnability::validate::{self, LEARNABLE_SCORE, SCORED_ON_HELD_OUT, ValidateOptions, Verdict};
use cassette_learn::train::run::Algo;

/// One dataset: validate's answers beside the long run's.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    pub dataset: String,
    /// The long run's final scores.
    pub known_bc: f64,
    pub known_td3bc: f64,
    pub known_source: Option<String>,
    pub bc_verdict: Verdict,
    pub offline_rl_verdict: Verdict,
    /// validate's final scores: BC, and TD3+BC at the α its answer rests on (else its best α).
    pub bc_score: Option<f64>,
    pub td3bc_score: Option<f64>,
    pub alpha: Option<f64>,
    pub bc_agrees: bool,
    /// `None` when validate could not score offline RL.
    pub offline_rl_agrees: Option<bool>,
    pub report: PathBuf,
    pub seconds: f64,
}

/// Verdict (learnable or not) against long-run outcome (learnable or not) for one question.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Confusion {
    pub both_learnable: usize,
    /// Validate said learnable, the long run did not reach 50.
    pub only_verdict: usize,
    /// The long run reached 50, validate did not say learnable.
    pub only_long_run: usize,
    pub neither: usize,
    /// Share of the datasets where the two agree.
    pub agreement: f64,
}

impl Confusion {
    fn of(pairs: impl Iterator<Item = (bool, bool)>) -> Confusion {
        let mut c = Confusion::default();
        for (verdict, long_run) in pairs {
            match (verdict, long_run) {
                (true, true) => c.both_learnable += 1,
                (true, false) => c.only_verdict += 1,
                (false, true) => c.only_long_run += 1,
                (false, false) => c.neither += 1,
            }
        }
        let n = c.both_learnable + c.only_verdict + c.only_long_run + c.neither;
        c.agreement = if n == 0 { 0.0 } else { (c.both_learnable + c.neither) as f64 / n as f64 };
        c
    }

    fn datasets(&self) -> usize {
        self.both_learnable + self.only_verdict + self.only_long_run + self.neither
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct Calibration {
    pub study: String,
    pub out: PathBuf,
    /// validate's budget: updates per learner, TD3+BC's α values, workers.
    pub steps: u64,
    pub alphas: Vec<f64>,
    pub workers: usize,
    pub rows: Vec<Row>,
    pub behaviour_cloning: Confusion,
    pub offline_rl: Confusion,
    /// Agreement over both questions' scored verdicts.
    pub agreement: f64,
    /// Median minutes of one dataset's validate.
    pub median_minutes: f64,
    pub json: PathBuf,
    pub markdown: PathBuf,
    pub built: Vec<String>,
    pub seconds: f64,
}

/// What validate.json holds that the calibration reads (from a new report and a resumed one alike).
#[derive(Deserialize)]
struct Brief {
    dataset: PathBuf,
    eval_every: u64,
    behaviour_cloning: BriefAnswer,
    offline_rl: BriefAnswer,
    scores: Vec<AlgoReport>,
    return_bound: Option<f64>,
    scoring: String,
    steps: u64,
    alphas: Vec<f64>,
    seed: u64,
    eval_on: Option<PathBuf>,
    seconds: f64,
}

#[derive(Deserialize)]
struct BriefAnswer {
    verdict: Verdict,
}

/// The calibration: datasets built where missing, validate on each (a finished report of the same
/// budget is kept with `--resume`), then the tables.
pub fn calibrate(opts: &StudyOptions, reporter: &StudyReporter) -> Result<Calibration> {
    let started = std::time::Instant::now();
    let study = Study::load(&opts.file, &opts.out.join("datasets"))?;
    for d in &study.datasets {
        if d.known.is_none() {
            let why = "a calibration dataset names its long-run outcome: known = { bc = …, td3bc = … }";
            return Err(study.dataset_error(d, "known", why));
        }
    }
    let alphas = study_alphas(&study);
    let all = study.names();
    build::check_sources(&study, &all)?;
    let _claim = prepare_out(opts)?;
    let out = &opts.out;
    cassette_data::output::write_file(&out.join("study.toml"), &std::fs::read(&opts.file).at(&opts.file)?)?;
    let built = build::build_missing(&study, &all, &opts.assets, opts.jobs, reporter)?;
    // Every dataset's environment and `evaluate_on` checked before the first validate runs.
    let ready: Vec<build::Ready> = study.datasets.iter().map(|d| build::ready(&study, d)).collect::<Result<_>>()?;
    build::check_evaluate_on(&study, &ready, &all)?;
    let labels: Vec<String> = validate::learners(&ValidateOptions { alphas: alphas.clone(), ..Default::default() })
        .iter()
        .map(|l| l.label())
        .collect();

    let mut rows = vec![];
    for (i, d) in study.datasets.iter().enumerate() {
        let vopts = ValidateOptions {
            steps: d.steps,
            eval_every: d.eval_every,
            seed: d.seeds.first().copied().unwrap_or(0),
            workers: opts.jobs,
            alphas: alphas.clone(),
            eval_on: d.evaluate_on.as_ref().and_then(|n| study.dataset(n)).map(|o| o.path.clone()),
        };
        let dir = out.join("validate").join(&d.name);
        let report = dir.join("validate.json");
        // A report is kept on --resume when it answers this run and its dataset was not just rebuilt.
        let kept = opts.resume
            && !opts.force
            && !built.contains(&d.name)
            && read_brief(&report).is_ok_and(|b| same_run(&b, &d.path, &vopts));
        let total = study.datasets.len();
        if !kept {
            reporter.report(StudyProgress::Validating { dataset: &d.name, index: i, total, learners: &labels });
            let forward = Forward { to: reporter, wrap: |e| StudyProgress::Validate(e) };
            // The folder is validate's own report (or missing): replacing it is safe.
            validate::validate(&d.path, &opts.assets, &dir, &vopts, true, &forward)?;
        }
        let brief = read_brief(&report)?;
        reporter.report(StudyProgress::Validated { dataset: &d.name, seconds: brief.seconds, index: i, total });
        rows.push(row_of(d, &brief, report));
    }
    let cal = tables(&study, opts, alphas, rows, built, started);
    let json = serde_json::to_vec_pretty(&cal).map_err(|e| Error::json(&cal.json, e))?;
    cassette_data::output::write_file(&cal.json, &json)?;
    cassette_data::output::write_file(&cal.markdown, markdown(&cal).as_bytes())?;
    Ok(cal)
}

/// TD3+BC's α values of the study (the paper's when it sets none).
fn study_alphas(study: &Study) -> Vec<f64> {
    let a: Vec<f64> =
        study.algos.iter().filter(|l| l.algo == Algo::Td3Bc).map(|l| l.alpha.unwrap_or(PAPER_ALPHA)).collect();
    if a.is_empty() { vec![PAPER_ALPHA] } else { a }
}

fn read_brief(path: &Path) -> Result<Brief> {
    let bytes = std::fs::read(path).at(path)?;
    serde_json::from_slice(&bytes).map_err(|e| Error::json(path, e))
}

/// Whether a finished report answers this run: the same dataset folder and budget.
fn same_run(b: &Brief, dataset: &Path, o: &ValidateOptions) -> bool {
    b.dataset == dataset
        && (b.steps, b.eval_every, b.seed) == (o.steps, o.eval_every, o.seed)
        && b.alphas == o.alphas
        && b.eval_on == o.eval_on
}

fn row_of(d: &StudyDataset, b: &Brief, report: PathBuf) -> Row {
    let known = d.known.clone().expect("checked before validating");
    let learnable = |v: Verdict| v == Verdict::Learnable;
    // Data that failed its checks was not trained: its stored answers stand.
    let (bc_v, rl_v, offline_rl_alpha) = if b.scores.is_empty() {
        (b.behaviour_cloning.verdict, b.offline_rl.verdict, None)
    } else {
        let (bc, rl, alpha) = validate::judge(&b.scores, b.return_bound, b.scoring == SCORED_ON_HELD_OUT);
        (bc.verdict, rl.verdict, alpha)
    };
    let bc_score = b.scores.iter().find(|s| s.algo == Algo::Bc).and_then(|s| s.final_score);
    let td3bc = b.scores.iter().filter(|s| s.algo == Algo::Td3Bc);
    let (alpha, td3bc_score) = match offline_rl_alpha {
        Some(a) => (Some(a), td3bc.clone().find(|s| s.alpha == Some(a)).and_then(|s| s.final_score)),
        None => td3bc
            .filter_map(|s| s.final_score.map(|f| (s.alpha, f)))
            .max_by(|x, y| x.1.total_cmp(&y.1))
            .map_or((None, None), |(a, f)| (a, Some(f))),
    };
    Row {
        dataset: d.name.clone(),
        known_bc: known.bc,
        known_td3bc: known.td3bc,
        known_source: known.source,
        bc_verdict: bc_v,
        offline_rl_verdict: rl_v,
        bc_score,
        td3bc_score,
        alpha,
        bc_agrees: learnable(bc_v) == (known.bc >= LEARNABLE_SCORE),
        offline_rl_agrees: (rl_v != Verdict::Unscored).then(|| learnable(rl_v) == (known.td3bc >= LEARNABLE_SCORE)),
        report,
        seconds: b.seconds,
    }
}

fn tables(
    study: &Study,
    opts: &StudyOptions,
    alphas: Vec<f64>,
    rows: Vec<Row>,
    built: Vec<String>,
    started: std::time::Instant,
) -> Calibration {
    let learnable = |v: Verdict| v == Verdict::Learnable;
    let bc = Confusion::of(rows.iter().map(|r| (learnable(r.bc_verdict), r.known_bc >= LEARNABLE_SCORE)));
    let rl = Confusion::of(
        rows.iter()
            .filter(|r| r.offline_rl_agrees.is_some())
            .map(|r| (learnable(r.offline_rl_verdict), r.known_td3bc >= LEARNABLE_SCORE)),
    );
    let scored = bc.datasets() + rl.datasets();
    let agreeing = bc.both_learnable + bc.neither + rl.both_learnable + rl.neither;
    let mut minutes: Vec<f64> = rows.iter().map(|r| r.seconds / 60.0).collect();
    minutes.sort_by(f64::total_cmp);
    let median_minutes = if minutes.is_empty() {
        0.0
    } else if minutes.len() % 2 == 1 {
        minutes[minutes.len() / 2]
    } else {
        (minutes[minutes.len() / 2 - 1] + minutes[minutes.len() / 2]) / 2.0
    };
    Calibration {
        study: study.name.clone(),
        out: opts.out.clone(),
        steps: study.datasets.first().map_or(0, |d| d.steps),
        alphas,
        workers: opts.jobs,
        behaviour_cloning: bc,
        offline_rl: rl,
        agreement: if scored == 0 { 0.0 } else { agreeing as f64 / scored as f64 },
        median_minutes,
        json: opts.out.join("calibration.json"),
        markdown: opts.out.join("calibration.md"),
        rows,
        built,
        seconds: started.elapsed().as_secs_f64(),
    }
}

fn verdict_word(v: Verdict) -> &'static str {
    match v {
        Verdict::Learnable => "learnable",
        Verdict::Weak => "weak",
        Verdict::Broken => "broken",
        Verdict::Unscored => "unscored",
    }
}

/// calibration.md: the two confusion tables, every dataset, and the disagreements.
pub fn markdown(c: &Calibration) -> String {
    let f = |v: Option<f64>| v.map_or("—".to_string(), |v| format!("{v:.1}"));
    // A long run without a final score (every seed diverged) is written `nan` in the file.
    let long = |v: f64| if v.is_nan() { "diverged".to_string() } else { format!("{v:.1}") };
    let alphas: Vec<String> = c.alphas.iter().map(|a| a.to_string()).collect();
    let mut s = format!(
        "# Calibration `{}`: validate's verdicts against the long-run outcomes\n\n\
         validate's budget: {} updates per learner, TD3+BC at α {}, {} workers; median {:.1} minutes per dataset.\n\
         A long run is learnable when its final score is ≥ {LEARNABLE_SCORE}, validate's threshold.\n\n\
         | question | both learnable | verdict only | long run only | neither | agreement |\n|---|---|---|---|---|---|\n",
        c.study,
        c.steps,
        alphas.join(", "),
        c.workers,
        c.median_minutes
    );
    for (q, t) in [("behaviour cloning", &c.behaviour_cloning), ("offline RL", &c.offline_rl)] {
        s += &format!(
            "| {q} | {} | {} | {} | {} | {:.0}% of {} |\n",
            t.both_learnable,
            t.only_verdict,
            t.only_long_run,
            t.neither,
            100.0 * t.agreement,
            t.datasets()
        );
    }
    s += &format!("\nBoth questions together: {:.0}% agreement.\n\n", 100.0 * c.agreement);
    s += "| dataset | bc, validate | bc, long run | verdict | td3bc, validate (α) | td3bc, long run | verdict | agree |\n|---|---|---|---|---|---|---|---|\n";
    for r in &c.rows {
        let agree = match (r.bc_agrees, r.offline_rl_agrees) {
            (true, Some(true) | None) => "yes",
            (false, Some(false)) => "neither",
            (false, _) => "not bc",
            (true, Some(false)) => "not offline RL",
        };
        let alpha = r.alpha.map_or(String::new(), |a| format!(" (α {a})"));
        s += &format!(
            "| {} | {} | {} | {} | {}{alpha} | {} | {} | {agree} |\n",
            r.dataset,
            f(r.bc_score),
            long(r.known_bc),
            verdict_word(r.bc_verdict),
            f(r.td3bc_score),
            long(r.known_td3bc),
            verdict_word(r.offline_rl_verdict)
        );
    }
    let mut off = vec![];
    for r in &c.rows {
        if !r.bc_agrees {
            off.push(format!(
                "- {}, behaviour cloning: validate says {} (bc {}), the long run reached {}",
                r.dataset,
                verdict_word(r.bc_verdict),
                f(r.bc_score),
                long(r.known_bc)
            ));
        }
        if r.offline_rl_agrees == Some(false) {
            off.push(format!(
                "- {}, offline RL: validate says {} (td3bc {} at α {}), the long run reached {}",
                r.dataset,
                verdict_word(r.offline_rl_verdict),
                f(r.td3bc_score),
                r.alpha.map_or("—".into(), |a| a.to_string()),
                long(r.known_td3bc)
            ));
        }
    }
    s += "\n## Disagreements\n\n";
    s += &if off.is_empty() { "None.\n".to_string() } else { off.join("\n") + "\n" };
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn confusion_counts_each_pair_and_the_agreement() {
        let c = Confusion::of([(true, true), (true, false), (false, true), (false, false), (false, false)].into_iter());
        assert_eq!((c.both_learnable, c.only_verdict, c.only_long_run, c.neither), (1, 1, 1, 2));
        assert!((c.agreement - 0.6).abs() < 1e-12);
        assert_eq!(Confusion::of(std::iter::empty()).agreement, 0.0);
    }
}
