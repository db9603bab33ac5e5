//! Per-column statistics for the manifest (mean, population std, min, max per dimension), gathered
//! one episode at a time. Non-finite values are counted and left out, so the stats stay valid JSON
//! and `inspect` reports where they are.
use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::record::{DatasetSpec, Episode};

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct VectorStats {
    pub mean: Vec<f64>,
    pub std: Vec<f64>,
    pub min: Vec<f64>,
    pub max: Vec<f64>,
    /// NaN/inf values seen (over all dimensions) and excluded from the numbers above.
    pub nonfinite: u64,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ScalarStats {
    pub mean: f64,
    pub std: f64,
    pub min: f64,
    pub max: f64,
    pub nonfinite: u64,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Stats {
    pub observations: VectorStats,
    pub actions: VectorStats,
    pub rewards: ScalarStats,
    pub reward_terms: BTreeMap<String, ScalarStats>,
    pub command_speed: ScalarStats,
    pub command_turn_rate: ScalarStats,
}

/// Welford's running mean and M2 per dimension.
#[derive(Debug, Clone)]
struct Accum {
    n: Vec<u64>,
    mean: Vec<f64>,
    m2: Vec<f64>,
    min: Vec<f64>,
    max: Vec<f64>,
    nonfinite: u64,
}

impl Accum {
    fn new(dims: usize) -> Self {
        Accum {
            n: vec![0; dims],
            mean: vec![0.0; dims],
            m2: vec![0.0; dims],
            min: vec![f64::INFINITY; dims],
            max: vec![f64::NEG_INFINITY; dims],
            nonfinite: 0,
        }
    }

    fn add(&mut self, flat: &[f32]) {
        let dims = self.n.len();
        if dims == 0 {
            return;
        }
        for row in flat.chunks_exact(dims) {
            for (d, &v) in row.iter().enumerate() {
                if !v.is_finite() {
                    self.nonfinite += 1;
                    continue;
                }
                let x = f64::from(v);
                self.n[d] += 1;
                let delta = x - self.mean[d];
                self.mean[d] += delta / self.n[d] as f64;
                self.m2[d] += delta * (x - self.mean[d]);
                self.min[d] = self.min[d].min(x);
                self.max[d] = self.max[d].max(x);
            }
        }
    }

    /// Folds `o` (gathered over later rows) into `self` (Chan et al.'s pairwise update), so per-episode
    /// accumulators built on several threads combine, in episode order, to the same bits every time.
    fn merge(&mut self, o: &Accum) {
        for d in 0..self.n.len() {
            let (na, nb) = (self.n[d], o.n[d]);
            if nb == 0 {
                continue;
            }
            if na == 0 {
                (self.n[d], self.mean[d], self.m2[d]) = (nb, o.mean[d], o.m2[d]);
            } else {
                let n = (na + nb) as f64;
                let delta = o.mean[d] - self.mean[d];
                self.mean[d] += delta * nb as f64 / n;
                self.m2[d] += o.m2[d] + delta * delta * (na as f64 * nb as f64 / n);
                self.n[d] = na + nb;
            }
            self.min[d] = self.min[d].min(o.min[d]);
            self.max[d] = self.max[d].max(o.max[d]);
        }
        self.nonfinite += o.nonfinite;
    }

    fn get(&self, d: usize) -> (f64, f64, f64, f64) {
        if self.n[d] == 0 {
            return (0.0, 0.0, 0.0, 0.0);
        }
        (self.mean[d], (self.m2[d] / self.n[d] as f64).sqrt(), self.min[d], self.max[d])
    }

    fn vector(&self) -> VectorStats {
        let all: Vec<_> = (0..self.n.len()).map(|d| self.get(d)).collect();
        VectorStats {
            mean: all.iter().map(|s| s.0).collect(),
            std: all.iter().map(|s| s.1).collect(),
            min: all.iter().map(|s| s.2).collect(),
            max: all.iter().map(|s| s.3).collect(),
            nonfinite: self.nonfinite,
        }
    }

    fn scalar(&self) -> ScalarStats {
        let (mean, std, min, max) = self.get(0);
        ScalarStats { mean, std, min, max, nonfinite: self.nonfinite }
    }
}

/// Gathers `Stats` over episodes.
#[derive(Debug, Clone)]
pub struct StatsAccum {
    observations: Accum,
    actions: Accum,
    rewards: Accum,
    terms: Vec<(String, Accum)>,
    command_speed: Accum,
    command_turn_rate: Accum,
}

impl StatsAccum {
    pub fn new(spec: &DatasetSpec) -> Self {
        StatsAccum {
            observations: Accum::new(spec.obs_dim()),
            actions: Accum::new(spec.act_dim()),
            rewards: Accum::new(1),
            terms: spec.reward_terms.iter().map(|n| (n.clone(), Accum::new(1))).collect(),
            command_speed: Accum::new(1),
            command_turn_rate: Accum::new(1),
        }
    }

    pub fn add(&mut self, ep: &Episode) {
        self.observations.add(&ep.observations);
        self.actions.add(&ep.actions);
        self.rewards.add(&ep.rewards);
        for ((_, acc), col) in self.terms.iter_mut().zip(&ep.reward_terms) {
            acc.add(col);
        }
        self.command_speed.add(&ep.command_speed);
        self.command_turn_rate.add(&ep.command_turn_rate);
    }

    /// Folds in an accumulator of the same spec gathered over later episodes.
    pub fn merge(&mut self, o: &StatsAccum) {
        self.observations.merge(&o.observations);
        self.actions.merge(&o.actions);
        self.rewards.merge(&o.rewards);
        for ((_, a), (_, b)) in self.terms.iter_mut().zip(&o.terms) {
            a.merge(b);
        }
        self.command_speed.merge(&o.command_speed);
        self.command_turn_rate.merge(&o.command_turn_rate);
    }

    /// The stats of one episode, to be merged in episode order.
    pub fn of_episode(spec: &DatasetSpec, ep: &Episode) -> Self {
        let mut a = StatsAccum::new(spec);
        a.add(ep);
        a
    }

    pub fn finish(&self) -> Stats {
        Stats {
            observations: self.observations.vector(),
            actions: self.actions.vector(),
            rewards: self.rewards.scalar(),
            reward_terms: self.terms.iter().map(|(n, a)| (n.clone(), a.scalar())).collect(),
            command_speed: self.command_speed.scalar(),
            command_turn_rate: self.command_turn_rate.scalar(),
        }
    }
}

/// The value at share `p` (0..1) of a sorted, non-empty slice: the nearest rank.
pub(crate) fn nearest_rank<T: Copy>(sorted: &[T], p: f64) -> T {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_two_pass_and_skips_nonfinite() {
        let mut a = Accum::new(2);
        a.add(&[1.0, 10.0, 2.0, f32::NAN, 3.0, 30.0]);
        a.add(&[4.0, f32::INFINITY]);
        let v = a.vector();
        assert_eq!(v.mean, vec![2.5, 20.0]);
        assert!((v.std[0] - 1.25f64.sqrt()).abs() < 1e-12);
        assert!((v.std[1] - 10.0).abs() < 1e-12);
        assert_eq!((v.min.clone(), v.max.clone()), (vec![1.0, 10.0], vec![4.0, 30.0]));
        assert_eq!(v.nonfinite, 2);
        assert_eq!(Accum::new(1).scalar(), ScalarStats::default());
    }

    #[test]
    fn merged_halves_match_one_pass() {
        let xs: Vec<f32> = (0..101).map(|i| ((i * 37 % 17) as f32 - 8.0) * 0.37 + 100.0).collect();
        let mut whole = Accum::new(1);
        whole.add(&xs);
        let mut a = Accum::new(1);
        a.add(&xs[..40]);
        let mut b = Accum::new(1);
        b.add(&xs[40..]);
        b.add(&[f32::NAN]);
        let mut empty = Accum::new(1);
        empty.merge(&a);
        empty.merge(&b);
        let (w, m) = (whole.scalar(), empty.scalar());
        assert!((w.mean - m.mean).abs() < 1e-12 && (w.std - m.std).abs() < 1e-12, "{w:?} {m:?}");
        assert_eq!((w.min, w.max, m.nonfinite), (m.min, m.max, 1));
    }
}
