//! cassette: offline-RL datasets for the Cassie biped.
//! Data flow: recipe → collect (sim + policy + reward) → dataset → convert/merge → train → report.
pub mod assets;
pub mod collect;
pub mod convert;
pub mod dataset;
pub mod evaluate;
pub mod error;
pub mod estimate;
pub mod hwlog;
pub mod mcap;
pub mod interop;
pub mod policy;
pub mod report;
pub mod reward;
pub mod rng;
pub mod sim;
pub mod train;

pub use error::{Error, Result};

/// Tool version and git commit, recorded in every manifest.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
pub const GIT_COMMIT: &str = env!("CASSETTE_GIT_COMMIT");
