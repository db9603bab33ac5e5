//! The speed/turn-tracking reward for Cassie, built from named terms.
//!
//! Every input comes from a [`RobotState`], so the same function runs on simulator truth
//! (collectors) and on estimated state (converters relabelling hardware logs). Each term is in
//! [0, 1]; the reward is their weighted sum with weights that add to 1, so the reward is in [0, 1].
//!
//! | term | formula | weight |
//! |---|---|---|
//! | `forward_velocity` | exp(−2·\|vx − v_cmd\|), vx in the commanded-heading frame | 0.25 |
//! | `lateral_velocity` | exp(−2·\|vy\|) | 0.10 |
//! | `heading` | exp(−4·\|wrap(ψ − ψ_cmd)\|), ψ the pelvis yaw, ψ_cmd the commanded heading (∫ turn rate) | 0.15 |
//! | `orientation` | exp(−20·(roll² + pitch²)) | 0.10 |
//! | `foot_force` | mean over feet of exp(−s·F/75), s = swing weight of that foot | 0.15 |
//! | `foot_speed` | mean over feet of exp(−2·(1−s)·\|v_foot\|) | 0.15 |
//! | `smoothness` | exp(−8·mean((a_t − a_{t−1})²)) | 0.10 |
//!
//! The swing weight of a foot comes from the gait clock: s_left = ½(1 + tanh(4·sin 2πφ)),
//! s_right = 1 − s_left, with φ in [0, 1) the policy's gait phase. Swing feet should carry no
//! force; stance feet should not slide.

use crate::sim::math::{roll_pitch_of, rotate_into_yaw, yaw_of};
use crate::sim::observe::ObsContext;

/// Robot state a reward needs. Velocities are in the commanded-heading frame unless noted.
#[derive(Debug, Clone, Default)]
pub struct RobotState {
    /// Pelvis linear velocity in the commanded-heading frame (m/s).
    pub pelvis_velocity: [f64; 3],
    /// Pelvis yaw (rad) and the commanded heading, the integral of the turn-rate command (rad).
    /// The instantaneous yaw rate sways with every step, so turning is scored by heading.
    pub yaw: f64,
    pub command_heading: f64,
    /// Pelvis roll and pitch (rad).
    pub roll: f64,
    pub pitch: f64,
    /// Ground-reaction force magnitude per foot (left, right), N.
    pub foot_force: [f64; 2],
    /// Foot linear speed per foot, world frame (m/s).
    pub foot_speed: [f64; 2],
    /// Gait phase in [0, 1).
    pub gait_phase: f64,
    /// Commanded forward speed (m/s) and turn rate (rad/s).
    pub command_speed: f64,
    pub command_turn_rate: f64,
}

impl RobotState {
    /// The state from a pelvis pose and velocity (`qpos`/`qvel`, free joint first), the controller
    /// context (heading, phase, commands) and per-foot force (N) and world velocity (m/s): the one
    /// construction shared by simulator truth (collectors) and estimates (converters).
    pub fn from_pose(
        qpos: &[f64],
        qvel: &[f64],
        ctx: &ObsContext,
        phase_period: f64,
        foot_force: [f64; 2],
        foot_velocity: [[f64; 3]; 2],
    ) -> RobotState {
        let quat = [qpos[3], qpos[4], qpos[5], qpos[6]];
        let (roll, pitch) = roll_pitch_of(quat);
        let speed = |v: &[f64; 3]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
        RobotState {
            pelvis_velocity: rotate_into_yaw([qvel[0], qvel[1], qvel[2]], ctx.heading),
            yaw: yaw_of(quat),
            command_heading: ctx.heading,
            roll,
            pitch,
            foot_force,
            foot_speed: [speed(&foot_velocity[0]), speed(&foot_velocity[1])],
            gait_phase: ctx.phase / phase_period,
            command_speed: ctx.speed,
            command_turn_rate: ctx.turn_rate,
        }
    }
}

pub const TERM_NAMES: [&str; 7] =
    ["forward_velocity", "lateral_velocity", "heading", "orientation", "foot_force", "foot_speed", "smoothness"];
pub const TERM_WEIGHTS: [f64; 7] = [0.25, 0.10, 0.15, 0.10, 0.15, 0.15, 0.10];

/// The reward and its terms (in `TERM_NAMES` order, unweighted).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reward {
    pub total: f64,
    pub terms: [f64; 7],
}

/// Swing weight of the left foot for a gait phase in [0, 1); the right foot's is 1 − this.
pub fn left_swing_weight(phase: f64) -> f64 {
    0.5 * (1.0 + (4.0 * (2.0 * std::f64::consts::PI * phase).sin()).tanh())
}

/// An angle folded into [−π, π).
pub fn wrap_angle(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

/// Computes the reward for one transition. `action` and `prev_action` are the policy outputs
/// of this step and the previous one (equal at the first step).
pub fn reward(s: &RobotState, action: &[f32], prev_action: &[f32]) -> Reward {
    let swing_l = left_swing_weight(s.gait_phase);
    let swing = [swing_l, 1.0 - swing_l];
    let foot_force = (0..2).map(|i| (-swing[i] * s.foot_force[i] / 75.0).exp()).sum::<f64>() / 2.0;
    let foot_speed = (0..2).map(|i| (-2.0 * (1.0 - swing[i]) * s.foot_speed[i]).exp()).sum::<f64>() / 2.0;
    let change = if action.is_empty() {
        0.0
    } else {
        action.iter().zip(prev_action).map(|(a, b)| ((a - b) as f64).powi(2)).sum::<f64>() / action.len() as f64
    };
    let terms = [
        (-2.0 * (s.pelvis_velocity[0] - s.command_speed).abs()).exp(),
        (-2.0 * s.pelvis_velocity[1].abs()).exp(),
        (-4.0 * wrap_angle(s.yaw - s.command_heading).abs()).exp(),
        (-20.0 * (s.roll * s.roll + s.pitch * s.pitch)).exp(),
        foot_force,
        foot_speed,
        (-8.0 * change).exp(),
    ];
    let total = terms.iter().zip(TERM_WEIGHTS).map(|(t, w)| t * w).sum();
    Reward { total, terms }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_sum_to_one() {
        assert!((TERM_WEIGHTS.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn perfect_tracking_scores_one() {
        // Left foot in mid swing (phase 0.25) with no force; right foot in stance, not sliding.
        let s = RobotState {
            pelvis_velocity: [1.0, 0.0, 0.0],
            yaw: 3.1,
            command_heading: 3.1 - std::f64::consts::TAU,
            foot_force: [0.0, 300.0],
            foot_speed: [1.5, 0.0],
            gait_phase: 0.25,
            command_speed: 1.0,
            command_turn_rate: 0.2,
            ..Default::default()
        };
        let r = reward(&s, &[0.1; 10], &[0.1; 10]);
        assert!(r.total > 0.99, "{r:?}");
    }

    #[test]
    fn each_error_lowers_its_term() {
        let base = RobotState { command_speed: 1.0, pelvis_velocity: [1.0, 0.0, 0.0], ..Default::default() };
        let r0 = reward(&base, &[], &[]);
        let slow = RobotState { pelvis_velocity: [0.5, 0.0, 0.0], ..base.clone() };
        assert!(reward(&slow, &[], &[]).terms[0] < r0.terms[0]);
        let tilted = RobotState { roll: 0.2, ..base.clone() };
        let off_heading = RobotState { yaw: 0.3, ..base.clone() };
        assert!(reward(&off_heading, &[], &[]).terms[2] < 0.31);
        assert!(reward(&tilted, &[], &[]).terms[3] < r0.terms[3]);
        let jerky = reward(&base, &[0.5; 10], &[0.0; 10]);
        assert!(jerky.terms[6] < 0.2);
        // A loaded swing foot is penalised.
        let loaded = RobotState { gait_phase: 0.25, foot_force: [300.0, 0.0], ..base.clone() };
        assert!(reward(&loaded, &[], &[]).terms[4] < 0.6);
    }
}
