//! Facts about the Menagerie Cassie model (agility_cassie, nq=35, nv=32, nu=10), checked against
//! the public expert policies. Indices are 0-based into MuJoCo's qpos/qvel.

/// qpos indices of the 10 motors (left hip-roll, hip-yaw, hip-pitch, knee, foot; then right).
pub const MOTOR_QPOS: [usize; 10] = [7, 8, 9, 14, 20, 21, 22, 23, 28, 34];
/// qvel indices of the same motors.
pub const MOTOR_QVEL: [usize; 10] = [6, 7, 8, 12, 18, 19, 20, 21, 25, 31];
/// Passive joints seen by the apex observation: left shin, tarsus, foot; right shin, tarsus, foot.
pub const JOINT_QPOS: [usize; 6] = [15, 16, 20, 29, 30, 34];
pub const JOINT_QVEL: [usize; 6] = [13, 14, 18, 26, 27, 31];
/// Shin and tarsus (left shin, left tarsus, right shin, right tarsus): the spring encoders.
pub const SPRING_QPOS: [usize; 4] = [15, 16, 29, 30];
pub const SPRING_QVEL: [usize; 4] = [13, 14, 26, 27];

pub const MOTOR_NAMES: [&str; 10] = [
    "left_hip_roll",
    "left_hip_yaw",
    "left_hip_pitch",
    "left_knee",
    "left_foot",
    "right_hip_roll",
    "right_hip_yaw",
    "right_hip_pitch",
    "right_knee",
    "right_foot",
];

/// Policy actions are PD targets relative to this motor offset.
pub const ACTION_OFFSET: [f64; 10] = [0.0045, 0.0, 0.4973, -1.1997, -1.5968, 0.0045, 0.0, 0.4973, -1.1997, -1.5968];

/// The standing start pose used with both policy families.
pub const STANDING_QPOS: [f64; 35] = [
    0.0, 0.0, 1.01, 1.0, 0.0, 0.0, 0.0, 0.0045, 0.0, 0.4973, 0.9785, -0.0164, 0.01787, -0.2049, -1.1997, 0.0, 1.4267,
    0.0, -1.5244, 1.5244, -1.5968, -0.0045, 0.0, 0.4973, 0.9786, 0.00386, -0.01524, -0.2051, -1.1997, 0.0, 1.4267, 0.0,
    -1.5244, 1.5244, -1.5968,
];

/// A fall: the pelvis below this height (m) ends the episode as terminal.
pub const FALL_HEIGHT: f64 = 0.6;

pub const NQ: usize = 35;
pub const NV: usize = 32;
pub const NU: usize = 10;
