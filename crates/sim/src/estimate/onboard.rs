//! The invariant EKF as a robot runs it on board (`[hardware_log] state_estimate = "inekf"`):
//! fed the raw sensor stream message by message, not a converter's control steps.
//!
//! - Every IMU sample propagates the filter (`inekf.rs`, (24)-(36)) with the previous sample's
//!   gyro and specific force held over the interval between their stamps, at the noise the
//!   sensor model quotes per 2 kHz sample (`InEkfNoise::default`).
//! - Encoder samples correct it, at most `CORRECTION_HZ` times a second, ((40)-(42)) with each stance foot's position in the pelvis
//!   (IMU) frame from the encoders through the model, s = FK(q_enc), noise J_b Σ_enc J_bᵀ plus the
//!   model's floor, then with the stance legs' velocity, v_b = −(ω × s + ṡ) (a planted foot is
//!   still; ṡ from the encoder rates). Stance comes from the spring-deflection force estimate with its hysteresis
//!   (`grf.rs`); feet are added to and removed from the state as they land and lift.
//! - The filter's body is the IMU, which sits `Kinematics::imu_offset` (r) from the pelvis
//!   origin: the feet are measured from it (s − r), and the pelvis state is reported from it,
//!   p = p_imu − R r, v_b = v_b,imu − ω × r.
//! - The filter starts from the pose it is given (a robot's estimator is initialised standing
//!   before the policy runs).
//!
//! Samples with NaN are carried over, never integrated (the filter counts them).
use nalgebra::{Matrix3, Quaternion, Rotation3, UnitQuaternion, Vector3};

use super::inekf::{InEkf, InEkfCounts, InEkfNoise};
use super::kinematics::{Encoders, Kinematics};
use super::{ContactDetector, foot_forces};
use crate::sim::cassie::{MOTOR_QVEL, SPRING_QVEL};

/// Corrections per second at most. The 2 kHz encoder stream carries little more than this: the
/// kinematics, the force estimate and two corrections cost about 65 µs a sample, and at 200 Hz the
/// filter keeps the accuracy of every sample (docs/state-estimation.md) at a tenth of the cost.
pub const CORRECTION_HZ: f64 = 100.0;

/// Noise of the stance legs' velocity measurement per encoder sample and axis (m/s): the encoder
/// rates' noise through the leg (about 5e-3 from the motors, 2.5e-2 from the springs) and the
/// rolling foot's model error. Chosen on the speed sweep's logs (docs/state-estimation.md).
pub const STANCE_VELOCITY_SIGMA: f64 = 0.05;

/// The filter's pelvis state: world position, w-first orientation (pelvis → world), velocity
/// in the world and the pelvis frames, and the gyro bias estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OnboardState {
    pub position: [f64; 3],
    pub orientation: [f64; 4],
    pub velocity_world: [f64; 3],
    pub velocity_body: [f64; 3],
    pub gyro_bias: [f64; 3],
    /// The pelvis height above the ground from the stance feet at their standing height (the
    /// last one while no foot is down); unlike the filter's z it does not drift.
    pub stance_height: f64,
}

pub struct OnboardInEkf {
    kin: Kinematics,
    contact: ContactDetector,
    filter: InEkf,
    /// The last IMU sample: stamp (s), gyro (rad/s), specific force (m/s²).
    last_imu: Option<(f64, [f64; 3], [f64; 3])>,
    /// The IMU in the pelvis frame (m).
    offset: Vector3<f64>,
    stance_height: f64,
    last_correction: Option<f64>,
}

fn rotation(q: [f64; 4]) -> Matrix3<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3])).to_rotation_matrix().into_inner()
}

impl OnboardInEkf {
    /// A filter on `kin`'s robot at the noise of the hardware-log sensor model.
    pub fn new(kin: Kinematics) -> OnboardInEkf {
        OnboardInEkf::with_noise(kin, InEkfNoise::default())
    }

    pub fn with_noise(kin: Kinematics, noise: InEkfNoise) -> OnboardInEkf {
        let offset = Vector3::from(kin.imu_offset);
        let filter = InEkf::new(noise);
        OnboardInEkf {
            kin,
            contact: ContactDetector::default(),
            filter,
            last_imu: None,
            offset,
            stance_height: 1.0,
            last_correction: None,
        }
    }

    /// Starts (or restarts) from the pelvis at rest: world position, w-first orientation, world
    /// velocity.
    pub fn initialise(&mut self, position: [f64; 3], orientation: [f64; 4], velocity: [f64; 3]) {
        let r = rotation(orientation);
        self.filter.set_state(r, Vector3::from(velocity), Vector3::from(position) + r * self.offset);
        self.stance_height = position[2];
        self.contact = ContactDetector::default();
        self.last_imu = None;
        self.last_correction = None;
    }

    /// Starts from a robot standing still: orientation (w-first) from its IMU, the pelvis above
    /// the lower foot at its standing height, at the horizontal origin.
    pub fn initialise_standing(&mut self, orientation: [f64; 4], enc: &Encoders) {
        self.kin.configure([0.0; 3], [1.0, 0.0, 0.0, 0.0], enc);
        let r = rotation(orientation);
        let lowest = (0..2).map(|s| (r * Vector3::from(self.kin.foot_position(s))).z).fold(f64::INFINITY, f64::min);
        self.initialise([0.0, 0.0, super::FOOT_ORIGIN_HEIGHT - lowest], orientation, [0.0; 3]);
    }

    /// An IMU sample stamped `t` (s): propagates over the interval since the previous one.
    pub fn imu(&mut self, t: f64, gyro: [f64; 3], accel: [f64; 3]) {
        if let Some((t0, g0, a0)) = self.last_imu
            && t > t0
        {
            self.filter.propagate_mean(g0, a0, t - t0);
        }
        if self.last_imu.is_none_or(|(t0, ..)| t > t0) {
            self.last_imu = Some((t, gyro, accel));
        }
    }

    /// An encoder sample stamped `t` (s): the stance feet's kinematics correct the filter, at
    /// most [`CORRECTION_HZ`] times a second (samples sooner after the last correction are
    /// skipped).
    pub fn encoders(&mut self, t: f64, enc: &Encoders) {
        if self.last_correction.is_some_and(|t0| t - t0 < 1.0 / CORRECTION_HZ - 1e-9) {
            return;
        }
        self.last_correction = Some(t);
        // The pelvis at the origin, level: the feet come out in the pelvis (IMU) frame.
        let q = self.kin.configure([0.0; 3], [1.0, 0.0, 0.0, 0.0], enc);
        let stance = self.contact.update(&foot_forces(&mut self.kin, &q));
        let noise = &self.filter.noise;
        let (sigma, floor) = (noise.encoder.powi(2), Matrix3::identity() * noise.kinematic_floor.powi(2));
        let feet: Vec<_> = (0..2)
            .map(|side| {
                let s = Vector3::from(self.kin.foot_position(side)) - self.offset;
                let jac = self.kin.foot_jacobian(side);
                let mut cov = floor;
                for &col in MOTOR_QVEL.iter().chain(&SPRING_QVEL) {
                    let jb = jac.column(col);
                    cov += sigma * jb * jb.transpose();
                }
                (side, stance[side], s, cov)
            })
            .collect();
        self.filter.correct(&feet);
        // The stance legs' velocity: a planted foot is still, so v_b = −(ω × s + ṡ), ṡ the foot's
        // velocity in the pelvis frame from the encoder rates; the mean over the stance feet.
        if stance[0] || stance[1] {
            let w = self.last_imu.map_or(Vector3::zeros(), |(_, g, _)| Vector3::from(g) - self.filter.biases().0);
            let qvel = Kinematics::velocity([0.0; 3], [0.0; 3], enc);
            let legs: Vec<Vector3<f64>> = (0..2)
                .filter(|&s| stance[s])
                .map(|s| {
                    let foot = Vector3::from(self.kin.foot_position(s)) - self.offset;
                    -(w.cross(&foot) + Vector3::from(self.kin.foot_velocity(s, &qvel)))
                })
                .collect();
            let v = legs.iter().sum::<Vector3<f64>>() / legs.len() as f64;
            self.filter.correct_velocity(&v, &(Matrix3::identity() * STANCE_VELOCITY_SIGMA.powi(2)));
        }
        let r = self.filter.rotation();
        let heights: Vec<f64> = (0..2)
            .filter(|&s| stance[s])
            .map(|s| super::FOOT_ORIGIN_HEIGHT - (r * Vector3::from(self.kin.foot_position(s))).z)
            .collect();
        if !heights.is_empty() {
            self.stance_height = heights.iter().sum::<f64>() / heights.len() as f64;
        }
    }

    /// The pelvis state, from the filter's IMU state and the last gyro sample (the lever arm).
    pub fn state(&self) -> OnboardState {
        let f = &self.filter;
        let (r, bg) = (f.rotation(), f.biases().0);
        let w = self.last_imu.map_or(Vector3::zeros(), |(_, g, _)| Vector3::from(g) - bg);
        let vb = r.transpose() * f.velocity() - w.cross(&self.offset);
        let v = r * vb;
        let p = f.position() - r * self.offset;
        let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
        OnboardState {
            position: [p.x, p.y, p.z],
            orientation: [q.w, q.i, q.j, q.k],
            velocity_world: [v.x, v.y, v.z],
            velocity_body: [vb.x, vb.y, vb.z],
            gyro_bias: bg.into(),
            stance_height: self.stance_height,
        }
    }

    /// The world-frame velocity block of the covariance as of the last correction, rotated into
    /// the pelvis frame: Rᵀ Σ_v R (bringing it up to date at every estimate would undo the
    /// deferred propagation).
    pub fn velocity_covariance_body(&self) -> Matrix3<f64> {
        let r = self.filter.rotation();
        let v = self.filter.covariance().fixed_view::<3, 3>(3, 3).into_owned();
        r.transpose() * v * r
    }

    pub fn counts(&self) -> InEkfCounts {
        self.filter.counts
    }
}
