//! The invariant EKF (`inekf.rs`) fed from a converter's control steps: pelvis velocity for
//! `[estimate] pelvis = "inekf"` on a log without `/state_estimate`.
//!
//! At each control step (the pelvis is the IMU frame; R the log's IMU orientation):
//! 1. propagate over the step with the step's gyro sample and the specific force Rᵀ(ā + g) of the
//!    step's mean world acceleration ā (the control steps carry no raw 2 kHz samples);
//! 2. correct with each stance foot's position s = Rᵀ(p_foot − p_pelvis) from the encoders through
//!    the model, noise w·(σ_enc² J_b J_bᵀ + floor² I) (J_b the foot Jacobian's encoder columns in
//!    the pelvis frame, w = max(1, F_ref/F)² for a foot force F); stance from the force estimate
//!    with its hysteresis (`grf.rs`);
//! 3. correct with the stance legs' velocity v_b = −(ω × s + J_b q̇) (force-weighted over the stance
//!    feet, as `pelvis::stance_velocity`), noise w·σ_v² I: at the control rate the foot positions
//!    alone leave the velocity too loosely tied (measured on the speed sweep's logs);
//! 4. report the velocity in the log's frame: R_log R̄ᵀ v̄ (the filter's own yaw is unobservable
//!    and drifts apart from the log's; the body-frame velocity does not depend on it).
use nalgebra::{Matrix3, Vector3};

use super::Measurement;
use super::inekf::{GRAVITY, InEkf, InEkfCounts, InEkfNoise, rotation};
use super::kinematics::Kinematics;
use crate::sim::cassie::{MOTOR_QVEL, NQ, SPRING_QVEL};

/// Noise at the control rate. The IMU terms are per control step (the 2 kHz sample noise is
/// negligible beside the error of holding the step's inputs constant); the slip and the
/// kinematic floor cover a foot origin that rolls on the ground and the model's own error.
/// Chosen on the speed sweep's hardware-style logs (docs/state-estimation.md).
pub fn control_rate_noise(dt: f64) -> InEkfNoise {
    InEkfNoise {
        gyro: 0.02,
        accel: 0.5,
        sample_dt: dt,
        slip: 0.1,
        kinematic_floor: 5e-3,
        init_velocity: 0.5,
        ..InEkfNoise::default()
    }
}

/// Stance-leg velocity noise (m/s) per axis at full load.
pub const LEG_VELOCITY_SIGMA: f64 = 0.01;
/// Below this foot force (N) a stance foot's measurements are trusted less, as (F_REF/F)².
pub const F_REF: f64 = 500.0;

fn load_weight(force: f64) -> f64 {
    (F_REF / force.max(1.0)).max(1.0).powi(2)
}

#[derive(Debug, Clone, Default)]
pub struct InEkfPelvis {
    filter: Option<InEkf>,
}

impl InEkfPelvis {
    /// The counts of the filter so far (zero before the first step).
    pub fn counts(&self) -> InEkfCounts {
        self.filter.as_ref().map_or_else(InEkfCounts::default, |f| f.counts)
    }

    /// One control step: the kinematics are configured at `q` (pelvis pose from the log's
    /// orientation); `force` the feet's force (0 in swing), `kin_v` the stance legs' world
    /// velocity. Returns the pelvis velocity in the log's world frame.
    pub fn step(
        &mut self,
        kin: &Kinematics,
        q: &[f64; NQ],
        m: &Measurement,
        stance: [bool; 2],
        force: [f64; 2],
        kin_v: Option<[f64; 3]>,
    ) -> [f64; 3] {
        let r_log = rotation(m.orientation);
        let f = self.filter.get_or_insert_with(|| {
            let mut f = InEkf::new(control_rate_noise(m.dt));
            f.set_state(r_log, Vector3::zeros(), Vector3::zeros());
            f
        });
        let spec = r_log.transpose() * (Vector3::from(m.mean_acc_world) - GRAVITY);
        f.propagate(m.angular_velocity, spec.into(), m.dt);
        // The filter's body is the IMU, r from the pelvis origin: feet are measured from it.
        let r = Vector3::from(kin.imu_offset);
        let omega = Vector3::from(m.angular_velocity) - f.biases().0;
        let pelvis = Vector3::new(q[0], q[1], q[2]) + r_log * r;
        let sigma = f.noise.encoder.powi(2);
        let floor = Matrix3::identity() * f.noise.kinematic_floor.powi(2);
        let feet: Vec<_> = (0..2)
            .map(|side| {
                let s = r_log.transpose() * (Vector3::from(kin.foot_position(side)) - pelvis);
                let jac = kin.foot_jacobian(side);
                let mut cov = floor;
                for &col in MOTOR_QVEL.iter().chain(&SPRING_QVEL) {
                    let jb = r_log.transpose() * jac.column(col);
                    cov += sigma * jb * jb.transpose();
                }
                (side, stance[side], s, cov * load_weight(force[side]))
            })
            .collect();
        let leg_velocity = kin_v.map(|kv| {
            let w = load_weight(force[0].max(force[1]));
            (
                r_log.transpose() * Vector3::from(kv) + omega.cross(&r),
                Matrix3::identity() * LEG_VELOCITY_SIGMA.powi(2) * w,
            )
        });
        f.correct(&feet, leg_velocity);
        let v = r_log * (f.rotation().transpose() * f.velocity() - omega.cross(&r));
        [v.x, v.y, v.z]
    }
}
