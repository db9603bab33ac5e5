//! The invariant EKF as a robot runs it on board (`[hardware_log] state_estimate = "inekf"`):
//! fed the raw sensor stream message by message, not a converter's control steps.
//!
//! - Every IMU sample propagates the filter (`inekf.rs`, (24)-(36)) with the previous sample's
//!   gyro and specific force held over the interval between their stamps, at the noise the
//!   sensor model quotes per 2 kHz sample (`InEkfNoise::default`).
//! - Encoder samples correct it ((40)-(42)), at most `CORRECTION_HZ` times a second, with the
//!   point of each stance foot's sole that bears on the ground, s = FK(q_enc) in the pelvis (IMU)
//!   frame: the lower end of the foot's collision capsule when it is tilted (heel strike, toe-off),
//!   its middle when flat (the foot origin itself moves as the foot pivots). Noise J Σ_enc Jᵀ plus
//!   the model's floor. Then with the stance legs' velocity v_b = −(ω × s + ṡ) (a planted point
//!   is still; ṡ from the encoder rates). Stance comes from the spring-deflection force estimate
//!   with its hysteresis (`grf.rs`, at `STANCE_ON` and `STANCE_OFF`); contact points are added
//!   and removed as feet land, lift or change the point they bear on.
//! - The filter's body is the IMU, which sits `Kinematics::imu_offset` (r) from the pelvis
//!   origin: the feet are measured from it (s − r), and the pelvis state is reported from it,
//!   p = p_imu − R r, v_b = v_b,imu − ω × r.
//! - The filter starts from the pose it is given (a robot's estimator is initialised standing
//!   before the policy runs).
//!
//! Samples with NaN are carried over, never integrated (the filter counts them).
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

use super::inekf::{InEkf, InEkfNoise, rotation};
use super::kinematics::{Encoders, Kinematics};
use super::{ContactDetector, foot_forces};
use crate::sim::cassie::{MOTOR_QVEL, SPRING_QVEL};

/// Corrections per second at most. The 2 kHz encoder stream carries little more than this: the
/// kinematics, the force estimate and two corrections cost about 65 µs a sample, and at 100 Hz the
/// filter keeps the accuracy of every sample (50 Hz loses some; docs/state-estimation.md) at a
/// twentieth of the cost.
pub const CORRECTION_HZ: f64 = 100.0;

/// Noise of the stance legs' velocity measurement per encoder sample and axis (m/s): the encoder
/// rates' noise through the leg (about 5e-3 from the motors, 2.5e-2 from the springs) and the
/// rolling foot's model error. Chosen on the speed sweep's logs (docs/state-estimation.md).
pub const STANCE_VELOCITY_SIGMA: f64 = 0.05;

/// Stance starts above this foot force (N) and ends below `STANCE_OFF`: a swinging leg's spring
/// deflection reads 80-120 N at 2-3 m/s (its inertia) while the stance foot carries 300-600 N,
/// so the reward's thresholds (`ContactDetector::default`, 120 and 80 N) would plant a swinging
/// foot. A robot standing still in double support (about 150 N a foot) is then in swing for the
/// filter, which runs on the IMU alone until a foot carries more (docs/state-estimation.md).
pub const STANCE_ON: f64 = 250.0;
pub const STANCE_OFF: f64 = 200.0;

/// Height difference (m) between a sole's two ends under which the foot counts as flat.
pub const LEVEL: f64 = 0.01;

/// The filter's pelvis state: world position, w-first orientation (pelvis → world), velocity
/// in the pelvis frame, and the angular velocity (the last gyro sample less the bias estimate).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OnboardState {
    pub position: [f64; 3],
    pub orientation: [f64; 4],
    pub velocity_body: [f64; 3],
    pub angular_velocity: [f64; 3],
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

impl OnboardInEkf {
    /// A filter on `kin`'s robot at the noise of the hardware-log sensor model.
    pub fn new(kin: Kinematics) -> OnboardInEkf {
        let offset = Vector3::from(kin.imu_offset);
        let filter = InEkf::new(InEkfNoise::default());
        OnboardInEkf {
            kin,
            contact: ContactDetector::new(STANCE_ON, STANCE_OFF),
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
        self.contact = ContactDetector::new(STANCE_ON, STANCE_OFF);
        self.last_imu = None;
        self.last_correction = None;
    }

    /// Starts from a robot standing still: orientation (w-first) from its IMU, the pelvis above
    /// the lowest point of the soles resting on the ground, at the horizontal origin.
    pub fn initialise_standing(&mut self, orientation: [f64; 4], enc: &Encoders) {
        self.kin.configure([0.0; 3], [1.0, 0.0, 0.0, 0.0], enc);
        let r = rotation(orientation);
        let height = (0..2)
            .flat_map(|s| self.kin.soles[s].ends.map(|e| self.kin.soles[s].radius - (r * self.kin.foot_point(s, &e)).z))
            .fold(f64::NEG_INFINITY, f64::max);
        self.initialise([0.0, 0.0, height], orientation, [0.0; 3]);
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
        let r = self.filter.rotation();
        let points = [0, 1].map(|side| self.contact_point(side, &r));
        // Each bearing point in the pelvis frame (the pelvis is at the origin here).
        let at = [0, 1].map(|side| self.kin.foot_point(side, &points[side].1));
        let noise = &self.filter.noise;
        let (sigma, floor) = (noise.encoder.powi(2), Matrix3::identity() * noise.kinematic_floor.powi(2));
        let feet: Vec<_> = (0..2)
            .map(|side| {
                let (which, local) = points[side];
                let s = at[side] - self.offset;
                let jac = self.kin.foot_point_jacobian(side, &local);
                let mut cov = floor;
                for &col in MOTOR_QVEL.iter().chain(&SPRING_QVEL) {
                    let jb = jac.column(col);
                    cov += sigma * jb * jb.transpose();
                }
                // A new point of the sole is a new contact: the old one is dropped, this one added.
                (3 * side + which, stance[side], s, cov)
            })
            .collect();
        self.filter.correct(&feet);
        // The stance legs' velocity: a planted point is still, so v_b = −(ω × s + ṡ), ṡ its
        // velocity in the pelvis frame from the encoder rates; the mean over the stance feet.
        if stance[0] || stance[1] {
            let w = self.rate();
            let qvel = Kinematics::velocity([0.0; 3], [0.0; 3], enc);
            let legs: Vec<Vector3<f64>> = (0..2)
                .filter(|&s| stance[s])
                .map(|s| -(w.cross(&(at[s] - self.offset)) + self.kin.foot_point_velocity(s, &points[s].1, &qvel)))
                .collect();
            let v = legs.iter().sum::<Vector3<f64>>() / legs.len() as f64;
            self.filter.correct_velocity(&v, &(Matrix3::identity() * STANCE_VELOCITY_SIGMA.powi(2)));
        }
        let r = self.filter.rotation();
        let heights: Vec<f64> =
            (0..2).filter(|&s| stance[s]).map(|s| self.kin.soles[s].radius - (r * at[s]).z).collect();
        if !heights.is_empty() {
            self.stance_height = heights.iter().sum::<f64>() / heights.len() as f64;
        }
    }

    /// The point of a foot's sole that bears on the ground, in the foot frame, and which it is
    /// (0, 1: an end of the capsule, 2: its middle): the lower end when the sole is tilted more
    /// than `LEVEL` in the world (`r`, the filter's orientation), else the middle.
    fn contact_point(&self, side: usize, r: &Matrix3<f64>) -> (usize, Vector3<f64>) {
        let ends = self.kin.soles[side].ends;
        let z = ends.map(|e| (r * self.kin.foot_point(side, &e)).z);
        if (z[0] - z[1]).abs() < LEVEL {
            (2, (ends[0] + ends[1]) / 2.0)
        } else if z[0] < z[1] {
            (0, ends[0])
        } else {
            (1, ends[1])
        }
    }

    /// The angular velocity: the last gyro sample less the filter's bias (zero before one).
    fn rate(&self) -> Vector3<f64> {
        self.last_imu.map_or(Vector3::zeros(), |(_, g, _)| Vector3::from(g) - self.filter.biases().0)
    }

    /// The pelvis state, from the filter's IMU state and the angular rate (the lever arm).
    pub fn state(&self) -> OnboardState {
        let f = &self.filter;
        let (r, w) = (f.rotation(), self.rate());
        let vb = r.transpose() * f.velocity() - w.cross(&self.offset);
        let p = f.position() - r * self.offset;
        let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
        OnboardState {
            position: [p.x, p.y, p.z],
            orientation: [q.w, q.i, q.j, q.k],
            velocity_body: [vb.x, vb.y, vb.z],
            angular_velocity: w.into(),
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
}
