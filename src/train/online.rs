//! Online TD3 (Fujimoto et al., 2018) in an environment of the env layer: the learner of `td3.rs`
//! (TD3+BC without the BC term), fed by its own interaction, in the order of CleanRL's
//! td3_continuous_action.py:
//! 1. for `start_steps` steps, uniform random actions and no updates;
//! 2. then the actor's action plus N(0, expl_noise²) (in the learner's [-1, 1] units), clipped;
//! 3. each transition goes to the replay buffer with not_done = 1 − terminated: a timeout is not
//!    terminal, its last transition bootstraps;
//! 4. one update per environment step after the start steps;
//! 5. every `eval_every` steps, the deterministic actor runs `eval_episodes` seeded episodes.
//!
//! States are not normalised (the buffer's normaliser is the identity); actions are scaled from the
//! environment's bounds to [-1, 1].
use crate::env::Env;
use crate::error::{Error, Result};
use crate::rng::Rng;
use crate::train::nn::{Mlp, Tape};
use crate::train::td3_bc::{Td3Bc, Td3BcConfig};
use crate::train::{ActionScale, Learner, Normalizer, ReplayBuffer, td3};
use std::path::Path;
use std::time::Instant;

/// The run's settings; the defaults are Fujimoto's TD3 (as CleanRL's).
#[derive(Debug, Clone)]
pub struct OnlineConfig {
    /// Environment steps in all.
    pub steps: u64,
    /// Uniform random actions (and no updates) for this many first steps.
    pub start_steps: u64,
    /// Std of the Gaussian exploration noise, in [-1, 1] action units.
    pub expl_noise: f32,
    /// Evaluate every this many steps; 0 = only at the end.
    pub eval_every: u64,
    /// Episodes per evaluation (deterministic actor, seeded resets).
    pub eval_episodes: usize,
    /// Seeds the learner, the random start actions, the exploration noise and the resets.
    pub seed: u64,
    /// The learner; `alpha` is forced to `None` (plain TD3).
    pub td3: Td3BcConfig,
}

impl Default for OnlineConfig {
    fn default() -> Self {
        OnlineConfig { steps: 1_000_000, start_steps: 25_000, expl_noise: 0.1, eval_every: 5_000, eval_episodes: 10, seed: 0, td3: td3::config() }
    }
}

/// One evaluation of the deterministic actor.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Evaluation {
    /// Environment steps done when it ran.
    pub step: u64,
    pub mean_return: f64,
    /// D4RL's normalised score of `mean_return` (`None` for an environment without references).
    pub normalised: Option<f64>,
}

/// What a run did and where its time went.
#[derive(Debug, Clone, serde::Serialize)]
pub struct OnlineSummary {
    pub steps: u64,
    /// Training episodes finished (terminated or truncated).
    pub episodes: u64,
    pub evaluations: Vec<Evaluation>,
    pub seconds: f64,
    /// Of `seconds`, the time spent in learner updates.
    pub update_seconds: f64,
    /// Of `seconds`, the time spent in evaluations.
    pub eval_seconds: f64,
}

/// The actor's action for one observation, in [-1, 1] units.
struct Actor {
    tape: Tape,
}

impl Actor {
    fn act(&mut self, actor: &Mlp, obs: &[f64], out: &mut [f32]) {
        for (x, &o) in self.tape.input_mut().iter_mut().zip(obs) {
            *x = o as f32;
        }
        actor.forward(&mut self.tape);
        out.copy_from_slice(self.tape.output());
    }
}

/// Trains TD3 in `env`, evaluating in `eval_env` (another instance of the same environment);
/// `on_eval` sees each evaluation as it happens (for progress and checkpoints).
pub fn train(env: &mut dyn Env, eval_env: &mut dyn Env, cfg: &OnlineConfig, on_eval: &mut dyn FnMut(&Evaluation, &Td3Bc)) -> Result<(Td3Bc, OnlineSummary)> {
    let spec = env.spec().clone();
    let (od, ad) = (spec.observation.dim(), spec.action.dim());
    let label = Path::new(spec.id);
    if eval_env.spec().id != spec.id {
        return Err(Error::invalid(label, "eval env", format!("is {}, training runs in {}", eval_env.spec().id, spec.id)));
    }
    if !spec.action.low.iter().chain(&spec.action.high).all(|x| x.is_finite()) {
        return Err(Error::invalid(label, "action bounds", "online TD3 needs finite action bounds to scale its [-1, 1] actions"));
    }
    let scale = ActionScale { low: spec.action.low.iter().map(|&x| x as f32).collect(), high: spec.action.high.iter().map(|&x| x as f32).collect() };
    let cap = cfg.steps as usize;
    let mut buffer = ReplayBuffer {
        obs_dim: od,
        act_dim: ad,
        obs: Vec::with_capacity(cap * od),
        act: Vec::with_capacity(cap * ad),
        next_obs: Vec::with_capacity(cap * od),
        reward: Vec::with_capacity(cap),
        not_done: Vec::with_capacity(cap),
        normalizer: Normalizer { mean: vec![0.0; od], std: vec![1.0; od] },
        action_scale: scale.clone(),
    };
    let mut learner = td3::new(od, ad, Td3BcConfig { seed: cfg.seed, ..cfg.td3.clone() });
    let mut actor = Actor { tape: Tape::new(learner.actor(), 1) };
    let mut rng = Rng::for_item(cfg.seed, 0x0417_1e);
    let (mut unit, mut action, mut env_action) = (vec![0.0f32; ad], vec![0.0f32; ad], vec![0.0f64; ad]);
    let mut summary = OnlineSummary { steps: 0, episodes: 0, evaluations: Vec::new(), seconds: 0.0, update_seconds: 0.0, eval_seconds: 0.0 };
    let start = Instant::now();
    let mut obs = env.reset(Rng::for_item(cfg.seed, 1).next_u64()).to_vec();
    for t in 0..cfg.steps {
        if t < cfg.start_steps {
            unit.iter_mut().for_each(|u| *u = rng.uniform(-1.0, 1.0));
        } else {
            actor.act(learner.actor(), &obs, &mut unit);
            unit.iter_mut().for_each(|u| *u = (*u + cfg.expl_noise * rng.normal()).clamp(-1.0, 1.0));
        }
        scale.from_unit(&unit, &mut action);
        env_action.iter_mut().zip(&action).for_each(|(e, &a)| *e = f64::from(a));
        let out = env.step(&env_action)?;
        buffer.obs.extend(obs.iter().map(|&x| x as f32));
        buffer.act.extend_from_slice(&unit);
        buffer.next_obs.extend(env.observation().iter().map(|&x| x as f32));
        buffer.reward.push(out.reward as f32);
        buffer.not_done.push(if out.terminated { 0.0 } else { 1.0 });
        if out.terminated || out.truncated {
            summary.episodes += 1;
            obs = env.reset(Rng::for_item(cfg.seed, 1 + summary.episodes).next_u64()).to_vec();
        } else {
            obs.copy_from_slice(env.observation());
        }
        if t >= cfg.start_steps {
            let u = Instant::now();
            learner.train_step(&buffer);
            summary.update_seconds += u.elapsed().as_secs_f64();
        }
        let done = t + 1;
        if (cfg.eval_every > 0 && done % cfg.eval_every == 0) || done == cfg.steps {
            let e = Instant::now();
            let ev = evaluate(eval_env, &learner, &mut actor, &scale, cfg.eval_episodes, cfg.seed, done)?;
            summary.eval_seconds += e.elapsed().as_secs_f64();
            on_eval(&ev, &learner);
            summary.evaluations.push(ev);
        }
    }
    summary.steps = cfg.steps;
    summary.seconds = start.elapsed().as_secs_f64();
    Ok((learner, summary))
}

/// The deterministic actor over `episodes` seeded episodes (the same seeds at every evaluation).
fn evaluate(env: &mut dyn Env, learner: &Td3Bc, actor: &mut Actor, scale: &ActionScale, episodes: usize, seed: u64, step: u64) -> Result<Evaluation> {
    let ad = env.spec().action.dim();
    let (mut unit, mut action, mut env_action) = (vec![0.0f32; ad], vec![0.0f32; ad], vec![0.0f64; ad]);
    let mut total = 0.0;
    for e in 0..episodes {
        env.reset(Rng::for_item(seed ^ 0xe7a1_5eed, e as u64).next_u64());
        loop {
            let obs = env.observation().to_vec();
            actor.act(learner.actor(), &obs, &mut unit);
            scale.from_unit(&unit, &mut action);
            env_action.iter_mut().zip(&action).for_each(|(o, &a)| *o = f64::from(a));
            let out = env.step(&env_action)?;
            total += out.reward;
            if out.terminated || out.truncated {
                break;
            }
        }
    }
    let mean_return = total / episodes.max(1) as f64;
    Ok(Evaluation { step, mean_return, normalised: env.spec().score.map(|s| s.normalise(mean_return)) })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env;

    fn hopper_run(steps: u64, start_steps: u64) -> OnlineSummary {
        let assets = env::test_assets();
        let cfg = OnlineConfig {
            steps,
            start_steps,
            eval_every: steps / 2,
            eval_episodes: 5,
            seed: 3,
            td3: Td3BcConfig { hidden: vec![64, 64], ..td3::config() },
            ..OnlineConfig::default()
        };
        let (mut e, mut ev) = (env::make("hopper", &assets).unwrap(), env::make("hopper", &assets).unwrap());
        train(&mut *e, &mut *ev, &cfg, &mut |_, _| {}).unwrap().1
    }

    /// A short run with small networks: after 20k steps (2k random) the deterministic actor must
    /// clearly beat the random start policy (uniform random actions average about 18 per episode).
    #[test]
    fn td3_learns_to_hop() {
        let s = hopper_run(20_000, 2_000);
        let ret: Vec<f64> = s.evaluations.iter().map(|e| e.mean_return).collect();
        eprintln!("hopper online TD3: returns {ret:?}, {} episodes, {:.1} s ({:.0}% updates)", s.episodes, s.seconds, 100.0 * s.update_seconds / s.seconds);
        assert_eq!(s.evaluations.len(), 2);
        assert!(ret[1] > 150.0, "{ret:?}");
    }

    #[test]
    fn the_same_seed_repeats_the_run() {
        let a = hopper_run(3_000, 1_000);
        assert_eq!(hopper_run(3_000, 1_000).evaluations, a.evaluations);
        assert!(a.episodes > 0 && a.update_seconds > 0.0);
    }

    #[test]
    fn an_eval_env_of_another_task_is_refused() {
        let assets = env::test_assets();
        let (mut e, mut ev) = (env::make("hopper", &assets).unwrap(), env::make("walker2d", &assets).unwrap());
        let err = train(&mut *e, &mut *ev, &OnlineConfig { steps: 10, ..OnlineConfig::default() }, &mut |_, _| {}).err().unwrap();
        assert!(err.to_string().contains("hopper: eval env: is walker2d"), "{err}");
    }
}
