//! Online TD3 (Fujimoto et al., 2018) in an environment of the env layer: the learner of `td3.rs`
//! (TD3+BC without the BC term), fed by its own interaction, in the order of CleanRL's
//! td3_continuous_action.py:
//! 1. for `start_steps` steps, uniform random actions and no updates;
//! 2. then the actor's action plus N(0, expl_noise²) (in the learner's [-1, 1] units), clipped;
//! 3. each transition goes to the replay buffer with not_done = 1 − terminated: a timeout is not
//!    terminal, its last transition bootstraps;
//! 4. one update per environment step after the start steps;
//! 5. at the first episode end after every `eval_every` steps (and at the last step), the
//!    deterministic actor runs `eval_episodes` seeded episodes; at the first episode end after
//!    every `checkpoint_every` steps the run's whole state is offered for saving (`OnlineHooks`).
//!
//! Both happen between episodes, so a saved run continues exactly: the next episode starts from
//! its seeded reset whether or not the process stopped there (`OnlineRun::resume`).
//! States are not normalised (the buffer's normaliser is the identity); actions are scaled from the
//! environment's bounds to [-1, 1].
use crate::train::nn::{Mlp, Tape};
use crate::train::td3_bc::{LearnerState, Td3Bc, Td3BcConfig};
use crate::train::{ActionScale, Learner, Normalizer, ReplayBuffer, td3};
use cassette_data::error::{Error, Result};
use cassette_data::rng::Rng;
use cassette_sim::env::Env;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::Instant;

/// The run's settings; the defaults are Fujimoto's TD3 (as CleanRL's).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OnlineConfig {
    /// Environment steps in all.
    pub steps: u64,
    /// Uniform random actions (and no updates) for this many first steps.
    pub start_steps: u64,
    /// Std of the Gaussian exploration noise, in [-1, 1] action units.
    pub expl_noise: f32,
    /// Evaluate at the first episode end after every this many steps; 0 = only at the end.
    pub eval_every: u64,
    /// Offer the run's state for saving at the first episode end after every this many steps; 0 = never.
    pub checkpoint_every: u64,
    /// Episodes per evaluation (deterministic actor, seeded resets).
    pub eval_episodes: usize,
    /// Seeds the learner, the random start actions, the exploration noise and the resets.
    pub seed: u64,
    /// The learner; `alpha` is forced to `None` (plain TD3).
    pub td3: Td3BcConfig,
}

impl Default for OnlineConfig {
    fn default() -> Self {
        OnlineConfig {
            steps: 1_000_000,
            start_steps: 25_000,
            expl_noise: 0.1,
            eval_every: 5_000,
            checkpoint_every: 0,
            eval_episodes: 10,
            seed: 0,
            td3: td3::config(),
        }
    }
}

/// One evaluation of the deterministic actor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// Environment steps done when it ran.
    pub step: u64,
    pub mean_return: f64,
    /// D4RL's normalised score of `mean_return` (`None` for an environment without references).
    pub normalised: Option<f64>,
}

/// What a run did and where its time went (over every process that ran it).
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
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

/// What the caller does along the run (progress, checkpoints, saved state).
pub trait OnlineHooks {
    /// Every 1,000 environment steps.
    fn progress(&mut self, _steps: u64, _summary: &OnlineSummary) {}
    /// After each evaluation: the actor it scored and the buffer's length then (the transitions
    /// collected up to this policy).
    fn evaluated(&mut self, _ev: &Evaluation, _learner: &Td3Bc, _buffer_len: usize) -> Result<()> {
        Ok(())
    }
    /// At each `checkpoint_every` point: the whole run, to save with `OnlineRun::state`.
    fn save(&mut self, _run: &OnlineRun) -> Result<()> {
        Ok(())
    }
}

/// Hooks that only forward evaluations to a closure.
struct OnEval<'a>(&'a mut dyn FnMut(&Evaluation, &Td3Bc));

impl OnlineHooks for OnEval<'_> {
    fn evaluated(&mut self, ev: &Evaluation, learner: &Td3Bc, _: usize) -> Result<()> {
        (self.0)(ev, learner);
        Ok(())
    }
}

/// Where a run is besides the learner and the buffer: what `OnlineRun::state` saves.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct RunProgress {
    /// Environment steps done.
    pub t: u64,
    pub summary: OnlineSummary,
    /// The exploration stream (start actions and noise).
    pub rng: [u64; 4],
    /// The next evaluation and save points (multiples of their intervals).
    pub next_eval: u64,
    pub next_save: u64,
}

/// A run's whole state at an episode boundary.
pub struct SavedRun {
    pub progress: RunProgress,
    pub learner: LearnerState,
    /// The replay buffer's columns: obs, act, next_obs, reward, not_done.
    pub buffer: [Vec<f32>; 5],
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

/// One online TD3 run: the learner, its buffer, the exploration stream and the step count.
pub struct OnlineRun {
    pub cfg: OnlineConfig,
    pub learner: Td3Bc,
    pub buffer: ReplayBuffer,
    scale: ActionScale,
    rng: Rng,
    progress: RunProgress,
}

impl OnlineRun {
    /// A new run in `env` (checked: finite action bounds).
    pub fn new(env: &dyn Env, cfg: &OnlineConfig) -> Result<OnlineRun> {
        let spec = env.spec();
        let (od, ad) = (spec.observation.dim(), spec.action.dim());
        if !spec.action.low.iter().chain(&spec.action.high).all(|x| x.is_finite()) {
            return Err(Error::invalid(
                Path::new(spec.id.as_str()),
                "action bounds",
                "online TD3 needs finite action bounds to scale its [-1, 1] actions",
            ));
        }
        let scale = ActionScale::of_env(&spec.action);
        let cap = cfg.steps as usize;
        let buffer = ReplayBuffer {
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
        let learner = td3::new(od, ad, Td3BcConfig { seed: cfg.seed, ..cfg.td3.clone() });
        let rng = Rng::for_item(cfg.seed, 0x0417_1e);
        let progress = RunProgress {
            t: 0,
            summary: OnlineSummary::default(),
            rng: rng.state(),
            next_eval: cfg.eval_every,
            next_save: cfg.checkpoint_every,
        };
        Ok(OnlineRun { cfg: cfg.clone(), learner, buffer, scale, rng, progress })
    }

    /// A run continued from `saved` (made by `state` of a run with this config in this env).
    /// `label` names the saved file in errors.
    pub fn resume(env: &dyn Env, cfg: &OnlineConfig, saved: SavedRun, label: &Path) -> Result<OnlineRun> {
        let mut run = OnlineRun::new(env, cfg)?;
        run.learner.restore(&saved.learner).map_err(|e| Error::invalid(label, "learner", e.to_string()))?;
        let [obs, act, next_obs, reward, not_done] = saved.buffer;
        let (od, ad) = (run.buffer.obs_dim, run.buffer.act_dim);
        let n = reward.len();
        if obs.len() != n * od
            || next_obs.len() != n * od
            || act.len() != n * ad
            || not_done.len() != n
            || n as u64 != saved.progress.t
        {
            return Err(Error::invalid(
                label,
                "buffer",
                format!(
                    "holds columns of other sizes than {n} transitions of {od} observations and {ad} actions at step {}",
                    saved.progress.t
                ),
            ));
        }
        run.buffer.obs.extend(obs);
        run.buffer.act.extend(act);
        run.buffer.next_obs.extend(next_obs);
        run.buffer.reward.extend(reward);
        run.buffer.not_done.extend(not_done);
        run.rng = Rng::from_state(saved.progress.rng);
        run.progress = saved.progress;
        Ok(run)
    }

    /// Environment steps done.
    pub fn steps_done(&self) -> u64 {
        self.progress.t
    }

    pub fn summary(&self) -> &OnlineSummary {
        &self.progress.summary
    }

    /// The whole state, to continue with `resume` (valid between episodes, which is when
    /// `OnlineHooks::save` is called).
    pub fn state(&self) -> SavedRun {
        let b = &self.buffer;
        SavedRun {
            progress: RunProgress { rng: self.rng.state(), ..self.progress.clone() },
            learner: self.learner.state(),
            buffer: [b.obs.clone(), b.act.clone(), b.next_obs.clone(), b.reward.clone(), b.not_done.clone()],
        }
    }

    /// Runs to `cfg.steps`, evaluating in `eval_env` (another instance of the same environment).
    pub fn run(&mut self, env: &mut dyn Env, eval_env: &mut dyn Env, hooks: &mut dyn OnlineHooks) -> Result<()> {
        let spec = env.spec().clone();
        if eval_env.spec().id != spec.id {
            return Err(Error::invalid(
                Path::new(spec.id.as_str()),
                "eval env",
                format!("is {}, training runs in {}", eval_env.spec().id, spec.id),
            ));
        }
        let (cfg, ad) = (self.cfg.clone(), spec.action.dim());
        let mut actor = Actor { tape: Tape::new(self.learner.actor(), 1) };
        let (mut unit, mut action, mut env_action) = (vec![0.0f32; ad], vec![0.0f32; ad], vec![0.0f64; ad]);
        let start = Instant::now();
        let seconds_before = self.progress.summary.seconds;
        let episode_seed = |episodes: u64| Rng::for_item(cfg.seed, 1 + episodes).next_u64();
        let mut obs = env.reset(episode_seed(self.progress.summary.episodes)).to_vec();
        while self.progress.t < cfg.steps {
            let t = self.progress.t;
            if t < cfg.start_steps {
                unit.iter_mut().for_each(|u| *u = self.rng.uniform(-1.0, 1.0));
            } else {
                actor.act(self.learner.actor(), &obs, &mut unit);
                unit.iter_mut().for_each(|u| *u = (*u + cfg.expl_noise * self.rng.normal()).clamp(-1.0, 1.0));
            }
            self.scale.from_unit(&unit, &mut action);
            env_action.iter_mut().zip(&action).for_each(|(e, &a)| *e = f64::from(a));
            let out = env.step(&env_action)?;
            let b = &mut self.buffer;
            b.obs.extend(obs.iter().map(|&x| x as f32));
            b.act.extend_from_slice(&unit);
            b.next_obs.extend(env.observation().iter().map(|&x| x as f32));
            b.reward.push(out.reward as f32);
            b.not_done.push(if out.terminated { 0.0 } else { 1.0 });
            let episode_end = out.terminated || out.truncated;
            if episode_end {
                self.progress.summary.episodes += 1;
                obs = env.reset(episode_seed(self.progress.summary.episodes)).to_vec();
            } else {
                obs.copy_from_slice(env.observation());
            }
            if t >= cfg.start_steps {
                let u = Instant::now();
                self.learner.train_step(&self.buffer);
                self.progress.summary.update_seconds += u.elapsed().as_secs_f64();
            }
            let done = t + 1;
            self.progress.t = done;
            self.progress.summary.steps = done;
            self.progress.summary.seconds = seconds_before + start.elapsed().as_secs_f64();
            if done.is_multiple_of(1000) {
                hooks.progress(done, &self.progress.summary);
            }
            let due = |next: u64| next > 0 && done >= next;
            if (episode_end && due(self.progress.next_eval)) || done == cfg.steps {
                let e = Instant::now();
                let ev = evaluate(eval_env, &self.learner, &mut actor, &self.scale, cfg.eval_episodes, cfg.seed, done)?;
                self.progress.summary.eval_seconds += e.elapsed().as_secs_f64();
                self.progress.summary.evaluations.push(ev);
                while due(self.progress.next_eval) {
                    self.progress.next_eval += cfg.eval_every;
                }
                hooks.evaluated(&ev, &self.learner, self.buffer.reward.len())?;
            }
            if episode_end && due(self.progress.next_save) && done < cfg.steps {
                while due(self.progress.next_save) {
                    self.progress.next_save += cfg.checkpoint_every;
                }
                self.progress.summary.seconds = seconds_before + start.elapsed().as_secs_f64();
                hooks.save(self)?;
            }
        }
        self.progress.summary.seconds = seconds_before + start.elapsed().as_secs_f64();
        Ok(())
    }
}

/// Trains TD3 in `env`, evaluating in `eval_env` (another instance of the same environment);
/// `on_eval` sees each evaluation as it happens.
pub fn train(
    env: &mut dyn Env,
    eval_env: &mut dyn Env,
    cfg: &OnlineConfig,
    on_eval: &mut dyn FnMut(&Evaluation, &Td3Bc),
) -> Result<(Td3Bc, OnlineSummary)> {
    let mut run = OnlineRun::new(env, cfg)?;
    run.run(env, eval_env, &mut OnEval(on_eval))?;
    let summary = run.progress.summary.clone();
    Ok((run.learner, summary))
}

/// The deterministic actor over `episodes` seeded episodes (the same seeds at every evaluation).
fn evaluate(
    env: &mut dyn Env,
    learner: &Td3Bc,
    actor: &mut Actor,
    scale: &ActionScale,
    episodes: usize,
    seed: u64,
    step: u64,
) -> Result<Evaluation> {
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
    use cassette_sim::env::EnvId;

    fn hopper_run(steps: u64, start_steps: u64) -> OnlineSummary {
        let assets = crate::test_assets_dir();
        let cfg = OnlineConfig {
            steps,
            start_steps,
            eval_every: steps / 2,
            eval_episodes: 5,
            seed: 3,
            td3: Td3BcConfig { hidden: vec![64, 64], ..td3::config() },
            ..OnlineConfig::default()
        };
        let (mut e, mut ev) = (EnvId::Hopper.make(&assets).unwrap(), EnvId::Hopper.make(&assets).unwrap());
        train(&mut *e, &mut *ev, &cfg, &mut |_, _| {}).unwrap().1
    }

    /// A short run with small networks: after 20k steps (2k random) the deterministic actor must
    /// clearly beat the random start policy (uniform random actions average about 18 per episode).
    #[test]
    fn td3_learns_to_hop() {
        let s = hopper_run(20_000, 2_000);
        let ret: Vec<f64> = s.evaluations.iter().map(|e| e.mean_return).collect();
        eprintln!(
            "hopper online TD3: returns {ret:?}, {} episodes, {:.1} s ({:.0}% updates)",
            s.episodes,
            s.seconds,
            100.0 * s.update_seconds / s.seconds
        );
        assert_eq!(s.evaluations.len(), 2);
        assert!(ret[1] > 150.0, "{ret:?}");
    }

    #[test]
    fn the_same_seed_repeats_the_run() {
        let a = hopper_run(3_000, 1_000);
        assert_eq!(hopper_run(3_000, 1_000).evaluations, a.evaluations);
        assert!(a.episodes > 0 && a.update_seconds > 0.0);
    }

    /// Saves every state the run offers; `resume` from the first continues to the same learner.
    struct Keep(Vec<SavedRun>);
    impl OnlineHooks for Keep {
        fn save(&mut self, run: &OnlineRun) -> Result<()> {
            self.0.push(run.state());
            Ok(())
        }
    }

    #[test]
    fn a_run_resumed_from_a_save_point_ends_bit_for_bit_as_the_whole_run() {
        let assets = crate::test_assets_dir();
        let cfg = OnlineConfig {
            steps: 3_000,
            start_steps: 500,
            eval_every: 1_000,
            checkpoint_every: 1_000,
            eval_episodes: 2,
            seed: 5,
            td3: Td3BcConfig { hidden: vec![32, 32], ..td3::config() },
            ..OnlineConfig::default()
        };
        let (mut e, mut ev) = (EnvId::Hopper.make(&assets).unwrap(), EnvId::Hopper.make(&assets).unwrap());
        let mut whole = OnlineRun::new(&*e, &cfg).unwrap();
        let mut kept = Keep(Vec::new());
        whole.run(&mut *e, &mut *ev, &mut kept).unwrap();
        assert!(kept.0.len() >= 2, "saved {} times", kept.0.len());
        let first = kept.0.remove(0);
        let at = first.progress.t;
        assert!((1_000..2_000).contains(&at) && first.buffer[3].len() as u64 == at, "saved at {at}");
        let (mut e2, mut ev2) = (EnvId::Hopper.make(&assets).unwrap(), EnvId::Hopper.make(&assets).unwrap());
        let mut resumed = OnlineRun::resume(&*e2, &cfg, first, Path::new("saved")).unwrap();
        resumed.run(&mut *e2, &mut *ev2, &mut Keep(Vec::new())).unwrap();
        assert_eq!(resumed.learner.state(), whole.learner.state());
        assert_eq!(resumed.summary().evaluations, whole.summary().evaluations);
        assert_eq!(resumed.summary().episodes, whole.summary().episodes);
        assert_eq!(resumed.buffer.reward, whole.buffer.reward);
    }

    #[test]
    fn an_eval_env_of_another_task_is_refused() {
        let assets = crate::test_assets_dir();
        let (mut e, mut ev) = (EnvId::Hopper.make(&assets).unwrap(), EnvId::Walker2d.make(&assets).unwrap());
        let err = train(&mut *e, &mut *ev, &OnlineConfig { steps: 10, ..OnlineConfig::default() }, &mut |_, _| {})
            .err()
            .unwrap();
        assert!(err.to_string().contains("hopper: eval env: is walker2d"), "{err}");
    }
}
