//! Offline RL trainers that sanity-check a dataset: TD3+BC (`td3_bc`), TD3 (`td3`) and BC (`bc`).
//!
//! Data flow: episodes → [`ReplayBuffer`] (normalised, actions in [-1, 1]) → a [`Learner`] updated
//! by minibatches → [`checkpoint::save_checkpoint`] (safetensors actor the policy loader reads).
//! The learners run on the fused kernels of [`nn`]. The crate's tests (`tests/oracle/`) re-implement
//! the same updates with candle-core autograd as the oracle, so candle is only a dev-dependency.
//!
//! ```no_run
//! # fn demo(episodes: &[cassette_data::dataset::Episode]) -> cassette_data::Result<()> {
//! use cassette_learn::train::{buffer::ReplayBuffer, td3_bc::{Td3Bc, Td3BcConfig}, Learner};
//! let buffer = ReplayBuffer::from_episodes(40, 10, episodes)?;
//! let mut learner = Td3Bc::new(40, 10, Td3BcConfig::default());
//! for _ in 0..1000 {
//!     let m = learner.train_step(&buffer);
//!     let _critic_loss = m.critic_loss;
//! }
//! # Ok(()) }
//! ```
pub mod bc;
pub mod buffer;
pub mod checkpoint;
pub mod fork_join;
pub mod load;
pub mod nn;
pub mod online;
pub mod online_files;
pub mod online_run;
pub mod run;
pub mod td3;
pub mod td3_bc;

pub use buffer::{ActionScale, Batch, Normalizer, ReplayBuffer};

/// What one update measured. Fields that an update did not compute (e.g. the actor loss on a
/// step without a delayed policy update) are `None`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Metrics {
    /// Number of updates done so far, this one included.
    pub step: u64,
    pub critic_loss: Option<f32>,
    pub actor_loss: Option<f32>,
    /// Mean squared error of the policy to the dataset actions (the BC term or BC's loss).
    pub bc_loss: Option<f32>,
    /// Mean Q1(s, a) over the batch.
    pub q_mean: Option<f32>,
    /// Mean of the Bellman target r + γ·not_done·min(Q1', Q2').
    pub target_q_mean: Option<f32>,
    /// TD3+BC's λ = α / mean|Q1(s, π(s))|.
    pub lambda: Option<f32>,
}

impl Metrics {
    /// The metrics that this update computed, under stable names.
    pub fn named(&self) -> impl Iterator<Item = (&'static str, f32)> + '_ {
        [
            ("losses/critic", self.critic_loss),
            ("losses/actor", self.actor_loss),
            ("losses/bc", self.bc_loss),
            ("q/mean", self.q_mean),
            ("q/target_mean", self.target_q_mean),
            ("lambda", self.lambda),
        ]
        .into_iter()
        .filter_map(|(k, v)| v.map(|v| (k, v)))
    }
}

/// What every trainer offers the driver (train/validate commands, checkpoints).
pub trait Learner {
    /// "td3bc", "td3" or "bc": recorded in the checkpoint metadata.
    fn algo(&self) -> &'static str;
    fn seed(&self) -> u64;
    /// The hyperparameters as a JSON object (saved with every checkpoint).
    fn config_json(&self) -> String;
    /// Samples one minibatch from `buffer` and performs one update.
    fn train_step(&mut self, buffer: &ReplayBuffer) -> Metrics;
    /// The policy network: normalised state in, tanh action in [-1, 1] out.
    fn actor(&self) -> &nn::Mlp;
    /// The twin critics, for algorithms that have them.
    fn critics(&self) -> Option<[&nn::Mlp; 2]>;
}

/// `dst[b] = [a[b] | c[b]]` row by row: the critic's input concat(s, a).
pub(crate) fn concat_rows(dst: &mut [f32], a: &[f32], a_dim: usize, c: &[f32], c_dim: usize) {
    let w = a_dim + c_dim;
    for ((row, x), y) in dst.chunks_exact_mut(w).zip(a.chunks_exact(a_dim)).zip(c.chunks_exact(c_dim)) {
        row[..a_dim].copy_from_slice(x);
        row[a_dim..].copy_from_slice(y);
    }
}
