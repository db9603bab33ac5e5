//! cassette-learn: learning from a dataset and checking what was learned. `train` holds the
//! lean trainer (TD3+BC, TD3 and BC on fused f32 matmuls, and online TD3), `evaluate` runs a
//! learned policy in the simulator under conditions (held-out commands, estimated state), and
//! `learnability` trains on a dataset and gives the verdict `cassette validate` prints.
//!
//! Training TD3+BC on a replay buffer:
//! ```no_run
//! # fn demo(episodes: &[cassette_data::dataset::Episode]) -> cassette_data::Result<()> {
//! use cassette_learn::train::{buffer::ReplayBuffer, td3_bc::{Td3Bc, Td3BcConfig}, Learner};
//! # Ok(()) }
//! ```
pub mod evaluate;
pub mod learnability;
pub mod train;

/// The asset directory unit tests read: $CASSETTE_ASSETS, else ../shared/assets beside the repo.
#[cfg(test)]
pub(crate) fn test_assets_dir() -> std::path::PathBuf {
    std::env::var_os("CASSETTE_ASSETS")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/assets").into())
}
