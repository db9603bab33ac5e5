//! The environment layer: what collection, evaluation and training speak to, whatever the robot.
//! An environment owns a MuJoCo model (a file or generated MJCF), resets from a seed, steps an
//! action into the next observation, a reward and the terminated/truncated flags, and describes
//! itself by an [`EnvSpec`]: observation and action bounds, control rate, episode length and the
//! D4RL reference returns that normalise a score. [`EnvId::make`] builds one by id.
//!
//! ```no_run
//! # fn main() -> cassette_data::Result<()> {
//! use cassette_sim::env::EnvId;
//! let mut env = EnvId::parse("hopper")?.make(std::path::Path::new("../shared/assets"))?;
//! env.reset(7);
//! let out = env.step(&[0.1, -0.2, 0.3])?;
//! println!("{:?} reward {} terminated {}", env.observation(), out.reward, out.terminated);
//! # Ok(()) }
//! ```
/// `Env::qpos`, `qvel` and `time` read from the environment's `physics` field.
macro_rules! state_from_physics {
    () => {
        fn qpos(&self) -> &[f64] {
            self.physics.qpos()
        }
        fn qvel(&self) -> &[f64] {
            self.physics.qvel()
        }
        fn time(&self) -> f64 {
            self.physics.time()
        }
    };
}

pub mod cassie;
mod id;
pub mod locomotion;
pub mod maze2d;
pub mod physics;

use cassette_data::error::{Error, Result};
pub use id::EnvId;
pub use physics::Physics;
use std::path::PathBuf;

/// Per-dimension bounds of an observation or an action (±inf where unbounded).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BoxSpace {
    pub low: Vec<f64>,
    pub high: Vec<f64>,
}

impl BoxSpace {
    pub fn unbounded(dim: usize) -> Self {
        BoxSpace { low: vec![f64::NEG_INFINITY; dim], high: vec![f64::INFINITY; dim] }
    }

    pub fn dim(&self) -> usize {
        self.low.len()
    }

    /// The bounds in f32, as actions are scaled into them (`record::unit_to_action`).
    pub fn bounds_f32(&self) -> (Vec<f32>, Vec<f32>) {
        let f32s = |v: &[f64]| v.iter().map(|&x| x as f32).collect();
        (f32s(&self.low), f32s(&self.high))
    }
}

pub use cassette_data::score::ScoreRef;

/// Where an environment's model comes from.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub enum ModelSource {
    /// A model file from the asset directory, checked against its pinned sha256.
    File(PathBuf),
    /// MJCF that cassette writes itself (the Maze2D layouts).
    Generated,
}

/// What an environment is, for collectors, evaluators, trainers and `cassette envs`.
#[derive(Debug, Clone, serde::Serialize)]
pub struct EnvSpec {
    pub id: EnvId,
    /// The environment this one reproduces, e.g. "Hopper-v5 (gymnasium 1.4.0)".
    pub reference: &'static str,
    pub model: ModelSource,
    pub observation: BoxSpace,
    pub action: BoxSpace,
    /// Simulated seconds per environment step (physics timestep × frames per step).
    pub dt: f64,
    /// The time limit: `truncated` is set on this step of an episode.
    pub max_episode_steps: usize,
    /// D4RL's references; `None` where D4RL has no such task (Cassie scores against its dataset).
    pub score: Option<ScoreRef>,
}

impl EnvSpec {
    /// Environment steps per simulated second.
    pub fn control_hz(&self) -> f64 {
        1.0 / self.dt
    }
}

/// What one step returned besides the observation (read it with [`Env::observation`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOutcome {
    pub reward: f64,
    /// The task ended (a fall): a true terminal for bootstrapping.
    pub terminated: bool,
    /// The time limit ended the episode and it did not terminate (never both, as D4RL stores them).
    pub truncated: bool,
}

/// A MuJoCo environment. Stepping on after `terminated` or `truncated` is allowed (the physics go
/// on, as in gymnasium's unwrapped environments); call `reset` to start a new episode.
pub trait Env: Send {
    fn spec(&self) -> &EnvSpec;
    /// Starts an episode from the environment's reset distribution, drawn from `seed` alone.
    fn reset(&mut self, seed: u64) -> &[f64];
    /// Applies `action` (spec().action.dim() values) and advances one environment step.
    fn step(&mut self, action: &[f64]) -> Result<StepOutcome>;
    /// The observation of the current state.
    fn observation(&self) -> &[f64];
    /// Sets qpos and qvel (as gymnasium's `unwrapped.set_state`) without restarting the time limit.
    fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<()>;
    /// Ground truth of the current state (D4RL's infos/qpos, infos/qvel).
    fn qpos(&self) -> &[f64];
    fn qvel(&self) -> &[f64];
    /// Simulated seconds since the episode's reset.
    fn time(&self) -> f64;

    /// The observation a dataset stores, when it differs from what the acting policy sees
    /// (Cassie can record one layout while its expert acts on another).
    fn recorded_observation(&self) -> &[f64] {
        self.observation()
    }
    /// The clock and command the observation is built with (Cassie), for a behaviour that builds
    /// its own observation from another view of the state.
    fn observation_context(&self) -> Option<&crate::sim::observe::ObsContext> {
        None
    }
    /// What the last step recorded besides the reward and the flags.
    fn step_info(&self) -> StepInfo<'_> {
        StepInfo::default()
    }
    /// The names of `StepInfo::reward_terms`, in order.
    fn reward_term_names(&self) -> &[&'static str] {
        &[]
    }
    /// `step` with an observer of the physics steps (Cassie's hardware-style logs); the other
    /// environments have nothing to show it and step as usual.
    fn step_watched(&mut self, action: &[f64], observer: &mut dyn cassie::EpisodeObserver) -> Result<StepOutcome> {
        let _ = observer;
        self.step(action)
    }
    /// Physics steps per environment step (for the collectors' steps/s).
    fn frames_per_step(&self) -> usize {
        1
    }
}

/// Per-step extras a dataset records (Cassie's reward terms, command and pushes).
#[derive(Debug, Clone, Copy, Default)]
pub struct StepInfo<'a> {
    pub reward_terms: &'a [f64],
    /// The command in effect (Cassie: forward speed m/s, turn rate rad/s); zero when none.
    pub command: [f64; 2],
    /// An external push acted during the step.
    pub perturbed: bool,
}

/// Fails unless `values` has `want` entries, naming the environment and the field.
pub(crate) fn check_len(env: EnvId, field: &'static str, values: &[f64], want: usize) -> Result<()> {
    if values.len() == want {
        Ok(())
    } else {
        Err(Error::EnvDim { env: env.to_string(), field, got: values.len(), want })
    }
}

/// The name of the one reward term a run in an environment records: the reward itself (as in
/// imported D4RL files, so the two merge).
pub const REWARD_TERM: &str = "reward";

/// The dataset spec of data recorded in `env` (collected episodes, and the checkpoints of
/// policies trained in it): the environment id as the observation layout (the evaluator rebuilds
/// the environment by it), Maze2D's named dims, `goal` as an info when asked for.
pub fn record_spec(env: &dyn Env, goal_info: bool) -> cassette_data::record::DatasetSpec {
    use cassette_data::record::{DatasetSpec, Dim, InfoColumn};
    let spec = env.spec();
    let dims = |prefix: &str, n: usize| (0..n).map(|i| Dim::new(format!("{prefix}_{i}"), "")).collect::<Vec<_>>();
    let (observations, actions) = if spec.id.is_maze2d() {
        (
            vec![Dim::new("x", "m"), Dim::new("y", "m"), Dim::new("vx", "m/s"), Dim::new("vy", "m/s")],
            vec![Dim::new("force_x", "normalised"), Dim::new("force_y", "normalised")],
        )
    } else {
        (dims("obs", spec.observation.dim()), dims("act", spec.action.dim()))
    };
    let infos = if goal_info {
        vec![InfoColumn::new("goal", vec![Dim::new("goal_x", "m"), Dim::new("goal_y", "m")])]
    } else {
        vec![]
    };
    DatasetSpec {
        observation_layout: spec.id.to_string(),
        observations,
        actions,
        reward_terms: vec![REWARD_TERM.to_string()],
        qpos_dim: Some(env.qpos().len()),
        qvel_dim: Some(env.qvel().len()),
        control_hz: spec.control_hz(),
        sim_hz: Some(spec.control_hz() * env.frames_per_step() as f64),
        infos,
    }
}

/// Counts the steps of an episode against its time limit.
#[derive(Debug, Clone, Copy)]
pub(crate) struct EpisodeClock {
    steps: usize,
    limit: usize,
}

impl EpisodeClock {
    pub fn new(limit: usize) -> Self {
        EpisodeClock { steps: 0, limit }
    }

    pub fn restart(&mut self) {
        self.steps = 0;
    }

    /// Counts a step and returns its outcome: truncated on the limit's step unless it terminated.
    pub fn tick(&mut self, reward: f64, terminated: bool) -> StepOutcome {
        self.steps += 1;
        StepOutcome { reward, terminated, truncated: !terminated && self.steps == self.limit }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_id_builds_and_an_unknown_one_lists_the_known() {
        for id in EnvId::ALL {
            let mut env = id.make(&crate::assets::test_dir()).unwrap();
            let spec = env.spec().clone();
            assert_eq!(spec.id, id);
            assert_eq!(env.reset(1).len(), spec.observation.dim(), "{id}");
            let err = env.step(&vec![0.0; spec.action.dim() + 1]).unwrap_err().to_string();
            assert_eq!(
                err,
                format!(
                    "{id}: action has {} values, the environment takes {}",
                    spec.action.dim() + 1,
                    spec.action.dim()
                )
            );
        }
        let err = EnvId::parse("hoper").err().unwrap().to_string();
        assert!(
            err.contains("unknown environment 'hoper'")
                && err.contains("maze2d-umaze, maze2d-medium")
                && err.contains("halfcheetah"),
            "{err}"
        );
    }

    #[test]
    fn the_clock_truncates_once_and_never_with_a_termination() {
        let mut c = EpisodeClock::new(3);
        let flags: Vec<_> = (0..4).map(|_| c.tick(0.0, false).truncated).collect();
        assert_eq!(flags, [false, false, true, false]);
        c.restart();
        c.tick(0.0, false);
        c.tick(0.0, false);
        let last = c.tick(0.0, true);
        assert!(last.terminated && !last.truncated);
    }

    #[test]
    fn normalised_scores_use_d4rl_constants() {
        let hopper = EnvId::Hopper.make(&crate::assets::test_dir()).unwrap();
        let s = hopper.spec().score.unwrap();
        assert_eq!((s.random, s.expert), (-20.272305, 3234.3));
        assert!((s.normalise(3234.3) - 100.0).abs() < 1e-9 && s.normalise(-20.272305).abs() < 1e-9);
    }
}
