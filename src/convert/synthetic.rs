//! A synthetic hardware-style log for benches and tests of the converter's plumbing: the topics,
//! types, rates and joint order of schemas/hardware-log.md, with smooth made-up motion around the
//! standing pose (no physics). No `cassette` metadata record: give the recipe
//! `observation_layout = "apex49"` and `control_hz = 33.333333333333336`.
use std::ops::Range;
use std::path::Path;

use cassette_data::error::Result;
// Stamps and joint order as in collected logs.
use cassette_mcap::encode::{Action, Command, Header, Imu, JointState, Odometry};
use cassette_mcap::{Compression, LogWriterOptions, WriteSummary};
pub use cassette_sim::hwlog::{EPOCH_NS, JOINT_NAMES};
use cassette_sim::sim::cassie::{MOTOR_QPOS, SPRING_QPOS, STANDING_QPOS};

/// Writes `seconds` of a 2 kHz log (IMU, joint states, state estimate; command and action at
/// 2000/60 Hz) to `path`.
pub fn write_log(path: &Path, seconds: f64, compression: Compression) -> Result<WriteSummary> {
    write_log_nan(path, seconds, compression, 0.0..0.0, 0.0..0.0)
}

/// As [`write_log`], with every IMU value NaN for stamps in `nan_imu` (seconds from the start),
/// a sensor that reports it has no reading, and every action value NaN in `nan_action`, a
/// controller fault.
pub fn write_log_nan(
    path: &Path,
    seconds: f64,
    compression: Compression,
    nan_imu: Range<f64>,
    nan_action: Range<f64>,
) -> Result<WriteSummary> {
    let mut w = LogWriterOptions::new().compression(compression).create(path)?;
    let names: Vec<String> = JOINT_NAMES.iter().map(|s| s.to_string()).collect();
    let steps = (seconds * 2000.0) as u64;
    let base: Vec<f64> = MOTOR_QPOS.iter().chain(&SPRING_QPOS).map(|&i| STANDING_QPOS[i]).collect();
    for k in 0..=steps {
        let t = k as f64 / 2000.0;
        let ns = EPOCH_NS + k * 500_000;
        let s = (std::f64::consts::TAU * 1.2 * t).sin();
        let c = (std::f64::consts::TAU * 1.2 * t).cos();
        let half = 0.5 * 0.02 * s;
        let imu = Imu {
            header: Header::new(ns, "pelvis"),
            orientation: [0.0, half.sin(), 0.0, half.cos()],
            angular_velocity: [0.01 * c, 0.02 * c, 0.0],
            linear_acceleration: [0.3 * s, 0.0, 9.81 + 0.5 * c],
            ..Default::default()
        };
        if nan_imu.contains(&t) {
            let nan = Imu {
                orientation: [f64::NAN; 4],
                angular_velocity: [f64::NAN; 3],
                linear_acceleration: [f64::NAN; 3],
                ..imu.clone()
            };
            w.write_msg("/imu", ns, &nan)?;
        } else {
            w.write_msg("/imu", ns, &imu)?;
        }
        let position: Vec<f64> =
            base.iter().enumerate().map(|(i, b)| b + 0.05 * s * if i % 5 == 3 { -1.0 } else { 1.0 }).collect();
        let velocity: Vec<f64> = (0..14).map(|_| 0.05 * std::f64::consts::TAU * 1.2 * c).collect();
        let js =
            JointState { header: Header::new(ns, ""), name: names.clone(), position, velocity, effort: vec![0.0; 14] };
        w.write_msg("/joint_states", ns, &js)?;
        let odom = Odometry {
            header: Header::new(ns, "world"),
            child_frame_id: "pelvis".into(),
            position: [t, 0.0, 1.0 + 0.02 * s],
            orientation: imu.orientation,
            linear: [1.0 + 0.1 * s, 0.05 * c, 0.0],
            angular: imu.angular_velocity,
            ..Default::default()
        };
        w.write_msg("/state_estimate", ns, &odom)?;
        if k % 60 == 0 && k < steps {
            w.write_msg("/command", ns, &Command { header: Header::new(ns, ""), speed: 1.0, turn_rate: 0.0 })?;
            let target = |i: usize| if nan_action.contains(&t) { f64::NAN } else { 0.1 * s * (i as f64 + 1.0) / 10.0 };
            let a = Action { header: Header::new(ns, ""), pd_targets: (0..10).map(target).collect() };
            w.write_msg("/action", ns, &a)?;
        }
    }
    Ok(w.finish()?)
}
