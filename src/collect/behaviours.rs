//! The behaviours a run in an environment acts with (D4RL's random and noisy-policy procedures),
//! and the check that a trained policy fits the environment it is to act in.
use std::path::Path;

use cassette_data::error::{Error, Result};
use cassette_data::rng::Rng;
use cassette_sim::env::Env;
use cassette_sim::policy::checkpoint::ActorCheckpoint;
use cassette_sim::rollout::{Behaviour, PolicyBehaviour};

/// Refuses a policy (read from `file`) of another environment than `env`: its observation layout
/// is the env id, its dims the env's.
pub(crate) fn check_fits(actor: &ActorCheckpoint, file: &Path, env: &dyn Env) -> Result<()> {
    let spec = env.spec();
    if actor.meta.observation_layout != spec.id.as_str() {
        return Err(Error::invalid(
            file,
            "observation_layout",
            format!("is '{}': a policy of another environment than '{}'", actor.meta.observation_layout, spec.id),
        ));
    }
    let (od, ad) = (actor.info().obs_dim, actor.info().act_dim);
    if (od, ad) != (spec.observation.dim(), spec.action.dim()) {
        return Err(Error::invalid(
            file,
            "dims",
            format!(
                "the policy takes {od} observations and gives {ad} actions; '{}' has {} and {}",
                spec.id,
                spec.observation.dim(),
                spec.action.dim()
            ),
        ));
    }
    Ok(())
}

/// Uniformly random actions inside the action bounds.
pub(crate) struct UniformActions {
    pub low: Vec<f64>,
    pub high: Vec<f64>,
    pub rng: Rng,
}

impl Behaviour for UniformActions {
    fn reset(&mut self, _env: &dyn Env) {}

    fn act(&mut self, _env: &dyn Env, action: &mut [f64]) {
        for ((a, &lo), &hi) in action.iter_mut().zip(&self.low).zip(&self.high) {
            *a = self.rng.range(lo, hi);
        }
    }
}

/// A policy's action plus N(0, σ²) on every dimension, clipped to the action bounds.
pub(crate) struct NoisyPolicy {
    pub inner: PolicyBehaviour,
    pub sigma: f64,
    pub low: Vec<f64>,
    pub high: Vec<f64>,
    pub rng: Rng,
}

impl Behaviour for NoisyPolicy {
    fn reset(&mut self, env: &dyn Env) {
        self.inner.reset(env);
    }

    fn act(&mut self, env: &dyn Env, action: &mut [f64]) {
        self.inner.act(env, action);
        if self.sigma > 0.0 {
            for ((a, &lo), &hi) in action.iter_mut().zip(&self.low).zip(&self.high) {
                *a = (*a + self.sigma * self.rng.normal_f64()).clamp(lo, hi);
            }
        }
    }
}
