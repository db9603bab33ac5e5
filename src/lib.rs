//! cassette: offline-RL datasets for the Cassie biped. This package is the top of the data flow:
//! `collect` runs recipes (expert policies in the simulator, datasets and hardware-style logs),
//! `convert` turns robot logs into datasets, `study` reruns the seed's experiments, and the
//! `cassette` binary is the CLI over them all. The layers below are crates of their own, named
//! here by their modules, so `cassette::dataset` is `cassette_data::dataset`:
//! - `cassette-mcap` (`mcap`): MCAP robot logs, read, decoded and written;
//! - `cassette-data` (`dataset`, `interop`, `record`, `output`, ...): datasets and their formats;
//! - `cassette-sim` (`sim`, `env`, `policy`, `estimate`, `hwlog`, ...): MuJoCo and the robots;
//! - `cassette-learn` (`train`, `evaluate`, `learnability`): the trainer and the verdict.
pub mod collect;
pub mod convert;
pub mod study;
pub mod toml_error;

pub use cassette_data::{
    Error, GIT_COMMIT, Result, VERSION, dataset, error, interop, log_dir, matmul, output, plot, progress, record, rng,
    score, tune_allocator,
};
pub use cassette_learn::{evaluate, learnability, train};
pub use cassette_mcap as mcap;
pub use cassette_sim::{assets, env, estimate, hwlog, policy, reward, rollout, sim};
