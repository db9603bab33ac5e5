//! Pelvis velocity and height when a log has no `/state_estimate`.
//!
//! What this first version does (it is NOT yet the contact-aided invariant EKF of Hartley et
//! al., IJRR 2020): a complementary filter at the control rate that
//! 1. predicts with the IMU: v⁻ = v + ā·Δt, where ā is the mean over the step of the world-frame
//!    acceleration R·f − g (f the accelerometer's specific force, R the IMU orientation);
//! 2. corrects with stance-leg kinematics: a stance foot does not move, so from
//!    v_foot = v + J_ω ω + J_q q̇ = 0 the pelvis velocity is v_kin = −(J_ω ω + J_q q̇)
//!    (J the foot-origin Jacobian, ω the gyro, q̇ the encoder velocities), averaged over the
//!    stance feet weighted by their estimated force;
//! 3. blends: v = v⁻ + (1 − e^{−Δt/τ})·(v_kin − v⁻), τ = `time_constant` (no stance foot: v⁻).
//!
//! Velocities are in the frame of the orientation used (the IMU's own world frame, whose yaw
//! drifts). Height: the stance feet's origins sit `foot_height` above the ground.
use super::kinematics::Kinematics;
use crate::sim::cassie::NV;

/// Pelvis velocity from the stance feet (world frame), or None with no foot in stance.
/// `qvel` holds the angular velocity and joint velocities; its linear part is ignored.
/// `weights` are the feet's stance weights (e.g. their force estimates, 0 in swing).
pub fn stance_velocity(kin: &Kinematics, qvel: &[f64; NV], weights: [f64; 2]) -> Option<[f64; 3]> {
    let total: f64 = weights.iter().sum();
    if total <= 0.0 {
        return None;
    }
    let mut v = *qvel;
    v[..3].fill(0.0);
    let mut out = [0.0; 3];
    for side in 0..2 {
        if weights[side] <= 0.0 {
            continue;
        }
        // The free joint's translational columns are the identity, so v_foot = v_pelvis + this.
        let rest = kin.foot_velocity(side, &v);
        for a in 0..3 {
            out[a] -= weights[side] / total * rest[a];
        }
    }
    Some(out)
}

/// Pelvis height from the stance feet: mean of (foot_height − foot z relative to the pelvis).
/// `pelvis_z` is the z the kinematics were configured with.
pub fn stance_height(kin: &Kinematics, pelvis_z: f64, stance: [bool; 2], foot_height: f64) -> Option<f64> {
    let feet: Vec<f64> =
        (0..2).filter(|&s| stance[s]).map(|s| pelvis_z - kin.foot_position(s)[2] + foot_height).collect();
    (!feet.is_empty()).then(|| feet.iter().sum::<f64>() / feet.len() as f64)
}

/// The complementary filter of the module docs.
#[derive(Debug, Clone)]
pub struct VelocityFilter {
    /// Correction time constant τ (s): smaller trusts the legs more, larger the IMU.
    pub time_constant: f64,
    v: Option<[f64; 3]>,
}

impl VelocityFilter {
    pub fn new(time_constant: f64) -> Self {
        VelocityFilter { time_constant, v: None }
    }

    /// Advances one step of `dt` seconds with the mean world acceleration over it and the
    /// kinematic velocity at its end (if a foot is in stance). Returns the estimate.
    pub fn step(&mut self, mean_acc_world: [f64; 3], dt: f64, kinematic: Option<[f64; 3]>) -> [f64; 3] {
        let gain = 1.0 - (-dt / self.time_constant.max(1e-6)).exp();
        let v = match (self.v, kinematic) {
            (None, Some(k)) => k,
            (None, None) => [0.0; 3],
            (Some(v), k) => {
                let pred = [0, 1, 2].map(|a| v[a] + mean_acc_world[a] * dt);
                match k {
                    Some(k) => [0, 1, 2].map(|a| pred[a] + gain * (k[a] - pred[a])),
                    None => pred,
                }
            }
        };
        self.v = Some(v);
        v
    }
}
