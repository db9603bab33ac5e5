//! State estimation from what a robot logs, for relabelling rewards and rebuilding observations.
//!
//! Per control step, an [`Estimator`] turns a [`Measurement`] (encoders, IMU, and the robot's own
//! pelvis estimate when the log has one) into an [`Estimate`]: a full MuJoCo-style qpos/qvel
//! (so the simulator's observation code can build the same named layout) and per-foot force,
//! velocity, height and stance. [`robot_state`] turns that into the reward's [`RobotState`].
//!
//! | quantity | formula | file |
//! |---|---|---|
//! | heel-spring angle q_h | achilles-rod loop closure: \|anchor(q_h) − ball\| = L, 1-D Newton | `kinematics.rs` |
//! | foot position p_f | forward kinematics of the rebuilt qpos (pelvis pose + encoders) | `kinematics.rs` |
//! | foot velocity v_f | J_f(q)·q̇, J_f the foot-origin Jacobian (mj_jac), q̇ pelvis twist + encoder rates | `kinematics.rs` |
//! | foot force F | (Jᵀ)⁺ b, J = [J_shin J_tarsus], b from τ = k·q of the shin and heel springs | `grf.rs` |
//! | stance | F above 120 N starts stance, below 80 N ends it (hysteresis) | `grf.rs` |
//! | pelvis velocity (no `/state_estimate`) | IMU-predicted, stance-kinematics-corrected complementary filter | `pelvis.rs` |
//! | pelvis velocity (no `/state_estimate`, `pelvis = "inekf"`) | contact-aided invariant EKF (Hartley et al. 2020) | `inekf.rs`, `pelvis_inekf.rs` |
//! | a hardware-style log's `/state_estimate` (`state_estimate = "inekf"`) | the invariant EKF on board: every IMU and encoder sample | `onboard.rs` |
//! | pelvis height (no `/state_estimate`) | stance feet's origins at their standing height above the ground | `pelvis.rs` |
pub mod grf;
pub mod inekf;
pub mod kinematics;
pub mod onboard;
pub mod pelvis;
pub mod pelvis_inekf;

use std::path::Path;

pub use grf::{ContactDetector, FootForce, foot_forces};
pub use kinematics::{Encoders, Kinematics};
pub use pelvis::VelocityFilter;
pub use pelvis_inekf::InEkfPelvis;

use crate::reward::RobotState;
use crate::sim::cassie::{NQ, NV};
use crate::sim::math::rotate_by;
use crate::sim::observe::ObsContext;
use cassette_data::error::Result;

/// Height of a standing foot's body origin above the ground (m), measured on the model's
/// standing pose after settling.
pub const FOOT_ORIGIN_HEIGHT: f64 = 0.026;

/// The robot's own pelvis estimate (a log's `/state_estimate`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PelvisState {
    pub position: [f64; 3],
    /// Linear velocity in the world frame (m/s).
    pub velocity_world: [f64; 3],
}

/// What the log says at one control step.
#[derive(Debug, Clone, Copy, Default)]
pub struct Measurement {
    pub encoders: Encoders,
    /// Pelvis orientation, w-first, pelvis → world.
    pub orientation: [f64; 4],
    /// Angular velocity in the pelvis frame (rad/s).
    pub angular_velocity: [f64; 3],
    /// Mean world-frame acceleration (gravity removed) over the step that ends here (m/s²).
    pub mean_acc_world: [f64; 3],
    /// Step length (s).
    pub dt: f64,
    pub pelvis: Option<PelvisState>,
}

impl Measurement {
    /// A control step's measurement from the latest readings: the encoders, the IMU's w-first
    /// orientation and gyro, the mean world-frame acceleration over the step, and the robot's own
    /// pelvis estimate with its orientation, which replaces the IMU's when there is one.
    pub fn from_readings(
        encoders: Encoders,
        imu: ([f64; 4], [f64; 3]),
        mean_acc_world: [f64; 3],
        dt: f64,
        estimate: Option<(PelvisState, [f64; 4])>,
    ) -> Measurement {
        let (orientation, pelvis) = match estimate {
            Some((pelvis, q)) => (q, Some(pelvis)),
            None => (imu.0, None),
        };
        Measurement { encoders, orientation, angular_velocity: imu.1, mean_acc_world, dt, pelvis }
    }
}

/// The running integral of the world-frame acceleration over IMU samples (trapezoids), so that
/// two readings a control step apart give the step's mean acceleration whatever the IMU's rate.
#[derive(Debug, Clone, Copy, Default)]
pub struct AccelerationIntegral {
    last: Option<(f64, [f64; 3])>,
    integral: [f64; 3],
}

impl AccelerationIntegral {
    /// Adds the sample `a` (m/s²) stamped `t` and returns the integral so far. A sample that does
    /// not advance past the previous one adds nothing (a repeated stamp in a log).
    pub fn add(&mut self, t: f64, a: [f64; 3]) -> [f64; 3] {
        match self.last {
            Some((t0, a0)) if t > t0 => {
                (0..3).for_each(|k| self.integral[k] += 0.5 * (a[k] + a0[k]) * (t - t0));
                self.last = Some((t, a));
            }
            Some(_) => {}
            None => self.last = Some((t, a)),
        }
        self.integral
    }

    pub fn value(&self) -> [f64; 3] {
        self.integral
    }
}

#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FootEstimate {
    pub force: FootForce,
    /// World-frame velocity and height of the foot body origin.
    pub velocity: [f64; 3],
    pub height: f64,
    pub stance: bool,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Estimate {
    pub qpos: [f64; NQ],
    pub qvel: [f64; NV],
    pub feet: [FootEstimate; 2],
}

/// The pelvis velocity filter used when a measurement has no pelvis estimate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PelvisFilter {
    /// The complementary filter of `pelvis.rs`.
    Complementary,
    /// The contact-aided invariant EKF of `inekf.rs`.
    InEkf,
}

pub struct Estimator {
    kin: Kinematics,
    contact: ContactDetector,
    filter: VelocityFilter,
    inekf: Option<InEkfPelvis>,
    height: f64,
}

impl Estimator {
    /// Loads the model from an agility_cassie folder.
    pub fn load(model_dir: &Path) -> Result<Estimator> {
        Ok(Estimator::new(Kinematics::load(model_dir)?))
    }

    pub fn new(kin: Kinematics) -> Estimator {
        Estimator {
            kin,
            contact: ContactDetector::default(),
            filter: VelocityFilter::new(0.1),
            inekf: None,
            height: 1.0,
        }
    }

    /// Chooses the pelvis velocity filter (the complementary one unless told otherwise).
    pub fn with_pelvis_filter(mut self, kind: PelvisFilter) -> Estimator {
        self.inekf = (kind == PelvisFilter::InEkf).then(InEkfPelvis::default);
        self
    }

    /// A fresh on-board invariant EKF on this estimator's robot, when it runs the invariant EKF.
    pub fn onboard(&self) -> Option<onboard::OnboardInEkf> {
        self.inekf.as_ref().map(|_| onboard::OnboardInEkf::new(self.kin.duplicate()))
    }

    /// The invariant EKF's counts (non-finite samples, gaps, covariance resets) since `reset`.
    pub fn inekf_counts(&self) -> Option<inekf::InEkfCounts> {
        self.inekf.as_ref().map(InEkfPelvis::counts)
    }

    /// Forgets the filter state (call at the start of every episode).
    pub fn reset(&mut self) {
        self.contact = ContactDetector::default();
        self.filter = VelocityFilter::new(self.filter.time_constant);
        self.inekf = self.inekf.as_ref().map(|_| InEkfPelvis::default());
        self.height = 1.0;
    }

    pub fn estimate(&mut self, m: &Measurement) -> Estimate {
        let position = m.pelvis.map_or([0.0, 0.0, self.height], |p| p.position);
        let mut q = self.kin.configure(position, m.orientation, &m.encoders);
        let forces = foot_forces(&self.kin, &q);
        let stance = self.contact.update(&forces);
        let velocity_world = match m.pelvis {
            Some(p) => p.velocity_world,
            None => {
                let probe = Kinematics::velocity([0.0; 3], m.angular_velocity, &m.encoders);
                let weights = [0, 1].map(|s| if stance[s] { forces[s].magnitude } else { 0.0 });
                let kin_v = pelvis::stance_velocity(&self.kin, &probe, weights);
                if let Some(h) = pelvis::stance_height(&self.kin, q[2], stance, FOOT_ORIGIN_HEIGHT) {
                    self.height = h;
                    q[2] = h;
                    self.kin.update(&q);
                }
                match &mut self.inekf {
                    Some(f) => f.step(&self.kin, &q, m, stance, weights, kin_v),
                    None => self.filter.step(m.mean_acc_world, m.dt, kin_v),
                }
            }
        };
        let qvel = Kinematics::velocity(velocity_world, m.angular_velocity, &m.encoders);
        let feet = [0, 1].map(|s| FootEstimate {
            force: forces[s],
            velocity: self.kin.foot_velocity(s, &qvel),
            height: self.kin.foot_position(s)[2],
            stance: stance[s],
        });
        Estimate { qpos: q, qvel, feet }
    }
}

/// World-frame acceleration (gravity removed) from an accelerometer's specific force `f` (body
/// frame) and the orientation `q` (w-first): R·f − [0, 0, 9.81].
pub fn world_acceleration(q: [f64; 4], f: [f64; 3]) -> [f64; 3] {
    let a = rotate_by(q, f);
    [a[0], a[1], a[2] - 9.81]
}

/// The reward's state from an estimate, as `env::cassie::robot_state` builds it from truth.
pub fn robot_state(est: &Estimate, ctx: &ObsContext) -> RobotState {
    let f = &est.feet;
    RobotState::from_pose(
        &est.qpos,
        &est.qvel,
        ctx,
        ctx.phase_period,
        [f[0].force.magnitude, f[1].force.magnitude],
        [f[0].velocity, f[1].velocity],
    )
}

#[cfg(test)]
mod tests;
