//! The estimated-state condition: the policy acts on what a robot's own stack would tell it. Every
//! physics step goes through the hardware-log sensors (`hwlog::Sensors`: noise, biases, drift,
//! quantisation, lost messages, and the state estimate: the invariant EKF on board, or the
//! noisy-truth model with its lag); at every control step the latest delivered
//! messages become a [`Measurement`], cassette's estimator rebuilds qpos/qvel from it (the pelvis
//! from the logged state estimate, as the shipped converter recipe does) and the observation is
//! built from that estimate. The reward, falls and tracking are still scored on the truth.
//!
//! The first action of an episode is taken on the true standing state: a robot's estimator has
//! run before its policy starts, and no sensor has been sampled yet at that instant.
use std::path::Path;
use std::sync::{Arc, Mutex, PoisonError};

use cassette_sim::env::Env;
use cassette_sim::env::cassie::EpisodePlan;
use cassette_sim::estimate::{AccelerationIntegral, Encoders, Estimator, Measurement, PelvisState, world_acceleration};
use cassette_sim::hwlog::{NoiseModel, Sensors, StateEstimator};
use cassette_sim::policy::Policy;
use cassette_sim::rollout::{Behaviour, EpisodeObserver, PolicyBehaviour};
use cassette_sim::sim::math::rotate_by;
use cassette_sim::sim::observe::{Layout, ObsContext};
use cassette_sim::sim::{CassieSim, StepSample};

/// The latest delivered messages of one episode, and the running integral of the world-frame
/// acceleration (trapezoids between IMU samples, as the converter integrates a log's `/imu`).
#[derive(Default)]
struct Latest {
    /// w-first orientation, gyro (rad/s).
    imu: Option<([f64; 4], [f64; 3])>,
    joints: Option<([f64; 14], [f64; 14])>,
    /// Position, w-first orientation, body-frame linear velocity.
    estimate: Option<([f64; 3], [f64; 4], [f64; 3])>,
    acc: AccelerationIntegral,
    /// The integral at the previous control step, for the step's mean acceleration.
    integral_at_step: [f64; 3],
}

fn wxyz(q: [f64; 4]) -> [f64; 4] {
    [q[3], q[0], q[1], q[2]]
}

/// The sensors of the running episode and what they delivered (shared by the observer of the
/// physics steps and the acting behaviour).
struct Shared {
    sensors: Sensors,
    latest: Latest,
}

impl Shared {
    fn sim_step(&mut self, s: &StepSample<'_>) {
        let sensors = &mut self.sensors;
        let d = sensors.sim_step(s);
        let l = &mut self.latest;
        let t = s.time;
        if d.imu.is_some() {
            let m = &sensors.imu;
            let q = wxyz(m.orientation);
            l.acc.add(t, world_acceleration(q, m.linear_acceleration));
            l.imu = Some((q, m.angular_velocity));
        }
        if d.joint_states.is_some() {
            let j = &sensors.joints;
            l.joints = Some((std::array::from_fn(|i| j.position[i]), std::array::from_fn(|i| j.velocity[i])));
        }
        if d.state_estimate.is_some() {
            let o = &sensors.odom;
            l.estimate = Some((o.position, wxyz(o.orientation), o.linear));
        }
    }

    /// The measurement of a control step of length `dt`, or None before every sensor has spoken.
    fn measurement(&mut self, dt: f64) -> Option<Measurement> {
        let l = &mut self.latest;
        let ((imu_q, gyro), (pos, vel)) = (l.imu?, l.joints?);
        let integral = l.acc.value();
        let mean_acc_world = [0, 1, 2].map(|k| (integral[k] - l.integral_at_step[k]) / dt);
        l.integral_at_step = integral;
        let estimate =
            l.estimate.map(|(position, q, lin)| (PelvisState { position, velocity_world: rotate_by(q, lin) }, q));
        Some(Measurement::from_readings(
            Encoders::from_joint_states(&pos, &vel),
            (imu_q, gyro),
            mean_acc_world,
            dt,
            estimate,
        ))
    }
}

/// Watches the physics steps for [`OnEstimatedState`] (pass it to `run_plan` as the observer).
pub struct SensorFeed(Arc<Mutex<Shared>>);

impl EpisodeObserver for SensorFeed {
    fn control_step(&mut self, _step: usize, _time: f64, _speed: f64, _turn_rate: f64, _action: &[f32]) {}

    fn sim_step(&mut self, sample: &StepSample<'_>) {
        self.0.lock().unwrap_or_else(PoisonError::into_inner).sim_step(sample);
    }
}

/// What the condition needs besides the policy: the estimator and the noise model, the noise
/// streams of episode k drawn from (`seed`, k).
pub struct EstimatedSetup {
    pub estimator: Estimator,
    pub noise: NoiseModel,
    pub seed: u64,
}

impl EstimatedSetup {
    /// The default hardware-log noise model with `/state_estimate` from `state_estimate`, and the
    /// estimator of the Cassie model in `assets`.
    pub fn standard(
        assets: &Path,
        seed: u64,
        state_estimate: StateEstimator,
    ) -> cassette_data::error::Result<EstimatedSetup> {
        let estimator = Estimator::load(&assets.join(cassette_sim::assets::MODEL_DIR))?;
        Ok(EstimatedSetup { estimator, noise: NoiseModel { state_estimate, ..NoiseModel::default() }, seed })
    }
}

/// A policy acting on the estimated state of a Cassie episode, observed in `layout`.
pub struct OnEstimatedState {
    inner: PolicyBehaviour,
    shared: Arc<Mutex<Shared>>,
    setup: EstimatedSetup,
    layout: Layout,
    /// The estimated pelvis velocity of the previous step (apex49's finite-difference acceleration).
    prev_world_vel: Option<[f64; 3]>,
    obs: Vec<f32>,
    obs_f64: Vec<f64>,
}

impl OnEstimatedState {
    /// The behaviour for `plan` (new sensors for its episode) and the observer that feeds it the
    /// physics steps; give both to `run_plan`.
    pub fn new(
        policy: Box<dyn Policy>,
        mut setup: EstimatedSetup,
        layout: Layout,
        sim: &CassieSim,
        plan: &EpisodePlan,
    ) -> cassette_data::error::Result<(OnEstimatedState, SensorFeed)> {
        let (sensors, _) =
            Sensors::new(&setup.noise, setup.seed, plan.episode_id, sim, Path::new("the estimated-state noise model"))?;
        setup.estimator.reset();
        let shared = Arc::new(Mutex::new(Shared { sensors, latest: Latest::default() }));
        let feed = SensorFeed(shared.clone());
        let dim = layout.dim();
        let b = OnEstimatedState {
            inner: PolicyBehaviour::new(policy),
            shared,
            setup,
            layout,
            prev_world_vel: None,
            obs: vec![0.0; dim],
            obs_f64: vec![0.0; dim],
        };
        Ok((b, feed))
    }

    pub fn into_parts(self) -> (Box<dyn Policy>, EstimatedSetup) {
        (self.inner.into_policy(), self.setup)
    }
}

impl Behaviour for OnEstimatedState {
    fn reset(&mut self, env: &dyn Env) {
        self.inner.reset(env);
    }

    fn act(&mut self, env: &dyn Env, action: &mut [f64]) {
        let truth = env.observation_context().expect("the estimated-state condition runs in Cassie");
        let m = self.shared.lock().unwrap_or_else(PoisonError::into_inner).measurement(truth.control_dt);
        let Some(m) = m else {
            // Before the first sensor messages: the true state (see the module note).
            self.prev_world_vel = Some(truth.prev_world_vel);
            return self.inner.act(env, action);
        };
        let e = self.setup.estimator.estimate(&m);
        // The clock and the command are the controller's own; the finite-difference acceleration
        // of apex49 runs on the estimates.
        let prev_world_vel = self.prev_world_vel.unwrap_or(truth.prev_world_vel);
        let mut ctx = ObsContext { prev_world_vel, ..truth.clone() };
        self.layout.observe_state(&e.qpos, &e.qvel, &mut ctx, &mut self.obs);
        self.prev_world_vel = Some(ctx.prev_world_vel);
        for (w, &x) in self.obs_f64.iter_mut().zip(&self.obs) {
            *w = x as f64;
        }
        self.inner.act_on(&self.obs_f64, action);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cassette_sim::env::cassie::Cassie;
    use cassette_sim::rollout::{Outcome, run_plan};

    /// The apex expert, keeping every observation it is given.
    struct Seeing {
        inner: Box<dyn Policy>,
        seen: Arc<Mutex<Vec<f32>>>,
    }

    impl Policy for Seeing {
        fn obs_dim(&self) -> usize {
            self.inner.obs_dim()
        }
        fn act_dim(&self) -> usize {
            self.inner.act_dim()
        }
        fn reset(&mut self) {
            self.inner.reset()
        }
        fn act(&mut self, obs: &[f32], act: &mut [f32]) {
            self.seen.lock().unwrap().extend_from_slice(obs);
            self.inner.act(obs, act)
        }
    }

    /// Per observation dim, the largest |estimated − true| over an episode, and the dim's spread.
    fn estimate_error(noise: NoiseModel) -> (Vec<f64>, Vec<f64>, bool) {
        let assets = crate::test_assets_dir();
        let mut env = Cassie::standard(&assets).unwrap();
        let seen = Arc::new(Mutex::new(Vec::new()));
        let policy = Box::new(Seeing {
            inner: cassette_sim::policy::load_policy(assets.join(cassette_sim::assets::APEX_POLICY)).unwrap(),
            seen: seen.clone(),
        });
        let mut setup = EstimatedSetup::standard(&assets, 3, StateEstimator::NoisyTruth).unwrap();
        setup.noise = noise;
        let plan = EpisodePlan {
            episode_id: 0,
            command_speed: 1.0,
            command_turn_rate: 0.0,
            policy_steps: 120,
            push: None,
            acting_speed: None,
            command_change: None,
        };
        let (mut b, mut feed) = OnEstimatedState::new(policy, setup, Layout::Apex49, env.sim(), &plan).unwrap();
        let Outcome::Done(ep) = run_plan(&mut env, &mut b, &plan, Some(&mut feed)).unwrap() else { panic!("diverged") };
        let seen = seen.lock().unwrap();
        assert_eq!(seen.len(), ep.observations.len(), "one observation per step");
        let dim = 49;
        let (mut err, mut spread) = (vec![0f64; dim], vec![0f64; dim]);
        for d in 0..dim {
            let truth: Vec<f64> = ep.observations.iter().skip(d).step_by(dim).map(|&x| x as f64).collect();
            let (lo, hi) = truth.iter().fold((f64::MAX, f64::MIN), |(l, h), &x| (l.min(x), h.max(x)));
            spread[d] = hi - lo;
            // Step 0 acts on the truth; the rest on estimates.
            err[d] = (1..ep.len()).map(|t| (seen[t * dim + d] as f64 - truth[t]).abs()).fold(0.0, f64::max);
        }
        (err, spread, ep.terminals.iter().any(|&t| t))
    }

    #[test]
    fn noiseless_sensors_give_the_true_observation_and_noise_moves_it() {
        let (err, spread, fell) = estimate_error(NoiseModel::noiseless());
        assert!(!fell, "the expert walks on its noiseless estimates");
        // Height, orientation, joint positions, clock and command (apex49's 0..15, 34..40, 46..49):
        // equal up to encoder steps and one physics step of lag.
        for d in (0..15).chain(34..40).chain(46..49) {
            assert!(err[d] < 0.01 + 0.05 * spread[d], "dim {d}: error {} over a spread of {}", err[d], spread[d]);
        }
        // Velocities and the finite-difference acceleration: the encoders' rates and the state
        // estimate, a physics step behind.
        for d in (15..34).chain(40..46) {
            assert!(err[d] < 0.05 + 0.15 * spread[d], "dim {d}: error {} over a spread of {}", err[d], spread[d]);
        }
        let (noisy, _, _) = estimate_error(NoiseModel::default());
        let moved = (0..49).filter(|&d| noisy[d] > err[d] + 1e-6).count();
        assert!(moved > 20, "the noise model reaches the observation: {moved} dims moved");
    }
}
