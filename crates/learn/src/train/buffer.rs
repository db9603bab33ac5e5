//! The replay data: every transition of a dataset in contiguous f32 arrays, already in the
//! learner's coordinates (normalised states, actions in [-1, 1]), and seeded minibatch sampling.
//!
//! Traps handled here, once:
//! - `not_done = 1 - terminal`. Timeouts are *not* terminal: a time-limited episode still has a
//!   future, so its last transition bootstraps like any other.
//! - States are normalised with the mean/std of `observations` (population std, + 1e-3 as in the
//!   TD3+BC reference); `next_observations` use the same statistics.
//! - Actions are scaled per dimension from the dataset's own min/max; a dimension with zero width
//!   maps to 0 (and back to its constant value) instead of dividing by zero.
use cassette_data::dataset::Episode;
use cassette_data::error::{Error, Result};
use cassette_data::rng::Rng;

/// Added to the state standard deviation, as in the TD3+BC reference implementation.
pub const STD_EPS: f32 = 1e-3;

/// State normaliser: `(obs - mean) / std`, where `std` already includes [`STD_EPS`].
#[derive(Debug, Clone, PartialEq)]
pub struct Normalizer {
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
}

impl Normalizer {
    pub fn apply(&self, obs: &[f32], out: &mut [f32]) {
        let d = self.mean.len();
        for (o, x) in out.chunks_exact_mut(d).zip(obs.chunks_exact(d)) {
            for j in 0..d {
                o[j] = (x[j] - self.mean[j]) / self.std[j];
            }
        }
    }
}

/// Per-dimension action bounds; the learner works in `[-1, 1]`.
#[derive(Debug, Clone, PartialEq)]
pub struct ActionScale {
    pub low: Vec<f32>,
    pub high: Vec<f32>,
}

impl ActionScale {
    /// An environment's action bounds (online training scales its actions by them).
    pub fn of_env(space: &cassette_sim::env::BoxSpace) -> ActionScale {
        let (low, high) = space.bounds_f32();
        ActionScale { low, high }
    }

    /// Dataset action → `[-1, 1]` (0 for a zero-width dimension).
    pub fn to_unit(&self, act: &[f32], out: &mut [f32]) {
        let d = self.low.len();
        for (o, a) in out.chunks_exact_mut(d).zip(act.chunks_exact(d)) {
            for j in 0..d {
                let w = self.high[j] - self.low[j];
                o[j] = if w > 0.0 { 2.0 * (a[j] - self.low[j]) / w - 1.0 } else { 0.0 };
            }
        }
    }

    /// `[-1, 1]` → dataset action: `low + (y + 1) / 2 * (high - low)` (the checkpoint's rule).
    pub fn from_unit(&self, y: &[f32], out: &mut [f32]) {
        let d = self.low.len();
        for (o, u) in out.chunks_exact_mut(d).zip(y.chunks_exact(d)) {
            o.copy_from_slice(u);
            cassette_data::record::unit_to_action(&self.low, &self.high, o);
        }
    }
}

/// One minibatch, preallocated once and refilled by [`ReplayBuffer::sample`].
#[derive(Debug, Clone)]
pub struct Batch {
    pub size: usize,
    pub obs: Vec<f32>,
    pub act: Vec<f32>,
    pub next_obs: Vec<f32>,
    pub reward: Vec<f32>,
    pub not_done: Vec<f32>,
}

impl Batch {
    pub fn new(size: usize, obs_dim: usize, act_dim: usize) -> Self {
        Batch {
            size,
            obs: vec![0.0; size * obs_dim],
            act: vec![0.0; size * act_dim],
            next_obs: vec![0.0; size * obs_dim],
            reward: vec![0.0; size],
            not_done: vec![0.0; size],
        }
    }
}

/// All transitions of a dataset, row-major, in learner coordinates.
#[derive(Debug, Clone)]
pub struct ReplayBuffer {
    pub obs_dim: usize,
    pub act_dim: usize,
    pub obs: Vec<f32>,
    pub act: Vec<f32>,
    pub next_obs: Vec<f32>,
    pub reward: Vec<f32>,
    pub not_done: Vec<f32>,
    pub normalizer: Normalizer,
    pub action_scale: ActionScale,
}

impl ReplayBuffer {
    /// Builds the buffer from episodes already in memory.
    pub fn from_episodes<'a>(
        obs_dim: usize,
        act_dim: usize,
        episodes: impl IntoIterator<Item = &'a Episode>,
    ) -> Result<Self> {
        Self::fill(obs_dim, act_dim, episodes.into_iter().map(Ok))
    }

    /// Builds the buffer from a reader's iterator, holding one episode at a time besides the buffer.
    pub fn from_results(
        obs_dim: usize,
        act_dim: usize,
        episodes: impl IntoIterator<Item = Result<Episode>>,
    ) -> Result<Self> {
        Self::fill(obs_dim, act_dim, episodes)
    }

    /// The one way episodes enter a buffer (the Parquet loader in `load` appends decoded columns
    /// to the same `Columns`).
    fn fill<E: std::borrow::Borrow<Episode>>(
        obs_dim: usize,
        act_dim: usize,
        episodes: impl IntoIterator<Item = Result<E>>,
    ) -> Result<Self> {
        let mut raw = Columns::new(obs_dim, act_dim);
        for ep in episodes {
            raw.push(ep?.borrow())?;
        }
        raw.finish()
    }

    pub fn len(&self) -> usize {
        self.reward.len()
    }

    /// The largest |reward| (what bounds the critics' Q: max|r| / (1 − γ)).
    pub fn max_abs_reward(&self) -> f64 {
        self.reward.iter().fold(0.0f64, |m, &r| m.max((r as f64).abs()))
    }

    pub fn is_empty(&self) -> bool {
        self.reward.is_empty()
    }

    /// Fills `batch` with `batch.size` transitions drawn uniformly with replacement (as the
    /// reference's `np.random.randint`). Deterministic for a given RNG state; never allocates.
    pub fn sample(&self, rng: &mut Rng, batch: &mut Batch) {
        let (od, ad) = (self.obs_dim, self.act_dim);
        for b in 0..batch.size {
            let i = rng.below(self.len());
            batch.obs[b * od..(b + 1) * od].copy_from_slice(&self.obs[i * od..(i + 1) * od]);
            batch.next_obs[b * od..(b + 1) * od].copy_from_slice(&self.next_obs[i * od..(i + 1) * od]);
            batch.act[b * ad..(b + 1) * ad].copy_from_slice(&self.act[i * ad..(i + 1) * ad]);
            batch.reward[b] = self.reward[i];
            batch.not_done[b] = self.not_done[i];
        }
    }
}

/// Raw columns gathered before the statistics are known.
pub(crate) struct Columns {
    od: usize,
    ad: usize,
    obs: Vec<f32>,
    act: Vec<f32>,
    next_obs: Vec<f32>,
    reward: Vec<f32>,
    not_done: Vec<f32>,
}

fn check_len(field: &'static str, episode: u64, got: usize, want: usize) -> Result<()> {
    if got == want { Ok(()) } else { Err(Error::ColumnLength { field, episode, got, want }) }
}

fn check_finite(field: &'static str, episode: u64, xs: &[f32], width: usize) -> Result<()> {
    match xs.iter().position(|x| !x.is_finite()) {
        None => Ok(()),
        Some(p) => Err(Error::NonFinite { field, episode, row: (p / width) as u64, value: xs[p] }),
    }
}

impl Columns {
    pub(crate) fn new(od: usize, ad: usize) -> Self {
        Columns { od, ad, obs: vec![], act: vec![], next_obs: vec![], reward: vec![], not_done: vec![] }
    }

    pub(crate) fn push(&mut self, ep: &Episode) -> Result<()> {
        let (n, id) = (ep.len(), ep.episode_id);
        check_len("observations", id, ep.observations.len(), n * self.od)?;
        check_len("next_observations", id, ep.next_observations.len(), n * self.od)?;
        check_len("actions", id, ep.actions.len(), n * self.ad)?;
        check_len("terminals", id, ep.terminals.len(), n)?;
        check_finite("observations", id, &ep.observations, self.od)?;
        check_finite("next_observations", id, &ep.next_observations, self.od)?;
        check_finite("actions", id, &ep.actions, self.ad)?;
        check_finite("rewards", id, &ep.rewards, 1)?;
        self.obs.extend_from_slice(&ep.observations);
        self.next_obs.extend_from_slice(&ep.next_observations);
        self.act.extend_from_slice(&ep.actions);
        self.reward.extend_from_slice(&ep.rewards);
        // Timeouts are deliberately ignored: only a true terminal stops bootstrapping.
        self.not_done.extend(ep.terminals.iter().map(|&t| if t { 0.0 } else { 1.0 }));
        Ok(())
    }

    /// Appends rows decoded straight from a Parquet batch; `ids` is the episode id of each row.
    pub(crate) fn push_rows(
        &mut self,
        ids: &[u64],
        obs: &[f32],
        next_obs: &[f32],
        act: &[f32],
        rewards: &[f32],
        terminals: impl Iterator<Item = bool>,
    ) -> Result<()> {
        let n = ids.len();
        let at = |field: &'static str, xs: &[f32], width: usize| match xs.iter().position(|x| !x.is_finite()) {
            None => Ok(()),
            Some(p) => {
                let row = p / width;
                let start = ids[..row].iter().rposition(|&i| i != ids[row]).map_or(0, |q| q + 1);
                Err(Error::NonFinite { field, episode: ids[row], row: (row - start) as u64, value: xs[p] })
            }
        };
        check_len("observations", ids.first().copied().unwrap_or(0), obs.len(), n * self.od)?;
        check_len("next_observations", ids.first().copied().unwrap_or(0), next_obs.len(), n * self.od)?;
        check_len("actions", ids.first().copied().unwrap_or(0), act.len(), n * self.ad)?;
        at("observations", obs, self.od)?;
        at("next_observations", next_obs, self.od)?;
        at("actions", act, self.ad)?;
        at("rewards", rewards, 1)?;
        self.obs.extend_from_slice(obs);
        self.next_obs.extend_from_slice(next_obs);
        self.act.extend_from_slice(act);
        self.reward.extend_from_slice(rewards);
        self.not_done.extend(terminals.map(|t| if t { 0.0 } else { 1.0 }));
        Ok(())
    }

    /// Appends another reader's rows after these.
    pub(crate) fn append(&mut self, mut other: Columns) {
        self.obs.append(&mut other.obs);
        self.next_obs.append(&mut other.next_obs);
        self.act.append(&mut other.act);
        self.reward.append(&mut other.reward);
        self.not_done.append(&mut other.not_done);
    }

    pub(crate) fn finish(mut self) -> Result<ReplayBuffer> {
        let n = self.reward.len();
        if n == 0 {
            return Err(Error::NothingToTrain { what: "the dataset has no transitions" });
        }
        let (od, ad) = (self.od, self.ad);
        // Statistics in f64: a million rows summed in f32 would lose digits.
        let mut sum = vec![0.0f64; od];
        for row in self.obs.chunks_exact(od) {
            for j in 0..od {
                sum[j] += row[j] as f64;
            }
        }
        let mean: Vec<f64> = sum.iter().map(|s| s / n as f64).collect();
        let mut sq = vec![0.0f64; od];
        for row in self.obs.chunks_exact(od) {
            for j in 0..od {
                sq[j] += (row[j] as f64 - mean[j]).powi(2);
            }
        }
        let normalizer = Normalizer {
            mean: mean.iter().map(|&m| m as f32).collect(),
            std: sq.iter().map(|&s| (s / n as f64).sqrt() as f32 + STD_EPS).collect(),
        };
        let (mut low, mut high) = (vec![f32::INFINITY; ad], vec![f32::NEG_INFINITY; ad]);
        for row in self.act.chunks_exact(ad) {
            for j in 0..ad {
                low[j] = low[j].min(row[j]);
                high[j] = high[j].max(row[j]);
            }
        }
        let action_scale = ActionScale { low, high };
        // In place, observations and next observations on two threads: this pass is memory-bound.
        let in_place = |xs: &mut Vec<f32>| {
            for row in xs.chunks_exact_mut(od) {
                for j in 0..od {
                    row[j] = (row[j] - normalizer.mean[j]) / normalizer.std[j];
                }
            }
        };
        let (mut obs, mut next_obs) = (std::mem::take(&mut self.obs), std::mem::take(&mut self.next_obs));
        std::thread::scope(|s| {
            s.spawn(|| in_place(&mut next_obs));
            in_place(&mut obs);
        });
        let mut act = std::mem::take(&mut self.act);
        let raw_act = act.clone();
        action_scale.to_unit(&raw_act, &mut act);
        Ok(ReplayBuffer {
            obs_dim: od,
            act_dim: ad,
            obs,
            act,
            next_obs,
            reward: self.reward,
            not_done: self.not_done,
            normalizer,
            action_scale,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn episode(id: u64, obs: &[[f32; 2]], act: &[f32], terminal_last: bool) -> Episode {
        let n = act.len();
        let mut e = Episode { episode_id: id, ..Default::default() };
        for t in 0..n {
            e.observations.extend_from_slice(&obs[t]);
            e.next_observations.extend_from_slice(&obs[t + 1]);
            e.actions.push(act[t]);
            e.rewards.push(t as f32);
            e.terminals.push(terminal_last && t + 1 == n);
            e.timeouts.push(!terminal_last && t + 1 == n);
        }
        e
    }

    #[test]
    fn normalises_scales_and_masks_only_terminals() {
        let a = episode(0, &[[1.0, 5.0], [3.0, 5.0], [5.0, 5.0]], &[-2.0, 2.0], true);
        let b = episode(1, &[[7.0, 5.0], [9.0, 5.0]], &[0.0], false); // ends in a timeout
        let buf = ReplayBuffer::from_episodes(2, 1, [&a, &b]).unwrap();
        assert_eq!(buf.len(), 3);
        // obs rows 1, 3, 7: mean 11/3, population std sqrt(56/9).
        let std = (56.0f32 / 9.0).sqrt() + STD_EPS;
        assert!((buf.normalizer.mean[0] - 11.0 / 3.0).abs() < 1e-6);
        assert!((buf.normalizer.std[0] - std).abs() < 1e-6);
        assert!((buf.normalizer.std[1] - STD_EPS).abs() < 1e-7, "constant dim keeps only the eps");
        assert!((buf.obs[0] - (1.0 - 11.0 / 3.0) / std).abs() < 1e-6);
        assert!((buf.next_obs[4] - (9.0 - 11.0 / 3.0) / std).abs() < 1e-6, "same stats for next_obs");
        assert_eq!(buf.act, vec![-1.0, 1.0, 0.0]);
        assert_eq!(buf.not_done, vec![1.0, 0.0, 1.0], "terminal masks, timeout does not");
        let mut back = [0.0; 3];
        buf.action_scale.from_unit(&buf.act, &mut back);
        assert_eq!(back, [-2.0, 2.0, 0.0]);
    }

    #[test]
    fn zero_width_action_maps_to_zero_and_back() {
        let s = ActionScale { low: vec![0.5], high: vec![0.5] };
        let mut y = [9.0];
        s.to_unit(&[0.5], &mut y);
        assert_eq!(y, [0.0]);
        s.from_unit(&[0.7], &mut y);
        assert_eq!(y, [0.5]);
    }

    #[test]
    fn rejects_nan_and_bad_lengths_with_context() {
        let mut a = episode(4, &[[1.0, 5.0], [3.0, 5.0], [5.0, 5.0]], &[-2.0, 2.0], true);
        a.next_observations[3] = f32::NAN;
        let e = ReplayBuffer::from_episodes(2, 1, [&a]).unwrap_err();
        assert!(matches!(e, Error::NonFinite { field: "next_observations", episode: 4, row: 1, .. }), "{e}");
        let mut b = episode(5, &[[1.0, 5.0], [3.0, 5.0]], &[0.0], true);
        b.actions.push(1.0);
        let e = ReplayBuffer::from_results(2, 1, [Ok(b)]).unwrap_err();
        assert!(matches!(e, Error::ColumnLength { field: "actions", got: 2, want: 1, .. }), "{e}");
        assert!(ReplayBuffer::from_episodes(2, 1, []).is_err());
    }

    #[test]
    fn sampling_is_seeded_and_rows_stay_aligned() {
        let obs: Vec<[f32; 2]> = (0..21).map(|i| [i as f32, -(i as f32)]).collect();
        let act: Vec<f32> = (0..20).map(|i| i as f32).collect();
        let buf = ReplayBuffer::from_episodes(2, 1, [&episode(0, &obs, &act, false)]).unwrap();
        let (mut b1, mut b2) = (Batch::new(16, 2, 1), Batch::new(16, 2, 1));
        buf.sample(&mut Rng::new(9), &mut b1);
        buf.sample(&mut Rng::new(9), &mut b2);
        assert_eq!(b1.obs, b2.obs);
        for b in 0..16 {
            let t = b1.reward[b] as usize; // reward == step index
            assert_eq!(b1.act[b], buf.act[t]);
            assert_eq!(b1.next_obs[2 * b], buf.next_obs[2 * t]);
        }
    }
}
