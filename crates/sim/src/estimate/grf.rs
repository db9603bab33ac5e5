//! Foot ground-reaction force from spring deflection (Cassie's legs are their own force sensors).
//!
//! The shin spring (k_s = 1500 N·m/rad) and the heel spring (k_h = 1250 N·m/rad) hold the leg
//! against the ground. Their torques are τ_s = k_s·q_s and τ_h = k_h·q_h (spring angles from rest,
//! q_s measured by the shin encoder, q_h solved from the achilles-rod loop, see `kinematics`).
//!
//! Quasi-static virtual work, taking the measured shin and tarsus angles as the leg's free
//! coordinates (motors held): the heel angle follows them through the loop, q_h = h(q_s, q_t),
//! so a force F at the foot does work F·(J_s δq_s + J_t δq_t) against the springs'
//! τ_s δq_s + τ_h (∂h/∂q_s δq_s + ∂h/∂q_t δq_t). Matching both coefficients,
//!
//! ```text
//!   Jᵀ F = b,   J = [J_s  J_t] (3 × 2, foot-origin Jacobian columns of the shin and tarsus),
//!               b = [τ_s + τ_h·∂h/∂q_s,  τ_h·∂h/∂q_t]
//!   F = (Jᵀ)⁺ b            (minimum-norm: the force in the leg's plane)
//! ```
//!
//! ∂h/∂q come from the closed loop by the implicit-function theorem (`Kinematics::heel_derivatives`).
//! The magnitude |F| is what the reward reads.
//! Ignored: the leg's own weight and inertia (a swing leg reads a few tens of N), the lateral
//! component the two springs cannot see, and a contact point away from the foot origin (the foot
//! motor balances that moment inside the leg). `F ≥ threshold` marks stance (see
//! [`ContactDetector`]).
use nalgebra::{Matrix2x3, Vector2, Vector3};

use super::kinematics::{HEEL_QPOS, Kinematics};
use crate::sim::cassie::{NQ, SPRING_QPOS};

/// qvel (dof) indices of the shin and tarsus joints (left, right).
const SHIN_DOF: [usize; 2] = [13, 26];
const TARSUS_DOF: [usize; 2] = [14, 27];

/// Force estimate of one foot.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FootForce {
    /// Force on the foot from the ground, world frame (N).
    pub force: [f64; 3],
    pub magnitude: f64,
    /// Spring torques (shin, heel), N·m.
    pub shin_torque: f64,
    pub heel_torque: f64,
}

/// Estimates both feet's forces at the configuration `q`, which `kin` holds computed (as
/// [`Kinematics::configure`] leaves it: heel springs solved, kinematics run).
pub fn foot_forces(kin: &Kinematics, q: &[f64; NQ]) -> [FootForce; 2] {
    // ∂h/∂q_s and ∂h/∂q_t of each leg's loop.
    let dh = [0, 1].map(|side| kin.heel_derivatives(side, SHIN_DOF[side], TARSUS_DOF[side]));
    let mut out = [FootForce::default(); 2];
    for side in 0..2 {
        let jac = kin.foot_jacobian(side);
        let (js, jt) = (jac.column(SHIN_DOF[side]).into_owned(), jac.column(TARSUS_DOF[side]).into_owned());
        let tau_s = kin.k_shin * q[SPRING_QPOS[2 * side]];
        let tau_h = kin.k_heel * q[HEEL_QPOS[side]];
        let b = Vector2::new(tau_s + tau_h * dh[side][0], tau_h * dh[side][1]);
        let jt_mat = Matrix2x3::from_rows(&[js.transpose(), jt.transpose()]);
        let f: Vector3<f64> = jt_mat.pseudo_inverse(1e-9).map(|p| p * b).unwrap_or_else(|_| Vector3::zeros());
        out[side] =
            FootForce { force: [f[0], f[1], f[2]], magnitude: f.norm(), shin_torque: tau_s, heel_torque: tau_h };
    }
    out
}

/// Stance/swing from the force estimate, with hysteresis so noise near the threshold does not
/// chatter: stance starts above `on` newtons and ends below `off`.
#[derive(Debug, Clone, Copy)]
pub struct ContactDetector {
    pub on: f64,
    pub off: f64,
    stance: [bool; 2],
}

impl Default for ContactDetector {
    fn default() -> Self {
        ContactDetector { on: 120.0, off: 80.0, stance: [true, true] }
    }
}

impl ContactDetector {
    pub fn new(on: f64, off: f64) -> Self {
        ContactDetector { on, off, stance: [true, true] }
    }
    pub fn update(&mut self, forces: &[FootForce; 2]) -> [bool; 2] {
        for side in 0..2 {
            let f = forces[side].magnitude;
            self.stance[side] = if self.stance[side] { f > self.off } else { f > self.on };
        }
        self.stance
    }
}
