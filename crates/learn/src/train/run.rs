//! One training run: dataset → replay buffer → learner updates, scored every so often by a
//! [`Scorer`] → metrics rows, the final checkpoint bytes and a divergence flag. Writing the files
//! is the caller's job (`learnability`), so `validate` can run several of these side by side. The
//! scorers (the simulator evaluator, the held-out action R²) live in `evaluate` and implement the
//! trait defined here, so the trainer does not depend on them.
use std::time::Instant;

use serde::Serialize;

use crate::train::bc::{Bc, BcConfig};
use crate::train::checkpoint::checkpoint_bytes;
use crate::train::nn::Mlp;
use crate::train::td3_bc::{Td3Bc, Td3BcConfig};
use crate::train::{Learner, ReplayBuffer, td3};
use cassette_data::dataset::DatasetSpec;
use cassette_data::error::Result;
use cassette_data::progress::Reporter;
use cassette_sim::policy::checkpoint::{ActorCheckpoint, read_bytes};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
pub enum Algo {
    #[serde(rename = "td3bc")]
    Td3Bc,
    #[serde(rename = "td3")]
    Td3,
    #[serde(rename = "bc")]
    Bc,
}

impl Algo {
    pub const ALL: [Algo; 3] = [Algo::Bc, Algo::Td3, Algo::Td3Bc];

    pub fn name(self) -> &'static str {
        match self {
            Algo::Td3Bc => "td3bc",
            Algo::Td3 => "td3",
            Algo::Bc => "bc",
        }
    }

    /// A learner with the paper's hyperparameters (TD3+BC's α = `alpha` when given).
    pub fn learner(
        self,
        obs_dim: usize,
        act_dim: usize,
        seed: u64,
        threads: usize,
        alpha: Option<f32>,
    ) -> Box<dyn Learner + Send> {
        match self {
            Algo::Td3Bc => {
                let d = Td3BcConfig::default();
                Box::new(Td3Bc::new(obs_dim, act_dim, Td3BcConfig { seed, threads, alpha: alpha.or(d.alpha), ..d }))
            }
            Algo::Td3 => Box::new(td3::new(obs_dim, act_dim, Td3BcConfig { seed, threads, ..td3::config() })),
            Algo::Bc => Box::new(Bc::new(obs_dim, act_dim, BcConfig { seed, threads, ..Default::default() })),
        }
    }
}

/// TD3+BC's α in the paper (and `train`'s default): its runs keep the plain label `td3bc`.
pub const PAPER_ALPHA: f64 = 2.5;

/// An algorithm with its α (TD3+BC at one value of α; the others have none), as studies and
/// `validate` run it side by side with others.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AlgoAlpha {
    pub algo: Algo,
    pub alpha: Option<f64>,
}

impl AlgoAlpha {
    /// What results, tables and figures call it: the algorithm's name, or `td3bc-aα` for an α
    /// other than the paper's 2.5 (so published numbers and findings still meet `td3bc`).
    pub fn label(&self) -> String {
        match self.alpha {
            Some(a) if a != PAPER_ALPHA => format!("{}-a{a}", self.algo.name()),
            _ => self.algo.name().to_string(),
        }
    }
}

#[derive(Debug, Clone)]
pub struct RunOptions {
    pub algo: Algo,
    pub steps: u64,
    /// Evaluate every this many updates (and always at the end); 0 = only at the end.
    pub eval_every: u64,
    /// Average the losses over windows of this many updates, one metrics row each.
    pub log_every: u64,
    pub seed: u64,
    pub threads: usize,
    /// TD3+BC's α (`None`: the paper's 2.5); other algorithms have none.
    pub alpha: Option<f32>,
}

/// One row of metrics.parquet: window means of the losses, plus the evaluation when one ran.
#[derive(Debug, Clone, Default, Serialize)]
pub struct MetricsRow {
    pub step: u64,
    pub seconds: f64,
    pub critic_loss: Option<f64>,
    pub actor_loss: Option<f64>,
    pub bc_loss: Option<f64>,
    pub q_mean: Option<f64>,
    pub target_q_mean: Option<f64>,
    pub lambda: Option<f64>,
    pub eval_score: Option<f64>,
    pub eval_return: Option<f64>,
    pub eval_speed_error: Option<f64>,
    pub eval_fall_rate: Option<f64>,
    /// R² of the actor on held-out actions (offline scoring; see `evaluate::heldout`).
    pub heldout_r2: Option<f64>,
}

/// Why training stopped early, if it did.
#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq)]
pub struct Divergence {
    pub step: u64,
    pub what: String,
    /// A NaN/inf loss (numerical failure), as opposed to a finite Q blow-up (overestimation).
    pub nonfinite: bool,
}

/// Scores the learner's actor during training (`evaluate::Evaluator` in the simulator,
/// `evaluate::HeldOut` offline).
pub trait Scorer {
    fn score(&mut self, actor: &Actor<'_>) -> Result<Score>;
}

/// The learner's actor at one moment, in the forms scorers take.
pub struct Actor<'a> {
    learner: &'a dyn Learner,
    buffer: &'a ReplayBuffer,
    spec: &'a DatasetSpec,
}

impl Actor<'_> {
    /// The network on normalised observations, outputs in [-1, 1].
    pub fn mlp(&self) -> &Mlp {
        self.learner.actor()
    }

    /// As a simulator policy, through the checkpoint format a user loads.
    pub fn policy(&self) -> Result<ActorCheckpoint> {
        actor_policy(self.learner, self.buffer, self.spec)
    }
}

/// One scoring, as it enters a metrics row.
#[derive(Debug, Clone, PartialEq)]
pub enum Score {
    /// In the simulator: the D4RL-normalised score, the mean return, the speed-tracking error
    /// (m/s) and the share of episodes that fell.
    /// (`speed_error` is Cassie's; environments without a command have none.)
    Sim { normalized_score: f64, mean_return: f64, speed_error: Option<f64>, fall_rate: f64 },
    /// Offline: R² of the actor on held-out actions.
    HeldOut { r2: f64 },
}

impl Score {
    fn fill(&self, row: &mut MetricsRow) {
        match *self {
            Score::Sim { normalized_score, mean_return, speed_error, fall_rate } => {
                row.eval_score = Some(normalized_score);
                row.eval_return = Some(mean_return);
                row.eval_speed_error = speed_error;
                row.eval_fall_rate = Some(fall_rate);
            }
            Score::HeldOut { r2 } => row.heldout_r2 = Some(r2),
        }
    }
}

pub struct RunResult {
    pub algo: Algo,
    pub rows: Vec<MetricsRow>,
    /// The last scoring, unless the run diverged after it.
    pub final_score: Option<Score>,
    pub best_score: Option<f64>,
    /// Held-out action R² at the best evaluation (offline scoring only).
    pub best_heldout_r2: Option<f64>,
    pub steps_done: u64,
    pub updates_per_s: f64,
    pub checkpoint: Vec<u8>,
    pub divergence: Option<Divergence>,
}

/// A training run's progress events (the CLI draws a bar per learner from them).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TrainProgress {
    /// `algo` has done `n` updates (online TD3: environment steps).
    Updates { algo: Algo, n: u64 },
    /// A simulator evaluation at `step`: the normalised score.
    Evaluated { algo: Algo, step: u64, score: f64 },
    /// An offline score at `step`: the held-out action R².
    Fitted { algo: Algo, step: u64, heldout_r2: f64 },
    /// Online TD3's evaluation at `step`: the mean return of its episodes.
    Returned { step: u64, mean_return: f64 },
}

impl TrainProgress {
    /// The learner the event is about.
    pub fn algo(self) -> Algo {
        match self {
            TrainProgress::Updates { algo, .. }
            | TrainProgress::Evaluated { algo, .. }
            | TrainProgress::Fitted { algo, .. } => algo,
            TrainProgress::Returned { .. } => Algo::Td3,
        }
    }
}

#[derive(Default)]
struct Window {
    sums: [f64; 6],
    counts: [u64; 6],
}

impl Window {
    fn add(&mut self, m: &crate::train::Metrics) -> Option<String> {
        let vals = [m.critic_loss, m.actor_loss, m.bc_loss, m.q_mean, m.target_q_mean, m.lambda];
        const NAMES: [&str; 6] = ["critic loss", "actor loss", "BC loss", "Q", "target Q", "lambda"];
        for (i, v) in vals.iter().enumerate() {
            if let Some(v) = v {
                if !v.is_finite() {
                    return Some(format!("{} is {v}", NAMES[i]));
                }
                self.sums[i] += *v as f64;
                self.counts[i] += 1;
            }
        }
        None
    }

    fn take(&mut self, step: u64, seconds: f64) -> MetricsRow {
        let mean = |i: usize| (self.counts[i] > 0).then(|| self.sums[i] / self.counts[i] as f64);
        let row = MetricsRow {
            step,
            seconds,
            critic_loss: mean(0),
            actor_loss: mean(1),
            bc_loss: mean(2),
            q_mean: mean(3),
            target_q_mean: mean(4),
            lambda: mean(5),
            ..Default::default()
        };
        *self = Window::default();
        row
    }
}

/// |Q| beyond this many times the largest return the rewards allow is a blow-up, not learning.
const Q_BLOWUP_FACTOR: f64 = 100.0;

/// Trains `opts.algo` on `buffer` and scores it with `scorer` (if any).
pub fn run(
    buffer: &ReplayBuffer,
    spec: &DatasetSpec,
    mut scorer: Option<&mut dyn Scorer>,
    opts: &RunOptions,
    reporter: &dyn Reporter<TrainProgress>,
) -> Result<RunResult> {
    let mut learner = opts.algo.learner(buffer.obs_dim, buffer.act_dim, opts.seed, opts.threads, opts.alpha);
    let q_limit = Q_BLOWUP_FACTOR * buffer.max_abs_reward().max(1.0) / (1.0 - crate::train::td3_bc::DISCOUNT);
    let started = Instant::now();
    let mut rows = Vec::new();
    let mut window = Window::default();
    let mut divergence = None;
    let (mut final_score, mut best_score) = (None::<Score>, None::<f64>);
    let mut best_r2 = None::<f64>;
    let log_every = opts.log_every.max(1);
    let mut step = 0;
    let mut train_seconds = 0.0;
    // The untrained policy starts every learning curve.
    if let Some(s) = scorer.as_deref_mut().filter(|_| opts.eval_every > 0) {
        let mut row = MetricsRow { step: 0, ..Default::default() };
        s.score(&Actor { learner: learner.as_ref(), buffer, spec })?.fill(&mut row);
        rows.push(row);
    }
    while step < opts.steps {
        let t0 = Instant::now();
        let m = learner.train_step(buffer);
        train_seconds += t0.elapsed().as_secs_f64();
        step += 1;
        let bad = window.add(&m).map(|w| (w, true)).or_else(|| {
            m.q_mean
                .filter(|q| (*q as f64).abs() > q_limit)
                .map(|q| (format!("mean Q is {q:.3e}, beyond {q_limit:.3e}"), false))
        });
        if let Some((what, nonfinite)) = bad {
            divergence = Some(Divergence { step, what, nonfinite });
            rows.push(window.take(step, started.elapsed().as_secs_f64()));
            break;
        }
        let eval_now = step == opts.steps || (opts.eval_every > 0 && step % opts.eval_every == 0);
        if step % log_every == 0 || eval_now {
            let mut row = window.take(step, started.elapsed().as_secs_f64());
            reporter.report(TrainProgress::Updates { algo: opts.algo, n: step });
            if eval_now && let Some(s) = scorer.as_deref_mut() {
                let score = s.score(&Actor { learner: learner.as_ref(), buffer, spec })?;
                score.fill(&mut row);
                match score {
                    Score::Sim { normalized_score, .. } => {
                        best_score = Some(best_score.map_or(normalized_score, |b| b.max(normalized_score)));
                        reporter.report(TrainProgress::Evaluated { algo: opts.algo, step, score: normalized_score });
                    }
                    Score::HeldOut { r2 } => {
                        best_r2 = Some(best_r2.map_or(r2, |b| b.max(r2)));
                        reporter.report(TrainProgress::Fitted { algo: opts.algo, step, heldout_r2: r2 });
                    }
                }
                final_score = Some(score);
            }
            rows.push(row);
        }
    }
    let checkpoint = checkpoint_bytes(
        std::path::Path::new("policy.safetensors"),
        learner.as_ref(),
        &buffer.normalizer,
        &buffer.action_scale,
        spec,
    )?;
    Ok(RunResult {
        algo: opts.algo,
        rows,
        final_score: if divergence.is_some() { None } else { final_score },
        best_score,
        best_heldout_r2: best_r2,
        steps_done: step,
        updates_per_s: if train_seconds > 0.0 { step as f64 / train_seconds } else { 0.0 },
        checkpoint,
        divergence,
    })
}

/// The learner's current actor as a simulator policy, through the same checkpoint format a user
/// loads, so evaluation exercises exactly what is saved.
pub fn actor_policy(learner: &dyn Learner, buffer: &ReplayBuffer, spec: &DatasetSpec) -> Result<ActorCheckpoint> {
    let path = std::path::Path::new("<in-memory policy>");
    let bytes = checkpoint_bytes(path, learner, &buffer.normalizer, &buffer.action_scale, spec)?;
    let (actor, meta) = read_bytes(path, &bytes)?;
    ActorCheckpoint::new(path, actor, meta)
}
