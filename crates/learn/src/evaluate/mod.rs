//! Runs a learned policy in the Cassie simulator on a dataset's own commands and scores it
//! D4RL-style: 100·(R − R_random)/(R_expert − R_random), per command and overall.
//!
//! R_expert is the mean return of the dataset's episodes with that command; R_random is the return
//! of a uniform-random policy inside the dataset's action range, run here once per command.
//! Evaluation episodes start from standing, have no pushes (unless `conditions.rs` asks for one),
//! and last as long as the longest dataset episode of their command, so returns compare like for like.
pub mod conditions;
pub mod estimated;
pub mod heldout;
pub mod in_env;
pub mod targets;

use std::path::Path;

use serde::Serialize;

pub use conditions::Condition;
pub use heldout::HeldOut;
pub use in_env::{EnvEval, EnvEvaluator};
pub use targets::{CommandTarget, EvalTargets, TargetScan};

use crate::train::run::{Actor, Score, Scorer};
use cassette_data::dataset::Episode;
use cassette_data::error::Result;
use cassette_data::rng::Rng;
use cassette_sim::env::Env;
use cassette_sim::env::cassie::{Cassie, EpisodePlan};
pub use cassette_sim::hwlog::StateEstimator;
use cassette_sim::policy::Policy;
use cassette_sim::rollout::{Outcome, PolicyBehaviour, run_plan};
use cassette_sim::sim::cassie::{NQ, NV};
use cassette_sim::sim::math::{rotate_into_yaw, yaw_of};
use std::f64::consts::{PI, TAU};

/// How one command went.
#[derive(Debug, Clone, Serialize)]
pub struct CommandResult {
    pub speed: f64,
    pub turn_rate: f64,
    #[serde(rename = "return")]
    pub ret: f64,
    pub expert_return: f64,
    pub random_return: f64,
    pub normalized_score: f64,
    /// |mean forward speed − command| after the warm-up (m/s), heading frame.
    pub speed_error: f64,
    /// |mean yaw rate − command| after the warm-up (rad/s).
    pub turn_error: f64,
    pub fell: bool,
    /// The physics blew up under this policy (counted as a fall with the return so far).
    pub diverged: bool,
    pub steps: usize,
}

#[derive(Debug, Clone, Serialize)]
pub struct EvalResult {
    /// 100·(ΣR − ΣR_random)/(ΣR_expert − ΣR_random) over the commands.
    pub normalized_score: f64,
    pub mean_return: f64,
    pub speed_error: f64,
    pub fall_rate: f64,
    pub diverged: usize,
    pub commands: Vec<CommandResult>,
}

/// A policy acting uniformly at random inside the dataset's action range.
pub struct UniformRandom {
    low: Vec<f32>,
    high: Vec<f32>,
    obs_dim: usize,
    rng: Rng,
}

impl UniformRandom {
    pub fn new(obs_dim: usize, low: Vec<f32>, high: Vec<f32>, seed: u64) -> Self {
        UniformRandom { low, high, obs_dim, rng: Rng::new(seed) }
    }
}

impl Policy for UniformRandom {
    fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    fn act_dim(&self) -> usize {
        self.low.len()
    }
    fn reset(&mut self) {}
    fn act(&mut self, _obs: &[f32], action: &mut [f32]) {
        for ((a, &lo), &hi) in action.iter_mut().zip(&self.low).zip(&self.high) {
            *a = lo + (hi - lo) * self.rng.unit_f64() as f32;
        }
    }
}

pub struct Evaluator {
    env: Cassie,
    pub targets: EvalTargets,
    /// R_random per command, in the order of `targets.commands`.
    pub random_returns: Vec<f64>,
    /// The full result of the last evaluation the trainer asked for (per-command detail).
    pub last: Option<EvalResult>,
    /// One push per episode (`conditions::eval_push`), R_random included.
    pushes: bool,
    /// The policy acts on the estimated state (`estimated.rs`); None: on the truth.
    estimated: Option<estimated::EstimatedSetup>,
}

/// One finished evaluation episode and its tracking errors.
struct Run {
    ret: f64,
    speed_error: f64,
    turn_error: f64,
    fell: bool,
    diverged: bool,
    steps: usize,
}

impl Evaluator {
    /// Loads the simulator and measures R_random for every command (seeded).
    pub fn new(assets_dir: &Path, targets: EvalTargets, seed: u64) -> Result<Evaluator> {
        Evaluator::under(assets_dir, targets, seed, Condition::Clean, StateEstimator::default())
    }

    /// `new` under `condition`: one push in every episode (the random baseline's too), or the
    /// policy acting on the estimated state. Held-out commands are the caller's targets
    /// (`conditions::held_out`); here they run as clean.
    /// `state_estimate` publishes the estimated condition's `/state_estimate`.
    pub fn under(
        assets_dir: &Path,
        targets: EvalTargets,
        seed: u64,
        condition: Condition,
        state_estimate: StateEstimator,
    ) -> Result<Evaluator> {
        let mut ev = Evaluator::with_random_returns(assets_dir, targets, vec![])?;
        ev.pushes = condition == Condition::Pushes;
        if condition == Condition::EstimatedState {
            ev.estimated = Some(estimated::EstimatedSetup::standard(assets_dir, seed, state_estimate)?);
        }
        let (od, low, high) = (ev.targets.layout.dim(), ev.targets.action_low.clone(), ev.targets.action_high.clone());
        let mut random: Box<dyn Policy> = Box::new(UniformRandom::new(od, low, high, seed ^ 0x5eed_0f_7a4d));
        for i in 0..ev.targets.commands.len() {
            let (run, back) = ev.run(random, i)?;
            random = back;
            ev.random_returns.push(run.ret);
        }
        Ok(ev)
    }

    /// A second evaluator on the same targets, reusing already measured R_random (one per command).
    pub fn with_random_returns(assets_dir: &Path, targets: EvalTargets, random_returns: Vec<f64>) -> Result<Evaluator> {
        let env = Cassie::load(assets_dir, targets.control.clone(), targets.phase_add, targets.layout, vec![])?;
        Ok(Evaluator { env, targets, random_returns, last: None, pushes: false, estimated: None })
    }

    /// Scores `policy` (which must take the dataset's observation layout) on every command.
    pub fn evaluate(&mut self, mut policy: Box<dyn Policy>) -> Result<EvalResult> {
        let mut commands = Vec::with_capacity(self.targets.commands.len());
        for i in 0..self.targets.commands.len() {
            let (run, back) = self.run(policy, i)?;
            policy = back;
            let t = &self.targets.commands[i];
            let r_rand = self.random_returns[i];
            commands.push(CommandResult {
                speed: t.speed,
                turn_rate: t.turn_rate,
                ret: run.ret,
                expert_return: t.expert_return,
                random_return: r_rand,
                normalized_score: normalized(run.ret, r_rand, t.expert_return),
                speed_error: run.speed_error,
                turn_error: run.turn_error,
                fell: run.fell,
                diverged: run.diverged,
                steps: run.steps,
            });
        }
        Ok(summarize(commands))
    }

    fn run(&mut self, policy: Box<dyn Policy>, command: usize) -> Result<(Run, Box<dyn Policy>)> {
        let t = &self.targets.commands[command];
        let plan = EpisodePlan {
            episode_id: command as u64,
            command_speed: t.speed,
            command_turn_rate: t.turn_rate,
            policy_steps: t.steps,
            push: self
                .pushes
                .then(|| conditions::eval_push(command, t, self.targets.warmup_steps, self.env.sim().timestep())),
            acting_speed: None,
            command_change: None,
        };
        let (outcome, policy) = match self.estimated.take() {
            None => {
                let mut behaviour = PolicyBehaviour::new(policy);
                (run_plan(&mut self.env, &mut behaviour, &plan, None)?, behaviour.into_policy())
            }
            Some(setup) => {
                let (mut behaviour, mut feed) =
                    estimated::OnEstimatedState::new(policy, setup, self.targets.layout, self.env.sim(), &plan)?;
                let outcome = run_plan(&mut self.env, &mut behaviour, &plan, Some(&mut feed))?;
                let (policy, setup) = behaviour.into_parts();
                self.estimated = Some(setup);
                (outcome, policy)
            }
        };
        let control_dt = self.env.spec().dt;
        let run = match outcome {
            Outcome::Done(ep) => tracking(&ep, t, control_dt, self.targets.warmup_steps),
            // Nothing usable is returned from a blown-up episode: score it as a fall at zero return.
            Outcome::Diverged { step } => Run {
                ret: 0.0,
                speed_error: t.speed.abs(),
                turn_error: t.turn_rate.abs(),
                fell: true,
                diverged: true,
                steps: step,
            },
        };
        Ok((run, policy))
    }
}

/// The trainer's scorer in the simulator; the per-command detail stays in `last`.
impl Scorer for Evaluator {
    fn score(&mut self, actor: &Actor<'_>) -> Result<Score> {
        let r = self.evaluate(Box::new(actor.policy()?))?;
        let score = Score::Sim {
            normalized_score: r.normalized_score,
            mean_return: r.mean_return,
            speed_error: Some(r.speed_error),
            fall_rate: r.fall_rate,
        };
        self.last = Some(r);
        Ok(score)
    }
}

/// What scores a dataset in simulation: Cassie on the dataset's own commands, or an environment
/// of the layer by D4RL's protocol (`in_env`).
pub enum SimScorer {
    Cassie(Evaluator),
    Env(EnvEvaluator),
}

impl SimScorer {
    /// The per-command detail of the last Cassie evaluation (environments have no commands).
    pub fn take_last(&mut self) -> Option<EvalResult> {
        match self {
            SimScorer::Cassie(e) => e.last.take(),
            SimScorer::Env(_) => None,
        }
    }
}

impl Scorer for SimScorer {
    fn score(&mut self, actor: &Actor<'_>) -> Result<Score> {
        match self {
            SimScorer::Cassie(e) => e.score(actor),
            SimScorer::Env(e) => e.score(actor),
        }
    }
}

/// 100·(R − R_random)/(R_expert − R_random); 0 when the expert is no better than random.
pub fn normalized(r: f64, r_random: f64, r_expert: f64) -> f64 {
    let span = r_expert - r_random;
    if span.abs() < 1e-9 { 0.0 } else { 100.0 * (r - r_random) / span }
}

fn summarize(commands: Vec<CommandResult>) -> EvalResult {
    let n = commands.len().max(1) as f64;
    let sum = |f: fn(&CommandResult) -> f64| commands.iter().map(f).sum::<f64>();
    let (r, rr, re) = (sum(|c| c.ret), sum(|c| c.random_return), sum(|c| c.expert_return));
    EvalResult {
        normalized_score: normalized(r, rr, re),
        mean_return: r / n,
        speed_error: sum(|c| c.speed_error) / n,
        fall_rate: commands.iter().filter(|c| c.fell).count() as f64 / n,
        diverged: commands.iter().filter(|c| c.diverged).count(),
        commands,
    }
}

/// Return, fall and tracking errors of an evaluation episode, from its recorded ground truth:
/// |mean forward speed − command| in the commanded-heading frame, and |mean yaw rate − command|
/// from the unwrapped pelvis yaw, both over the steps after the warm-up.
fn tracking(ep: &Episode, t: &CommandTarget, control_dt: f64, warmup: usize) -> Run {
    let (qpos, qvel) = (ep.qpos.as_deref().unwrap_or(&[]), ep.qvel.as_deref().unwrap_or(&[]));
    let rows = qvel.len() / NV;
    let (mut speed_sum, mut yaw_change, mut prev_yaw) = (0.0, 0.0, None::<f64>);
    for step in warmup..rows {
        // The commanded heading at this step (it advances after every policy step).
        let heading = t.turn_rate * control_dt * step as f64;
        let v = &qvel[step * NV..step * NV + 3];
        speed_sum += rotate_into_yaw([v[0], v[1], v[2]], heading)[0];
        let q = &qpos[step * NQ + 3..step * NQ + 7];
        let yaw = yaw_of([q[0], q[1], q[2], q[3]]);
        if let Some(p) = prev_yaw {
            yaw_change += (yaw - p + PI).rem_euclid(TAU) - PI;
        }
        prev_yaw = Some(yaw);
    }
    let k = rows.saturating_sub(warmup);
    let (speed_error, turn_error) = if k < 2 {
        (t.speed.abs(), t.turn_rate.abs())
    } else {
        let speed = speed_sum / k as f64;
        let yaw_rate = yaw_change / ((k - 1) as f64 * control_dt);
        ((speed - t.speed).abs(), (yaw_rate - t.turn_rate).abs())
    };
    Run {
        ret: ep.rewards.iter().map(|&r| r as f64).sum(),
        speed_error,
        turn_error,
        fell: ep.terminals.last().copied().unwrap_or(false),
        diverged: false,
        steps: ep.len(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalised_score_is_d4rl_style() {
        assert_eq!(normalized(10.0, 10.0, 110.0), 0.0);
        assert_eq!(normalized(110.0, 10.0, 110.0), 100.0);
        assert_eq!(normalized(60.0, 10.0, 110.0), 50.0);
        assert!(normalized(0.0, 10.0, 110.0) < 0.0, "worse than random is negative");
        assert_eq!(normalized(5.0, 3.0, 3.0), 0.0, "no span, no score");
    }

    #[test]
    fn random_policy_stays_in_bounds_and_is_seeded() {
        let mut a = UniformRandom::new(3, vec![-1.0, 2.0], vec![1.0, 2.5], 4);
        let mut b = UniformRandom::new(3, vec![-1.0, 2.0], vec![1.0, 2.5], 4);
        let (mut x, mut y) = ([0.0f32; 2], [0.0f32; 2]);
        for _ in 0..100 {
            a.act(&[0.0; 3], &mut x);
            b.act(&[0.0; 3], &mut y);
            assert_eq!(x, y);
            assert!((-1.0..=1.0).contains(&x[0]) && (2.0..=2.5).contains(&x[1]));
        }
    }
}
