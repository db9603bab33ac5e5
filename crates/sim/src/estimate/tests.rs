//! The estimators against the simulator's truth on an apex walk (noise-free encoders and an ideal
//! IMU: the true mean acceleration over each step). The figures go to stderr for the report.
use super::*;
use crate::policy::control::ControlSpec;
use crate::sim::cassie::{ACTION_OFFSET, MOTOR_QPOS, MOTOR_QVEL, SPRING_QPOS, SPRING_QVEL};
use crate::sim::test_sim;

fn assets() -> std::path::PathBuf {
    std::env::var_os("CASSETTE_ASSETS")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/assets").into())
}

pub(crate) fn pearson(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let cov: f64 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = a.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = b.iter().map(|y| (y - mb).powi(2)).sum();
    cov / (va * vb).sqrt()
}

#[derive(Default)]
struct Series {
    force: (Vec<f64>, Vec<f64>),
    foot_speed: (Vec<f64>, Vec<f64>),
    vx: (Vec<f64>, Vec<f64>),
    vy: (Vec<f64>, Vec<f64>),
    height: (Vec<f64>, Vec<f64>),
    stance_agree: (usize, usize),
}

/// Walks `seconds` at `speed` and records estimate vs truth after a 1 s settle.
fn walk(speed: f64, seconds: f64, with_pelvis: bool) -> Series {
    walk_with(speed, seconds, with_pelvis, PelvisFilter::Complementary)
}

fn walk_with(speed: f64, seconds: f64, with_pelvis: bool, filter: PelvisFilter) -> Series {
    let mut sim = test_sim();
    let c = ControlSpec::apex();
    let mut policy = crate::policy::load_policy(assets().join(crate::assets::APEX_POLICY)).unwrap();
    let mut est = Estimator::load(&assets().join(crate::assets::MODEL_DIR)).unwrap().with_pelvis_filter(filter);
    let dt = sim.timestep() * c.sim_steps as f64;
    let mut ctx = ObsContext::new(c.phase_period, dt);
    ctx.speed = speed;
    let (mut obs, mut act) = (vec![0f32; 49], vec![0f32; 10]);
    let mut s = Series::default();
    let mut prev_v = [0.0; 3];
    for t in 0..(seconds / dt) as usize {
        c.layout.observe(&sim, &mut ctx, &mut obs);
        policy.act(&obs, &mut act);
        let target: [f64; 10] = std::array::from_fn(|i| act[i] as f64 + ACTION_OFFSET[i]);
        sim.step_pd(&target, &c.kp, &c.kd, c.sim_steps);
        ctx.phase = c.advance_phase(ctx.phase, 2.0);
        sim.forward();
        let (q, v) = (sim.qpos().to_vec(), sim.qvel().to_vec());
        let m = Measurement {
            encoders: Encoders {
                motor_pos: MOTOR_QPOS.map(|i| q[i]),
                motor_vel: MOTOR_QVEL.map(|i| v[i]),
                spring_pos: SPRING_QPOS.map(|i| q[i]),
                spring_vel: SPRING_QVEL.map(|i| v[i]),
            },
            orientation: [q[3], q[4], q[5], q[6]],
            angular_velocity: [v[3], v[4], v[5]],
            mean_acc_world: [0, 1, 2].map(|a| (v[a] - prev_v[a]) / dt),
            dt,
            pelvis: with_pelvis
                .then(|| PelvisState { position: [q[0], q[1], q[2]], velocity_world: [v[0], v[1], v[2]] }),
        };
        prev_v = [v[0], v[1], v[2]];
        let e = est.estimate(&m);
        if t as f64 * dt < 1.0 {
            continue;
        }
        let truth = sim.feet();
        for side in 0..2 {
            s.force.0.push(e.feet[side].force.magnitude);
            s.force.1.push(truth[side].force);
            let sp = |x: [f64; 3]| x.iter().map(|a| a * a).sum::<f64>().sqrt();
            s.foot_speed.0.push(sp(e.feet[side].velocity));
            s.foot_speed.1.push(sp(truth[side].velocity));
            s.stance_agree.0 += usize::from(e.feet[side].stance == (truth[side].force > 100.0));
            s.stance_agree.1 += 1;
        }
        s.vx.0.push(e.qvel[0]);
        s.vx.1.push(v[0]);
        s.vy.0.push(e.qvel[1]);
        s.vy.1.push(v[1]);
        s.height.0.push(e.qpos[2]);
        s.height.1.push(q[2]);
    }
    s
}

fn mae(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).sum::<f64>() / a.len() as f64
}

#[test]
fn force_and_foot_velocity_track_the_simulator() {
    let s = walk(1.0, 4.0, true);
    let (rf, rv) = (pearson(&s.force.0, &s.force.1), pearson(&s.foot_speed.0, &s.foot_speed.1));
    let agree = s.stance_agree.0 as f64 / s.stance_agree.1 as f64;
    eprintln!(
        "estimator vs truth (1 m/s): foot force r = {rf:.3} (MAE {:.1} N), foot speed r = {rv:.3} (MAE {:.3} m/s), stance agreement {:.1}%",
        mae(&s.force.0, &s.force.1),
        mae(&s.foot_speed.0, &s.foot_speed.1),
        100.0 * agree
    );
    assert!(rf > 0.85, "foot force correlation {rf}");
    assert!(rv > 0.99, "foot speed correlation {rv}");
    assert!(agree > 0.85, "stance agreement {agree}");
}

#[test]
fn pelvis_velocity_without_a_state_estimate_tracks_the_simulator() {
    let s = walk(1.5, 4.0, false);
    let (rx, mx) = (pearson(&s.vx.0, &s.vx.1), mae(&s.vx.0, &s.vx.1));
    let my = mae(&s.vy.0, &s.vy.1);
    let mh = mae(&s.height.0, &s.height.1);
    eprintln!(
        "pelvis estimator vs truth (1.5 m/s): vx r = {rx:.3} MAE {mx:.3} m/s, vy MAE {my:.3} m/s, height MAE {mh:.3} m"
    );
    assert!(rx > 0.7 && mx < 0.15, "vx r {rx} MAE {mx}");
    assert!(my < 0.15, "vy MAE {my}");
    assert!(mh < 0.05, "height MAE {mh}");
}

#[test]
fn the_invariant_ekf_tracks_the_simulator_without_a_state_estimate() {
    let s = walk_with(1.5, 4.0, false, PelvisFilter::InEkf);
    let (rx, mx) = (pearson(&s.vx.0, &s.vx.1), mae(&s.vx.0, &s.vx.1));
    let my = mae(&s.vy.0, &s.vy.1);
    eprintln!("invariant EKF vs truth (1.5 m/s): vx r = {rx:.3} MAE {mx:.3} m/s, vy MAE {my:.3} m/s");
    // Measured: r 0.75, MAE 0.054 m/s (the complementary filter: r 0.83, MAE 0.081 m/s).
    assert!(rx > 0.7 && mx < 0.07, "vx r {rx} MAE {mx}");
    assert!(my < 0.1, "vy MAE {my}");
}
