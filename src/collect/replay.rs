//! D4RL's medium-replay: the replay buffer of an online run (`cassette train --online`) up to a
//! checkpoint, as episodes. The buffer holds transitions only, so an episode ends where it
//! terminated (not_done = 0), where the next row does not start from this row's next observation
//! (a reset at the time limit: a timeout), and at the buffer's end (a timeout). Units start at
//! episode starts, the first at or after each multiple of `chunk_steps`, so no episode is cut.
use std::ops::Range;
use std::path::Path;

use cassette_data::error::{Error, Result};
use cassette_data::record::{Episode, Source};
use cassette_learn::train::online_run;
use cassette_sim::env::Env;

pub struct Replay {
    obs_dim: usize,
    act_dim: usize,
    obs: Vec<f32>,
    /// In the environment's units (the buffer keeps the learner's [-1, 1]).
    act: Vec<f32>,
    next_obs: Vec<f32>,
    reward: Vec<f32>,
    not_done: Vec<f32>,
    /// Every episode's rows, in order.
    episodes: Vec<Range<usize>>,
    units: Vec<u64>,
}

impl Replay {
    /// The first `upto` transitions of the run saved in `run_dir` (its resume file).
    pub fn load(run_dir: &Path, upto: usize, chunk_steps: usize, env: &dyn Env) -> Result<Replay> {
        let path = run_dir.join(online_run::RESUME_FILE);
        let (saved_env, buffer) = online_run::replay_buffer(&path)?;
        let spec = env.spec();
        if saved_env != spec.id.as_str() {
            return Err(Error::invalid(&path, "env", format!("the run trained in {saved_env}, not {}", spec.id)));
        }
        let [obs, act, next_obs, reward, not_done] = buffer;
        let (od, ad) = (spec.observation.dim(), spec.action.dim());
        if reward.len() < upto {
            return Err(Error::invalid(
                &path,
                "buffer",
                format!(
                    "holds {} transitions; the checkpoint needs the first {upto} (resume the run past it)",
                    reward.len()
                ),
            ));
        }
        // The buffer holds [-1, 1] actions; the run executed them scaled by the one f32 rule.
        let (low, high) = spec.action.bounds_f32();
        let mut act = act[..upto * ad].to_vec();
        act.chunks_exact_mut(ad).for_each(|row| cassette_data::record::unit_to_action(&low, &high, row));
        let mut r = Replay {
            obs_dim: od,
            act_dim: ad,
            obs: obs[..upto * od].to_vec(),
            act,
            next_obs: next_obs[..upto * od].to_vec(),
            reward: reward[..upto].to_vec(),
            not_done: not_done[..upto].to_vec(),
            episodes: Vec::new(),
            units: Vec::new(),
        };
        let mut start = 0;
        for t in 0..upto {
            let reset_next = t + 1 < upto && r.obs[(t + 1) * od..(t + 2) * od] != r.next_obs[t * od..(t + 1) * od];
            if r.not_done[t] == 0.0 || reset_next || t + 1 == upto {
                r.episodes.push(start..t + 1);
                start = t + 1;
            }
        }
        let mut next_unit = 0;
        for e in &r.episodes {
            if e.start >= next_unit {
                r.units.push(e.start as u64);
                next_unit = (e.start / chunk_steps + 1) * chunk_steps;
            }
        }
        Ok(r)
    }

    pub fn transitions(&self) -> usize {
        self.reward.len()
    }

    pub fn unit_ids(&self) -> Vec<u64> {
        self.units.clone()
    }

    /// The episodes of unit `unit_id` (those starting from it up to the next unit), ids = first row.
    pub fn unit(&self, unit_id: u64, dt: f64) -> Vec<Episode> {
        let end = self.units.iter().find(|&&u| u > unit_id).map_or(usize::MAX, |&u| u as usize);
        let (od, ad) = (self.obs_dim, self.act_dim);
        self.episodes
            .iter()
            .filter(|e| e.start >= unit_id as usize && e.start < end)
            .map(|e| {
                let n = e.len();
                let last_terminal = self.not_done[e.end - 1] == 0.0;
                let rewards = self.reward[e.clone()].to_vec();
                Episode {
                    episode_id: e.start as u64,
                    source: Some(Source::Sim),
                    time: (0..n).map(|k| k as f64 * dt).collect(),
                    observations: self.obs[e.start * od..e.end * od].to_vec(),
                    actions: self.act[e.start * ad..e.end * ad].to_vec(),
                    next_observations: self.next_obs[e.start * od..e.end * od].to_vec(),
                    reward_terms: vec![rewards.clone()],
                    rewards,
                    terminals: (0..n).map(|k| k + 1 == n && last_terminal).collect(),
                    timeouts: (0..n).map(|k| k + 1 == n && !last_terminal).collect(),
                    command_speed: vec![0.0; n],
                    command_turn_rate: vec![0.0; n],
                    perturbed: vec![false; n],
                    ..Default::default()
                }
            })
            .collect()
    }
}
