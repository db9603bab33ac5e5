//! Expert policies: observation vector in, 10 PD-target offsets out.
//! Loaders read PyTorch files directly (no Python): the legacy pickled-module format (apex) and
//! the zip state-dict format (roadrunner), plus safetensors checkpoints written by our trainer.
//!
//! ```no_run
//! use cassette_sim::policy::{Policy, load};
//! let mut p = load("policies/apex/nodelta_neutral_StateEst_symmetry_speed0-3_freq1-2.actor.pt")?;
//! assert_eq!((p.info.obs_dim, p.info.act_dim), (49, 10));
//! let mut action = [0f32; 10];
//! p.policy.act(&[0.0; 49], &mut action);
//! # Ok::<(), cassette_data::Error>(())
//! ```
pub mod apex;
pub mod checkpoint;
pub mod envelope;
pub mod mlp;
pub mod pickle;
pub mod roadrunner;
pub mod torch;

pub use apex::ApexMlp;
pub use checkpoint::ActorCheckpoint;
pub use roadrunner::RoadrunnerLstm;

use cassette_data::error::{Error, IoContext, Result};
use std::io::Read;
use std::path::{Path, PathBuf};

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

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PolicyKind {
    /// apex feed-forward expert (normalised input, ReLU MLP, linear output).
    Apex,
    /// roadrunner LSTM expert (recurrent).
    Roadrunner,
    /// cassette-actor-v1 safetensors checkpoint (normalised input, ReLU MLP, tanh, rescaled).
    Checkpoint,
}

/// What a loaded policy is, for manifests and `inspect`.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyInfo {
    pub kind: PolicyKind,
    pub path: PathBuf,
    pub obs_dim: usize,
    pub act_dim: usize,
    /// Output width of every layer (LSTM layers give their hidden size); the last is `act_dim`.
    pub layers: Vec<usize>,
    pub recurrent: bool,
    /// Extra facts found in the file, e.g. ("obs_mean_len", "49"), ("model_class_name", "LSTMActor").
    pub notes: Vec<(String, String)>,
}

pub struct LoadedPolicy {
    pub policy: Box<dyn Policy>,
    pub info: PolicyInfo,
}

/// Loads any supported policy file, choosing the loader from the file's contents (not its name).
pub fn load(path: impl AsRef<Path>) -> Result<LoadedPolicy> {
    let path = path.as_ref();
    let mut head = [0u8; 9];
    let mut f = std::fs::File::open(path).at(path)?;
    let n = f.read(&mut head).at(path)?;
    let head = &head[..n];
    if head.starts_with(b"PK\x03\x04") || head.first() == Some(&0x80) {
        let t = torch::TorchFile::open(path)?;
        if t.get("lstm.weight_ih_l0").is_some() {
            let p = RoadrunnerLstm::from_torch(&t)?;
            let info = p.info().clone();
            return Ok(LoadedPolicy { policy: Box::new(p), info });
        }
        if t.get("means.weight").is_some() && t.get("obs_mean").is_some() {
            let p = ApexMlp::from_torch(&t)?;
            let info = p.info().clone();
            return Ok(LoadedPolicy { policy: Box::new(p), info });
        }
        let names: Vec<&str> = t.tensors().iter().map(|(n, _)| n.as_str()).collect();
        return Err(Error::invalid(
            path,
            "policy layout",
            format!(
                "a {:?} torch file, but neither an apex MLP (actor_layers.*, means.*, obs_mean) nor a roadrunner LSTM (lstm.*, means.*); it holds [{}]",
                t.format,
                names.join(", ")
            ),
        ));
    }
    // safetensors: an 8-byte little-endian header length, then a JSON header.
    if head.len() == 9 && head[8] == b'{' {
        let p = ActorCheckpoint::open(path)?;
        let info = p.info().clone();
        return Ok(LoadedPolicy { policy: Box::new(p), info });
    }
    let hex: Vec<String> = head.iter().take(8).map(|b| format!("{b:02x}")).collect();
    Err(Error::invalid(
        path,
        "file header",
        format!(
            "not a policy file: starts with [{}]; want a torch .pt (zip or legacy) or a cassette-actor-v1 .safetensors",
            hex.join(" ")
        ),
    ))
}

/// `load` without the metadata.
pub fn load_policy(path: impl AsRef<Path>) -> Result<Box<dyn Policy>> {
    load(path).map(|l| l.policy)
}
