//! cassette-sim: the robots and what drives them. `sim` loads the Cassie model in MuJoCo and steps
//! its PD loop; `env` is the environment layer (Cassie, D4RL's Maze2D and Gym-MuJoCo robots)
//! behind one trait; `policy` runs the expert walking policies (apex, roadrunner) and trained
//! checkpoints; `reward` scores a step; `rollout` records episodes; `estimate` rebuilds state the
//! way a robot does (kinematics, contact forces, filters); `hwlog` writes hardware-style MCAP logs
//! from the simulated sensors. Models and policies come from the asset directory (`assets`).
//!
//! Stepping an environment:
//! ```no_run
//! let mut env = cassette_sim::env::EnvId::Hopper.make(std::path::Path::new("../shared/assets"))?;
//! env.reset(0);
//! let step = env.step(&vec![0.0; env.spec().action.dim()])?;
//! println!("{} observations, reward {}", env.observation().len(), step.reward);
//! # Ok::<(), cassette_data::Error>(())
//! ```
pub mod assets;
pub mod env;
pub mod estimate;
pub mod hwlog;
pub mod policy;
pub mod reward;
pub mod rollout;
pub mod sim;
