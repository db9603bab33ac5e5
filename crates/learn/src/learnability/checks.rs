//! Data checks `validate` runs before training: any of these makes a dataset broken, whatever the
//! learners would do with it. They stream over episodes, one at a time.
use serde::Serialize;

use cassette_data::dataset::Episode;

/// A share of offending rows above this is a defect, not noise.
pub const MAX_BAD_SHARE: f64 = 0.01;

#[derive(Debug, Clone, Default, Serialize)]
pub struct DataChecks {
    pub episodes: u64,
    pub transitions: u64,
    /// Non-finite values per column.
    pub nonfinite_observations: u64,
    pub nonfinite_next_observations: u64,
    pub nonfinite_actions: u64,
    pub nonfinite_rewards: u64,
    /// Rows whose next_observation differs from the following row's observation (within an
    /// episode, before its last row).
    pub misaligned_rows: u64,
    pub alignment_checked_rows: u64,
    /// Action values outside the action envelope (Cassie's PD targets: `policy::envelope`), when
    /// the dataset has one.
    pub actions_out_of_bounds: u64,
    pub actions_checked: u64,
    /// First offending places, for the report.
    pub examples: Vec<String>,
}

pub struct DataCheck {
    /// `[low, high]` per action value, when the dataset's actions have an envelope.
    envelope: Option<Vec<[f64; 2]>>,
    obs_dim: usize,
    act_dim: usize,
    pub result: DataChecks,
}

const MAX_EXAMPLES: usize = 5;

impl DataCheck {
    pub fn new(obs_dim: usize, act_dim: usize, envelope: Option<Vec<[f64; 2]>>) -> Self {
        DataCheck { envelope: envelope.filter(|e| e.len() == act_dim), obs_dim, act_dim, result: DataChecks::default() }
    }

    fn example(&mut self, s: String) {
        if self.result.examples.len() < MAX_EXAMPLES {
            self.result.examples.push(s);
        }
    }

    pub fn add(&mut self, ep: &Episode) {
        let (n, od, ad, id) = (ep.len(), self.obs_dim, self.act_dim, ep.episode_id);
        let r = &mut self.result;
        r.episodes += 1;
        r.transitions += n as u64;
        let count = |xs: &[f32]| xs.iter().filter(|x| !x.is_finite()).count() as u64;
        let nf = [count(&ep.observations), count(&ep.next_observations), count(&ep.actions), count(&ep.rewards)];
        r.nonfinite_observations += nf[0];
        r.nonfinite_next_observations += nf[1];
        r.nonfinite_actions += nf[2];
        r.nonfinite_rewards += nf[3];
        for (k, name) in ["observations", "next_observations", "actions", "rewards"].iter().enumerate() {
            if nf[k] > 0 {
                self.example(format!("episode {id}: {} non-finite {name}", nf[k]));
            }
        }

        let mut misaligned = 0;
        for t in 0..n.saturating_sub(1) {
            let next = &ep.next_observations[t * od..(t + 1) * od];
            let following = &ep.observations[(t + 1) * od..(t + 2) * od];
            let same = next
                .iter()
                .zip(following)
                .all(|(a, b)| (a - b).abs() <= 1e-5 * (1.0 + b.abs()) || (a.is_nan() && b.is_nan()));
            if !same {
                misaligned += 1;
            }
        }
        self.result.misaligned_rows += misaligned;
        self.result.alignment_checked_rows += n.saturating_sub(1) as u64;
        if misaligned > 0 {
            self.example(format!(
                "episode {id}: {misaligned} of {} rows have next_observations ≠ the next row's observations",
                n.saturating_sub(1)
            ));
        }

        if let Some(ranges) = &self.envelope {
            let mut out = 0;
            for row in ep.actions.chunks_exact(ad) {
                for (&a, &[lo, hi]) in row.iter().zip(ranges) {
                    if a.is_finite() && !(lo..=hi).contains(&(a as f64)) {
                        out += 1;
                    }
                }
            }
            self.result.actions_out_of_bounds += out;
            self.result.actions_checked += ep.actions.len() as u64;
            if out > 0 {
                self.example(format!("episode {id}: {out} action values outside the PD-target envelope"));
            }
        }
    }
}

impl DataChecks {
    /// The reasons this data is broken (empty when it is fine).
    pub fn problems(&self) -> Vec<String> {
        let mut p = vec![];
        if self.transitions == 0 {
            p.push("the dataset has no transitions".into());
        }
        let nf = [
            ("observations", self.nonfinite_observations),
            ("next_observations", self.nonfinite_next_observations),
            ("actions", self.nonfinite_actions),
            ("rewards", self.nonfinite_rewards),
        ];
        for (name, n) in nf {
            if n > 0 {
                p.push(format!("{n} NaN/inf values in {name}"));
            }
        }
        let share = |a: u64, b: u64| if b == 0 { 0.0 } else { a as f64 / b as f64 };
        let mis = share(self.misaligned_rows, self.alignment_checked_rows);
        if mis > MAX_BAD_SHARE {
            p.push(format!(
                "observations and next_observations are misaligned: {:.1}% of rows ({} of {}) have a next_observation that is not the next row's observation",
                100.0 * mis,
                self.misaligned_rows,
                self.alignment_checked_rows
            ));
        }
        let oob = share(self.actions_out_of_bounds, self.actions_checked);
        if oob > MAX_BAD_SHARE {
            p.push(format!(
                "{:.1}% of action values ({} of {}) lie outside the PD-target envelope (joint range ± peak torque / kp), where the motors saturate whatever the joint does: check units and offsets",
                100.0 * oob,
                self.actions_out_of_bounds,
                self.actions_checked
            ));
        }
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn episode(obs: &[f32], act: &[f32]) -> Episode {
        let n = obs.len() - 1;
        Episode {
            observations: obs[..n].to_vec(),
            next_observations: obs[1..].to_vec(),
            actions: act.to_vec(),
            rewards: vec![1.0; n],
            terminals: vec![false; n],
            timeouts: (0..n).map(|t| t + 1 == n).collect(),
            ..Default::default()
        }
    }

    #[test]
    fn aligned_finite_data_has_no_problems() {
        let mut c = DataCheck::new(1, 1, None);
        c.add(&episode(&[0.0, 1.0, 2.0, 3.0], &[0.0, 0.1, 0.2]));
        assert_eq!(c.result.alignment_checked_rows, 2);
        assert!(c.result.problems().is_empty(), "{:?}", c.result.problems());
    }

    #[test]
    fn finds_nan_and_misalignment() {
        let mut c = DataCheck::new(1, 1, None);
        let mut ep = episode(&[0.0, 1.0, 2.0, 3.0], &[0.0, 0.1, 0.2]);
        ep.next_observations.swap(0, 1);
        ep.rewards[2] = f32::INFINITY;
        c.add(&ep);
        let p = c.result.problems().join("; ");
        assert!(p.contains("1 NaN/inf values in rewards"), "{p}");
        assert!(p.contains("misaligned") && p.contains("2 of 2"), "{p}");
    }

    #[test]
    fn actions_outside_the_envelope_are_counted() {
        const NU: usize = 10;
        let mut c = DataCheck::new(1, NU, Some(vec![[-3.0, 3.0]; NU]));
        // 10 rad is a unit error (degrees / 5.7…).
        let mut act = vec![0.0f32; 2 * NU];
        act[3] = 10.0;
        c.add(&episode(&[0.0, 1.0, 2.0], &act));
        assert_eq!(c.result.actions_out_of_bounds, 1);
        assert_eq!(c.result.actions_checked, 2 * NU as u64);
        // An envelope of another width than the actions is not applied.
        assert!(DataCheck::new(1, 3, Some(vec![[-3.0, 3.0]; NU])).envelope.is_none());
        assert!(c.result.problems().iter().any(|p| p.contains("PD-target envelope")));
    }
}
