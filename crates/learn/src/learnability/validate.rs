//! `cassette validate`: data checks, then BC, TD3 and TD3+BC for a short budget on two threads,
//! each evaluated in the simulator, then a verdict with its reasons.
//!
//! Verdict: **broken** when the data fails a check (NaN/inf, next_observations misaligned, actions
//! outside the PD-target envelope), BC diverges, or TD3+BC hits NaN/inf; **learnable** when BC or TD3+BC reaches
//! ≥ 50 normalised score at some evaluation; **weak** otherwise. Datasets the simulator cannot
//! replay (another robot's D4RL file) are scored offline instead: learnable when BC or TD3+BC
//! explains ≥ 50% of the variance of held-out actions (every tenth episode, left out of training). TD3 without the BC term is reported
//! but never decides: offline TD3 is expected to overestimate Q on narrow data (the paper's point).
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use serde::Serialize;

use super::checks::{DataCheck, DataChecks};
use super::{AlgoReport, MAX_EVAL_COMMANDS, curve_of, metrics, stage_out};
use crate::evaluate::{EnvEvaluator, EvalResult, EvalTargets, Evaluator, HeldOut, SimScorer, TargetScan, in_env};
use crate::train::ReplayBuffer;
use crate::train::buffer::Columns;
use crate::train::run::{self, Algo, RunOptions, RunResult, Scorer, TrainProgress};
use cassette_data::dataset::Dataset;
use cassette_data::dataset::action_coverage::{ActionCoverage, CoverageOptions, CoverageScan};
use cassette_data::error::{Error, Result};
use cassette_data::plot;
use cassette_data::progress::Reporter;
use cassette_data::record::Episode;
use cassette_sim::env::EnvId;
use cassette_sim::sim::observe::Layout;

/// Normalised score at which a dataset counts as learnable.
pub const LEARNABLE_SCORE: f64 = 50.0;

#[derive(Debug, Clone)]
pub struct ValidateOptions {
    pub steps: u64,
    pub eval_every: u64,
    pub seed: u64,
    /// Training jobs run side by side (one core each).
    pub workers: usize,
}

impl Default for ValidateOptions {
    fn default() -> Self {
        ValidateOptions { steps: DEFAULT_STEPS, eval_every: DEFAULT_STEPS / 10, seed: 0, workers: 2 }
    }
}

/// Sized so the three runs finish within ten minutes on two busy cores (~1.5 minutes on quiet ones).
pub const DEFAULT_STEPS: u64 = 20_000;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Verdict {
    Learnable,
    Weak,
    Broken,
}

#[derive(Debug, Clone, Serialize)]
pub struct ValidateReport {
    pub dataset: PathBuf,
    pub verdict: Verdict,
    pub reasons: Vec<String>,
    /// "simulator" (Cassie layouts: normalised score in MuJoCo on the dataset's commands),
    /// "environment" (a run recipe's dataset: D4RL's protocol in its environment, see
    /// `evaluate::in_env`) or "held-out actions" (any other dataset: R² of the policy on every
    /// tenth episode, which is left out of training).
    pub scoring: &'static str,
    pub checks: DataChecks,
    /// How many actions the data holds near each state (`inspect --deep` reports the same).
    pub action_coverage: Option<ActionCoverage>,
    pub scores: Vec<AlgoReport>,
    /// Per-command results of the best learner's final evaluation.
    pub commands: Vec<crate::evaluate::CommandResult>,
    pub random_returns: Vec<f64>,
    pub report: PathBuf,
    pub plot: Option<PathBuf>,
    pub metrics: Option<PathBuf>,
    pub seconds: f64,
}

/// Validates `dataset_dir` into the report folder `out` (staged: refused when it exists without
/// `force`, replaced whole once the new report is complete).
pub fn validate(
    dataset_dir: &Path,
    assets_dir: &Path,
    out: &Path,
    opts: &ValidateOptions,
    force: bool,
    reporter: &dyn Reporter<TrainProgress>,
) -> Result<ValidateReport> {
    let stage = stage_out(out, force, cassette_data::output::Kind::ValidateReport)?;
    let report = validate_into(dataset_dir, assets_dir, out, stage.tmp(), opts, reporter)?;
    stage.commit()?;
    Ok(report)
}

const REPORT_FILE: &str = "validate.json";

/// `validate`, writing into `dir` what will be at `out`: check the data in one pass, train the
/// three learners only if it passes, then decide.
fn validate_into(
    dataset_dir: &Path,
    assets_dir: &Path,
    out: &Path,
    dir: &Path,
    opts: &ValidateOptions,
    reporter: &dyn Reporter<TrainProgress>,
) -> Result<ValidateReport> {
    let started = std::time::Instant::now();
    let dataset = Dataset::open(dataset_dir)?;
    let spec = dataset.manifest.spec.clone();
    // Cassie layouts are replayed in the simulator; any other dataset (e.g. an imported D4RL file
    // of another robot) is scored offline on held-out episodes and needs no assets.
    let layout = cassette_sim::sim::observe::Layout::parse(&spec.observation_layout).ok();
    // A run recipe's dataset names its environment: scored there by D4RL's protocol.
    let env = in_env::env_of(&spec);
    let scoring = match (layout, env) {
        (Some(_), _) => "simulator",
        (None, Some(_)) => "environment",
        (None, None) => "held-out actions",
    };
    let scanned = scan(&dataset, layout.is_some() || env.is_some(), action_envelope(layout, assets_dir)?)?;
    let mut report = untrained_report(dataset_dir, out, scoring, &scanned.checks);
    report.action_coverage = scanned.coverage.clone();
    let mut reasons = scanned.checks.problems();
    if !reasons.is_empty() {
        reasons.push("not trained: fix the data first".into());
        report.reasons = reasons;
        return finish(report, dir, started);
    }

    let (buffer, targets, heldout) = learner_inputs(&dataset, scanned, layout.is_some())?;
    let scorers = Scorers { targets: targets.as_ref(), env, heldout: heldout.as_ref() };
    let (runs, random_returns) = train_all(&buffer, &spec, &scorers, assets_dir, opts, reporter)?;
    report.random_returns = random_returns;
    write_runs(&mut report, &runs, &dataset.manifest.name, heldout.is_some(), out, dir)?;
    conclude(&mut report, &runs, heldout.is_some().then_some(spec.observation_layout.as_str()));
    if let Some(w) = report.action_coverage.as_ref().and_then(ActionCoverage::warning) {
        report.reasons.push(w);
    }
    if let Some(id) = env {
        let n = in_env::episodes_for(id);
        report.reasons.push(format!("scored in {id} by D4RL's protocol: {n} seeded episodes, the mean return normalised with D4RL's reference returns"));
    }
    finish(report, dir, started)
}

/// Where a Cassie layout's actions may lie (from the model's joint ranges and torque limits), so
/// the checks can flag actions outside it; `None` for other datasets, which need no assets.
fn action_envelope(layout: Option<Layout>, assets_dir: &Path) -> Result<Option<Vec<[f64; 2]>>> {
    layout.map(|l| cassette_sim::policy::envelope::action_envelope(l, assets_dir)).transpose()
}

/// What one pass over the data gathers: the checks, plus the evaluation targets and the replay
/// buffer's columns (datasets scored in simulation) or the episodes for the held-out split (others).
struct Scanned {
    checks: DataChecks,
    simulated: bool,
    targets: TargetScan,
    /// `None` once an episode did not fit (a non-finite value, which fails the checks anyway).
    columns: Option<Columns>,
    kept: Vec<Episode>,
    coverage: Option<ActionCoverage>,
}

/// Reads every episode once, so a large dataset is not read again before training.
fn scan(dataset: &Dataset, simulated: bool, envelope: Option<Vec<[f64; 2]>>) -> Result<Scanned> {
    let spec = &dataset.manifest.spec;
    let mut check = DataCheck::new(spec.obs_dim(), spec.act_dim(), envelope);
    let mut targets = TargetScan::for_spec(spec);
    let (mut kept, mut columns) = (vec![], Some(Columns::new(spec.obs_dim(), spec.act_dim())));
    let mut coverage = CoverageScan::new(spec, &dataset.manifest.stats, &CoverageOptions::default());
    for ep in dataset.episodes() {
        let ep = ep?;
        check.add(&ep);
        coverage.add(&ep);
        if simulated {
            targets.add(&ep);
            if columns.as_mut().is_some_and(|c| c.push(&ep).is_err()) {
                columns = None;
            }
        } else {
            kept.push(ep);
        }
    }
    Ok(Scanned { checks: check.result, simulated, targets, columns, kept, coverage: coverage.finish() })
}

/// The report as it stands before any training: the checks and where the report will be.
fn untrained_report(dataset_dir: &Path, out: &Path, scoring: &'static str, checks: &DataChecks) -> ValidateReport {
    ValidateReport {
        dataset: dataset_dir.to_path_buf(),
        verdict: Verdict::Broken,
        reasons: vec![],
        scoring,
        checks: checks.clone(),
        action_coverage: None,
        scores: vec![],
        commands: vec![],
        random_returns: vec![],
        report: out.join(REPORT_FILE),
        plot: None,
        metrics: None,
        seconds: 0.0,
    }
}

/// The replay buffer and what scores the learners: simulator targets for Cassie layouts, nothing
/// more for an environment's dataset (scored by D4RL's protocol), else a held-out split (which
/// takes every tenth episode out of the buffer).
fn learner_inputs(
    dataset: &Dataset,
    scanned: Scanned,
    cassie: bool,
) -> Result<(ReplayBuffer, Option<EvalTargets>, Option<HeldOut>)> {
    let spec = &dataset.manifest.spec;
    if scanned.simulated {
        let buffer = match scanned.columns {
            Some(c) => c.finish().map_err(|e| e.in_dataset(&dataset.dir))?,
            None => ReplayBuffer::from_dataset(dataset, 2)?,
        };
        let targets = if cassie { Some(EvalTargets::new(dataset, scanned.targets, MAX_EVAL_COMMANDS)?) } else { None };
        return Ok((buffer, targets, None));
    }
    let (buffer, heldout) =
        HeldOut::split(spec.obs_dim(), spec.act_dim(), &scanned.kept).map_err(|e| e.in_dataset(&dataset.dir))?;
    Ok((buffer, None, Some(heldout)))
}

/// Writes each learner's policy, the metrics of all three and their curves into `dir`, and lists
/// them in the report under the names they will have at `out`. A plot that fails is a reason, not an error.
fn write_runs(
    report: &mut ValidateReport,
    runs: &[(RunResult, Option<EvalResult>)],
    name: &str,
    offline: bool,
    out: &Path,
    dir: &Path,
) -> Result<()> {
    for (r, _) in runs {
        let file = format!("{}.safetensors", r.algo.name());
        cassette_data::output::write_file(&dir.join(&file), &r.checkpoint)?;
        report.scores.push(AlgoReport::of(r, out.join(file)));
    }
    let rows: Vec<(&str, &[run::MetricsRow])> = runs.iter().map(|(r, _)| (r.algo.name(), r.rows.as_slice())).collect();
    metrics::write_metrics(&dir.join("metrics.parquet"), &rows)?;
    report.metrics = Some(out.join("metrics.parquet"));
    let curves: Vec<_> = runs.iter().map(|(r, _)| curve_of(r)).collect();
    let title = format!("validate {name}: BC, TD3, TD3+BC");
    let axis = if offline { "held-out action R² (%)" } else { "normalised score" };
    match plot::write_curves(&dir.join("curves.png"), &title, axis, Some(LEARNABLE_SCORE), &curves) {
        Ok(()) => report.plot = Some(out.join("curves.png")),
        Err(e) => report.reasons.push(format!("(no plot: {e})")),
    }
    Ok(())
}

/// The verdict and its reasons (ahead of any plot note), and the per-command detail of the best
/// learner that counts. `offline_layout` names the layout of a dataset scored on held-out actions.
fn conclude(report: &mut ValidateReport, runs: &[(RunResult, Option<EvalResult>)], offline_layout: Option<&str>) {
    let (verdict, mut why) = decide(&report.scores);
    if let Some(layout) = offline_layout {
        why.push(format!(
            "scored offline: no simulator here replays observation layout {layout:?}; R² of the policy on the actions of every tenth episode, left out of training"
        ));
    }
    report.verdict = verdict;
    report.reasons.splice(0..0, why);
    let best = runs
        .iter()
        .filter(|(r, _)| r.algo != Algo::Td3)
        .filter_map(|(_, last)| last.as_ref())
        .max_by(|a, b| a.normalized_score.total_cmp(&b.normalized_score));
    report.commands = best.map(|e| e.commands.clone()).unwrap_or_default();
}

/// BC, TD3 and TD3+BC side by side on `opts.workers` threads, each scored in the simulator
/// (`targets`) or on held-out actions; the runs in `Algo::ALL` order with the per-command detail
/// of their last simulator evaluation, and R_random per command.
/// What scores the learners: one of Cassie's targets, an environment, or held-out actions.
struct Scorers<'a> {
    targets: Option<&'a EvalTargets>,
    env: Option<EnvId>,
    heldout: Option<&'a HeldOut>,
}

fn train_all(
    buffer: &ReplayBuffer,
    spec: &cassette_data::dataset::DatasetSpec,
    scorers: &Scorers<'_>,
    assets_dir: &Path,
    opts: &ValidateOptions,
    reporter: &dyn Reporter<TrainProgress>,
) -> Result<(Vec<(RunResult, Option<EvalResult>)>, Vec<f64>)> {
    let (targets, heldout) = (scorers.targets, scorers.heldout);
    let mut random_returns = vec![];
    let mut evaluators = vec![];
    if let Some(t) = targets {
        let first = Evaluator::new(assets_dir, t.clone(), opts.seed)?;
        random_returns = first.random_returns.clone();
        evaluators.push(first);
    }
    let evaluators = Mutex::new(evaluators);

    // Longest jobs first so the two workers finish together.
    let jobs = Mutex::new(vec![Algo::Bc, Algo::Td3, Algo::Td3Bc]);
    // Each run with the per-command detail of its last simulator evaluation.
    let results: Mutex<Vec<Result<(RunResult, Option<EvalResult>)>>> = Mutex::new(vec![]);
    std::thread::scope(|s| {
        for _ in 0..opts.workers.clamp(1, 3) {
            s.spawn(|| {
                let ev = match (evaluators.lock().unwrap().pop(), targets, scorers.env) {
                    (Some(ev), _, _) => Ok(Some(SimScorer::Cassie(ev))),
                    (None, Some(t), _) => Evaluator::with_random_returns(assets_dir, t.clone(), random_returns.clone())
                        .map(|e| Some(SimScorer::Cassie(e))),
                    (None, None, Some(id)) => {
                        EnvEvaluator::new(id, assets_dir, opts.seed).map(|e| Some(SimScorer::Env(e)))
                    }
                    (None, None, None) => Ok(None),
                };
                let mut ev = match ev {
                    Ok(ev) => ev,
                    Err(e) => return results.lock().unwrap().push(Err(e)),
                };
                loop {
                    let Some(algo) = jobs.lock().unwrap().pop() else { break };
                    let ro = RunOptions {
                        algo,
                        steps: opts.steps,
                        eval_every: opts.eval_every,
                        log_every: 100,
                        seed: opts.seed,
                        threads: 1,
                        alpha: None,
                    };
                    let mut offline = heldout;
                    let scorer: Option<&mut dyn Scorer> = match (ev.as_mut(), offline.as_mut()) {
                        (Some(e), _) => Some(e),
                        (None, Some(h)) => Some(h),
                        (None, None) => None,
                    };
                    let r = run::run(buffer, spec, scorer, &ro, reporter);
                    let last = ev.as_mut().and_then(SimScorer::take_last);
                    results.lock().unwrap().push(r.map(|r| {
                        let last = last.filter(|_| r.final_score.is_some());
                        (r, last)
                    }));
                }
            });
        }
    });
    let mut runs = results.into_inner().unwrap().into_iter().collect::<Result<Vec<_>>>()?;
    runs.sort_by_key(|(r, _)| Algo::ALL.iter().position(|a| *a == r.algo));
    Ok((runs, random_returns))
}

/// The verdict from the learners' scores (the data checks already passed). A NaN/inf loss in BC or
/// TD3+BC, or any BC blow-up, is broken. A finite Q blow-up of TD3 or TD3+BC is reported but does
/// not decide: value overestimation on small, narrow datasets is the known failure of offline
/// TD3-style learners (the seed study saw it on every Cassie set), while BC may still learn.
pub fn decide(scores: &[AlgoReport]) -> (Verdict, Vec<String>) {
    let mut reasons = vec![];
    let mut broken = false;
    for s in scores {
        let Some(d) = &s.divergence else { continue };
        let fatal = s.algo == Algo::Bc || (s.algo == Algo::Td3Bc && d.nonfinite);
        broken |= fatal;
        let note = match (fatal, s.algo) {
            (true, _) => String::new(),
            (false, Algo::Td3) => {
                " — offline TD3 without the BC term is expected to overestimate; not held against the data".into()
            }
            (false, _) => " — Q overestimation, usual with few transitions; the verdict rests on the scores".into(),
        };
        reasons.push(format!("{} diverged at update {}: {}{note}", s.algo.name(), d.step, d.what));
    }
    if broken {
        return (Verdict::Broken, reasons);
    }
    let best = scores
        .iter()
        .filter(|s| s.algo != Algo::Td3)
        .filter_map(|s| s.best_score.map(|b| (s.algo, b)))
        .max_by(|a, b| a.1.total_cmp(&b.1));
    match best {
        Some((algo, b)) if b >= LEARNABLE_SCORE => {
            reasons.insert(0, format!("{} reached {b:.1} normalised score (≥ {LEARNABLE_SCORE})", algo.name()));
            (Verdict::Learnable, reasons)
        }
        Some((algo, b)) => {
            reasons.insert(0, format!("best learner {} reached only {b:.1} normalised score (< {LEARNABLE_SCORE}); more data coverage or a longer run may help", algo.name()));
            (Verdict::Weak, reasons)
        }
        None => decide_offline(scores, reasons),
    }
}

/// The verdict from held-out action R² (datasets the simulator cannot replay): learnable when BC
/// or TD3+BC explains at least half of the held-out action variance.
fn decide_offline(scores: &[AlgoReport], mut reasons: Vec<String>) -> (Verdict, Vec<String>) {
    let best = scores
        .iter()
        .filter(|s| s.algo != Algo::Td3)
        .filter_map(|s| s.best_heldout_r2.map(|b| (s.algo, b)))
        .max_by(|a, b| a.1.total_cmp(&b.1));
    let threshold = LEARNABLE_SCORE / 100.0;
    match best {
        Some((algo, r2)) if r2 >= threshold => {
            reasons.insert(
                0,
                format!(
                    "{} explains {:.0}% of the held-out action variance (R² {r2:.2} ≥ {threshold})",
                    algo.name(),
                    100.0 * r2
                ),
            );
            (Verdict::Learnable, reasons)
        }
        Some((algo, r2)) => {
            reasons.insert(0, format!("best learner {} explains only {:.0}% of the held-out action variance (R² {r2:.2} < {threshold}): the actions are hard to predict from the observations", algo.name(), 100.0 * r2.max(0.0)));
            (Verdict::Weak, reasons)
        }
        None => {
            reasons.insert(0, "no evaluation ran".into());
            (Verdict::Weak, reasons)
        }
    }
}

fn finish(mut report: ValidateReport, dir: &Path, started: std::time::Instant) -> Result<ValidateReport> {
    report.seconds = started.elapsed().as_secs_f64();
    let json = serde_json::to_vec_pretty(&report).map_err(|e| Error::json(&report.report, e))?;
    cassette_data::output::write_file(&dir.join(REPORT_FILE), &json)?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::run::Divergence;

    fn report(algo: Algo, best: Option<f64>, diverged: bool) -> AlgoReport {
        AlgoReport {
            algo,
            steps: 10,
            updates_per_s: 1.0,
            final_score: best,
            best_score: best,
            speed_error: None,
            fall_rate: None,
            divergence: diverged.then(|| Divergence { step: 7, what: "critic loss is NaN".into(), nonfinite: true }),
            heldout_r2: None,
            best_heldout_r2: None,
            policy: PathBuf::new(),
        }
    }

    #[test]
    fn verdicts_follow_the_rules() {
        let (v, r) = decide(&[
            report(Algo::Bc, Some(55.0), false),
            report(Algo::Td3, Some(1.0), false),
            report(Algo::Td3Bc, Some(20.0), false),
        ]);
        assert_eq!(v, Verdict::Learnable);
        assert!(r[0].starts_with("bc reached 55.0"), "{r:?}");
        let (v, _) = decide(&[
            report(Algo::Bc, Some(30.0), false),
            report(Algo::Td3, Some(90.0), false),
            report(Algo::Td3Bc, Some(49.9), false),
        ]);
        assert_eq!(v, Verdict::Weak, "TD3 alone never makes a dataset learnable");
        let (v, r) = decide(&[report(Algo::Bc, Some(80.0), false), report(Algo::Td3Bc, None, true)]);
        assert_eq!(v, Verdict::Broken);
        assert!(r[0].contains("td3bc diverged at update 7"), "{r:?}");
        let mut blowup = report(Algo::Td3Bc, Some(5.0), true);
        blowup.divergence.as_mut().unwrap().nonfinite = false;
        let (v, r) = decide(&[report(Algo::Bc, Some(80.0), false), report(Algo::Td3, None, true), blowup]);
        assert_eq!(v, Verdict::Learnable, "finite Q blow-ups are reported, not held against the data");
        assert!(r.iter().any(|x| x.contains("td3 diverged") && x.contains("expected")), "{r:?}");
        assert!(r.iter().any(|x| x.contains("td3bc diverged") && x.contains("overestimation")), "{r:?}");
        let (v, _) = decide(&[report(Algo::Bc, None, true), report(Algo::Td3Bc, Some(90.0), false)]);
        assert_eq!(v, Verdict::Broken, "a BC blow-up is broken data or a broken trainer");
        let offline =
            |algo, r2: f64| AlgoReport { best_heldout_r2: Some(r2), heldout_r2: Some(r2), ..report(algo, None, false) };
        let (v, r) = decide(&[offline(Algo::Bc, 0.8), offline(Algo::Td3, 0.1), offline(Algo::Td3Bc, 0.3)]);
        assert_eq!(v, Verdict::Learnable);
        assert!(r[0].starts_with("bc explains 80%"), "{r:?}");
        let (v, _) = decide(&[offline(Algo::Bc, 0.2), offline(Algo::Td3, 0.9), offline(Algo::Td3Bc, 0.49)]);
        assert_eq!(v, Verdict::Weak);
    }
}
