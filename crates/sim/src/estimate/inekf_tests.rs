//! The invariant EKF on synthetic walks whose truth is generated here: IMU and foot kinematics
//! exact, plus the noise the filter is told about.
use super::*;
use cassette_data::rng::Rng;

/// IMU (and truth) rate of the synthetic walks (Hz) and the kinematic correction's divisor.
const IMU_HZ: f64 = 1000.0;
const KIN_EVERY: usize = 5;
/// Foot measurement noise (m, per axis, IMU frame).
const FOOT_SIGMA: f64 = 2e-3;

fn noise() -> InEkfNoise {
    InEkfNoise { sample_dt: 1.0 / IMU_HZ, init_orientation: 0.03, init_velocity: 0.3, ..InEkfNoise::default() }
}

fn n3(rng: &mut Rng, s: f64) -> Vector3<f64> {
    Vector3::new(rng.normal_f64(), rng.normal_f64(), rng.normal_f64()) * s
}

/// Stance of each foot at `t`: 0.7 s strides, 0.4 s of stance each, so there is double support.
fn stance(t: f64) -> [bool; 2] {
    [t.rem_euclid(0.7) < 0.4, (t + 0.35).rem_euclid(0.7) < 0.4]
}

/// The true body rate (IMU frame) and desired world acceleration of a 1 m/s walk with sway.
fn inputs(t: f64) -> (Vector3<f64>, Vector3<f64>) {
    let w = 2.0 * std::f64::consts::PI * 1.4;
    let omega = Vector3::new(0.3 * (w * t).sin(), 0.2 * (w * t + 1.0).sin(), 0.1 * (0.5 * w * t).sin());
    // v_des = [1 + 0.1 sin wt, 0.05 sin(wt/2), 0.03 sin wt].
    let acc = Vector3::new(0.1 * w * (w * t).cos(), 0.025 * w * (0.5 * w * t).cos(), 0.03 * w * (w * t).cos());
    (omega, acc)
}

/// One synthetic run's truth and filter, stepped together.
struct Run {
    rng: Rng,
    t: f64,
    step: usize,
    r: Matrix3<f64>,
    v: Vector3<f64>,
    p: Vector3<f64>,
    feet: [Option<Vector3<f64>>; 2],
    bg: Vector3<f64>,
    ba: Vector3<f64>,
    f: InEkf,
}

impl Run {
    /// The filter starts at (I, [1, 0, 0], 0); the truth at exp(ξ₀) of that, ξ₀ ~ N(0, P₀).
    fn new(seed: u64) -> Run {
        let mut rng = Rng::new(seed);
        let nz = noise();
        let mut f = InEkf::new(nz.clone());
        f.set_state(Matrix3::identity(), Vector3::new(1.0, 0.0, 0.0), Vector3::zeros());
        let (phi, xv, xp) =
            (n3(&mut rng, nz.init_orientation), n3(&mut rng, nz.init_velocity), n3(&mut rng, nz.init_position));
        let (rot, jl) = (gamma(0, &phi), gamma(1, &phi));
        let (bg, ba) = (n3(&mut rng, nz.init_gyro_bias), n3(&mut rng, nz.init_accel_bias));
        Run { rng, t: 0.0, step: 0, r: rot, v: rot * f.velocity() + jl * xv, p: jl * xp, feet: [None; 2], bg, ba, f }
    }

    /// One IMU interval; `imu` turns the true (gyro, accel) into what the filter receives.
    fn advance(&mut self, imu: impl FnOnce(&mut Rng, [f64; 3], [f64; 3]) -> Option<([f64; 3], [f64; 3], f64)>) {
        let dt = 1.0 / IMU_HZ;
        let (omega, acc) = inputs(self.t);
        let spec = self.r.transpose() * (acc - GRAVITY);
        let nz = self.f.noise.clone();
        let gyro = omega + self.bg + n3(&mut self.rng, nz.gyro);
        let accel = spec + self.ba + n3(&mut self.rng, nz.accel);
        (self.r, self.v, self.p) = integrate(&self.r, &self.v, &self.p, &omega, &spec, dt);
        self.t += dt;
        self.step += 1;
        if let Some((g, a, dt)) = imu(&mut self.rng, gyro.into(), accel.into()) {
            self.f.propagate(g, a, dt);
        }
        let st = stance(self.t);
        for k in 0..2 {
            self.feet[k] = match (st[k], self.feet[k]) {
                (false, _) => None,
                (true, None) => Some(self.p + self.r * Vector3::new(0.0, if k == 0 { 0.12 } else { -0.12 }, -0.85)),
                (true, Some(d)) => Some(d + n3(&mut self.rng, nz.slip * dt.sqrt())),
            };
        }
        if self.step.is_multiple_of(KIN_EVERY) {
            let cov = Matrix3::identity() * FOOT_SIGMA.powi(2);
            let meas: Vec<_> = (0..2)
                .map(|k| match self.feet[k] {
                    Some(d) => (k, true, self.r.transpose() * (d - self.p) + n3(&mut self.rng, FOOT_SIGMA), cov),
                    None => (k, false, Vector3::zeros(), cov),
                })
                .collect();
            self.f.correct(&meas, None);
        }
    }

    fn exact(&mut self) {
        self.advance(|_, g, a| Some((g, a, 1.0 / IMU_HZ)));
    }

    /// |Rᵀv − R̄ᵀv̄|: the velocity in the IMU frame, which unobservable yaw does not enter.
    fn body_velocity_error(&self) -> f64 {
        (self.r.transpose() * self.v - self.f.rotation().transpose() * self.f.velocity()).norm()
    }

    /// NEES of the velocity and of roll/pitch.
    fn nees(&self) -> (f64, f64) {
        self.f.nees(&self.r, &self.v)
    }
}

#[test]
fn velocity_error_stays_small_on_a_noisy_walk() {
    let mut run = Run::new(7);
    let (mut sq, mut n, mut worst) = (0.0, 0, 0.0f64);
    while run.t < 6.0 {
        run.exact();
        if run.t > 1.0 {
            let e = run.body_velocity_error();
            sq += e * e;
            n += 1;
            worst = worst.max(e);
        }
    }
    let rms = (sq / n as f64).sqrt();
    // Roll and pitch rate biases are observable (through gravity); the yaw rate bias is not.
    let (bg, _) = run.f.biases();
    let tilt_bias = (bg - run.bg).xy().norm();
    eprintln!(
        "inekf synthetic walk: body velocity RMS error {rms:.4} m/s, worst {worst:.4} m/s, roll/pitch gyro bias error {tilt_bias:.2e} rad/s"
    );
    assert!(rms < 0.03 && worst < 0.08, "velocity RMS {rms}, worst {worst}");
    assert!(tilt_bias < 1e-3, "gyro bias {bg:?} vs {:?}", run.bg);
    assert_eq!(run.f.counts, InEkfCounts::default());
}

#[test]
fn nees_of_velocity_and_tilt_lies_in_the_chi_square_band() {
    const RUNS: usize = 60;
    const CHECKS: usize = 20;
    // Every 0.1 s over 2 s (the first check after the first landing and correction).
    let mut anees = vec![(0.0, 0.0); CHECKS];
    for seed in 0..RUNS {
        let mut run = Run::new(1000 + seed as u64);
        for slot in anees.iter_mut() {
            for _ in 0..(0.1 * IMU_HZ) as usize {
                run.exact();
            }
            let (nv, nt) = run.nees();
            slot.0 += nv / RUNS as f64;
            slot.1 += nt / RUNS as f64;
        }
    }
    super::assert_consistent("inekf", &anees, RUNS);
}

#[test]
fn non_finite_samples_and_gaps_are_carried_over_and_counted() {
    let mut run = Run::new(11);
    let (mut nan, mut gaps) = (0u64, 0u64);
    let mut held = 0.0;
    while run.t < 4.0 {
        let step = run.step;
        // Every 0.5 s: 10 samples of NaN; every 1.3 s: 40 ms without any sample.
        let is_gap = step % 1300 >= 600 && step % 1300 < 640;
        let is_nan = !is_gap && step % 500 >= 100 && step % 500 < 110;
        nan += u64::from(is_nan);
        gaps += u64::from(step % 1300 == 640);
        run.advance(|_, g, a| {
            let dt = 1.0 / IMU_HZ + std::mem::take(&mut held);
            if is_gap {
                held = dt;
                return None;
            }
            Some(if is_nan { ([f64::NAN, g[1], g[2]], a, dt) } else { (g, a, dt) })
        });
    }
    let c = run.f.counts;
    assert_eq!((c.non_finite_samples, c.gaps, c.covariance_resets), (nan, gaps, 0), "{c:?}");
    assert!(nan > 0 && gaps > 0);
    let e = run.body_velocity_error();
    assert!(e < 0.05, "velocity error {e} after gaps");
    assert!(run.f.covariance().iter().all(|x| x.is_finite()));
    // A NaN foot position is skipped and counted, never used.
    let cov = Matrix3::identity() * 1e-6;
    run.f.correct(&[(0, true, Vector3::new(f64::NAN, 0.0, -0.8), cov), (1, false, Vector3::zeros(), cov)], None);
    assert_eq!(run.f.counts.non_finite_kinematics, 1);
    // A correction whose foot and velocity both hold NaN counts once.
    let nan = Vector3::new(f64::NAN, 0.0, 0.0);
    run.f.correct(&[(0, true, nan, cov)], Some((nan, cov)));
    assert_eq!(run.f.counts.non_finite_kinematics, 2);
    assert!(run.f.velocity().iter().all(|x| x.is_finite()));
}

#[test]
fn a_covariance_that_is_not_positive_definite_is_reset_and_counted() {
    let mut run = Run::new(3);
    while run.t < 1.0 {
        run.exact();
    }
    let n = run.f.covariance().nrows();
    let initial = run.f.initial_covariance();
    let mut bad = run.f.covariance().clone();
    bad[(4, 4)] = -1.0;
    run.f.set_covariance(bad);
    assert_eq!(run.f.counts.covariance_resets, 1);
    assert_eq!(run.f.covariance(), &initial);
    assert_eq!(run.f.covariance().nrows(), n);
    let mut nan = initial.clone();
    nan[(0, 1)] = f64::NAN;
    run.f.set_covariance(nan);
    assert_eq!(run.f.counts.covariance_resets, 2);
    // The filter recovers: velocity is observable again within a second.
    while run.t < 3.0 {
        run.exact();
    }
    let e = run.body_velocity_error();
    assert!(e < 0.05, "velocity error {e} after the reset");
    assert_eq!(run.f.counts.covariance_resets, 2);
}

#[test]
fn a_foot_that_never_lifts_drifts_only_as_its_slip_noise_allows() {
    // Standing still for 60 s on both feet: exact IMU at rest, exact kinematics plus noise.
    let mut rng = Rng::new(5);
    let nz = noise();
    let mut f = InEkf::new(nz.clone());
    let dt = 1.0 / IMU_HZ;
    let feet = [Vector3::new(0.0, 0.12, -0.85), Vector3::new(0.0, -0.12, -0.85)];
    let cov = Matrix3::identity() * FOOT_SIGMA.powi(2);
    let seconds = 60.0;
    let mut d0 = None;
    let mut p0 = None;
    for step in 0..(seconds * IMU_HZ) as usize {
        f.propagate([0.0; 3], (-GRAVITY).into(), dt);
        if step % KIN_EVERY == 0 {
            let meas: Vec<_> = (0..2).map(|k| (k, true, feet[k] + n3(&mut rng, FOOT_SIGMA), cov)).collect();
            f.correct(&meas, None);
        }
        if d0.is_none() {
            d0 = f.contact(0);
            p0 = f.contact_index(0).map(|i| f.covariance()[(i, i)]);
        }
    }
    let (d0, p0) = (d0.unwrap(), p0.unwrap());
    let drift = (f.contact(0).unwrap() - d0).norm();
    let i = f.contact_index(0).unwrap();
    let var = f.covariance()[(i, i)];
    let walk = nz.slip.powi(2) * seconds;
    eprintln!(
        "inekf standing {seconds} s: contact drift {drift:.4} m, its variance {var:.2e} m² (slip allows {walk:.2e})"
    );
    assert!(drift < 5.0 * walk.sqrt(), "contact drift {drift} m");
    assert!(var <= p0 + walk * 1.01, "contact variance {var} grew past its slip noise {walk}");
    assert!(f.velocity().norm() < 0.01, "velocity {}", f.velocity());
    assert_eq!(f.counts, InEkfCounts::default());
}

#[test]
fn the_lie_group_helpers_agree_with_their_definitions() {
    let w = Vector3::new(0.3, -0.2, 0.5);
    let r = exp_so3(&w);
    assert!((log_so3(&r) - w).norm() < 1e-12);
    assert!((r.transpose() * r - Matrix3::identity()).norm() < 1e-12);
    // Γ₁ and Γ₂ against their series.
    let k = skew(&w);
    let mut series = [Matrix3::zeros(), Matrix3::zeros()];
    let mut term = Matrix3::identity();
    for n in 0..30 {
        let f = |m: usize| (1..=n + m).map(|x| x as f64).product::<f64>();
        series[0] += term / f(1);
        series[1] += term / f(2);
        term *= k;
    }
    assert!((gamma(1, &w) - series[0]).norm() < 1e-12);
    assert!((gamma(2, &w) - series[1]).norm() < 1e-12);
    assert!((gamma(1, &(w * 1e-7)) - Matrix3::identity()).norm() < 1e-6);
    // All three against their series, at the IMU's small angles too, either side of where the
    // closed forms give way to the series (|x| = 0.01).
    for x in [w, w * 0.0165, w * 0.016, w * 1e-3, w * 1e-6] {
        let (g, k) = (gammas(&x), skew(&x));
        for m in 0..3 {
            let (mut series, mut term) = (Matrix3::zeros(), Matrix3::identity());
            for n in 0..30 {
                series += term / (1..=n + m).map(|x| x as f64).product::<f64>();
                term *= k;
            }
            assert!((g[m] - series).norm() < 1e-14, "Γ{m} at |w| = {}", x.norm());
        }
    }
}

#[test]
fn the_closed_form_propagation_is_the_dense_series() {
    // A filter in double support (two contact points: the largest state), mid-walk.
    let mut run = Run::new(5);
    while run.f.contacts.len() < 2 {
        run.exact();
    }
    let f = &run.f;
    let (r, v, p, dt) = (f.rotation(), f.velocity() + Vector3::new(0.1, -0.2, 0.05), f.position(), 0.01);
    let (n, b) = (f.dim(), f.bias_index());
    // A of (29), Φ by its series, Ad_X̄ (31) and Q, all dense.
    let mut a = DMatrix::<f64>::zeros(n, n);
    let set = |m: &mut DMatrix<f64>, i: usize, j: usize, x: &Matrix3<f64>| m.fixed_view_mut::<3, 3>(i, j).copy_from(x);
    set(&mut a, 3, 0, &skew(&GRAVITY));
    set(&mut a, 6, 3, &Matrix3::identity());
    set(&mut a, 0, b, &-r);
    set(&mut a, 3, b, &(-skew(&v) * r));
    set(&mut a, 6, b, &(-skew(&p) * r));
    set(&mut a, 3, b + 3, &-r);
    let mut adj = DMatrix::<f64>::identity(n, n);
    for (i, x) in [(0, None), (3, Some(v)), (6, Some(p))] {
        set(&mut adj, i, i, &r);
        if let Some(x) = x {
            set(&mut adj, i, 0, &(skew(&x) * r));
        }
    }
    for (k, (_, d)) in f.contacts.iter().enumerate() {
        let i = 9 + 3 * k;
        set(&mut a, i, b, &(-skew(d) * r));
        set(&mut adj, i, i, &r);
        set(&mut adj, i, 0, &(skew(d) * r));
    }
    let ad = &a * dt;
    assert!((&ad * &ad * &ad * &ad).amax() < 1e-300, "A is nilpotent");
    let phi = DMatrix::identity(n, n) + &ad + &ad * &ad * 0.5 + &ad * &ad * &ad / 6.0;
    assert!((f.transition(&r, &v, &p, dt) - &phi).amax() < 1e-15);
    let nz = &f.noise;
    let mut q = vec![nz.gyro.powi(2) * nz.sample_dt; 3];
    q.extend([nz.accel.powi(2) * nz.sample_dt; 3]);
    q.extend([0.0; 3]);
    q.extend([nz.slip.powi(2); 6]);
    q.extend([nz.gyro_bias_walk.powi(2); 3]);
    q.extend([nz.accel_bias_walk.powi(2); 3]);
    let q = DMatrix::from_diagonal(&DVector::from_vec(q));
    let want = &phi * f.covariance() * phi.transpose() + &phi * &adj * q * adj.transpose() * phi.transpose() * dt;
    let mut g = run.f.clone();
    g.propagate_covariance(&r, &v, &p, dt);
    let err = (g.covariance() - &want).amax() / want.amax();
    assert!(err < 1e-13, "closed form against the dense series: relative error {err:e}");
}
