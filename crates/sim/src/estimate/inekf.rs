//! Contact-aided invariant EKF (Hartley, Ghaffari, Eustice, Grizzle, IJRR 2020; "(n)" below is
//! that paper's equation n as numbered in arXiv 1904.09251), right-invariant form with IMU biases
//! alongside the group state ("imperfect IEKF", paper §5).
//!
//! State X ∈ SE_{2+K}(3): orientation R (IMU → world), velocity v, position p (world) and one
//! world point d_k per foot in stance. Error ξ with X_true = exp(ξ) X̄, ordered
//! [φ, v, p, d_1..d_K, b_g, b_a] (3 each); the bias error is b_true − b̄.
//!
//! - Propagation (IMU): exact integration of (24) for inputs held over dt (SO(3) exponential,
//!   left Jacobians Γ₁, Γ₂), covariance through Φ = exp(A dt) of the error dynamics (29) (exact:
//!   A is nilpotent, A⁴ = 0) and the discrete noise Φ Ad_X̄ Q Ad_X̄ᵀ Φᵀ dt (36).
//! - Correction (leg kinematics): Y = X⁻¹ b + V (40), innovation z = R̄ s − (d̄_k − p̄),
//!   H = [0 0 −I … I …] (41), noise R̄ J Σ_enc Jᵀ R̄ᵀ (42), X ← exp(K z) X̄, Joseph-form P.
//! - Contacts: on landing d_k = p + R s is appended, its error ξ_d = ξ_p + R̄ n (the augmentation
//!   of §6.3); on lift-off its rows and columns are dropped (marginalised).
//!
//! Yaw and horizontal position are unobservable; roll, pitch, velocity and biases are observable.
//!
//! Bad input: a sample with NaN or an infinity is never integrated — its interval is carried to
//! the next finite sample and counted; an interval longer than `max_step` is counted as a gap.
//! A covariance that is not finite, symmetric and positive definite after a step is reset to
//! the initial one (counted).
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

/// Gravity in the world frame (m/s²).
pub const GRAVITY: Vector3<f64> = Vector3::new(0.0, 0.0, -9.81);

/// Noise of the filter (standard deviations; continuous-time densities are σ²·`sample_dt`).
///
/// Defaults follow the hardware-log sensor model (`crates/sim/src/hwlog/noise.rs`): gyro white noise
/// 5e-4 rad/s and accelerometer 1e-2 m/s² per 2 kHz sample, per-episode biases of 2e-3 rad/s and
/// 2e-2 m/s² (the initial bias uncertainty), shin/tarsus encoders 2e-4 rad, encoder rates 1e-2
/// (motors) and 5e-2 rad/s (shin/tarsus).
#[derive(Debug, Clone, PartialEq)]
pub struct InEkfNoise {
    /// Gyro white noise per sample (rad/s).
    pub gyro: f64,
    /// Accelerometer white noise per sample (m/s²).
    pub accel: f64,
    /// Sample interval the two above are quoted at (s).
    pub sample_dt: f64,
    /// Bias random walks (rad/s/√s, m/s²/√s).
    pub gyro_bias_walk: f64,
    pub accel_bias_walk: f64,
    /// Contact point slip, a velocity random walk of each d_k (m/s/√s... as a density, m/√s).
    pub slip: f64,
    /// Joint encoder noise (rad), mapped to the foot through the leg Jacobian.
    pub encoder: f64,
    /// Encoder-rate white noise per sample (rad/s), the motors' and the shin/tarsus joints',
    /// mapped to a stance leg's velocity through its Jacobian.
    pub motor_rate: f64,
    pub joint_rate: f64,
    /// Floor on the kinematic measurement noise per axis (m): the model's own error.
    pub kinematic_floor: f64,
    /// Initial standard deviations: orientation (rad), velocity (m/s), position (m), gyro bias
    /// (rad/s), accelerometer bias (m/s²).
    pub init_orientation: f64,
    pub init_velocity: f64,
    pub init_position: f64,
    pub init_gyro_bias: f64,
    pub init_accel_bias: f64,
}

impl Default for InEkfNoise {
    fn default() -> Self {
        InEkfNoise {
            gyro: 5e-4,
            accel: 1e-2,
            sample_dt: 1.0 / 2000.0,
            gyro_bias_walk: 1e-5,
            accel_bias_walk: 1e-4,
            slip: 0.01,
            encoder: 2e-4,
            motor_rate: 1e-2,
            joint_rate: 5e-2,
            kinematic_floor: 1e-3,
            init_orientation: 0.05,
            init_velocity: 0.5,
            init_position: 0.01,
            init_gyro_bias: 2e-3,
            init_accel_bias: 2e-2,
        }
    }
}

/// What went wrong on the way, for the report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct InEkfCounts {
    /// IMU samples with NaN or an infinity (not integrated).
    pub non_finite_samples: u64,
    /// Propagation intervals longer than `max_step` (integrated in one step).
    pub gaps: u64,
    /// Covariance resets after it lost positive definiteness.
    pub covariance_resets: u64,
    /// Corrections with NaN in a foot's or the legs' velocity measurement (that part skipped),
    /// one per correction however many of its parts had NaN.
    pub non_finite_kinematics: u64,
}

impl InEkfCounts {
    /// Nothing to report.
    pub fn is_clean(&self) -> bool {
        *self == InEkfCounts::default()
    }

    pub fn add(&mut self, other: &InEkfCounts) {
        self.non_finite_samples += other.non_finite_samples;
        self.gaps += other.gaps;
        self.covariance_resets += other.covariance_resets;
        self.non_finite_kinematics += other.non_finite_kinematics;
    }
}

/// What happened, the counts that are not zero ("3 gaps in the IMU stream, 1 covariance reset").
impl std::fmt::Display for InEkfCounts {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let parts: Vec<String> = [
            (self.non_finite_samples, "IMU samples with NaN carried over"),
            (self.gaps, "gaps in the IMU stream"),
            (self.covariance_resets, "covariance resets"),
            (self.non_finite_kinematics, "kinematic corrections with NaN skipped"),
        ]
        .iter()
        .filter(|(n, _)| *n > 0)
        .map(|(n, what)| format!("{n} {what}"))
        .collect();
        write!(f, "{}", parts.join(", "))
    }
}

/// The filter. `feet` contact slots map a caller's foot index to a column of the state.
#[derive(Debug, Clone)]
pub struct InEkf {
    pub noise: InEkfNoise,
    /// Intervals longer than this (s) are counted as gaps.
    pub max_step: f64,
    r: Matrix3<f64>,
    v: Vector3<f64>,
    p: Vector3<f64>,
    /// (foot id, d) per foot in stance, in state order.
    contacts: Vec<(usize, Vector3<f64>)>,
    bg: Vector3<f64>,
    ba: Vector3<f64>,
    cov: DMatrix<f64>,
    /// Time not yet integrated (after non-finite samples).
    pending_dt: f64,
    /// [`InEkf::propagate_mean`]: the state the covariance was last brought to, and the time
    /// since, not yet propagated into it.
    cov_behind: Option<(Matrix3<f64>, Vector3<f64>, Vector3<f64>, f64)>,
    pub counts: InEkfCounts,
}

/// The rotation matrix of a w-first quaternion (normalised first).
pub fn rotation(q: [f64; 4]) -> Matrix3<f64> {
    nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]))
        .to_rotation_matrix()
        .into_inner()
}

/// u× (the cross-product matrix).
pub fn skew(u: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -u.z, u.y, u.z, 0.0, -u.x, -u.y, u.x, 0.0)
}

/// SO(3) exponential (Rodrigues).
pub fn exp_so3(w: &Vector3<f64>) -> Matrix3<f64> {
    let t = w.norm();
    let k = skew(w);
    if t < 1e-8 {
        return Matrix3::identity() + k + 0.5 * k * k;
    }
    Matrix3::identity() + (t.sin() / t) * k + ((1.0 - t.cos()) / (t * t)) * k * k
}

/// SO(3) logarithm (the rotation vector).
pub fn log_so3(r: &Matrix3<f64>) -> Vector3<f64> {
    let c = ((r.trace() - 1.0) / 2.0).clamp(-1.0, 1.0);
    let t = c.acos();
    let w = Vector3::new(r[(2, 1)] - r[(1, 2)], r[(0, 2)] - r[(2, 0)], r[(1, 0)] - r[(0, 1)]);
    if t < 1e-8 { 0.5 * w } else { w * (t / (2.0 * t.sin())) }
}

/// Γ_m(w) = Σ_n (w×)ⁿ / (n + m)! for m = 0, 1, 2: Γ₀ = exp, Γ₁ the left Jacobian, Γ₂ its
/// integral (paper (25)).
pub fn gamma(m: usize, w: &Vector3<f64>) -> Matrix3<f64> {
    gammas(w)[m]
}

/// Γ₀, Γ₁ and Γ₂ of one w, sharing its norm, sine, cosine and (w×)² (the IMU-rate hot path).
pub fn gammas(w: &Vector3<f64>) -> [Matrix3<f64>; 3] {
    let t = w.norm();
    let (k, i) = (skew(w), Matrix3::identity());
    let kk = k * k;
    if t < 1e-2 {
        // The IMU's angles (~1e-3 rad a sample): the coefficients' series to t⁶, whose next
        // terms are below 1e-21, with no sine or cosine; the closed forms lose digits here.
        let t2 = t * t;
        let series = |c: [f64; 4]| c[0] + t2 * (c[1] + t2 * (c[2] + t2 * c[3]));
        let a0 = series([1.0, -1.0 / 6.0, 1.0 / 120.0, -1.0 / 5040.0]);
        let b0 = series([0.5, -1.0 / 24.0, 1.0 / 720.0, -1.0 / 40320.0]);
        let b1 = series([1.0 / 6.0, -1.0 / 120.0, 1.0 / 5040.0, -1.0 / 362880.0]);
        let b2 = series([1.0 / 24.0, -1.0 / 720.0, 1.0 / 40320.0, -1.0 / 3628800.0]);
        return [i + a0 * k + b0 * kk, i + b0 * k + b1 * kk, 0.5 * i + b1 * k + b2 * kk];
    }
    // 1 − cos t = 2 sin²(t/2) and t² + 2 cos t − 2 = (t − 2 sin(t/2))(t + 2 sin(t/2)): at the IMU's
    // angles (~1e-3 rad) the plain forms cancel to a few digits (Γ₂'s last term by several %).
    let (s, h, t2) = (t.sin(), 2.0 * (0.5 * t).sin(), t * t);
    let (a, b) = (0.5 * h * h / t2, (t - s) / (t2 * t));
    [i + (s / t) * k + a * kk, i + a * k + b * kk, 0.5 * i + b * k + ((t - h) * (t + h) / (2.0 * t2 * t2)) * kk]
}

/// (24) integrated exactly for a constant unbiased rate ω and specific force a over dt:
/// R⁺ = R Γ₀(ω dt), v⁺ = v + R Γ₁(ω dt) a dt + g dt, p⁺ = p + v dt + R Γ₂(ω dt) a dt² + ½ g dt².
pub fn integrate(
    r: &Matrix3<f64>,
    v: &Vector3<f64>,
    p: &Vector3<f64>,
    w: &Vector3<f64>,
    a: &Vector3<f64>,
    dt: f64,
) -> (Matrix3<f64>, Vector3<f64>, Vector3<f64>) {
    let [g0, g1, g2] = gammas(&(w * dt));
    let r1 = r * g0;
    let v1 = v + r * g1 * a * dt + GRAVITY * dt;
    let p1 = p + v * dt + r * g2 * a * dt * dt + 0.5 * GRAVITY * dt * dt;
    (r1, v1, p1)
}

fn v3(x: &DVector<f64>, at: usize) -> Vector3<f64> {
    Vector3::new(x[at], x[at + 1], x[at + 2])
}

impl InEkf {
    /// A filter at rest at the origin, level (R = I), with no contact and zero biases.
    pub fn new(noise: InEkfNoise) -> InEkf {
        let mut f = InEkf {
            noise,
            max_step: 0.02,
            r: Matrix3::identity(),
            v: Vector3::zeros(),
            p: Vector3::zeros(),
            contacts: Vec::new(),
            bg: Vector3::zeros(),
            ba: Vector3::zeros(),
            cov: DMatrix::zeros(15, 15),
            pending_dt: 0.0,
            cov_behind: None,
            counts: InEkfCounts::default(),
        };
        f.cov = f.initial_covariance();
        f
    }

    /// Sets the pose and velocity (contacts are dropped; the covariance is the initial one).
    pub fn set_state(&mut self, r: Matrix3<f64>, v: Vector3<f64>, p: Vector3<f64>) {
        (self.r, self.v, self.p) = (r, v, p);
        self.cov_behind = None;
        self.contacts.clear();
        self.cov = self.initial_covariance();
    }

    pub fn rotation(&self) -> Matrix3<f64> {
        self.r
    }
    pub fn velocity(&self) -> Vector3<f64> {
        self.v
    }
    pub fn position(&self) -> Vector3<f64> {
        self.p
    }
    pub fn biases(&self) -> (Vector3<f64>, Vector3<f64>) {
        (self.bg, self.ba)
    }
    /// The covariance as of the last correction or flush.
    pub fn covariance(&self) -> &DMatrix<f64> {
        &self.cov
    }
    /// The contact point of a foot in stance.
    pub fn contact(&self, foot: usize) -> Option<Vector3<f64>> {
        self.contacts.iter().find(|c| c.0 == foot).map(|c| c.1)
    }
    /// The state index of a foot's contact point.
    pub fn contact_index(&self, foot: usize) -> Option<usize> {
        self.contacts.iter().position(|c| c.0 == foot).map(|k| 9 + 3 * k)
    }
    fn dim(&self) -> usize {
        15 + 3 * self.contacts.len()
    }
    fn bias_index(&self) -> usize {
        9 + 3 * self.contacts.len()
    }

    /// P₀ for the current contacts: diagonal; a contact starts as certain as the position.
    fn initial_covariance(&self) -> DMatrix<f64> {
        let n = &self.noise;
        let mut d = vec![n.init_orientation.powi(2); 3];
        d.extend([n.init_velocity.powi(2); 3]);
        d.extend([n.init_position.powi(2); 3]);
        d.extend(std::iter::repeat_n(n.init_position.powi(2), 3 * self.contacts.len()));
        d.extend([n.init_gyro_bias.powi(2); 3]);
        d.extend([n.init_accel_bias.powi(2); 3]);
        DMatrix::from_diagonal(&DVector::from_vec(d))
    }

    /// Propagates over `dt` seconds with the gyro ω̃ (rad/s) and accelerometer specific force ã
    /// (m/s²), both in the IMU frame, held over the interval.
    pub fn propagate(&mut self, gyro: [f64; 3], accel: [f64; 3], dt: f64) {
        self.propagate_mean(gyro, accel, dt);
        self.flush_covariance();
    }

    /// [`InEkf::propagate`] of the state only: the covariance follows over the whole interval
    /// at the next correction (or [`InEkf::flush_covariance`]), with Φ of the state the interval
    /// began at. At the IMU rate between corrections a few ms apart this saves one n×n
    /// propagation per sample.
    pub fn propagate_mean(&mut self, gyro: [f64; 3], accel: [f64; 3], dt: f64) {
        if !(dt.is_finite() && dt > 0.0) {
            return;
        }
        if !gyro.iter().chain(&accel).all(|x| x.is_finite()) {
            self.counts.non_finite_samples += 1;
            self.pending_dt += dt;
            return;
        }
        let dt = dt + std::mem::take(&mut self.pending_dt);
        if dt > self.max_step {
            self.counts.gaps += 1;
        }
        let w = Vector3::from(gyro) - self.bg;
        let a = Vector3::from(accel) - self.ba;
        let (r0, v0, p0) = (self.r, self.v, self.p);
        (self.r, self.v, self.p) = integrate(&r0, &v0, &p0, &w, &a, dt);
        match &mut self.cov_behind {
            Some(behind) => behind.3 += dt,
            None => self.cov_behind = Some((r0, v0, p0, dt)),
        }
    }

    /// Brings the covariance up to the state (after [`InEkf::propagate_mean`]).
    pub fn flush_covariance(&mut self) {
        if self.catch_up() {
            self.check_covariance();
        }
    }

    /// The deferred propagation, unchecked (a correction checks once, after its update);
    /// whether there was one.
    fn catch_up(&mut self) -> bool {
        let Some((r, v, p, dt)) = self.cov_behind.take() else { return false };
        self.propagate_covariance(&r, &v, &p, dt);
        true
    }

    /// Φ P Φᵀ + Φ Ad Q Adᵀ Φᵀ dt with A of (29) at the state before the step (36), as
    /// Φ M Φᵀ with M = P + Ad Q Adᵀ dt, both in closed form. Φ = I + N with N a handful of 3×3
    /// blocks, so Φ M = M + N M and then (Φ M) Φᵀ = Φ M + (Φ M) Nᵀ, block by block: O(n²)
    /// instead of two dense n³ products.
    fn propagate_covariance(&mut self, r: &Matrix3<f64>, v: &Vector3<f64>, p: &Vector3<f64>, dt: f64) {
        let blocks = self.transition_blocks(r, v, p, dt);
        let mut m = self.cov.clone();
        self.add_process_noise(&mut m, v, p, dt);
        let mut phi_m = m.clone();
        for &(i, c, b) in &blocks {
            let mut rows = phi_m.fixed_rows_mut::<3>(i);
            rows += b * m.fixed_rows::<3>(c);
        }
        let mut out = phi_m.clone();
        for &(i, c, b) in &blocks {
            let mut cols = out.fixed_columns_mut::<3>(i);
            cols += phi_m.fixed_columns::<3>(c) * b.transpose();
        }
        self.cov = out;
    }

    /// Φ = exp(A dt) = I + A dt + (A dt)²/2 + (A dt)³/6 exactly (A⁴ = 0), dense.
    #[cfg(test)]
    pub(crate) fn transition(&self, r: &Matrix3<f64>, v: &Vector3<f64>, p: &Vector3<f64>, dt: f64) -> DMatrix<f64> {
        let mut phi = DMatrix::<f64>::identity(self.dim(), self.dim());
        for (i, c, b) in self.transition_blocks(r, v, p, dt) {
            phi.fixed_view_mut::<3, 3>(i, c).copy_from(&b);
        }
        phi
    }

    /// The blocks (row, column, value) of Φ − I, where Φ = exp(A dt) = I + A dt + (A dt)²/2 +
    /// (A dt)³/6 exactly (A⁴ = 0) and A (29) has G = g× at (v, φ), I at (p, v), and in the bias
    /// columns −Ad_X̄ (the "imperfect" part): −R at (φ, b_g) and (v, b_a), −(x×) R at (x, b_g)
    /// for x = v, p, d_k. Its powers leave these blocks.
    fn transition_blocks(
        &self,
        r: &Matrix3<f64>,
        v: &Vector3<f64>,
        p: &Vector3<f64>,
        dt: f64,
    ) -> Vec<(usize, usize, Matrix3<f64>)> {
        let b = self.bias_index();
        let (g, i3) = (skew(&GRAVITY), Matrix3::identity());
        let (h2, h3) = (dt * dt / 2.0, dt * dt * dt / 6.0);
        let (gr, vr) = (g * r, skew(v) * r);
        let mut blocks = vec![
            (3, 0, g * dt),
            (6, 0, g * h2),
            (6, 3, i3 * dt),
            (0, b, -r * dt),
            (3, b, -vr * dt - gr * h2),
            (6, b, -skew(p) * r * dt - vr * h2 - gr * h3),
            (3, b + 3, -r * dt),
            (6, b + 3, -r * h2),
        ];
        blocks.extend(self.contacts.iter().enumerate().map(|(k, (_, d))| (9 + 3 * k, b, -skew(d) * r * dt)));
        blocks
    }

    /// m += Ad_X̄ Q Ad_X̄ᵀ dt. Ad_X̄ (31) has R on the diagonal (I for the biases) and (x×) R in
    /// the first column for x = v, p, d_k; Q is isotropic per block, so the blocks are
    /// q_φ I at (φ, φ), q_φ x× at (x, φ), and q_φ (x×)(y×)ᵀ + [x = y] q_x I at (x, y).
    fn add_process_noise(&self, m: &mut DMatrix<f64>, v: &Vector3<f64>, p: &Vector3<f64>, dt: f64) {
        let nz = &self.noise;
        let b = self.bias_index();
        let q_phi = nz.gyro.powi(2) * nz.sample_dt * dt;
        // (index, x, q_x) of the blocks with a lever in Ad's first column.
        let mut levers = vec![(3, *v, nz.accel.powi(2) * nz.sample_dt * dt), (6, *p, 0.0)];
        levers.extend(self.contacts.iter().enumerate().map(|(k, (_, d))| (9 + 3 * k, *d, nz.slip.powi(2) * dt)));
        let i3 = Matrix3::identity();
        let mut add = |i: usize, j: usize, x: Matrix3<f64>| {
            let mut blk = m.fixed_view_mut::<3, 3>(i, j);
            blk += x;
        };
        add(0, 0, i3 * q_phi);
        for &(i, x, q_x) in &levers {
            let sx = skew(&x);
            add(i, 0, sx * q_phi);
            add(0, i, sx.transpose() * q_phi);
            for &(j, y, _) in &levers {
                add(i, j, sx * skew(&y).transpose() * q_phi);
            }
            add(i, i, i3 * q_x);
        }
        add(b, b, i3 * nz.gyro_bias_walk.powi(2) * dt);
        add(b + 3, b + 3, i3 * nz.accel_bias_walk.powi(2) * dt);
    }

    /// Stance bookkeeping, then one correction with the stance feet's kinematics and, when
    /// given, a velocity measured in the IMU frame. `feet[i]` = (foot id, in stance, IMU → foot
    /// position s in the IMU frame (m), its covariance (m²)). A foot that lands is added from the
    /// current pose; a foot not listed or not in stance is removed. `velocity` = (v_b (m/s), its
    /// covariance (m²/s²)), e.g. from a stance leg's encoder rates, v_b = −(ω × s + J_b q̇): the
    /// right-invariant form (40) with b = [0, 1, 0, …], z = R̄ v_b − v̄, H = [0 I 0 …], stacked
    /// under the feet's rows (one update, one check of P).
    pub fn correct(
        &mut self,
        feet: &[(usize, bool, Vector3<f64>, Matrix3<f64>)],
        velocity: Option<(Vector3<f64>, Matrix3<f64>)>,
    ) {
        self.catch_up();
        let ok = |s: &Vector3<f64>, c: &Matrix3<f64>| s.iter().chain(c.iter()).all(|x| x.is_finite());
        let keep: Vec<usize> = feet.iter().filter(|f| f.1 && ok(&f.2, &f.3)).map(|f| f.0).collect();
        let mut non_finite = feet.iter().any(|f| f.1 && !ok(&f.2, &f.3));
        for k in (0..self.contacts.len()).rev() {
            if !keep.contains(&self.contacts[k].0) {
                self.remove_contact(k);
            }
        }
        let mut measured = Vec::new();
        for &(id, stance, s, c) in feet {
            if !stance || !ok(&s, &c) {
                continue;
            }
            match self.contacts.iter().position(|x| x.0 == id) {
                Some(k) => measured.push((k, s, c)),
                None => self.add_contact(id, &s, &c),
            }
        }
        let velocity = match velocity {
            Some((v, c)) if !ok(&v, &c) => {
                non_finite = true;
                None
            }
            v => v,
        };
        self.counts.non_finite_kinematics += non_finite as u64;
        if !measured.is_empty() || velocity.is_some() {
            self.update(&measured, velocity);
        }
        self.check_covariance();
    }

    /// Marginalises contact k out: drop its rows and columns.
    fn remove_contact(&mut self, k: usize) {
        let i = 9 + 3 * k;
        self.cov = self.cov.clone().remove_rows(i, 3).remove_columns(i, 3);
        self.contacts.remove(k);
    }

    /// Appends d = p + R s; ξ_d = ξ_p + R̄ n, so P ← F P Fᵀ + G N Gᵀ (F copies the p rows).
    fn add_contact(&mut self, id: usize, s: &Vector3<f64>, c: &Matrix3<f64>) {
        let n = self.dim();
        let i = self.bias_index();
        let mut f = DMatrix::<f64>::zeros(n + 3, n);
        for row in 0..i {
            f[(row, row)] = 1.0;
        }
        for k in 0..3 {
            f[(i + k, 6 + k)] = 1.0;
        }
        for row in i..n {
            f[(row + 3, row)] = 1.0;
        }
        let mut cov = &f * &self.cov * f.transpose();
        let rn = self.r * c * self.r.transpose();
        let mut blk = cov.fixed_view_mut::<3, 3>(i, i);
        blk += rn;
        self.cov = cov;
        self.contacts.push((id, self.p + self.r * s));
    }

    /// The stacked kinematic correction (41)-(42) for contacts already in the state, and the
    /// velocity's rows under them.
    fn update(
        &mut self,
        measured: &[(usize, Vector3<f64>, Matrix3<f64>)],
        velocity: Option<(Vector3<f64>, Matrix3<f64>)>,
    ) {
        let n = self.dim();
        let feet = 3 * measured.len();
        let m = feet + if velocity.is_some() { 3 } else { 0 };
        let mut h = DMatrix::<f64>::zeros(m, n);
        let mut nn = DMatrix::<f64>::zeros(m, m);
        let mut z = DVector::<f64>::zeros(m);
        for (j, (k, s, c)) in measured.iter().enumerate() {
            let d = self.contacts[*k].1;
            let r = 3 * j;
            h.fixed_view_mut::<3, 3>(r, 6).copy_from(&-Matrix3::identity());
            h.fixed_view_mut::<3, 3>(r, 9 + 3 * k).copy_from(&Matrix3::identity());
            nn.fixed_view_mut::<3, 3>(r, r).copy_from(&(self.r * c * self.r.transpose()));
            z.fixed_rows_mut::<3>(r).copy_from(&(self.r * s - (d - self.p)));
        }
        if let Some((v_body, c)) = velocity {
            h.fixed_view_mut::<3, 3>(feet, 3).copy_from(&Matrix3::identity());
            nn.fixed_view_mut::<3, 3>(feet, feet).copy_from(&(self.r * c * self.r.transpose()));
            z.fixed_rows_mut::<3>(feet).copy_from(&(self.r * v_body - self.v));
        }
        self.kalman(&h, &nn, &z);
    }

    /// K = P Hᵀ (H P Hᵀ + N)⁻¹, X ← exp(K z) X̄, Joseph-form P.
    fn kalman(&mut self, h: &DMatrix<f64>, nn: &DMatrix<f64>, z: &DVector<f64>) {
        let pht = &self.cov * h.transpose();
        let s = h * &pht + nn;
        let Some(s_inv) = s.clone().try_inverse() else {
            return;
        };
        let k = &pht * s_inv;
        let delta = &k * z;
        self.retract(&delta);
        // Joseph form, (I − KH) P (I − KH)ᵀ + K N Kᵀ, expanded to P − K HP − (K HP)ᵀ + K S Kᵀ
        // (HP = (PHᵀ)ᵀ, P symmetric): the same for any K, in O(n²m) instead of O(n³).
        let khp = &k * pht.transpose();
        let ksk = &k * (s * k.transpose());
        self.cov = &self.cov - &khp - khp.transpose() + ksk;
    }

    /// X ← exp(δ) X̄ (group part, (20)), θ ← θ̄ + δ_θ.
    fn retract(&mut self, delta: &DVector<f64>) {
        let phi = v3(delta, 0);
        let (rot, jl) = (gamma(0, &phi), gamma(1, &phi));
        self.r = rot * self.r;
        self.v = rot * self.v + jl * v3(delta, 3);
        self.p = rot * self.p + jl * v3(delta, 6);
        for k in 0..self.contacts.len() {
            let d = self.contacts[k].1;
            self.contacts[k].1 = rot * d + jl * v3(delta, 9 + 3 * k);
        }
        let b = self.bias_index();
        self.bg += v3(delta, b);
        self.ba += v3(delta, b + 3);
    }

    /// Resets P (and a non-finite state) when P is no longer finite, symmetric, positive definite.
    fn check_covariance(&mut self) {
        let c = &mut self.cov;
        let n = c.nrows();
        let scale = c.diagonal().amax().max(1e-300);
        let pairs = || (0..n).flat_map(|i| (0..i).map(move |j| (i, j)));
        let symmetric = pairs().all(|(i, j)| (c[(i, j)] - c[(j, i)]).abs() <= 1e-9 * scale);
        let finite = c.iter().all(|x| x.is_finite());
        if finite && symmetric && c.clone().cholesky().is_some() {
            // Remove rounding asymmetry so it never accumulates.
            for (i, j) in pairs() {
                let mean = 0.5 * (c[(i, j)] + c[(j, i)]);
                (c[(i, j)], c[(j, i)]) = (mean, mean);
            }
            return;
        }
        self.counts.covariance_resets += 1;
        let state = self.r.iter().chain(self.v.iter()).chain(self.p.iter()).chain(self.bg.iter()).chain(self.ba.iter());
        if !state.copied().all(f64::is_finite) || self.contacts.iter().any(|c| !c.1.iter().all(|x| x.is_finite())) {
            *self = InEkf {
                noise: self.noise.clone(),
                max_step: self.max_step,
                counts: self.counts,
                ..InEkf::new(self.noise.clone())
            };
            return;
        }
        self.cov = self.initial_covariance();
    }

    /// Overwrites the covariance (for tests of the reset path).
    #[cfg(test)]
    pub(crate) fn set_covariance(&mut self, c: DMatrix<f64>) {
        self.cov = c;
        self.check_covariance();
    }

    /// The right-invariant error ξ = log(X_true X̄⁻¹) of the orientation and velocity, for
    /// consistency checks: (φ, ξ_v) with X_true = exp(ξ) X̄.
    pub fn error_to(&self, r_true: &Matrix3<f64>, v_true: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
        let dr = r_true * self.r.transpose();
        let phi = log_so3(&dr);
        let jl = gamma(1, &phi);
        let xv = jl.try_inverse().unwrap_or_else(Matrix3::identity) * (v_true - dr * self.v);
        (phi, xv)
    }

    /// NEES against the truth of the velocity (3 dof) and of roll/pitch (the world x, y rotation
    /// error, 2 dof), with the covariance as it stands.
    #[cfg(test)]
    pub(crate) fn nees(&self, r_true: &Matrix3<f64>, v_true: &Vector3<f64>) -> (f64, f64) {
        let (phi, xv) = self.error_to(r_true, v_true);
        let pv = self.cov.fixed_view::<3, 3>(3, 3).into_owned();
        let pt = self.cov.fixed_view::<2, 2>(0, 0).into_owned();
        let tilt = nalgebra::Vector2::new(phi.x, phi.y);
        let nv = (xv.transpose() * pv.try_inverse().unwrap() * xv)[0];
        let nt = (tilt.transpose() * pt.try_inverse().unwrap() * tilt)[0];
        (nv, nt)
    }
}

/// Holds the velocity and roll/pitch NEES averaged over `runs` Monte-Carlo runs at each check
/// (`anees`) against the chi-square 95% band: a consistent filter has each check inside with
/// probability 0.95, and 17 of 20 is what one that is fails with probability below 2%; the
/// means over the checks must sit in the band as well. Prints the figures for the docs.
#[cfg(test)]
pub(crate) fn assert_consistent(filter: &str, anees: &[(f64, f64)], runs: usize) {
    // The chi-square quantile (Wilson–Hilferty; within 0.5% for the dof used here).
    let chi2 = |k: f64, z: f64| k * (1.0 - 2.0 / (9.0 * k) + z * (2.0 / (9.0 * k)).sqrt()).powi(3);
    let band = |dof: f64| {
        let k = dof * runs as f64;
        (chi2(k, -1.959_964) / runs as f64, chi2(k, 1.959_964) / runs as f64)
    };
    let (bv, bt) = (band(3.0), band(2.0));
    let inside = |x: f64, b: (f64, f64)| x >= b.0 && x <= b.1;
    let checks = anees.len();
    let in_v = anees.iter().filter(|a| inside(a.0, bv)).count();
    let in_t = anees.iter().filter(|a| inside(a.1, bt)).count();
    let mean_v = anees.iter().map(|a| a.0).sum::<f64>() / checks as f64;
    let mean_t = anees.iter().map(|a| a.1).sum::<f64>() / checks as f64;
    eprintln!(
        "{filter} NEES over {runs} runs: velocity mean {mean_v:.2} (band {:.2}-{:.2}, {in_v}/{checks} inside), roll/pitch mean {mean_t:.2} (band {:.2}-{:.2}, {in_t}/{checks} inside)",
        bv.0, bv.1, bt.0, bt.1
    );
    eprintln!("velocity ANEES: {:?}", anees.iter().map(|a| (a.0 * 100.0).round() / 100.0).collect::<Vec<_>>());
    eprintln!("tilt ANEES: {:?}", anees.iter().map(|a| (a.1 * 100.0).round() / 100.0).collect::<Vec<_>>());
    let enough = checks - checks * 3 / 20;
    assert!(in_v >= enough && inside(mean_v, bv), "velocity NEES {anees:?}");
    assert!(in_t >= enough && inside(mean_t, bt), "tilt NEES {anees:?}");
}

#[cfg(test)]
#[path = "inekf_tests.rs"]
mod tests;
