//! estimate/onboard: the invariant EKF run on board (`estimate::onboard`) on a 60 s apex walk at
//! 1 m/s. Three figures, the peers taking turns in rounds, medians reported:
//!
//! - the filter alone on the walk's recorded 2 kHz IMU and encoder stream, against raw `mj_step`
//!   over the same 60 s (the physical limit of the simulation it rides on) and against real time
//!   (a robot's budget: ≥ 200×);
//! - writing the walk's hardware-style log with `state_estimate = "inekf"` against the default
//!   noisy-truth estimate (what `collect --hardware-log` adds), with the policy and physics;
//! - converting that log without its state topic, `pelvis = "inekf"` against the complementary
//!   filter (`pelvis = "estimate"`).
//!
//! `cargo bench --bench estimator` (`ROUNDS=n`, default 5; assets from $CASSETTE_ASSETS or
//! ../shared/assets).
use std::path::{Path, PathBuf};
use std::time::Instant;

use cassette::convert::{self, ConvertOptions, recipe::ConvertRecipe};
use cassette::env::cassie::Cassie;
use cassette::estimate::Encoders;
use cassette::estimate::onboard::OnboardInEkf;
use cassette::hwlog::{LogContext, NoiseModel, Recorder, Sensors, StateEstimator};
use cassette::output::WriteMode;
use cassette::policy::control::ControlSpec;
use cassette::progress::Silent;
use cassette::rollout::{EpisodeObserver, EpisodePlan, Outcome, PolicyBehaviour, run_plan};
use cassette::sim::StepSample;
use cassette::sim::observe::Layout;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");
const APEX: &str = "policies/apex/nodelta_neutral_StateEst_symmetry_speed0-3_freq1-2.actor.pt";
const SECONDS: f64 = 60.0;

fn assets() -> PathBuf {
    std::env::var_os("CASSETTE_ASSETS").map(PathBuf::from).unwrap_or_else(|| format!("{ROOT}/../shared/assets").into())
}

fn apex() -> (Cassie, PolicyBehaviour) {
    let loaded = cassette::policy::load(assets().join(APEX)).unwrap();
    let control = ControlSpec::for_policy(&loaded.info).unwrap();
    let env = Cassie::load(&assets(), control, 2.0, Layout::Apex49, vec![]).unwrap();
    (env, PolicyBehaviour::new(loaded.policy))
}

fn plan(env: &Cassie) -> EpisodePlan {
    let control_dt = env.sim().timestep() * env.control().sim_steps as f64;
    EpisodePlan {
        episode_id: 0,
        command_speed: 1.0,
        command_turn_rate: 0.0,
        policy_steps: (SECONDS / control_dt).round() as usize,
        push: None,
        acting_speed: None,
        command_change: None,
    }
}

/// What the sensors delivered, in delivery order: (log time, IMU sample or encoders).
enum Reading {
    Imu(f64, [f64; 3], [f64; 3]),
    Joints(f64, Encoders),
}

struct Capture {
    sensors: Sensors,
    readings: Vec<(u64, Reading)>,
    start: Option<([f64; 3], [f64; 4])>,
}

impl EpisodeObserver for Capture {
    fn control_step(&mut self, _: usize, _: f64, _: f64, _: f64, _: &[f32]) {}
    fn sim_step(&mut self, s: &StepSample<'_>) {
        let q = s.qpos;
        self.start.get_or_insert(([q[0], q[1], q[2]], [q[3], q[4], q[5], q[6]]));
        let d = self.sensors.sim_step(s);
        if let Some(t) = d.imu {
            let m = &self.sensors.imu;
            self.readings.push((t, Reading::Imu(s.time, m.angular_velocity, m.linear_acceleration)));
        }
        if let Some(t) = d.joint_states {
            let j = &self.sensors.joints;
            self.readings.push((t, Reading::Joints(s.time, Encoders::from_joint_states(&j.position, &j.velocity))));
        }
    }
}

fn ctx() -> LogContext {
    LogContext {
        episode: 0,
        seed: 1,
        recipe: "bench".into(),
        observation_layout: "apex49".into(),
        control_hz: 2000.0 / 60.0,
        sim_hz: 2000.0,
        phase_add: 2.0,
        phase_period: 27.0,
    }
}

/// Seconds to run the walk with a hardware-style log of `noise` written to `path`.
fn record(noise: &NoiseModel, path: &Path) -> f64 {
    let (mut env, mut behaviour) = apex();
    let p = plan(&env);
    let t = Instant::now();
    let mut rec = Recorder::create(path, noise, &ctx(), env.sim(), Path::new("bench")).unwrap();
    let Outcome::Done(_) = run_plan(&mut env, &mut behaviour, &p, Some(&mut rec as &mut dyn EpisodeObserver)).unwrap()
    else {
        panic!("the walk fell")
    };
    rec.finish().unwrap();
    t.elapsed().as_secs_f64()
}

fn convert_seconds(log: &Path, out: &Path, pelvis: &str) -> f64 {
    let text = std::fs::read_to_string(format!("{ROOT}/converters/cassie-ros2.toml")).unwrap();
    let (i, j) = (text.find("[topics.state]").unwrap(), text.find("[topics.command]").unwrap());
    let text = format!("{}{}", &text[..i], &text[j..]).replace("pelvis = \"log\" ", &format!("pelvis = \"{pelvis}\""));
    let recipe = ConvertRecipe::parse(Path::new("nostate.toml"), &text).unwrap();
    let opts = ConvertOptions {
        logs: vec![log.to_path_buf()],
        recipe,
        recipe_text: text,
        recipe_path: "nostate.toml".into(),
        out: out.to_path_buf(),
        assets: assets(),
        mode: WriteMode::Force,
        skip_bad: false,
        truth: None,
        reuse: Vec::new(),
    };
    let t = Instant::now();
    convert::convert(&opts, &Silent).unwrap();
    t.elapsed().as_secs_f64()
}

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    xs[xs.len() / 2]
}

fn main() {
    cassette::tune_allocator(); // as the CLI does
    let rounds: usize = std::env::var("ROUNDS").ok().and_then(|r| r.parse().ok()).unwrap_or(5);
    let tmp = tempfile::tempdir().unwrap();

    // The walk's sensor stream, as the filter on board receives it.
    let (mut env, mut behaviour) = apex();
    let p = plan(&env);
    let (sensors, _) = Sensors::new(&NoiseModel::default(), 1, 0, env.sim(), Path::new("bench")).unwrap();
    let mut cap = Capture { sensors, readings: vec![], start: None };
    let Outcome::Done(_) = run_plan(&mut env, &mut behaviour, &p, Some(&mut cap as &mut dyn EpisodeObserver)).unwrap()
    else {
        panic!("the walk fell")
    };
    cap.readings.sort_by_key(|(t, _)| *t);
    let (pos, quat) = cap.start.unwrap();
    let kin = cassette::estimate::Kinematics::load(&assets().join(cassette::assets::MODEL_DIR)).unwrap();
    let mut filter = OnboardInEkf::new(kin);

    let mut sim = cassette::sim::CassieSim::load(&assets().join(cassette::assets::MODEL_DIR)).unwrap();
    let steps = (SECONDS / sim.timestep()).round() as usize;
    let noisy = NoiseModel::default();
    let inekf = NoiseModel { state_estimate: StateEstimator::Inekf, ..NoiseModel::default() };
    let log = tmp.path().join("walk.mcap");
    let (mut t_filter, mut t_step, mut t_noisy, mut t_inekf, mut t_cf, mut t_conv) =
        (vec![], vec![], vec![], vec![], vec![], vec![]);
    for round in 0..rounds {
        let t = Instant::now();
        filter.initialise(pos, quat, [0.0; 3]);
        for (_, r) in &cap.readings {
            match r {
                Reading::Imu(t, g, a) => filter.imu(*t, *g, *a),
                Reading::Joints(t, enc) => filter.encoders(*t, enc),
            }
        }
        std::hint::black_box(filter.state());
        t_filter.push(t.elapsed().as_secs_f64());

        sim.reset_standing();
        let t = Instant::now();
        sim.step_raw(steps);
        t_step.push(t.elapsed().as_secs_f64());

        t_noisy.push(record(&noisy, &tmp.path().join(format!("noisy-{round}.mcap"))));
        t_inekf.push(record(&inekf, &log));
        t_cf.push(convert_seconds(&log, &tmp.path().join("cf"), "estimate"));
        t_conv.push(convert_seconds(&log, &tmp.path().join("inekf"), "inekf"));
    }
    let (f, s) = (median(t_filter), median(t_step));
    let imu = cap.readings.iter().filter(|(_, r)| matches!(r, Reading::Imu(..))).count();
    println!(
        "estimate/onboard/filter: {SECONDS:.0} s walk ({imu} IMU and {} encoder samples) in {:.3} s: {:.0}x real time (robot budget: 200x); {:.2}x raw mj_step's {:.3} s",
        cap.readings.len() - imu,
        f,
        SECONDS / f,
        f / s,
        s
    );
    let (n, i) = (median(t_noisy), median(t_inekf));
    println!(
        "estimate/onboard/log: the walk with its hardware-style log in {i:.2} s with inekf, {n:.2} s with noisy-truth: {:.1}% slower (budget 15%)",
        100.0 * (i / n - 1.0)
    );
    let (c, k) = (median(t_cf), median(t_conv));
    println!(
        "estimate/onboard/convert: the log without its state topic in {k:.2} s with pelvis = inekf, {c:.2} s with the complementary filter: {:.1}% slower",
        100.0 * (k / c - 1.0)
    );
    println!("medians of {rounds} rounds, the measurements taking turns");
}
