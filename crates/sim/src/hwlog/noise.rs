//! The noise model of hardware-style logs: what Cassie's sensors, encoders, state estimator and
//! message transport do to the truth. Read from an optional `[hardware_log]` recipe section; every
//! field has a default, so an empty section (or none) gives the documented model.
//!
//! Sources of the defaults: the agility_cassie model's own sensor attributes (gyro `noise="5e-4"`
//! `cutoff="34.9"`, accelerometer `noise="1e-2"` `cutoff="157"`, shin/tarsus `jointpos noise="2e-4"`,
//! and the encoder bit counts in the sensors' `user` values: 13 bits per motor revolution, 18 bits
//! for the joint encoders). MuJoCo applies none of the noise, so it is all added here. The bias,
//! drift, lag, jitter and drop values are cassette's choice of plausible levels, not measurements.
use cassette_data::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// One value per topic. Two types with their own defaults, so a partial table (e.g.
/// `[hardware_log.drop_probability]` with only `imu`) keeps the documented default of the others.
macro_rules! per_topic {
    ($(#[$doc:meta])* $name:ident, $imu:expr, $joints:expr, $est:expr, $cmd:expr, $act:expr) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
        #[serde(deny_unknown_fields, default)]
        pub struct $name {
            pub imu: f64,
            pub joint_states: f64,
            pub state_estimate: f64,
            pub command: f64,
            pub action: f64,
        }

        impl Default for $name {
            fn default() -> Self {
                $name { imu: $imu, joint_states: $joints, state_estimate: $est, command: $cmd, action: $act }
            }
        }

        impl $name {
            pub const ZERO: $name = $name { imu: 0.0, joint_states: 0.0, state_estimate: 0.0, command: 0.0, action: 0.0 };
            /// (topic key, value) in the order the topics are listed in the contract.
            pub fn all(&self) -> [(&'static str, f64); 5] {
                [
                    ("imu", self.imu),
                    ("joint_states", self.joint_states),
                    ("state_estimate", self.state_estimate),
                    ("command", self.command),
                    ("action", self.action),
                ]
            }
        }
    };
}

per_topic!(
    /// Receive delay scale per topic (ms).
    JitterMs, 0.02, 0.02, 0.1, 0.1, 0.1
);
per_topic!(
    /// Probability that one message of a topic is lost.
    DropProbability, 1e-3, 1e-3, 2e-3, 0.0, 0.0
);

/// What publishes a hardware-style log's `/state_estimate`.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "kebab-case")]
pub enum StateEstimator {
    /// The simulator's truth with white noise, a lag and a random walk (`estimator_*`).
    NoisyTruth,
    /// The contact-aided invariant EKF run on board on the log's own noisy IMU and encoder
    /// messages as they arrive (`estimate::onboard`); the `estimator_*` fields do not apply.
    #[default]
    Inekf,
}

/// Sensor, encoder, estimator and transport noise of a hardware-style log. All noise is Gaussian
/// white noise with the given standard deviation unless said otherwise; biases are drawn once per
/// episode, per axis, from N(0, bias²).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct NoiseModel {
    /// `/imu` rate (Hz); must divide the 2 kHz physics rate.
    pub imu_hz: f64,
    /// `/joint_states` rate (Hz); must divide the physics rate.
    pub joint_states_hz: f64,
    /// `/state_estimate` rate (Hz); must divide the physics rate.
    pub state_estimate_hz: f64,

    /// Gyro white noise (rad/s). Model: 5e-4.
    pub gyro_noise: f64,
    /// Gyro constant bias, std of the per-episode draw (rad/s).
    pub gyro_bias: f64,
    /// Accelerometer white noise (m/s²). Model: 1e-2.
    pub accel_noise: f64,
    /// Accelerometer constant bias, std of the per-episode draw (m/s²).
    pub accel_bias: f64,
    /// IMU orientation: roll/pitch white noise (rad).
    pub tilt_noise: f64,
    /// IMU orientation: yaw random walk (rad/√s); the IMU filter's heading drifts.
    pub yaw_drift: f64,

    /// Motor encoder resolution, counts per motor revolution as a power of two (model: 13); the
    /// joint-side step is 2π / 2^bits / gear.
    pub motor_encoder_bits: u32,
    /// Shin/tarsus joint encoder resolution, bits per revolution (model: 18): step 2π / 2^bits.
    pub joint_encoder_bits: u32,
    /// Shin/tarsus position white noise before quantisation (rad). Model: 2e-4.
    pub joint_position_noise: f64,
    /// Motor velocity white noise (rad/s, joint side).
    pub motor_velocity_noise: f64,
    /// Shin/tarsus velocity white noise (rad/s).
    pub joint_velocity_noise: f64,

    /// What publishes `/state_estimate`: "noisy-truth" or "inekf".
    pub state_estimate: StateEstimator,
    /// Estimated pelvis linear velocity: white noise per axis (m/s).
    pub estimator_velocity_noise: f64,
    /// Estimated pelvis position: horizontal (x, y) random walk (m/√s).
    pub estimator_position_drift: f64,
    /// Estimator lag (ms): the estimate stamped t describes the truth at t − lag.
    pub estimator_lag_ms: f64,

    /// Receive delay per topic (ms): log_time = header.stamp + |N(0, jitter²)|.
    pub jitter_ms: JitterMs,
    /// Probability that a message of a topic is lost.
    pub drop_probability: DropProbability,
}

impl Default for NoiseModel {
    fn default() -> Self {
        NoiseModel {
            imu_hz: 2000.0,
            joint_states_hz: 2000.0,
            state_estimate_hz: 2000.0,
            gyro_noise: 5e-4,
            gyro_bias: 2e-3,
            accel_noise: 1e-2,
            accel_bias: 2e-2,
            tilt_noise: 2e-3,
            yaw_drift: 1e-3,
            motor_encoder_bits: 13,
            joint_encoder_bits: 18,
            joint_position_noise: 2e-4,
            motor_velocity_noise: 1e-2,
            joint_velocity_noise: 5e-2,
            state_estimate: StateEstimator::default(),
            estimator_velocity_noise: 5e-2,
            estimator_position_drift: 1e-2,
            estimator_lag_ms: 5.0,
            jitter_ms: JitterMs::default(),
            drop_probability: DropProbability::default(),
        }
    }
}

impl NoiseModel {
    /// A model with every noise, drift, lag, jitter and drop at zero (rates and encoder
    /// resolution kept): the log then carries the truth up to quantisation.
    pub fn noiseless() -> Self {
        NoiseModel {
            gyro_noise: 0.0,
            gyro_bias: 0.0,
            accel_noise: 0.0,
            accel_bias: 0.0,
            tilt_noise: 0.0,
            yaw_drift: 0.0,
            joint_position_noise: 0.0,
            motor_velocity_noise: 0.0,
            joint_velocity_noise: 0.0,
            estimator_velocity_noise: 0.0,
            estimator_position_drift: 0.0,
            estimator_lag_ms: 0.0,
            jitter_ms: JitterMs::ZERO,
            drop_probability: DropProbability::ZERO,
            // With its noise at zero, the noisy-truth estimate is the truth.
            state_estimate: StateEstimator::NoisyTruth,
            ..Self::default()
        }
    }

    /// A noise model as a log's metadata or `hardware-log.json` stored it. Those written before
    /// `state_estimate` existed have no such key and were noisy-truth, whatever today's default.
    pub fn from_stored(mut value: serde_json::Value) -> serde_json::Result<NoiseModel> {
        Self::mark_stored(&mut value);
        serde_json::from_value(value)
    }

    /// Gives a stored noise model without `state_estimate` the noisy-truth it was written with.
    pub fn mark_stored(value: &mut serde_json::Value) {
        if let Some(m) = value.as_object_mut() {
            m.entry("state_estimate").or_insert_with(|| "noisy-truth".into());
        }
    }

    /// Checks ranges; `path` is the recipe, for the message.
    pub fn validate(&self, path: &Path) -> Result<()> {
        let bad = |field: &str, reason: String| Err(Error::invalid(path, format!("hardware_log.{field}"), reason));
        for (field, hz) in [
            ("imu_hz", self.imu_hz),
            ("joint_states_hz", self.joint_states_hz),
            ("state_estimate_hz", self.state_estimate_hz),
        ] {
            // Above the physics rate a sensor would only repeat samples; the bound keeps a log's size sane.
            if !(hz > 0.0 && hz <= 10_000.0) {
                return bad(field, format!("{hz} Hz must be a positive rate up to 10000 Hz"));
            }
        }
        let stds = [
            ("gyro_noise", self.gyro_noise),
            ("gyro_bias", self.gyro_bias),
            ("accel_noise", self.accel_noise),
            ("accel_bias", self.accel_bias),
            ("tilt_noise", self.tilt_noise),
            ("yaw_drift", self.yaw_drift),
            ("joint_position_noise", self.joint_position_noise),
            ("motor_velocity_noise", self.motor_velocity_noise),
            ("joint_velocity_noise", self.joint_velocity_noise),
            ("estimator_velocity_noise", self.estimator_velocity_noise),
            ("estimator_position_drift", self.estimator_position_drift),
            ("estimator_lag_ms", self.estimator_lag_ms),
        ];
        if let Some((field, v)) = stds.iter().find(|(_, v)| !(*v >= 0.0 && v.is_finite())) {
            return bad(field, format!("{v} must be a finite value ≥ 0"));
        }
        // The lag is a buffer of physics steps and jitter delays messages: both must stay small.
        if self.estimator_lag_ms > 1000.0 {
            return bad("estimator_lag_ms", format!("{} ms is more than the 1000 ms limit", self.estimator_lag_ms));
        }
        for (field, bits) in
            [("motor_encoder_bits", self.motor_encoder_bits), ("joint_encoder_bits", self.joint_encoder_bits)]
        {
            if !(1..=32).contains(&bits) {
                return bad(field, format!("{bits} bits is outside 1..32"));
            }
        }
        for (topic, v) in self.jitter_ms.all() {
            if !(0.0..=1000.0).contains(&v) {
                return bad(&format!("jitter_ms.{topic}"), format!("{v} ms must be in 0..1000 ms"));
            }
        }
        for (topic, p) in self.drop_probability.all() {
            if !(0.0..1.0).contains(&p) {
                return bad(
                    &format!("drop_probability.{topic}"),
                    format!("{p} is not a probability in 0..1 (1 would drop every message)"),
                );
            }
        }
        Ok(())
    }

    /// Physics steps between messages of a topic at `hz`, or an error naming the field when `hz`
    /// does not divide the physics rate.
    pub fn decimation(field: &str, hz: f64, sim_hz: f64, path: &Path) -> Result<usize> {
        let n = (sim_hz / hz).round();
        if n < 1.0 || (sim_hz / n - hz).abs() > 1e-6 * hz {
            return Err(Error::invalid(
                path,
                format!("hardware_log.{field}"),
                format!(
                    "{hz} Hz does not divide the {sim_hz} Hz physics rate; use {sim_hz}/N, e.g. {} or {}",
                    sim_hz,
                    sim_hz / 2.0
                ),
            ));
        }
        Ok(n as usize)
    }

    /// Physics steps between `/imu`, `/joint_states` and `/state_estimate` messages, or an error
    /// naming the rate that does not divide the physics rate.
    pub fn decimations(&self, sim_hz: f64, path: &Path) -> Result<[usize; 3]> {
        Ok([
            Self::decimation("imu_hz", self.imu_hz, sim_hz, path)?,
            Self::decimation("joint_states_hz", self.joint_states_hz, sim_hz, path)?,
            Self::decimation("state_estimate_hz", self.state_estimate_hz, sim_hz, path)?,
        ])
    }

    /// The model as JSON (MCAP metadata `noise`, manifest `hardware_log.noise`).
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("the noise model serialises")
    }
}

/// Joint-side quantisation step of an encoder with `bits` per revolution behind a `gear` ratio.
pub fn encoder_step(bits: u32, gear: f64) -> f64 {
    std::f64::consts::TAU / (2f64).powi(bits as i32) / gear
}

/// Rounds `x` to the nearest multiple of `step`.
pub fn quantise(x: f64, step: f64) -> f64 {
    (x / step).round() * step
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The on-board filter is told the noise the default sensor model makes, sensor by sensor.
    #[test]
    fn the_filter_s_noise_defaults_are_the_sensor_model_s() {
        let (f, m) = (crate::estimate::inekf::InEkfNoise::default(), NoiseModel::default());
        assert_eq!(1.0 / f.sample_dt, m.imu_hz);
        assert_eq!((f.gyro, f.accel), (m.gyro_noise, m.accel_noise));
        assert_eq!((f.init_gyro_bias, f.init_accel_bias), (m.gyro_bias, m.accel_bias));
        assert_eq!(f.encoder, m.joint_position_noise);
        assert_eq!((f.motor_rate, f.joint_rate), (m.motor_velocity_noise, m.joint_velocity_noise));
        assert_eq!(m.joint_states_hz, m.imu_hz);
    }

    /// A noise model stored before `state_estimate` existed was noisy-truth; one that names it
    /// keeps it; a recipe without the key gets today's default, the on-board filter.
    #[test]
    fn a_stored_noise_model_without_its_estimator_was_noisy_truth() {
        let mut old = serde_json::to_value(NoiseModel::default()).unwrap();
        old.as_object_mut().unwrap().remove("state_estimate");
        assert_eq!(NoiseModel::from_stored(old.clone()).unwrap().state_estimate, StateEstimator::NoisyTruth);
        let named = serde_json::to_value(NoiseModel::default()).unwrap();
        assert_eq!(NoiseModel::from_stored(named).unwrap().state_estimate, StateEstimator::Inekf);
        let recipe: NoiseModel = serde_json::from_value(old).unwrap();
        assert_eq!(recipe.state_estimate, StateEstimator::Inekf);
    }

    #[test]
    fn partial_section_keeps_defaults_and_unknown_keys_fail() {
        let m: NoiseModel = toml::from_str("gyro_noise = 0.01\n[drop_probability]\nimu = 0.1\n").unwrap();
        assert_eq!(m.gyro_noise, 0.01);
        assert_eq!(m.drop_probability.imu, 0.1);
        assert_eq!(m.drop_probability.joint_states, 1e-3, "a partial table keeps the other defaults");
        assert_eq!(m.accel_noise, 1e-2);
        assert!(toml::from_str::<NoiseModel>("gyro_nosie = 1.0").unwrap_err().to_string().contains("gyro_nosie"));
    }

    #[test]
    fn validation_names_the_field() {
        let p = Path::new("r.toml");
        NoiseModel::default().validate(p).unwrap();
        NoiseModel::noiseless().validate(p).unwrap();
        let m = NoiseModel {
            drop_probability: DropProbability { action: 1.0, ..DropProbability::default() },
            ..NoiseModel::default()
        };
        let e = m.validate(p).unwrap_err().to_string();
        assert!(e.contains("r.toml") && e.contains("hardware_log.drop_probability.action"), "{e}");
        let e = NoiseModel { gyro_noise: -1.0, ..NoiseModel::default() }.validate(p).unwrap_err().to_string();
        assert!(e.contains("hardware_log.gyro_noise"), "{e}");
        assert_eq!(NoiseModel::decimation("imu_hz", 500.0, 2000.0, p).unwrap(), 4);
        let e = NoiseModel::decimation("imu_hz", 300.0, 2000.0, p).unwrap_err().to_string();
        assert!(e.contains("hardware_log.imu_hz") && e.contains("2000"), "{e}");
    }

    #[test]
    fn encoder_steps_follow_the_model_bits() {
        assert!((encoder_step(13, 25.0) - 3.068e-5).abs() < 1e-8);
        assert!((encoder_step(18, 1.0) - 2.397e-5).abs() < 1e-8);
        let s = encoder_step(13, 16.0);
        let q = quantise(0.123456, s);
        assert!(((q / s) - (q / s).round()).abs() < 1e-9 && (q - 0.123456).abs() <= s / 2.0);
    }
}
