//! `cassette validate`: data checks, then BC, TD3 and TD3+BC at a few values of α for a short
//! budget on two threads, each evaluated in the simulator, then two verdicts with their reasons.
//!
//! The two questions have different answers on the same data (the seed study's point), so each
//! gets its own verdict:
//! - **behaviour cloning**: can BC recover the behaviour? Learnable when BC's final evaluation
//!   reaches ≥ 50 normalised score; broken when BC diverges.
//! - **offline RL**: can TD3+BC learn from it? Judged on the α whose critic stays inside the
//!   return bound (mean Q ≤ max|r| / (1 − γ), what no return the rewards allow can exceed) with the
//!   best final score: learnable when that score is ≥ 50; weak when it is lower or no α keeps its
//!   critic inside the bound. The reasons give the evidence: each α's score and Q, the action
//!   coverage (one action per state leaves the critic nothing to compare) and how far the reward
//!   separates the dataset's best and worst episodes.
//!
//! The overall `verdict` is **broken** when the data fails a check (NaN/inf, next_observations
//! misaligned, actions outside the PD-target envelope) or either question is, **learnable** when
//! either is, **weak** otherwise. Datasets the simulator cannot replay (another robot's D4RL file)
//! are scored offline instead: BC is learnable when it explains ≥ 50% of the variance of held-out
//! actions (every tenth episode, left out of training), and the offline-RL question is unscored
//! (a policy meant to improve on the data cannot be scored against its actions). TD3 without the
//! BC term is reported but never decides: offline TD3 is expected to overestimate Q on narrow data.
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use serde::Serialize;

use super::checks::{DataCheck, DataChecks};
use super::{AlgoReport, MAX_EVAL_COMMANDS, curve_of, metrics, stage_out};
use crate::evaluate::{EnvEvaluator, EvalResult, EvalTargets, Evaluator, HeldOut, SimScorer, TargetScan, in_env};
use crate::train::ReplayBuffer;
use crate::train::buffer::Columns;
use crate::train::run::{self, Algo, AlgoAlpha, PAPER_ALPHA, RunOptions, RunResult, Scorer, TrainProgress};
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
    /// TD3+BC's α values, one run each.
    pub alphas: Vec<f64>,
    /// Score on this Cassie dataset's commands instead of the dataset's own (as `train --eval-on`).
    pub eval_on: Option<PathBuf>,
}

impl Default for ValidateOptions {
    fn default() -> Self {
        ValidateOptions {
            steps: DEFAULT_STEPS,
            eval_every: DEFAULT_STEPS / 10,
            seed: 0,
            workers: 2,
            alphas: DEFAULT_ALPHAS.to_vec(),
            eval_on: None,
        }
    }
}

/// Updates per learner (docs/training.md gives the minutes this takes on 2 cores).
pub const DEFAULT_STEPS: u64 = 20_000;

/// TD3+BC's α values: the paper's 2.5, and two that weigh the BC term more, which small or narrow
/// data needs (docs/results/cassie-offline-rl.md: 0.25 learns where 2.5 falls).
pub const DEFAULT_ALPHAS: [f64; 3] = [0.25, 1.0, PAPER_ALPHA];

/// The learners `validate` trains, in the order it reports them: BC, TD3, then TD3+BC per α.
pub fn learners(opts: &ValidateOptions) -> Vec<AlgoAlpha> {
    let mut all = vec![AlgoAlpha { algo: Algo::Bc, alpha: None }, AlgoAlpha { algo: Algo::Td3, alpha: None }];
    all.extend(opts.alphas.iter().map(|&a| AlgoAlpha { algo: Algo::Td3Bc, alpha: Some(a) }));
    all
}

/// A learner's training event, tagged with its place in [`learners`] (one progress bar each).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LearnerProgress {
    pub learner: usize,
    pub event: TrainProgress,
}

/// Forwards one run's events to validate's reporter under the run's index.
struct Tagged<'a> {
    learner: usize,
    to: &'a dyn Reporter<LearnerProgress>,
}

impl Reporter<TrainProgress> for Tagged<'_> {
    fn report(&self, event: TrainProgress) {
        self.to.report(LearnerProgress { learner: self.learner, event });
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Verdict {
    Learnable,
    Weak,
    Broken,
    /// The question cannot be scored here (offline RL on a dataset no simulator replays).
    Unscored,
}

/// One question's answer: the verdict and the evidence for it.
#[derive(Debug, Clone, Serialize)]
pub struct Answer {
    pub verdict: Verdict,
    pub reasons: Vec<String>,
}

/// How far the reward separates the dataset's episodes: each episode's mean reward per step
/// against the mean of the episodes with its command (so a grid of speeds, whose rewards differ by
/// command, is not taken for a mix of good and bad behaviour), averaged over its best and worst
/// quarter of episodes.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct RewardSeparation {
    pub episodes: usize,
    /// Mean reward per step over all episodes.
    pub mean_rate: f64,
    /// The best and the worst quarter's mean difference from their command's mean.
    pub best_quarter: f64,
    pub worst_quarter: f64,
    /// (best − worst) / |mean rate|.
    pub gap: f64,
}

/// Below this gap the reward barely tells the data's good behaviour from its bad.
const SEPARATION_GAP: f64 = 0.1;

impl RewardSeparation {
    /// From each episode's command (its first step's speed and turn rate) and mean reward per
    /// step; `None` with fewer than four episodes.
    fn of(episodes: &[([u32; 2], f64)]) -> Option<RewardSeparation> {
        if episodes.len() < 4 {
            return None;
        }
        let mut by_command: std::collections::BTreeMap<[u32; 2], (f64, usize)> = Default::default();
        for (key, rate) in episodes {
            let e = by_command.entry(*key).or_default();
            *e = (e.0 + rate, e.1 + 1);
        }
        let mut diffs: Vec<f64> = episodes
            .iter()
            .map(|(key, rate)| {
                let (sum, n) = by_command[key];
                rate - sum / n as f64
            })
            .collect();
        diffs.sort_by(f64::total_cmp);
        let q = diffs.len() / 4;
        let mean = |s: &[f64]| s.iter().sum::<f64>() / s.len() as f64;
        let (worst, best) = (mean(&diffs[..q]), mean(&diffs[diffs.len() - q..]));
        let mean_rate = episodes.iter().map(|e| e.1).sum::<f64>() / episodes.len() as f64;
        Some(RewardSeparation {
            episodes: episodes.len(),
            mean_rate,
            best_quarter: best,
            worst_quarter: worst,
            gap: (best - worst) / mean_rate.abs().max(1e-9),
        })
    }

    fn sentence(&self) -> String {
        let (b, w, g) = (self.best_quarter, self.worst_quarter, 100.0 * self.gap);
        let spread = format!(
            "the best quarter of episodes earns {b:+.3} per step against its command's mean, the worst {w:+.3}: {g:.0}% of the mean reward {:.3}",
            self.mean_rate
        );
        if self.gap < SEPARATION_GAP {
            format!(
                "the reward barely separates the dataset's episodes ({spread}), so there is little for offline RL to improve on beyond imitation"
            )
        } else {
            format!("the reward separates the dataset's episodes: {spread}")
        }
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct ValidateReport {
    pub dataset: PathBuf,
    /// Broken if the data or either question is, learnable if either question is, else weak.
    pub verdict: Verdict,
    /// Both answers' first reasons, then notes on the data and the scoring.
    pub reasons: Vec<String>,
    /// Can behaviour cloning recover the behaviour?
    pub behaviour_cloning: Answer,
    /// Can offline RL (TD3+BC) learn from the data?
    pub offline_rl: Answer,
    /// The α the offline-RL answer rests on: the best final score among those whose critic stayed
    /// inside the return bound.
    pub offline_rl_alpha: Option<f64>,
    /// max|r| / (1 − γ): no mean Q above it is a return the rewards allow.
    pub return_bound: Option<f64>,
    pub reward_separation: Option<RewardSeparation>,
    /// The Cassie dataset whose commands the scores are on, when not the dataset's own.
    pub eval_on: Option<PathBuf>,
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
    /// The budget: updates per learner, TD3+BC's α values and the seed.
    pub steps: u64,
    pub eval_every: u64,
    pub alphas: Vec<f64>,
    pub seed: u64,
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
    reporter: &dyn Reporter<LearnerProgress>,
) -> Result<ValidateReport> {
    let stage = stage_out(out, force, cassette_data::output::Kind::ValidateReport)?;
    let report = validate_into(dataset_dir, assets_dir, out, stage.tmp(), opts, reporter)?;
    stage.commit()?;
    Ok(report)
}

const REPORT_FILE: &str = "validate.json";

/// The report's `scoring` for a dataset no simulator replays (its offline-RL question is unscored).
pub const SCORED_ON_HELD_OUT: &str = "held-out actions";

/// `validate`, writing into `dir` what will be at `out`: check the data in one pass, train the
/// three learners only if it passes, then decide.
fn validate_into(
    dataset_dir: &Path,
    assets_dir: &Path,
    out: &Path,
    dir: &Path,
    opts: &ValidateOptions,
    reporter: &dyn Reporter<LearnerProgress>,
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
        (None, None) => SCORED_ON_HELD_OUT,
    };
    let scanned = scan(&dataset, layout.is_some() || env.is_some(), action_envelope(layout, assets_dir)?)?;
    let mut report = untrained_report(dataset_dir, out, scoring, &scanned.checks);
    (report.steps, report.eval_every, report.alphas, report.seed) =
        (opts.steps, opts.eval_every, opts.alphas.clone(), opts.seed);
    report.eval_on = opts.eval_on.clone();
    report.action_coverage = scanned.coverage.clone();
    report.reward_separation = RewardSeparation::of(&scanned.reward_rates);
    let mut reasons = scanned.checks.problems();
    if !reasons.is_empty() {
        reasons.push("not trained: fix the data first".into());
        report.behaviour_cloning = Answer { verdict: Verdict::Broken, reasons: reasons.clone() };
        report.offline_rl = Answer { verdict: Verdict::Broken, reasons: reasons.clone() };
        report.reasons = reasons;
        return finish(report, dir, started);
    }

    let (buffer, targets, heldout) = learner_inputs(&dataset, scanned, layout.is_some())?;
    let targets = match &opts.eval_on {
        None => targets,
        Some(on) => Some(super::targets_elsewhere(targets.as_ref(), None, dataset_dir, on)?),
    };
    let max_reward = buffer.max_abs_reward();
    // All-zero rewards bound nothing: any Q is noise around zero.
    report.return_bound = (max_reward > 0.0).then(|| max_reward / (1.0 - crate::train::td3_bc::DISCOUNT));
    let scorers = Scorers { targets: targets.as_ref(), env, heldout: heldout.as_ref() };
    let (runs, random_returns) = train_all(&buffer, &spec, &scorers, assets_dir, opts, reporter)?;
    report.random_returns = random_returns;
    write_runs(&mut report, &runs, &dataset.manifest.name, heldout.is_some(), out, dir)?;
    conclude(&mut report, &runs, heldout.is_some().then_some(spec.observation_layout.as_str()));
    // What the data lacks for offline RL, beside its answer when it is not learnable.
    let coverage = report.action_coverage.as_ref().and_then(ActionCoverage::warning);
    let separation = report.reward_separation.as_ref().map(RewardSeparation::sentence);
    if report.offline_rl.verdict == Verdict::Weak {
        report.offline_rl.reasons.extend(coverage.iter().chain(&separation).cloned());
    }
    report.reasons.extend(coverage.into_iter().chain(separation));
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
    /// Each episode's command (bit patterns of its first speed and turn rate) and mean reward per step.
    reward_rates: Vec<([u32; 2], f64)>,
}

/// Reads every episode once, so a large dataset is not read again before training.
fn scan(dataset: &Dataset, simulated: bool, envelope: Option<Vec<[f64; 2]>>) -> Result<Scanned> {
    let spec = &dataset.manifest.spec;
    let mut check = DataCheck::new(spec.obs_dim(), spec.act_dim(), envelope);
    let mut targets = TargetScan::for_spec(spec);
    let (mut kept, mut columns) = (vec![], Some(Columns::new(spec.obs_dim(), spec.act_dim())));
    let mut coverage = CoverageScan::new(spec, &dataset.manifest.stats, &CoverageOptions::default());
    let mut reward_rates = vec![];
    for ep in dataset.episodes() {
        let ep = ep?;
        check.add(&ep);
        coverage.add(&ep);
        if !ep.rewards.is_empty() {
            let command =
                [ep.command_speed.first(), ep.command_turn_rate.first()].map(|c| c.map_or(0, |c| c.to_bits()));
            reward_rates.push((command, ep.rewards.iter().map(|&r| r as f64).sum::<f64>() / ep.rewards.len() as f64));
        }
        if simulated {
            targets.add(&ep);
            if columns.as_mut().is_some_and(|c| c.push(&ep).is_err()) {
                columns = None;
            }
        } else {
            kept.push(ep);
        }
    }
    Ok(Scanned { checks: check.result, simulated, targets, columns, kept, coverage: coverage.finish(), reward_rates })
}

/// The report as it stands before any training: the checks and where the report will be.
fn untrained_report(dataset_dir: &Path, out: &Path, scoring: &'static str, checks: &DataChecks) -> ValidateReport {
    ValidateReport {
        dataset: dataset_dir.to_path_buf(),
        verdict: Verdict::Broken,
        reasons: vec![],
        behaviour_cloning: Answer { verdict: Verdict::Broken, reasons: vec![] },
        offline_rl: Answer { verdict: Verdict::Broken, reasons: vec![] },
        offline_rl_alpha: None,
        return_bound: None,
        reward_separation: None,
        eval_on: None,
        scoring,
        checks: checks.clone(),
        action_coverage: None,
        scores: vec![],
        commands: vec![],
        random_returns: vec![],
        report: out.join(REPORT_FILE),
        plot: None,
        metrics: None,
        steps: 0,
        eval_every: 0,
        alphas: vec![],
        seed: 0,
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

/// One learner's run with the per-command detail of its last simulator evaluation.
struct Run {
    learner: AlgoAlpha,
    result: RunResult,
    last: Option<EvalResult>,
}

/// Writes each learner's policy, the metrics of all and their curves into `dir`, and lists
/// them in the report under the names they will have at `out`. A plot that fails is a reason, not an error.
fn write_runs(
    report: &mut ValidateReport,
    runs: &[Run],
    name: &str,
    offline: bool,
    out: &Path,
    dir: &Path,
) -> Result<()> {
    let labels: Vec<String> = runs.iter().map(|r| r.learner.label()).collect();
    for (run, label) in runs.iter().zip(&labels) {
        let file = format!("{label}.safetensors");
        cassette_data::output::write_file(&dir.join(&file), &run.result.checkpoint)?;
        let mut entry = AlgoReport::of(&run.result, out.join(file));
        entry.alpha = run.learner.alpha;
        report.scores.push(entry);
    }
    let rows: Vec<(&str, &[run::MetricsRow])> =
        runs.iter().zip(&labels).map(|(r, l)| (l.as_str(), r.result.rows.as_slice())).collect();
    metrics::write_metrics(&dir.join("metrics.parquet"), &rows)?;
    report.metrics = Some(out.join("metrics.parquet"));
    let curves: Vec<_> = runs.iter().zip(&labels).map(|(r, l)| curve_of(&r.result, l)).collect();
    let title = format!("validate {name}: BC, TD3, TD3+BC");
    let axis = if offline { "held-out action R² (%)" } else { "normalised score" };
    match plot::write_curves(&dir.join("curves.png"), &title, axis, Some(LEARNABLE_SCORE), &curves) {
        Ok(()) => report.plot = Some(out.join("curves.png")),
        Err(e) => report.reasons.push(format!("(no plot: {e})")),
    }
    Ok(())
}

/// Both verdicts, the overall one and their reasons (ahead of any plot note), and the
/// per-command detail of the learner the best answer rests on. `offline_layout` names the layout
/// of a dataset scored on held-out actions.
fn conclude(report: &mut ValidateReport, runs: &[Run], offline_layout: Option<&str>) {
    let (bc, rl, alpha) = judge(&report.scores, report.return_bound, offline_layout.is_some());
    let mut why = vec![format!("behaviour cloning: {}", bc.reasons[0]), format!("offline RL: {}", rl.reasons[0])];
    if let Some(layout) = offline_layout {
        why.push(format!(
            "scored offline: no simulator here replays observation layout {layout:?}; R² of the policy on the actions of every tenth episode, left out of training"
        ));
    }
    report.verdict = overall(bc.verdict, rl.verdict);
    report.reasons.splice(0..0, why);
    // The per-command detail of the run the better answer rests on.
    let bc_run = runs.iter().find(|r| r.learner.algo == Algo::Bc);
    let rl_run = runs.iter().find(|r| r.learner.algo == Algo::Td3Bc && r.learner.alpha == alpha);
    let best = [bc_run, rl_run]
        .into_iter()
        .flatten()
        .filter_map(|r| r.last.as_ref())
        .max_by(|a, b| a.normalized_score.total_cmp(&b.normalized_score));
    report.commands = best.map(|e| e.commands.clone()).unwrap_or_default();
    report.behaviour_cloning = bc;
    report.offline_rl = rl;
    report.offline_rl_alpha = alpha;
}

/// Both questions' answers from the learners' scores, and the α offline RL's rests on: what a
/// report concludes, and what a calibration recomputes from a stored report (so the rules can
/// change without training again). `held_out`: scored on held-out actions, where offline RL's
/// question is unscored.
pub fn judge(scores: &[AlgoReport], return_bound: Option<f64>, held_out: bool) -> (Answer, Answer, Option<f64>) {
    let bc = decide_bc(scores);
    if held_out {
        let why = "not scored: improving on the data cannot be measured against its own actions; a simulator scores it";
        return (bc, Answer { verdict: Verdict::Unscored, reasons: vec![why.into()] }, None);
    }
    let (rl, alpha) = decide_offline_rl(scores, return_bound.unwrap_or(f64::INFINITY));
    (bc, rl, alpha)
}

/// Broken if either question is, learnable if either is, else weak.
fn overall(bc: Verdict, rl: Verdict) -> Verdict {
    match (bc, rl) {
        (Verdict::Broken, _) | (_, Verdict::Broken) => Verdict::Broken,
        (Verdict::Learnable, _) | (_, Verdict::Learnable) => Verdict::Learnable,
        _ => Verdict::Weak,
    }
}

/// What scores the learners: one of Cassie's targets, an environment, or held-out actions.
struct Scorers<'a> {
    targets: Option<&'a EvalTargets>,
    env: Option<EnvId>,
    heldout: Option<&'a HeldOut>,
}

/// Every learner of [`learners`] side by side on `opts.workers` threads, each scored in the
/// simulator (`targets`, an environment) or on held-out actions; the runs in [`learners`] order,
/// and R_random per command.
fn train_all(
    buffer: &ReplayBuffer,
    spec: &cassette_data::dataset::DatasetSpec,
    scorers: &Scorers<'_>,
    assets_dir: &Path,
    opts: &ValidateOptions,
    reporter: &dyn Reporter<LearnerProgress>,
) -> Result<(Vec<Run>, Vec<f64>)> {
    let (targets, heldout) = (scorers.targets, scorers.heldout);
    let mut random_returns = vec![];
    let mut evaluators = vec![];
    if let Some(t) = targets {
        let first = Evaluator::new(assets_dir, t.clone(), opts.seed)?;
        random_returns = first.random_returns.clone();
        evaluators.push(first);
    }
    let evaluators = Mutex::new(evaluators);

    let all = learners(opts);
    // Popped from the back: BC last, so the slow critic runs start first and the workers finish together.
    let jobs = Mutex::new(all.iter().copied().enumerate().collect::<Vec<_>>());
    let results: Mutex<Vec<Result<(usize, Run)>>> = Mutex::new(vec![]);
    std::thread::scope(|s| {
        for _ in 0..opts.workers.clamp(1, all.len()) {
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
                    let Some((index, learner)) = jobs.lock().unwrap().pop() else { break };
                    let ro = RunOptions {
                        algo: learner.algo,
                        steps: opts.steps,
                        eval_every: opts.eval_every,
                        log_every: 100,
                        seed: opts.seed,
                        threads: 1,
                        alpha: learner.alpha.map(|a| a as f32),
                    };
                    let mut offline = heldout;
                    let scorer: Option<&mut dyn Scorer> = match (ev.as_mut(), offline.as_mut()) {
                        (Some(e), _) => Some(e),
                        (None, Some(h)) => Some(h),
                        (None, None) => None,
                    };
                    let tagged = Tagged { learner: index, to: reporter };
                    let r = run::run(buffer, spec, scorer, &ro, &tagged);
                    let last = ev.as_mut().and_then(SimScorer::take_last);
                    results.lock().unwrap().push(r.map(|result| {
                        let last = last.filter(|_| result.final_score.is_some());
                        (index, Run { learner, result, last })
                    }));
                }
            });
        }
    });
    let mut runs = results.into_inner().unwrap().into_iter().collect::<Result<Vec<_>>>()?;
    runs.sort_by_key(|(i, _)| *i);
    Ok((runs.into_iter().map(|(_, r)| r).collect(), random_returns))
}

/// The label validate's reasons give a learner: `td3bc α=0.25`.
fn named(s: &AlgoReport) -> String {
    match s.alpha {
        Some(a) => format!("{} α={a}", s.algo.name()),
        None => s.algo.name().to_string(),
    }
}

/// The score a verdict rests on: the final simulator evaluation, else the final held-out R² (%).
fn final_of(s: &AlgoReport) -> Option<f64> {
    s.final_score.or(s.heldout_r2.map(|r| 100.0 * r))
}

/// Can behaviour cloning recover the behaviour? Broken on any BC blow-up (broken data or a broken
/// trainer), learnable when its final score (or held-out R², in %) is ≥ 50.
pub fn decide_bc(scores: &[AlgoReport]) -> Answer {
    let Some(bc) = scores.iter().find(|s| s.algo == Algo::Bc) else {
        return Answer { verdict: Verdict::Weak, reasons: vec!["BC did not run".into()] };
    };
    if let Some(d) = &bc.divergence {
        let why = format!("bc diverged at update {}: {}", d.step, d.what);
        return Answer { verdict: Verdict::Broken, reasons: vec![why] };
    }
    let falls = bc.fall_rate.map(|f| format!(", falls {:.0}%", 100.0 * f)).unwrap_or_default();
    match (bc.final_score, bc.heldout_r2) {
        (Some(f), _) if f >= LEARNABLE_SCORE => Answer {
            verdict: Verdict::Learnable,
            reasons: vec![format!("bc reached {f:.1} normalised score (≥ {LEARNABLE_SCORE}){falls}")],
        },
        (Some(f), _) => Answer {
            verdict: Verdict::Weak,
            reasons: vec![format!(
                "bc reached only {f:.1} normalised score (< {LEARNABLE_SCORE}){falls}; more data coverage or a longer run may help"
            )],
        },
        (None, Some(r2)) if r2 >= LEARNABLE_SCORE / 100.0 => Answer {
            verdict: Verdict::Learnable,
            reasons: vec![format!(
                "bc explains {:.0}% of the held-out action variance (R² {r2:.2} ≥ {})",
                100.0 * r2,
                LEARNABLE_SCORE / 100.0
            )],
        },
        (None, Some(r2)) => Answer {
            verdict: Verdict::Weak,
            reasons: vec![format!(
                "bc explains only {:.0}% of the held-out action variance (R² {r2:.2} < {}): the actions are hard to predict from the observations",
                100.0 * r2.max(0.0),
                LEARNABLE_SCORE / 100.0
            )],
        },
        (None, None) => Answer { verdict: Verdict::Weak, reasons: vec!["no evaluation of bc ran".into()] },
    }
}

/// Can offline RL learn from the data? Each TD3+BC α is judged by its final score and whether its
/// critic stayed inside `bound` (a mean Q above the largest return the rewards allow is
/// overestimation, which grows with training); the answer rests on the best α that stayed inside.
/// A NaN/inf loss fails its α; at every α it is broken. Returns the answer and that α.
pub fn decide_offline_rl(scores: &[AlgoReport], bound: f64) -> (Answer, Option<f64>) {
    let runs: Vec<&AlgoReport> = scores.iter().filter(|s| s.algo == Algo::Td3Bc).collect();
    if runs.is_empty() {
        return (Answer { verdict: Verdict::Weak, reasons: vec!["TD3+BC did not run".into()] }, None);
    }
    let mut reasons = vec![];
    // A NaN/inf loss at one α is that α failing; at every α it is the trainer or the data.
    let nonfinite = |s: &AlgoReport| s.divergence.as_ref().is_some_and(|d| d.nonfinite);
    if runs.iter().all(|s| nonfinite(s)) {
        let (s, d) = (runs[0], runs[0].divergence.as_ref().expect("diverged"));
        let why = format!("{} diverged at update {}: {} (and every other α)", named(s), d.step, d.what);
        return (Answer { verdict: Verdict::Broken, reasons: vec![why] }, None);
    }
    let inside = |s: &AlgoReport| {
        s.divergence.is_none() && s.q_max.is_none_or(|q| q <= bound) && s.q_min.is_none_or(|q| q >= -bound)
    };
    if runs.len() > 1 {
        let finals: Vec<f64> = runs.iter().filter_map(|s| final_of(s)).collect();
        let (lo, hi) = finals.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &f| (l.min(f), h.max(f)));
        let each: Vec<String> = runs
            .iter()
            .map(|s| {
                let f = final_of(s).map_or("diverged".into(), |f| format!("{f:.1}"));
                let q = s.q_max.map_or(String::new(), |q| format!(", Q ≤ {q:.0}"));
                let out = if inside(s) || s.divergence.is_some() { "" } else { ", critic past the bound" };
                format!("α={} {f}{q}{out}", s.alpha.unwrap_or(PAPER_ALPHA))
            })
            .collect();
        let spread = if finals.len() > 1 { format!(" (spread {:.1})", hi - lo) } else { String::new() };
        reasons.push(format!("TD3+BC over α: {}{spread}", each.join("; ")));
    }
    let chosen = runs
        .iter()
        .filter(|s| inside(s))
        .filter_map(|s| final_of(s).map(|f| (*s, f)))
        .max_by(|a, b| a.1.total_cmp(&b.1));
    let bc = scores.iter().find(|s| s.algo == Algo::Bc).and_then(final_of);
    let Some((s, f)) = chosen else {
        let worst = runs.iter().filter_map(|s| s.q_max).reduce(f64::max);
        let seen = worst.map_or(String::new(), |q| format!(" (Q up to {q:.0})"));
        reasons.insert(
            0,
            format!(
                "no α kept its critic inside the return bound (|mean Q| ≤ {bound:.0}, max|r|/(1−γ)) without diverging: the critics overestimate{seen}, and longer training makes it worse"
            ),
        );
        return (Answer { verdict: Verdict::Weak, reasons }, None);
    };
    let q = match s.q_max {
        Some(q) if bound.is_finite() => format!(", mean Q ≤ {q:.0} inside the return bound {bound:.0}"),
        Some(q) => format!(", mean Q ≤ {q:.0} (every reward is 0: no return bound)"),
        None => String::new(),
    };
    let falls = s.fall_rate.map(|x| format!(", falls {:.0}%", 100.0 * x)).unwrap_or_default();
    let against_bc = match bc {
        Some(b) if f > b + 5.0 => format!("; beats bc ({b:.1})"),
        Some(b) => format!("; does not beat bc ({b:.1})"),
        None => String::new(),
    };
    let alpha = s.alpha.unwrap_or(PAPER_ALPHA);
    if f >= LEARNABLE_SCORE {
        reasons.insert(
            0,
            format!("{} reached {f:.1} normalised score (≥ {LEARNABLE_SCORE}){q}{falls}{against_bc}", named(s)),
        );
        (Answer { verdict: Verdict::Learnable, reasons }, Some(alpha))
    } else {
        reasons.insert(
            0,
            format!(
                "the best α inside the return bound, {alpha}, reached only {f:.1} normalised score (< {LEARNABLE_SCORE}){q}{falls}{against_bc}"
            ),
        );
        (Answer { verdict: Verdict::Weak, reasons }, Some(alpha))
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

    fn report(algo: Algo, last: Option<f64>, diverged: bool) -> AlgoReport {
        AlgoReport {
            algo,
            alpha: None,
            steps: 10,
            updates_per_s: 1.0,
            final_score: last,
            best_score: last,
            speed_error: None,
            fall_rate: None,
            divergence: diverged.then(|| Divergence { step: 7, what: "critic loss is NaN".into(), nonfinite: true }),
            q_max: None,
            q_min: None,
            heldout_r2: None,
            best_heldout_r2: None,
            policy: PathBuf::new(),
        }
    }

    fn td3bc(alpha: f64, last: f64, q_max: f64) -> AlgoReport {
        AlgoReport { alpha: Some(alpha), q_max: Some(q_max), ..report(Algo::Td3Bc, Some(last), false) }
    }

    #[test]
    fn behaviour_cloning_is_judged_on_bc_alone() {
        let a = decide_bc(&[report(Algo::Bc, Some(55.0), false), report(Algo::Td3Bc, Some(20.0), false)]);
        assert_eq!(a.verdict, Verdict::Learnable);
        assert!(a.reasons[0].starts_with("bc reached 55.0"), "{a:?}");
        let a = decide_bc(&[report(Algo::Bc, Some(30.0), false), report(Algo::Td3Bc, Some(90.0), false)]);
        assert_eq!(a.verdict, Verdict::Weak, "TD3+BC's score does not answer BC's question");
        let a = decide_bc(&[report(Algo::Bc, None, true)]);
        assert_eq!(a.verdict, Verdict::Broken, "a BC blow-up is broken data or a broken trainer");
        let offline =
            |r2: f64| AlgoReport { heldout_r2: Some(r2), best_heldout_r2: Some(r2), ..report(Algo::Bc, None, false) };
        let a = decide_bc(&[offline(0.8)]);
        assert_eq!(a.verdict, Verdict::Learnable);
        assert!(a.reasons[0].starts_with("bc explains 80%"), "{a:?}");
        assert_eq!(decide_bc(&[offline(0.2)]).verdict, Verdict::Weak);
    }

    #[test]
    fn offline_rl_rests_on_the_best_alpha_whose_critic_stays_inside_the_bound() {
        let bc = report(Algo::Bc, Some(100.0), false);
        // α = 2.5 scores higher at this moment but its critic is past the bound: it does not count.
        let (a, alpha) = decide_offline_rl(
            &[bc.clone(), td3bc(0.25, 95.0, 31.0), td3bc(1.0, 75.0, 80.0), td3bc(2.5, 97.0, 185.0)],
            100.0,
        );
        assert_eq!((a.verdict, alpha), (Verdict::Learnable, Some(0.25)), "{a:?}");
        assert!(a.reasons[0].starts_with("td3bc α=0.25 reached 95.0"), "{a:?}");
        assert!(a.reasons[0].contains("does not beat bc"), "{a:?}");
        assert!(a.reasons[1].contains("α=2.5 97.0, Q ≤ 185, critic past the bound"), "{a:?}");
        assert!(a.reasons[1].contains("spread 22.0"), "{a:?}");
        // Every critic past the bound: weak, whatever the scores say now.
        let (a, alpha) = decide_offline_rl(&[bc.clone(), td3bc(0.25, 60.0, 120.0), td3bc(2.5, 70.0, 300.0)], 100.0);
        assert_eq!((a.verdict, alpha), (Verdict::Weak, None));
        assert!(a.reasons[0].starts_with("no α kept its critic inside the return bound"), "{a:?}");
        // Inside the bound but low: weak, naming the α.
        let (a, alpha) = decide_offline_rl(&[bc, td3bc(0.25, 14.0, 40.0), td3bc(2.5, -8.0, 190.0)], 100.0);
        assert_eq!((a.verdict, alpha), (Verdict::Weak, Some(0.25)));
        assert!(a.reasons[0].contains("0.25, reached only 14.0"), "{a:?}");
        // A stopped run does not count even when its last Q was inside the bound.
        let mut blowup = td3bc(2.5, 99.0, 60.0);
        blowup.divergence = Some(Divergence { step: 7, what: "mean Q".into(), nonfinite: false });
        let (a, alpha) = decide_offline_rl(&[td3bc(0.25, 80.0, 50.0), blowup], 100.0);
        assert_eq!((a.verdict, alpha), (Verdict::Learnable, Some(0.25)), "{a:?}");
        // A critic running away below −bound is past it too.
        let low = AlgoReport { q_min: Some(-500.0), ..td3bc(0.25, 90.0, 10.0) };
        let (a, alpha) = decide_offline_rl(&[low, td3bc(1.0, 70.0, 40.0)], 100.0);
        assert_eq!(alpha, Some(1.0), "{a:?}");
        // A NaN at one α fails that α; at every α the answer is broken.
        let nan = |alpha| AlgoReport { alpha: Some(alpha), ..report(Algo::Td3Bc, None, true) };
        let (a, alpha) = decide_offline_rl(&[td3bc(0.25, 80.0, 50.0), nan(1.0)], 100.0);
        assert_eq!((a.verdict, alpha), (Verdict::Learnable, Some(0.25)), "{a:?}");
        assert!(a.reasons[1].contains("α=1 diverged"), "{a:?}");
        let (a, _) = decide_offline_rl(&[nan(0.25), nan(1.0)], 100.0);
        assert_eq!(a.verdict, Verdict::Broken);
        assert!(a.reasons[0].contains("td3bc α=0.25 diverged at update 7"), "{a:?}");
        let (a, _) = decide_offline_rl(&[nan(0.25), AlgoReport { q_max: None, ..nan(1.0) }], 100.0);
        assert!(!a.reasons.iter().any(|r| r.contains("inf")), "{a:?}");
    }

    #[test]
    fn the_overall_verdict_is_broken_then_learnable_then_weak() {
        use Verdict::*;
        assert_eq!(overall(Learnable, Broken), Broken);
        assert_eq!(overall(Weak, Learnable), Learnable);
        assert_eq!(overall(Learnable, Unscored), Learnable);
        assert_eq!(overall(Weak, Unscored), Weak);
    }

    #[test]
    fn reward_separation_compares_episodes_with_their_own_command() {
        assert!(RewardSeparation::of(&[([0, 0], 1.0); 3]).is_none());
        // Two commands whose rewards differ, every episode at its command's level: no separation.
        let grid: Vec<_> = (0..8).map(|i| ([i % 2, 0], if i % 2 == 0 { 0.9 } else { 0.5 })).collect();
        let r = RewardSeparation::of(&grid).unwrap();
        assert!(r.gap.abs() < 1e-12, "{r:?}");
        assert!(r.sentence().contains("barely separates"), "{}", r.sentence());
        // Half the episodes of one command fall early: they earn less per step.
        let mixed: Vec<_> = (0..8).map(|i| ([0, 0], if i % 2 == 0 { 0.9 } else { 0.3 })).collect();
        let r = RewardSeparation::of(&mixed).unwrap();
        assert!((r.best_quarter - 0.3).abs() < 1e-12 && (r.worst_quarter + 0.3).abs() < 1e-12, "{r:?}");
        assert!((r.gap - 1.0).abs() < 1e-12, "{r:?}");
        assert!(r.sentence().starts_with("the reward separates"), "{}", r.sentence());
    }
}
