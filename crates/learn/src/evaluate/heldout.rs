//! The offline score for datasets no simulator here can replay (imported D4RL or Minari data of
//! another robot): how much of the variance of *held-out* actions a policy explains,
//! R² = 1 − Σ(π(s) − a)² / Σ(a − ā)², in the learner's [-1, 1] action space, where ā is the
//! training set's mean action. 1 reproduces the behaviour policy; 0 is no better than its mean.
//! It says whether the data can be fitted and generalises, not whether the policy would walk.
use crate::train::ReplayBuffer;
use crate::train::nn::{Mlp, Tape};
use crate::train::run::{Actor, Score, Scorer};
use cassette_data::dataset::Episode;
use cassette_data::error::{Error, Result};

/// Every `HOLDOUT_EVERY`-th episode is held out (or the last tenth of a single episode).
pub const HOLDOUT_EVERY: usize = 10;

/// Held-out transitions in the training buffer's coordinates.
#[derive(Debug, Clone)]
pub struct HeldOut {
    pub obs_dim: usize,
    pub act_dim: usize,
    /// Normalised with the training statistics.
    pub obs: Vec<f32>,
    /// Scaled to [-1, 1] with the training action bounds (may fall outside).
    pub act: Vec<f32>,
    /// Σ(a − ā_train)² over every held-out entry.
    baseline_sse: f64,
}

impl HeldOut {
    /// Splits episodes into a training buffer and a held-out set.
    pub fn split(obs_dim: usize, act_dim: usize, episodes: &[Episode]) -> Result<(ReplayBuffer, HeldOut)> {
        // Only a single episode needs new (sliced) episodes; otherwise both sides borrow.
        let sliced: Vec<Episode>;
        let (train, held): (Vec<&Episode>, Vec<&Episode>) = match episodes {
            [] => return Err(Error::NothingToTrain { what: "the dataset has no episodes" }),
            [ep] => {
                let cut = ep.len() - (ep.len() / HOLDOUT_EVERY).max(1);
                sliced =
                    vec![learner_rows(ep, 0, cut, obs_dim, act_dim), learner_rows(ep, cut, ep.len(), obs_dim, act_dim)];
                (vec![&sliced[0]], vec![&sliced[1]])
            }
            _ => {
                // Every tenth episode; with fewer than ten, the last one.
                let last = episodes.len() - 1;
                let held = |i: usize| i % HOLDOUT_EVERY == HOLDOUT_EVERY - 1 || (i == last && last < HOLDOUT_EVERY - 1);
                let (h, t): (Vec<_>, Vec<_>) = episodes.iter().enumerate().partition(|(i, _)| held(*i));
                (t.into_iter().map(|(_, e)| e).collect(), h.into_iter().map(|(_, e)| e).collect())
            }
        };
        let buffer = ReplayBuffer::from_episodes(obs_dim, act_dim, train)?;
        let mut h = HeldOut { obs_dim, act_dim, obs: vec![], act: vec![], baseline_sse: 0.0 };
        for ep in held {
            let n = ep.len();
            let (mut o, mut a) = (vec![0.0; n * obs_dim], vec![0.0; n * act_dim]);
            buffer.normalizer.apply(&ep.observations, &mut o);
            buffer.action_scale.to_unit(&ep.actions, &mut a);
            h.obs.extend(o);
            h.act.extend(a);
        }
        let mut mean = vec![0.0f64; act_dim];
        for row in buffer.act.chunks_exact(act_dim) {
            row.iter().zip(&mut mean).for_each(|(&a, m)| *m += a as f64);
        }
        mean.iter_mut().for_each(|m| *m /= buffer.len().max(1) as f64);
        h.baseline_sse = h
            .act
            .chunks_exact(act_dim)
            .flat_map(|row| row.iter().zip(&mean).map(|(&a, m)| (a as f64 - m).powi(2)))
            .sum();
        Ok((buffer, h))
    }

    pub fn len(&self) -> usize {
        self.act.len() / self.act_dim.max(1)
    }

    pub fn is_empty(&self) -> bool {
        self.act.is_empty()
    }

    /// R² of `actor` (normalised state in, [-1, 1] action out) on the held-out rows.
    pub fn r2(&self, actor: &Mlp) -> f64 {
        const ROWS: usize = 1024;
        let mut tape = Tape::new(actor, ROWS);
        let mut sse = 0.0f64;
        for (obs, act) in self.obs.chunks(ROWS * self.obs_dim).zip(self.act.chunks(ROWS * self.act_dim)) {
            let rows = act.len() / self.act_dim;
            if rows < ROWS {
                tape = Tape::new(actor, rows);
            }
            tape.input_mut().copy_from_slice(obs);
            actor.forward(&mut tape);
            sse += tape.output().iter().zip(act).map(|(&p, &a)| (p as f64 - a as f64).powi(2)).sum::<f64>();
        }
        if self.baseline_sse > 0.0 {
            1.0 - sse / self.baseline_sse
        } else if sse == 0.0 {
            1.0
        } else {
            f64::NEG_INFINITY
        }
    }
}

/// Rows `start..end` of an episode, with the columns a learner reads.
fn learner_rows(ep: &Episode, start: usize, end: usize, od: usize, ad: usize) -> Episode {
    Episode {
        episode_id: ep.episode_id,
        observations: ep.observations[start * od..end * od].to_vec(),
        next_observations: ep.next_observations[start * od..end * od].to_vec(),
        actions: ep.actions[start * ad..end * ad].to_vec(),
        rewards: ep.rewards[start..end].to_vec(),
        terminals: ep.terminals[start..end].to_vec(),
        timeouts: ep.timeouts.get(start..end).map(<[bool]>::to_vec).unwrap_or_default(),
        ..Default::default()
    }
}

/// The trainer's offline scorer; one held-out set serves every training run at once.
impl Scorer for &HeldOut {
    fn score(&mut self, actor: &Actor<'_>) -> Result<Score> {
        Ok(Score::HeldOut { r2: self.r2(actor.mlp()) })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::nn::Output;
    use cassette_data::rng::Rng;

    fn episodes(n: usize, len: usize) -> Vec<Episode> {
        let mut rng = Rng::new(3);
        (0..n as u64)
            .map(|id| {
                let mut ep = Episode { episode_id: id, ..Default::default() };
                ep.observations = (0..len * 2).map(|_| rng.normal()).collect();
                ep.next_observations = ep.observations.clone();
                ep.actions = ep.observations.chunks(2).map(|o| (0.3 * o[0]).tanh()).collect();
                ep.rewards = vec![0.0; len];
                ep.terminals = vec![false; len];
                ep.timeouts = vec![false; len];
                ep
            })
            .collect()
    }

    #[test]
    fn no_episodes_is_an_error_naming_the_dataset() {
        let e = HeldOut::split(2, 1, &[]).unwrap_err().in_dataset("/data/ds");
        assert!(matches!(e, Error::NoData { .. }), "{e}");
        assert_eq!(e.to_string(), "/data/ds: the dataset has no episodes");
    }

    #[test]
    fn holds_out_every_tenth_episode_or_the_tail_of_one() {
        let eps = episodes(25, 20);
        let (buf, h) = HeldOut::split(2, 1, &eps).unwrap();
        assert_eq!((buf.len(), h.len()), (23 * 20, 2 * 20), "episodes 9 and 19");
        let (buf, h) = HeldOut::split(2, 1, &eps[..3]).unwrap();
        assert_eq!((buf.len(), h.len()), (40, 20));
        let (buf, h) = HeldOut::split(2, 1, &eps[..1]).unwrap();
        assert_eq!((buf.len(), h.len()), (18, 2));
    }

    #[test]
    fn r2_is_zero_for_the_mean_and_near_one_for_a_perfect_fit() {
        let (_, h) = HeldOut::split(2, 1, &episodes(30, 50)).unwrap();
        // An actor that always outputs ~0 is close to the mean action (≈ 0 for symmetric data).
        let zero = Mlp::zeros(&[2, 4, 1], Output::Tanh);
        let r = h.r2(&zero);
        assert!(r.abs() < 0.05, "mean predictor: {r}");
        // A random network is worse than the mean.
        let random = Mlp::new(&[2, 16, 1], Output::Tanh, &mut Rng::new(9));
        assert!(h.r2(&random) < r);
        // The exact target (identity on the scaled action) explains all of it.
        let exact =
            HeldOut { act: h.act.clone(), obs: h.act.clone(), obs_dim: 1, act_dim: 1, baseline_sse: h.baseline_sse };
        let mut id = Mlp::zeros(&[1, 1], Output::Linear);
        id.params[0] = 1.0;
        assert!((exact.r2(&id) - 1.0).abs() < 1e-9);
    }
}
