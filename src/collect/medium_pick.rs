//! D4RL's medium policy among the checkpoints of a `train --online` run: the one whose behaviour
//! scores closest to a third of the final policy's evaluation return.
//!
//! A checkpoint's single evaluation (10 noiseless episodes, taken during training) is too noisy to
//! pick by: walker2d's swing by 20 normalised points between neighbours, and the exploration noise
//! the dataset is collected with lowers the return further. So each candidate is run again as the
//! dataset will run it: with the run's exploration noise, over the same seeded episodes for every
//! candidate (common random numbers, so the comparison is not luck of the resets).
//!
//! The candidates are the checkpoints up to the first whose evaluation reaches two thirds of the
//! final return: the way up, not a later dip of the expert (which is not a medium policy).
use super::behaviours::NoisyPolicy;
use cassette_data::error::{Error, Result};
use cassette_data::rng::Rng;
use cassette_learn::train::online_run::CheckpointEntry;
use cassette_sim::env::Env;
use cassette_sim::policy::checkpoint::ActorCheckpoint;
use cassette_sim::rollout::{Outcome, PolicyBehaviour, record_episode};
use std::path::Path;

/// Episodes each candidate is run for.
pub const EPISODES: usize = 20;
/// The seed of those episodes' resets and noise (the same for every candidate and recipe, so a
/// medium dataset and its medium-replay agree on the checkpoint).
const SEED: u64 = 0x6d65_6469_756d; // "medium"

/// The pick and the measurements behind it (written to the manifest).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct MediumPick {
    /// A third of the final checkpoint's evaluation return.
    pub target: f64,
    pub action_noise: f64,
    pub episodes: usize,
    pub candidates: Vec<Candidate>,
    /// Index into `candidates` (and the run's checkpoint list).
    pub chosen: usize,
}

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Candidate {
    pub step: u64,
    /// The evaluation return the run recorded.
    pub evaluation: f64,
    /// Mean return over `EPISODES` noisy episodes.
    pub behaviour: f64,
}

/// How many leading checkpoints are candidates: those up to the first whose evaluation return
/// reaches two thirds of the last (all, if none does).
pub fn window(evaluations: &[f64]) -> usize {
    let last = evaluations[evaluations.len() - 1];
    evaluations.iter().position(|&r| r >= last * 2.0 / 3.0).map_or(evaluations.len(), |i| i + 1)
}

/// The candidate whose behaviour return is closest to `target` (the first of equals).
pub fn closest(behaviour: &[f64], target: f64) -> usize {
    (0..behaviour.len())
        .min_by(|&a, &b| (behaviour[a] - target).abs().total_cmp(&(behaviour[b] - target).abs()))
        .expect("not empty")
}

/// Picks the medium checkpoint of the run in `dir` (`checkpoints` in run order, not empty),
/// running each candidate in `env` with N(0, `action_noise`²) on its actions.
pub fn pick(dir: &Path, checkpoints: &[CheckpointEntry], env: &mut dyn Env, action_noise: f64) -> Result<MediumPick> {
    let evaluations: Vec<f64> = checkpoints.iter().map(|c| c.mean_return).collect();
    let target = evaluations[evaluations.len() - 1] / 3.0;
    let mut candidates = Vec::new();
    for entry in &checkpoints[..window(&evaluations)] {
        let file = dir.join(&entry.file);
        let actor = ActorCheckpoint::open(&file)?;
        super::behaviours::check_fits(&actor, &file, env)?;
        let behaviour = behaviour_return(env, actor, action_noise, &file)?;
        candidates.push(Candidate { step: entry.step, evaluation: entry.mean_return, behaviour });
    }
    let chosen = closest(&candidates.iter().map(|c| c.behaviour).collect::<Vec<_>>(), target);
    Ok(MediumPick { target, action_noise, episodes: EPISODES, candidates, chosen })
}

/// The actor's mean return over the pick's seeded episodes, acting with noise. A diverged
/// episode is an error: the checkpoint could not be judged.
fn behaviour_return(env: &mut dyn Env, actor: ActorCheckpoint, sigma: f64, file: &Path) -> Result<f64> {
    let bounds = env.spec().action.clone();
    let mut rng = Rng::new(SEED);
    let inner = PolicyBehaviour::new(Box::new(actor));
    let mut noisy = NoisyPolicy { inner, sigma, low: bounds.low, high: bounds.high, rng: rng.fork(1) };
    let mut total = 0.0;
    for i in 0..EPISODES {
        env.reset(rng.next_u64());
        let limit = env.spec().max_episode_steps;
        match record_episode(env, &mut noisy, i as u64, limit, None)? {
            Outcome::Done(ep) => total += ep.rewards.iter().map(|&r| r as f64).sum::<f64>(),
            Outcome::Diverged { step } => {
                return Err(Error::invalid(
                    file,
                    "medium pick",
                    format!("the simulation diverged at step {step} of episode {i} while measuring this checkpoint"),
                ));
            }
        }
    }
    Ok(total / EPISODES as f64)
}

#[cfg(test)]
mod tests {
    use super::{closest, window};

    #[test]
    fn candidates_stop_at_the_first_evaluation_past_two_thirds() {
        // hopper-like: a later dip (1189 at the sixth) is outside the window.
        assert_eq!(window(&[80.0, 600.0, 1180.0, 1700.0, 3300.0, 1189.0, 3590.0]), 5);
        assert_eq!(window(&[50.0]), 1);
        // Negative returns never reach two thirds of a negative last below them: all are candidates.
        assert_eq!(window(&[-30.0, -10.0, -20.0]), 2);
        assert_eq!(window(&[-300.0, -250.0, -200.0]), 3);
    }

    #[test]
    fn the_pick_is_the_behaviour_closest_to_the_target() {
        // walker2d-like: the noisy behaviour of the evaluation's closest (1069) scores far lower.
        let behaviour = [20.0, 700.0, 830.0, 1250.0, 1900.0];
        assert_eq!(closest(&behaviour, 1286.0), 3);
        assert_eq!(closest(&[5.0, 5.0], 5.0), 0);
    }
}
