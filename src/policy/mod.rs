//! Expert policies: observation vector in, 10 PD-target offsets out.
//! Loaders read PyTorch files directly (no Python): the legacy pickled-module format (apex) and
//! the zip state-dict format (roadrunner), plus safetensors checkpoints written by our trainer.

pub mod control;

/// A deterministic policy that may keep recurrent state between calls.
pub trait Policy: Send {
    fn obs_dim(&self) -> usize;
    fn act_dim(&self) -> usize;
    /// Clears recurrent state at the start of an episode.
    fn reset(&mut self);
    /// Writes `act_dim()` values into `action`.
    fn act(&mut self, obs: &[f32], action: &mut [f32]);
}
