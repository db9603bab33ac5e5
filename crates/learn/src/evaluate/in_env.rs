//! Scores a learned policy in the environment a run recipe's dataset was collected in (its spec
//! names the environment id as its observation layout), by D4RL's protocol: a fixed set of
//! seeded episodes from the environment's reset distribution (Maze2D: 100, toward the fixed
//! evaluation goal; the locomotion tasks: 10), each to its time limit or a termination, the mean
//! return normalised with D4RL's reference returns.
use crate::train::run::{Actor, Score, Scorer};
use cassette_data::error::{Error, Result};
use cassette_data::record::DatasetSpec;
use cassette_data::rng::Rng;
use cassette_sim::env::{Env, EnvId, ScoreRef};
use cassette_sim::policy::Policy;
use cassette_sim::rollout::{Behaviour, PolicyBehaviour};
use serde::Serialize;
use std::path::Path;

/// The environment a dataset is scored in, if its spec names one of the layer's (Cassie's
/// datasets name an observation layout and are scored on their own commands instead).
pub fn env_of(spec: &DatasetSpec) -> Option<EnvId> {
    EnvId::of_d4rl_layout(&spec.observation_layout)
}

/// Evaluation episodes per score: D4RL's 100 for Maze2D, 10 for the locomotion tasks.
pub fn episodes_for(env_id: EnvId) -> usize {
    if env_id.is_maze2d() { 100 } else { 10 }
}

/// One evaluation.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct EnvEval {
    pub env: EnvId,
    pub normalized_score: f64,
    pub mean_return: f64,
    /// Share of episodes that ended in a termination (a fall).
    pub termination_rate: f64,
    /// Episodes whose physics blew up under the policy (scored at their return so far).
    pub diverged: usize,
    pub episodes: usize,
}

pub struct EnvEvaluator {
    env: Box<dyn Env>,
    id: EnvId,
    score: ScoreRef,
    seeds: Vec<u64>,
    pub last: Option<EnvEval>,
}

impl EnvEvaluator {
    pub fn new(env_id: EnvId, assets: &Path, seed: u64) -> Result<Self> {
        let env = env_id.make(assets)?;
        let score = env.spec().score.ok_or_else(|| {
            Error::invalid(Path::new(env_id.as_str()), "score", "the environment has no reference returns")
        })?;
        let seeds =
            (0..episodes_for(env_id) as u64).map(|k| Rng::for_item(seed ^ 0xe7a1_0f_e4b5, k).next_u64()).collect();
        Ok(EnvEvaluator { env, id: env_id, score, seeds, last: None })
    }

    /// The mean over the evaluation episodes (the same seeds every time, so curves compare).
    pub fn evaluate(&mut self, policy: Box<dyn Policy>) -> Result<EnvEval> {
        let mut behaviour = PolicyBehaviour::new(policy);
        let mut action = vec![0.0; self.env.spec().action.dim()];
        let (mut total, mut terminated, mut diverged) = (0.0, 0, 0);
        for &seed in &self.seeds {
            self.env.reset(seed);
            behaviour.reset(self.env.as_ref());
            for _ in 0..self.env.spec().max_episode_steps {
                behaviour.act(self.env.as_ref(), &mut action);
                let out = match self.env.step(&action) {
                    Ok(out) => out,
                    Err(Error::Diverged { .. }) => {
                        diverged += 1;
                        break;
                    }
                    Err(e) => return Err(e),
                };
                total += out.reward;
                if out.terminated {
                    terminated += 1;
                }
                if out.terminated || out.truncated {
                    break;
                }
            }
        }
        let n = self.seeds.len() as f64;
        let mean_return = total / n;
        Ok(EnvEval {
            env: self.id,
            normalized_score: self.score.normalise(mean_return),
            mean_return,
            termination_rate: terminated as f64 / n,
            diverged,
            episodes: self.seeds.len(),
        })
    }
}

impl Scorer for EnvEvaluator {
    fn score(&mut self, actor: &Actor<'_>) -> Result<Score> {
        let r = self.evaluate(Box::new(actor.policy()?))?;
        let score = Score::Sim {
            normalized_score: r.normalized_score,
            mean_return: r.mean_return,
            speed_error: None,
            fall_rate: r.termination_rate,
        };
        self.last = Some(r);
        Ok(score)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Steers the point mass straight at the evaluation goal (no planning): reaches it only from
    /// cells in sight of it, so it scores between random and D4RL's controller.
    struct Greedy;

    impl Policy for Greedy {
        fn obs_dim(&self) -> usize {
            4
        }
        fn act_dim(&self) -> usize {
            2
        }
        fn reset(&mut self) {}
        fn act(&mut self, obs: &[f32], act: &mut [f32]) {
            act[0] = (10.0 * (1.0 - obs[0]) - obs[2]).clamp(-1.0, 1.0);
            act[1] = (10.0 * (1.0 - obs[1]) - obs[3]).clamp(-1.0, 1.0);
        }
    }

    #[test]
    fn maze2d_scores_use_d4rls_constants_and_fixed_seeds() {
        let assets = crate::test_assets_dir();
        let mut ev = EnvEvaluator::new(EnvId::Maze2dUmaze, &assets, 0).unwrap();
        let a = ev.evaluate(Box::new(Greedy)).unwrap();
        let b = ev.evaluate(Box::new(Greedy)).unwrap();
        assert_eq!(a, b, "the same episodes every time");
        assert_eq!(a.episodes, 100);
        assert_eq!(a.normalized_score, 100.0 * (a.mean_return - 23.85) / (161.86 - 23.85));
        assert!(a.mean_return > 0.0 && a.termination_rate == 0.0, "{a:?}");
        let mut other = EnvEvaluator::new(EnvId::Maze2dUmaze, &assets, 1).unwrap();
        assert_ne!(other.evaluate(Box::new(Greedy)).unwrap().mean_return, a.mean_return, "another seed, other starts");
    }

    #[test]
    fn only_layer_environments_other_than_cassie_are_scored_here() {
        let mut spec = cassette_data::dataset::synthetic::synthetic_spec(4, 2, true);
        assert_eq!(env_of(&spec), None);
        spec.observation_layout = "hopper".into();
        assert_eq!(env_of(&spec), Some(EnvId::Hopper));
        spec.observation_layout = "cassie".into();
        assert_eq!(env_of(&spec), None);
    }
}
