//! Records episodes in any environment of the layer: a behaviour (an expert policy, a
//! controller, random actions, a learned policy) acts, the environment steps, and every
//! transition is kept with its reward terms, flags and ground truth. Shared by the collector,
//! the hardware-log recorder and the evaluators.
use crate::env::Env;
use crate::env::cassie::Cassie;
use crate::policy::Policy;
use cassette_data::error::Error;
use cassette_data::record::{Episode, Source};

pub use crate::env::cassie::{EpisodeObserver, EpisodePlan, Push, dataset_spec, robot_state};

/// What chooses the actions of an episode.
pub trait Behaviour: Send {
    /// Called after the environment's reset, before the episode's first action.
    fn reset(&mut self, env: &dyn Env);
    /// Writes `env.spec().action.dim()` values into `action`.
    fn act(&mut self, env: &dyn Env, action: &mut [f64]);
}

/// A policy acting on the environment's observation (f32, as torch policies and the trainer's
/// networks take it).
pub struct PolicyBehaviour {
    pub policy: Box<dyn Policy>,
    obs: Vec<f32>,
    act: Vec<f32>,
}

impl PolicyBehaviour {
    pub fn new(policy: Box<dyn Policy>) -> Self {
        let (obs, act) = (vec![0.0; policy.obs_dim()], vec![0.0; policy.act_dim()]);
        PolicyBehaviour { policy, obs, act }
    }

    pub fn into_policy(self) -> Box<dyn Policy> {
        self.policy
    }
}

impl Behaviour for PolicyBehaviour {
    fn reset(&mut self, _env: &dyn Env) {
        self.policy.reset();
    }

    fn act(&mut self, env: &dyn Env, action: &mut [f64]) {
        self.act_on(env.observation(), action);
    }
}

impl PolicyBehaviour {
    /// The policy's action on `observation` (another view of the state than the environment's own).
    pub fn act_on(&mut self, observation: &[f64], action: &mut [f64]) {
        for (o, &x) in self.obs.iter_mut().zip(observation) {
            *o = x as f32;
        }
        self.policy.act(&self.obs, &mut self.act);
        for (a, &x) in action.iter_mut().zip(&self.act) {
            *a = x as f64;
        }
    }
}

pub use cassette_data::record::{ACTION_NOISE_INFO, RANDOM_ACTION_INFO};

/// Exploration around another behaviour (a Cassie recipe's `[exploration]`): Gaussian noise of
/// σ_i = level × (high_i − low_i) on each action value, clipped to the bounds (or to the expert's
/// own value where that lies beyond them: PD targets past a joint's range are legal); with
/// probability `epsilon`, a uniformly random action instead. The level is the episode's, or drawn
/// per step from several. What it returns is what the environment executes and the dataset
/// records. Switched off, it is the inner behaviour and draws nothing.
pub struct Exploring<B: Behaviour> {
    pub inner: B,
    low: Vec<f64>,
    high: Vec<f64>,
    /// One level holds for the episode; several: each step draws one uniformly.
    levels: Vec<f64>,
    epsilon: f64,
    rng: Option<cassette_data::rng::Rng>,
    /// Per step of the current episode: the noise level, and whether the action was a random one.
    pub level: Vec<f64>,
    pub random: Vec<bool>,
}

impl<B: Behaviour> Exploring<B> {
    pub fn new(inner: B, bounds: &crate::env::BoxSpace) -> Self {
        let (low, high) = (bounds.low.clone(), bounds.high.clone());
        Exploring {
            inner,
            low,
            high,
            levels: vec![0.0],
            epsilon: 0.0,
            rng: None,
            level: Vec::new(),
            random: Vec::new(),
        }
    }

    /// The next episode's exploration: noise `levels` (one, or several to draw from per step),
    /// random share `epsilon`, drawn from `rng`; `None` switches it off.
    pub fn set_episode(&mut self, settings: Option<(Vec<f64>, f64, cassette_data::rng::Rng)>) {
        (self.levels, self.epsilon, self.rng) = match settings {
            Some((levels, epsilon, rng)) if !levels.is_empty() => (levels, epsilon, Some(rng)),
            _ => (vec![0.0], 0.0, None),
        };
    }
}

impl<B: Behaviour> Behaviour for Exploring<B> {
    fn reset(&mut self, env: &dyn Env) {
        self.level.clear();
        self.random.clear();
        self.inner.reset(env);
    }

    fn act(&mut self, env: &dyn Env, action: &mut [f64]) {
        self.inner.act(env, action);
        let Some(rng) = self.rng.as_mut() else { return };
        // A single level draws nothing for it, so per-episode datasets keep their streams.
        let level = match self.levels.as_slice() {
            [one] => *one,
            many => many[rng.below(many.len())],
        };
        // The same draws at every level, so two levels of one episode differ only by the scale.
        let random = rng.unit_f64() < self.epsilon;
        for ((a, &lo), &hi) in action.iter_mut().zip(&self.low).zip(&self.high) {
            let (noise, uniform) = (rng.normal_f64(), rng.range(lo, hi));
            *a = if random { uniform } else { (*a + level * (hi - lo) * noise).clamp(lo.min(*a), hi.max(*a)) };
        }
        self.level.push(level);
        self.random.push(random);
    }
}

/// A degraded expert (a Cassie recipe's `[degrade]`): it observes the state with N(0, σ²) added
/// to every value and its actions act `delay` steps late (the first action stands in until
/// then). What it returns is what is executed and recorded. Switched off, it is the policy.
pub struct Degraded {
    pub inner: PolicyBehaviour,
    sigma: f64,
    delay: usize,
    rng: Option<cassette_data::rng::Rng>,
    noisy: Vec<f64>,
    queue: std::collections::VecDeque<Vec<f64>>,
}

impl Degraded {
    pub fn new(inner: PolicyBehaviour) -> Self {
        Degraded { inner, sigma: 0.0, delay: 0, rng: None, noisy: Vec::new(), queue: Default::default() }
    }

    /// The next episode's degradation: observation noise `sigma`, `delay` steps, noise drawn from
    /// `rng`; `None` switches it off.
    pub fn set_episode(&mut self, settings: Option<(f64, usize, cassette_data::rng::Rng)>) {
        (self.sigma, self.delay, self.rng) = match settings {
            Some((sigma, delay, rng)) => (sigma, delay, Some(rng)),
            None => (0.0, 0, None),
        };
    }

    pub fn active(&self) -> bool {
        self.rng.is_some()
    }
}

impl Behaviour for Degraded {
    fn reset(&mut self, env: &dyn Env) {
        self.queue.clear();
        self.inner.reset(env);
    }

    fn act(&mut self, env: &dyn Env, action: &mut [f64]) {
        let Some(rng) = self.rng.as_mut() else { return self.inner.act(env, action) };
        self.noisy.clear();
        self.noisy.extend(env.observation().iter().map(|&x| x + self.sigma * rng.normal_f64()));
        self.inner.act_on(&self.noisy, action);
        if self.queue.len() < self.delay {
            // Nothing is due yet: the episode's first decision stands in.
            self.queue.push_back(action.to_vec());
            action.copy_from_slice(&self.queue[0]);
        } else if self.delay > 0 {
            // The decision of `delay` steps ago goes out; its buffer carries this one's.
            let mut slot = self.queue.pop_front().expect("delay > 0 decisions queued");
            slot.swap_with_slice(action);
            self.queue.push_back(slot);
        }
    }
}

/// What became of an episode.
pub enum Outcome {
    /// Complete (ended by the time limit, by a termination or after `max_steps`).
    Done(Episode),
    /// The physics diverged (NaN or MuJoCo instability) at this step; nothing is written.
    Diverged { step: usize },
}

/// Records an episode from the environment's current state (reset it first) for at most
/// `max_steps` steps, ending early on a termination or the time limit. With an observer, the
/// environment's physics steps are watched (Cassie's hardware-style logs).
pub fn record_episode(
    env: &mut dyn Env,
    behaviour: &mut dyn Behaviour,
    episode_id: u64,
    max_steps: usize,
    mut observer: Option<&mut dyn EpisodeObserver>,
) -> cassette_data::error::Result<Outcome> {
    behaviour.reset(env);
    let mut rec = Recording::new(env, episode_id, max_steps);
    let mut action = vec![0.0; env.spec().action.dim()];
    for t in 0..max_steps {
        behaviour.act(env, &mut action);
        rec.before_step(env, &action);
        let stepped = match observer.as_deref_mut() {
            Some(o) => env.step_watched(&action, o),
            None => env.step(&action),
        };
        let out = match stepped {
            Ok(out) => out,
            Err(Error::Diverged { .. }) => return Ok(Outcome::Diverged { step: t }),
            Err(e) => return Err(e),
        };
        rec.after_step(env, out);
        if out.terminated || out.truncated {
            break;
        }
    }
    Ok(Outcome::Done(rec.finish()))
}

/// Runs a Cassie `plan` from the standing pose to its end (or a fall).
pub fn run_plan(
    env: &mut Cassie,
    behaviour: &mut dyn Behaviour,
    plan: &EpisodePlan,
    observer: Option<&mut dyn EpisodeObserver>,
) -> cassette_data::error::Result<Outcome> {
    env.begin(plan);
    record_episode(env, behaviour, plan.episode_id, plan.policy_steps, observer)
}

/// An episode being recorded, column by column.
struct Recording {
    ep: Episode,
    qpos: Vec<f64>,
    qvel: Vec<f64>,
}

impl Recording {
    fn new(env: &dyn Env, episode_id: u64, steps: usize) -> Self {
        let (obs_dim, act_dim) = (env.recorded_observation().len(), env.spec().action.dim());
        let mut ep = Episode { episode_id, source: Some(Source::Sim), ..Default::default() };
        ep.observations.reserve(steps * obs_dim);
        ep.next_observations.reserve(steps * obs_dim);
        ep.actions.reserve(steps * act_dim);
        ep.reward_terms = vec![Vec::with_capacity(steps); env.reward_term_names().len()];
        let (qpos, qvel) = (Vec::with_capacity(steps * env.qpos().len()), Vec::with_capacity(steps * env.qvel().len()));
        Recording { ep, qpos, qvel }
    }

    /// The state the step starts from: its observation and ground truth (D4RL's infos/qpos).
    fn before_step(&mut self, env: &dyn Env, action: &[f64]) {
        self.ep.time.push(env.time());
        self.qpos.extend_from_slice(env.qpos());
        self.qvel.extend_from_slice(env.qvel());
        self.ep.observations.extend(env.recorded_observation().iter().map(|&x| x as f32));
        self.ep.actions.extend(action.iter().map(|&x| x as f32));
    }

    fn after_step(&mut self, env: &dyn Env, out: crate::env::StepOutcome) {
        let ep = &mut self.ep;
        ep.next_observations.extend(env.recorded_observation().iter().map(|&x| x as f32));
        ep.rewards.push(out.reward as f32);
        let info = env.step_info();
        for (col, &term) in ep.reward_terms.iter_mut().zip(info.reward_terms) {
            col.push(term as f32);
        }
        ep.terminals.push(out.terminated);
        ep.timeouts.push(out.truncated);
        ep.command_speed.push(info.command[0] as f32);
        ep.command_turn_rate.push(info.command[1] as f32);
        ep.perturbed.push(info.perturbed);
    }

    fn finish(mut self) -> Episode {
        self.ep.qpos = Some(self.qpos);
        self.ep.qvel = Some(self.qvel);
        self.ep
    }
}
