//! The recorder on a real short apex episode: with the noise off, every logged value is the truth
//! (up to the encoder grid), the estimator lag shifts the estimate by exactly one control step,
//! observing leaves the episode unchanged, and the noise statistics match the model.
use super::noise::encoder_step;
use super::*;
use crate::env::cassie::Cassie;
use crate::policy::control::ControlSpec;
use crate::rollout::EpisodePlan;
use crate::rollout::{EpisodeObserver, Outcome, PolicyBehaviour, run_plan};
use crate::sim::cassie::{MOTOR_QPOS, MOTOR_QVEL, SPRING_QPOS};
use crate::sim::math::rotate_by;
use crate::sim::observe::Layout;
use crate::sim::test_sim;
use cassette_mcap::LogReader;
use std::collections::BTreeMap;

/// The apex expert in its control loop on the test model (loaded here, not through `collect`,
/// which sits above this module).
fn apex() -> (Cassie, PolicyBehaviour) {
    let dir = std::env::var_os("CASSETTE_ASSETS")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/assets").into());
    let loaded =
        crate::policy::load(dir.join("policies/apex/nodelta_neutral_StateEst_symmetry_speed0-3_freq1-2.actor.pt"))
            .unwrap();
    let control = ControlSpec::for_policy(&loaded.info).unwrap();
    (Cassie::new(test_sim(), control, 2.0, Layout::Apex49, vec![]), PolicyBehaviour::new(loaded.policy))
}

fn ctx() -> LogContext {
    LogContext {
        episode: 7,
        seed: 3,
        recipe: "t".into(),
        observation_layout: "apex49".into(),
        control_hz: 2000.0 / 60.0,
        sim_hz: 2000.0,
        phase_add: 2.0,
        phase_period: 27.0,
    }
}

const PLAN: EpisodePlan = EpisodePlan {
    episode_id: 7,
    command_speed: 1.0,
    command_turn_rate: 0.2,
    policy_steps: 12,
    push: None,
    acting_speed: None,
    command_change: None,
};

/// Decoded messages by topic, as (header.stamp ns, value).
type ByTopic = BTreeMap<String, Vec<(u64, cassette_mcap::Value)>>;

/// Runs PLAN with a recorder of `noise`; returns the episode, the log summary and the messages.
fn record(noise: &NoiseModel, path: &Path) -> (cassette_data::record::Episode, cassette_mcap::WriteSummary, ByTopic) {
    let (mut env, mut behaviour) = apex();
    let mut rec = Recorder::create(path, noise, &ctx(), env.sim(), Path::new("t.toml")).unwrap();
    let Outcome::Done(ep) =
        run_plan(&mut env, &mut behaviour, &PLAN, Some(&mut rec as &mut dyn EpisodeObserver)).unwrap()
    else {
        panic!("diverged")
    };
    let summary = rec.finish().unwrap();
    let mut by_topic = ByTopic::new();
    for item in LogReader::open(path).unwrap().decoded() {
        let (m, v) = item.unwrap();
        let stamp = (v.get("header.stamp.sec").unwrap().as_f64().unwrap() as u64) * 1_000_000_000
            + v.get("header.stamp.nanosec").unwrap().as_f64().unwrap() as u64;
        assert!(m.log_time_ns >= stamp);
        by_topic.entry(m.channel.topic.clone()).or_default().push((stamp, v));
    }
    (ep, summary, by_topic)
}

fn at_stamp(msgs: &[(u64, cassette_mcap::Value)], stamp: u64) -> &cassette_mcap::Value {
    &msgs.iter().find(|(s, _)| *s == stamp).unwrap_or_else(|| panic!("no message stamped {stamp}")).1
}

fn vec3(v: &cassette_mcap::Value, path: &str) -> [f64; 3] {
    let g = |k: &str| v.get(&format!("{path}.{k}")).unwrap().as_f64().unwrap();
    [g("x"), g("y"), g("z")]
}

#[test]
fn noiseless_log_is_the_truth_and_the_lag_is_one_control_step() {
    let tmp = tempfile::tempdir().unwrap();
    let noise = NoiseModel { estimator_lag_ms: 30.0, ..NoiseModel::noiseless() };
    let (ep, summary, msgs) = record(&noise, &tmp.path().join("e.mcap"));
    let (mut env, mut behaviour) = apex();
    let plain = match run_plan(&mut env, &mut behaviour, &PLAN, None).unwrap() {
        Outcome::Done(e) => e,
        Outcome::Diverged { .. } => panic!(),
    };
    assert_eq!(plain.qpos, ep.qpos, "observing does not change the episode");
    assert_eq!(plain.observations, ep.observations);
    assert_eq!(summary.topics["/imu"], 12 * 60);
    assert_eq!(summary.topics["/action"], 12);
    let md = read_metadata(&summary.path).unwrap();
    assert_eq!((md.context.clone(), md.noise.clone()), (ctx(), noise.clone()));

    let (qpos, qvel) = (ep.qpos.as_ref().unwrap(), ep.qvel.as_ref().unwrap());
    let steps: [f64; 14] = std::array::from_fn(|i| {
        if i < 10 { encoder_step(13, [25.0, 25.0, 16.0, 16.0, 50.0][i % 5]) } else { encoder_step(18, 1.0) }
    });
    for t in 0..ep.len() {
        let stamp = super::sensors::stamp_ns(ep.time[t]);
        let (q, v) = (&qpos[t * 35..(t + 1) * 35], &qvel[t * 32..(t + 1) * 32]);
        let js = at_stamp(&msgs["/joint_states"], stamp);
        let pos = js.get("position").unwrap().to_f64s().unwrap();
        let vel = js.get("velocity").unwrap().to_f64s().unwrap();
        for i in 0..10 {
            assert!((pos[i] - q[MOTOR_QPOS[i]]).abs() <= steps[i] / 2.0 + 1e-12, "motor {i}");
            assert_eq!(vel[i], v[MOTOR_QVEL[i]]);
        }
        for k in 0..4 {
            assert!((pos[10 + k] - q[SPRING_QPOS[k]]).abs() <= steps[10 + k] / 2.0 + 1e-12);
        }
        let imu = at_stamp(&msgs["/imu"], stamp);
        let gyro = vec3(imu, "angular_velocity");
        for i in 0..3 {
            assert!((gyro[i] - v[3 + i]).abs() < 1e-9, "the gyro measures qvel[3..6] (body frame)");
        }
        let action = at_stamp(&msgs["/action"], stamp).get("pd_targets").unwrap().to_f64s().unwrap();
        assert_eq!(action, ep.actions[t * 10..(t + 1) * 10].iter().map(|&a| a as f64).collect::<Vec<_>>());
        let cmd = at_stamp(&msgs["/command"], stamp);
        assert_eq!(cmd.get("turn_rate").unwrap().as_f64(), Some(0.2));
        // 30 ms lag = one control step: the estimate stamped at row t+1 is the truth of row t.
        if t + 1 < ep.len() {
            let est = at_stamp(&msgs["/state_estimate"], super::sensors::stamp_ns(ep.time[t + 1]));
            let p = vec3(est, "pose.pose.position");
            assert_eq!(p, [q[0], q[1], q[2]]);
            let lin = vec3(est, "twist.twist.linear");
            let want = rotate_by([q[3], -q[4], -q[5], -q[6]], [v[0], v[1], v[2]]);
            for i in 0..3 {
                assert!((lin[i] - want[i]).abs() < 1e-12, "twist in the body frame");
            }
        }
    }
    // Specific force: the start pose is a few mm above the ground, so the first samples are near
    // free fall; on average over the episode the accelerometer carries the weight, +g on z.
    let az: Vec<f64> = msgs["/imu"].iter().map(|(_, m)| vec3(m, "linear_acceleration")[2]).collect();
    assert!(az[0] < 5.0, "falling onto the feet at the start: {}", az[0]);
    let mean = az.iter().sum::<f64>() / az.len() as f64;
    assert!((8.5..11.0).contains(&mean), "mean specific force on z {mean}");
}

#[test]
fn noise_statistics_follow_the_model_and_an_unfinished_log_is_removed() {
    let tmp = tempfile::tempdir().unwrap();
    let noise = NoiseModel { gyro_noise: 0.02, accel_noise: 0.0, ..NoiseModel::noiseless() };
    let (_, _, msgs) = record(&noise, &tmp.path().join("n.mcap"));
    let (_, _, truth_msgs) = record(&NoiseModel::noiseless(), &tmp.path().join("t.mcap"));
    // Gyro minus truth over every 2 kHz sample: std 0.02 (bias 0 here), within 5 %.
    let (mut sum, mut sq, mut n) = (0.0, 0.0, 0.0);
    for ((_, a), (_, b)) in msgs["/imu"].iter().zip(&truth_msgs["/imu"]) {
        let (ga, gb) = (vec3(a, "angular_velocity"), vec3(b, "angular_velocity"));
        for i in 0..3 {
            let d = ga[i] - gb[i];
            sum += d;
            sq += d * d;
            n += 1.0;
        }
    }
    let std = (sq / n - (sum / n).powi(2)).sqrt();
    assert!((std - 0.02).abs() < 0.001, "gyro noise std {std} over {n} samples");

    // Biases: drawn per episode from (seed, episode), the same for the same episode.
    let sim = test_sim();
    let model = NoiseModel::default();
    let a = Recorder::create(&tmp.path().join("a.mcap"), &model, &ctx(), &sim, Path::new("t.toml")).unwrap();
    let b = Recorder::create(&tmp.path().join("b.mcap"), &model, &ctx(), &sim, Path::new("t.toml")).unwrap();
    let c = Recorder::create(
        &tmp.path().join("c.mcap"),
        &model,
        &LogContext { episode: 8, ..ctx() },
        &sim,
        Path::new("t.toml"),
    )
    .unwrap();
    assert_eq!(a.biases(), b.biases());
    assert_ne!(a.biases(), c.biases());
    drop((a, b, c));
    let left: Vec<_> =
        std::fs::read_dir(tmp.path()).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    assert!(
        !left.iter().any(|n| n.starts_with("a.") || n.starts_with(".a.")),
        "an unfinished log leaves nothing: {left:?}"
    );
}

/// Compares each `/state_estimate` the sensors deliver with the truth of its physics step.
struct AgainstTruth {
    sensors: Sensors,
    /// Body-frame velocity error (m/s) and tilt error (rad) of each estimate after the first second.
    velocity: Vec<[f64; 3]>,
    tilt: Vec<f64>,
    /// Heading error (rad): the yaw of the estimated orientation against the truth's.
    yaw: Vec<f64>,
}

impl EpisodeObserver for AgainstTruth {
    fn control_step(&mut self, _: usize, _: f64, _: f64, _: f64, _: &[f32]) {}

    fn sim_step(&mut self, s: &crate::sim::StepSample<'_>) {
        let d = self.sensors.sim_step(s);
        if d.state_estimate.is_none() || s.time < 1.0 {
            return;
        }
        let (q, v) = (s.qpos, s.qvel);
        let conj = |q: [f64; 4]| [q[0], -q[1], -q[2], -q[3]];
        let truth_q = [q[3], q[4], q[5], q[6]];
        let truth_vb = rotate_by(conj(truth_q), [v[0], v[1], v[2]]);
        let o = &self.sensors.odom;
        let est_q = [o.orientation[3], o.orientation[0], o.orientation[1], o.orientation[2]];
        self.velocity.push([0, 1, 2].map(|i| o.linear[i] - truth_vb[i]));
        // Tilt: the angle between the world's up as each orientation sees it in the body.
        let (up_t, up_e) = (rotate_by(conj(truth_q), [0.0, 0.0, 1.0]), rotate_by(conj(est_q), [0.0, 0.0, 1.0]));
        let dot: f64 = (0..3).map(|i| up_t[i] * up_e[i]).sum();
        self.tilt.push(dot.clamp(-1.0, 1.0).acos());
        let (fwd_t, fwd_e) = (rotate_by(truth_q, [1.0, 0.0, 0.0]), rotate_by(est_q, [1.0, 0.0, 0.0]));
        let yaw = fwd_e[1].atan2(fwd_e[0]) - fwd_t[1].atan2(fwd_t[0]);
        self.yaw.push((yaw + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI);
    }
}

fn rms(xs: impl Iterator<Item = f64>) -> f64 {
    let (mut s, mut n) = (0.0, 0.0);
    for x in xs {
        s += x * x;
        n += 1.0;
    }
    (s / n).sqrt()
}

/// `state_estimate = "inekf"`: the on-board invariant EKF, fed the noisy, quantised, delayed
/// messages of the default sensor model, tracks apex walks over the speed sweep (0-3 m/s, 10 s
/// each): body-frame velocity, tilt and heading.
#[test]
fn the_onboard_invariant_ekf_tracks_the_walk_from_the_noisy_messages() {
    let noise = NoiseModel { state_estimate: super::StateEstimator::Inekf, ..NoiseModel::default() };
    for speed in [0.0, 1.0, 2.0, 3.0] {
        let (mut env, mut behaviour) = apex();
        let (sensors, _) = Sensors::new(&noise, 3, 7, env.sim(), Path::new("t.toml")).unwrap();
        let mut watch = AgainstTruth { sensors, velocity: vec![], tilt: vec![], yaw: vec![] };
        let plan = EpisodePlan { policy_steps: 330, command_turn_rate: 0.0, command_speed: speed, ..PLAN };
        let observer = Some(&mut watch as &mut dyn EpisodeObserver);
        let Outcome::Done(_) = run_plan(&mut env, &mut behaviour, &plan, observer).unwrap() else {
            panic!("diverged at {speed} m/s")
        };
        let axis = |k: usize| rms(watch.velocity.iter().map(|e| e[k]));
        let max = watch.velocity.iter().map(|e| e.iter().map(|x| x * x).sum::<f64>().sqrt()).fold(0.0, f64::max);
        let tilt = rms(watch.tilt.iter().copied());
        let yaw = watch.yaw.iter().fold(0.0f64, |m, y| m.max(y.abs()));
        eprintln!(
            "onboard inekf at {speed} m/s: {} estimates, velocity RMSE x {:.3} y {:.3} z {:.3} m/s (max |e| {max:.3}), tilt RMSE {tilt:.4} rad, largest heading error {yaw:.4} rad",
            watch.velocity.len(),
            axis(0),
            axis(1),
            axis(2),
        );
        // Measured: at most 0.007, 0.017 and 0.034 m/s over the sweep; the noisy-truth model's
        // white noise alone is 0.05.
        assert!(axis(0) < 0.02 && axis(1) < 0.03 && axis(2) < 0.05, "velocity RMSE at {speed} m/s");
        assert!(max < 0.1, "largest velocity error {max} at {speed} m/s");
        assert!(tilt < 0.006, "tilt RMSE {tilt}");
        assert!(yaw < 0.01, "the IMU's attitude gives the heading: {yaw}");
    }
}
