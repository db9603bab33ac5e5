//! Offline TD3 (Fujimoto et al., 2018) on a fixed dataset: TD3+BC with the behaviour-cloning
//! term switched off, so the actor loss is −mean Q1(s, π(s)). Everything else (twin critics,
//! target smoothing, delayed policy updates, Polyak targets) is shared with `td3_bc.rs`, which
//! is where the update reads top to bottom. Offline TD3 is expected to overestimate Q on
//! out-of-dataset actions; it is the baseline that shows what the BC term buys.
use crate::train::td3_bc::{Td3Bc, Td3BcConfig};

/// The TD3+BC defaults with `alpha: None`.
pub fn config() -> Td3BcConfig {
    Td3BcConfig { alpha: None, ..Td3BcConfig::default() }
}

/// An offline TD3 learner; `cfg.alpha` is forced to `None`.
pub fn new(obs_dim: usize, act_dim: usize, cfg: Td3BcConfig) -> Td3Bc {
    Td3Bc::new(obs_dim, act_dim, Td3BcConfig { alpha: None, ..cfg })
}
