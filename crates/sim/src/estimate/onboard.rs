//! The invariant EKF as a robot runs it on board (`[hardware_log] state_estimate = "inekf"`):
//! fed the raw sensor stream message by message, not a converter's control steps.
//!
//! - Every IMU sample propagates the filter (`inekf.rs`, (24)-(36)) with the previous sample's
//!   gyro and specific force held over the interval between their stamps, at the noise the
//!   sensor model quotes per 2 kHz sample (`InEkfNoise::default`).
//! - Encoder samples correct it ((40)-(42)), at most `CORRECTION_HZ` times a second, with the
//!   point each stance foot's sole bears on, s = FK(q_enc) in the pelvis (IMU) frame: for the
//!   horizontal, the point along the sole the foot yaws about (`SOLE_PIVOT`, near the toe); for
//!   the vertical, the sole's lower end (the foot pivots about it as it rolls, and its height is
//!   continuous from heel to toe, so one stance is one contact). The foot origin itself moves as
//!   the foot pivots. Noise J Σ_enc Jᵀ plus the model's floor. In the same update, the stance
//!   legs' velocity v_b = −(ω × s + ṡ), taken the same way (a planted point is still; ṡ from the
//!   encoder rates), with the rates' noise through the leg plus `STANCE_VELOCITY_FLOOR`. Stance
//!   comes from the spring-deflection force estimate with its hysteresis (`grf.rs`, at
//!   `STANCE_ON` and `STANCE_OFF`, or `SUPPORT_ON`/`SUPPORT_OFF` while no foot reaches those);
//!   contact points are added and removed as feet land and lift.
//! - The filter's body is the IMU, which sits `Kinematics::imu_offset` (r) from the pelvis
//!   origin: the feet are measured from it (s − r), and the pelvis state is reported from it,
//!   p = p_imu − R r, v_b = v_b,imu − ω × r.
//! - The filter starts from the pose it is given (a robot's estimator is initialised standing
//!   before the policy runs).
//!
//! Samples with NaN are carried over, never integrated (the filter counts them).
use nalgebra::{Matrix3, Rotation3, SMatrix, UnitQuaternion, Vector3};

use super::inekf::{InEkf, InEkfCounts, InEkfNoise, rotation};
use super::kinematics::{Encoders, FootJacobian, Kinematics};
use super::{ContactDetector, foot_forces};
use crate::sim::cassie::{MOTOR_QVEL, NV, SPRING_QVEL};

/// Corrections per second at most. The 2 kHz encoder stream carries little more than this: the
/// kinematics, the force estimate and the update cost about 15 µs a sample, and at 100 Hz the
/// filter keeps the accuracy of every sample (50 Hz loses some; docs/state-estimation.md) at a
/// twentieth of the cost.
pub const CORRECTION_HZ: f64 = 100.0;

/// The stance legs' velocity measurement: the encoder rates' noise through the leg Jacobian
/// (`InEkfNoise::motor_rate` and `joint_rate`), plus this floor per axis (m/s)
/// for what the contact model leaves out (the sole rolls and twists under load). Chosen so the
/// filter's velocity covariance matches its errors over Monte-Carlo walks (NEES test in
/// `hwlog::recorder_tests`); 0.02 made it four times too confident, at the same accuracy.
pub const STANCE_VELOCITY_FLOOR: f64 = 0.08;

/// Where along the sole, from heel (0) to toe (1), a foot in stance turns: on apex walks at
/// 1.5 m/s the sole's lateral velocity through stance averaged zero 70-85% of the way to the toe,
/// its middle slid 0.014-0.04 m/s sideways as the foot yawed about that point.
pub const SOLE_PIVOT: f64 = 0.8;

/// Stance starts above this foot force (N) and ends below `STANCE_OFF`: a swinging leg's spring
/// deflection reads 80-120 N at 2-3 m/s (its inertia) while the stance foot carries 300-600 N,
/// so the reward's thresholds (`ContactDetector::default`, 120 and 80 N) would plant a swinging
/// foot. A robot standing still in double support carries about 150 N a foot, under both: see
/// [`SUPPORT_ON`].
pub const STANCE_ON: f64 = 250.0;
pub const STANCE_OFF: f64 = 200.0;

/// Once no foot has been in stance for `SUPPORT_AFTER` (s), the feet above these thresholds (the
/// reward's own, 120 and 80 N) are, until the first clear single support (a foot at the stance
/// threshold, the other under `SUPPORT_OFF`): a robot is held up by something, and one standing
/// in double support shares its weight, about 150 N a foot, shifting it from foot to foot
/// without lifting either. Walking, no foot is in stance only for moments (the hand-over at
/// 2-3 m/s), when a swinging leg may read 80-120 N; planted, it biased the velocity 0.04 m/s at
/// 2 m/s.
pub const SUPPORT_ON: f64 = 120.0;
pub const SUPPORT_OFF: f64 = 80.0;
pub const SUPPORT_AFTER: f64 = 0.1;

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
    /// The lower thresholds' verdict, in use while `supported` (since `contact` had no foot down
    /// from `unsupported` on for `SUPPORT_AFTER`).
    support: ContactDetector,
    unsupported: Option<f64>,
    supported: bool,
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
            support: ContactDetector::new(SUPPORT_ON, SUPPORT_OFF),
            unsupported: None,
            supported: false,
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
        self.support = ContactDetector::new(SUPPORT_ON, SUPPORT_OFF);
        self.unsupported = None;
        self.supported = false;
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
        let forces = foot_forces(&self.kin, &q);
        let (primary, support) = (self.contact.update(&forces), self.support.update(&forces));
        if primary.contains(&true) {
            self.unsupported = None;
            // Support ends at the first clear single support: a foot at the stance threshold,
            // the other lifted.
            if support.iter().filter(|&&s| s).count() == 1 {
                self.supported = false;
            }
        } else if t - *self.unsupported.get_or_insert(t) >= SUPPORT_AFTER {
            self.supported = true;
        }
        let stance = if self.supported { support } else { primary };
        let r = self.filter.rotation();
        // Projectors onto the world's horizontal plane and vertical, in the pelvis frame.
        let up = r.transpose() * Vector3::z();
        let vertical = up * up.transpose();
        let horizontal = Matrix3::identity() - vertical;
        // Each stance foot's bearing point in the pelvis frame (the pelvis is at the origin here)
        // less the IMU's offset: the sole's pivot (`SOLE_PIVOT`) horizontally, its lower end
        // vertically; its Jacobian, and ω × s, taken the same way (the two points are apart).
        let w = self.rate();
        let legs: Vec<(usize, Vector3<f64>, FootJacobian, Vector3<f64>)> = (0..2)
            .filter(|&side| stance[side])
            .map(|side| {
                let [pm, pe] = self.bearing_point(side, &r).map(|local| {
                    (self.kin.foot_point(side, &local) - self.offset, self.kin.foot_point_jacobian(side, &local))
                });
                let point = horizontal * pm.0 + vertical * pe.0;
                let turn = horizontal * w.cross(&pm.0) + vertical * w.cross(&pe.0);
                (side, point, horizontal * pm.1 + vertical * pe.1, turn)
            })
            .collect();
        let noise = &self.filter.noise;
        let floor = Matrix3::identity() * noise.kinematic_floor.powi(2);
        let spread = |jac: &FootJacobian, cols: &[usize], sd: f64| {
            cols.iter().map(|&c| sd.powi(2) * jac.column(c) * jac.column(c).transpose()).sum::<Matrix3<f64>>()
        };
        let mut feet = [0, 1].map(|side| (side, false, Vector3::zeros(), Matrix3::zeros()));
        for (side, point, jac, _) in &legs {
            let cov = floor + spread(jac, &MOTOR_QVEL, noise.encoder) + spread(jac, &SPRING_QVEL, noise.encoder);
            feet[*side] = (*side, true, *point, cov);
        }
        // The stance legs' velocity: a planted point is still, so v_b = −(ω × s + ṡ), ṡ its
        // velocity in the pelvis frame from the encoder rates; the mean over the stance feet.
        let velocity = (!legs.is_empty()).then(|| {
            let qvel = SMatrix::<f64, NV, 1>::from_column_slice(&Kinematics::velocity([0.0; 3], [0.0; 3], enc));
            let n = legs.len() as f64;
            let (mut v, mut cov) = (Vector3::zeros(), Matrix3::zeros());
            for (_, _, jac, turn) in &legs {
                v -= (turn + jac * qvel) / n;
                let c = Matrix3::identity() * STANCE_VELOCITY_FLOOR.powi(2)
                    + spread(jac, &MOTOR_QVEL, noise.motor_rate)
                    + spread(jac, &SPRING_QVEL, noise.joint_rate);
                cov += c / (n * n);
            }
            (v, cov)
        });
        self.filter.correct(&feet, velocity);
        let r = self.filter.rotation();
        let heights: Vec<f64> =
            legs.iter().map(|(side, point, ..)| self.kin.soles[*side].radius - (r * (point + self.offset)).z).collect();
        if !heights.is_empty() {
            self.stance_height = heights.iter().sum::<f64>() / heights.len() as f64;
        }
    }

    /// Where a foot's sole bears on the ground, in the foot frame: the point `SOLE_PIVOT` of the
    /// way from heel to toe for the horizontal (the foot yaws about it) and its lower end in the
    /// world (`r`, the filter's orientation) for the vertical (the foot pivots about it). The lower end's height is continuous as the foot
    /// rolls from one end to the other, so the point is one contact through the stance.
    fn bearing_point(&self, side: usize, r: &Matrix3<f64>) -> [Vector3<f64>; 2] {
        let ends = self.kin.soles[side].ends;
        let z = ends.map(|e| (r * self.kin.foot_point(side, &e)).z);
        [ends[0] * (1.0 - SOLE_PIVOT) + ends[1] * SOLE_PIVOT, if z[0] < z[1] { ends[0] } else { ends[1] }]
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

    /// What the filter met on the way: NaN samples, gaps, covariance resets.
    pub fn counts(&self) -> InEkfCounts {
        self.filter.counts
    }

    /// The filter itself and the stamp of its last correction, for consistency checks.
    #[cfg(test)]
    pub(crate) fn filter(&self) -> (&InEkf, Option<f64>) {
        (&self.filter, self.last_correction)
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
