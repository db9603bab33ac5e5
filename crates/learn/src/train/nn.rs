//! The fused hot path: MLPs whose forward and backward passes run in preallocated buffers, and
//! Adam / Polyak updates as single loops over one flat parameter vector per network.
//!
//! Layout (matches PyTorch and the checkpoint): layer `i` stores its weight `[out, in]` row-major,
//! then its bias `[out]`, back to back in `Mlp::params`; gradients and Adam moments use the same
//! layout, so every optimiser step is one loop. Matrix products go through gemm's f32 kernels
//! (`gemm-f32`, AVX-512 via its `x86-v4` feature; the `gemm` umbrella would also compile the
//! f64, f16 and complex kernels); elementwise loops are compiled twice and pick
//! AVX-512 at run time. Every product runs on the calling thread; two-way parallelism comes from
//! splitting rows between the two sides of a [`Pair`] (`split_rows`, `backward_split`,
//! `Adam::step_halves`). Nothing here allocates after construction except the few slice
//! references of a row split (gemm packs into its own thread-local scratch).
use crate::train::fork_join::Pair;
use cassette_data::matmul::matmul;
use cassette_data::rng::Rng;

/// What follows the last layer. Hidden layers are always ReLU.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Output {
    Linear,
    Tanh,
}

/// Compiles `body` generically and once more with AVX-512 enabled, and dispatches at run time.
/// Both copies compute bit-identical results (Rust never contracts `a * b + c` into an FMA).
macro_rules! simd_fn {
    ($(#[$m:meta])* $vis:vis fn $name:ident($($arg:ident : $ty:ty),* $(,)?) $body:block) => {
        $(#[$m])* $vis fn $name($($arg: $ty),*) {
            #[inline(always)]
            fn body($($arg: $ty),*) $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx2,fma")]
                unsafe fn v4($($arg: $ty),*) { body($($arg),*) }
                if std::arch::is_x86_feature_detected!("avx512f") {
                    // SAFETY: the CPU supports the features `v4` was compiled for.
                    return unsafe { v4($($arg),*) };
                }
            }
            body($($arg),*)
        }
    };
}

/// A multilayer perceptron with all parameters in one flat vector.
#[derive(Debug, Clone, PartialEq)]
pub struct Mlp {
    /// Layer widths, input first: `[in, h1, .., out]`.
    pub sizes: Vec<usize>,
    pub output: Output,
    pub params: Vec<f32>,
    offsets: Vec<usize>,
}

impl Mlp {
    /// PyTorch `nn.Linear` default init: kaiming_uniform(a=√5) weights, i.e. U(±1/√fan_in), and
    /// bias U(±1/√fan_in); drawn layer by layer, weight before bias.
    pub fn new(sizes: &[usize], output: Output, rng: &mut Rng) -> Self {
        let mut mlp = Mlp::zeros(sizes, output);
        for i in 0..mlp.layers() {
            let bound = 1.0 / (sizes[i] as f32).sqrt();
            let (w, b) = mlp.layer_ranges(i);
            for p in &mut mlp.params[w.start..b.end] {
                *p = rng.uniform(-bound, bound);
            }
        }
        mlp
    }

    pub fn zeros(sizes: &[usize], output: Output) -> Self {
        assert!(sizes.len() >= 2, "an MLP needs an input and an output width");
        let mut offsets = vec![0];
        for w in sizes.windows(2) {
            offsets.push(offsets.last().unwrap() + w[0] * w[1] + w[1]);
        }
        let n = *offsets.last().unwrap();
        Mlp { sizes: sizes.to_vec(), output, params: vec![0.0; n], offsets }
    }

    pub fn layers(&self) -> usize {
        self.sizes.len() - 1
    }
    pub fn in_dim(&self) -> usize {
        self.sizes[0]
    }
    pub fn out_dim(&self) -> usize {
        *self.sizes.last().unwrap()
    }

    /// Index ranges of layer `i`'s weight `[out, in]` and bias `[out]` in `params`.
    pub fn layer_ranges(&self, i: usize) -> (std::ops::Range<usize>, std::ops::Range<usize>) {
        let (o, nin, nout) = (self.offsets[i], self.sizes[i], self.sizes[i + 1]);
        (o..o + nin * nout, o + nin * nout..o + nin * nout + nout)
    }

    /// Multiply-adds of one forward pass per sample (for FLOP accounting).
    pub fn macs(&self) -> usize {
        self.sizes.windows(2).map(|w| w[0] * w[1]).sum()
    }

    /// Runs the network on `tape.input_mut()`, storing every layer's activation in the tape.
    pub fn forward(&self, tape: &mut Tape) {
        self.forward_rows(&mut tape.rows())
    }

    /// `forward` on some rows of a tape (rows are independent samples, so two halves can run
    /// on two threads and give the same numbers as one call on all rows).
    pub fn forward_rows(&self, t: &mut TapeRows) {
        let b = t.batch;
        for i in 0..self.layers() {
            let (nin, nout) = (self.sizes[i], self.sizes[i + 1]);
            let (w, bias) = self.layer_ranges(i);
            let (before, after) = t.acts.split_at_mut(i + 1);
            let (x, y) = (&before[i][..b * nin], &mut after[0][..b * nout]);
            for row in y.chunks_exact_mut(nout) {
                row.copy_from_slice(&self.params[bias.clone()]);
            }
            // y[b×out] += x[b×in] · Wᵀ, Wᵀ read in place through strides.
            matmul((b, nout, nin), y, nout, true, (x, nin, 1), (&self.params[w], 1, nin));
            if i + 1 < self.layers() {
                relu(y);
            } else if self.output == Output::Tanh {
                y.iter_mut().for_each(|v| *v = v.tanh());
            }
        }
    }

    /// Backpropagates `d_out` (∂loss/∂output, `[batch, out]`) through the activations of the
    /// last `forward`. Writes parameter gradients into `grads` (overwriting; same layout as
    /// `params`) and ∂loss/∂input into `d_in`, each only if asked for.
    pub fn backward(&self, tape: &mut Tape, d_out: &[f32], grads: Option<&mut [f32]>, d_in: Option<&mut [f32]>) {
        self.backward_rows(&mut tape.rows(), d_out, grads, d_in)
    }

    /// `backward` on some rows of a tape; `grads` then sums over those rows only.
    pub fn backward_rows(
        &self,
        t: &mut TapeRows,
        d_out: &[f32],
        mut grads: Option<&mut [f32]>,
        d_in: Option<&mut [f32]>,
    ) {
        let (b, layers) = (t.batch, self.layers());
        let TapeRows { acts, delta, delta2, .. } = t;
        let nlast = self.out_dim();
        let d = &mut delta[..b * nlast];
        d.copy_from_slice(&d_out[..b * nlast]);
        if self.output == Output::Tanh {
            tanh_grad(d, &acts[layers][..b * nlast]);
        }
        let mut d_in = d_in;
        for i in (0..layers).rev() {
            let (nin, nout) = (self.sizes[i], self.sizes[i + 1]);
            let (w, bias) = self.layer_ranges(i);
            let x = &acts[i][..b * nin];
            let dy = &delta[..b * nout];
            if let Some(g) = grads.as_deref_mut() {
                // dW[out×in] = dyᵀ · x
                matmul((nout, nin, b), &mut g[w.clone()], nin, false, (dy, 1, nout), (x, nin, 1));
                col_sum(&mut g[bias], dy, nout);
            }
            let dst: &mut [f32] = if i > 0 {
                &mut delta2[..b * nin]
            } else if let Some(di) = d_in.as_deref_mut() {
                &mut di[..b * nin]
            } else {
                break;
            };
            // dx[b×in] = dy · W
            matmul((b, nin, nout), dst, nin, false, (dy, nout, 1), (&self.params[w], nin, 1));
            if i > 0 {
                relu_grad(dst, x);
                std::mem::swap(delta, delta2);
            }
        }
    }

    /// Parameter gradients of the whole batch on the two threads of `pair`: per layer, each
    /// side computes half of dW's output rows (each a full-batch sum, in the same order as
    /// one call would) and half of the batch rows of ∂loss/∂x. One join per layer.
    pub fn backward_split(&self, tape: &mut Tape, d_out: &[f32], grads: &mut [f32], pair: &mut Pair) {
        let (b, layers) = (tape.batch, self.layers());
        let Tape { acts, delta, delta2, .. } = tape;
        let nlast = self.out_dim();
        delta[..b * nlast].copy_from_slice(&d_out[..b * nlast]);
        if self.output == Output::Tanh {
            tanh_grad(&mut delta[..b * nlast], &acts[layers][..b * nlast]);
        }
        let rows = b / 2;
        for i in (0..layers).rev() {
            let (nin, nout) = (self.sizes[i], self.sizes[i + 1]);
            let (w, bias) = self.layer_ranges(i);
            let half_out = nout / 2;
            let (x, dy, weights) = (&acts[i][..b * nin], &delta[..b * nout], &self.params[w.clone()]);
            let (gw, gb) = grads[w.start..bias.end].split_at_mut(nin * nout);
            let (gw0, gw1) = gw.split_at_mut(half_out * nin);
            let (gb0, gb1) = gb.split_at_mut(half_out);
            let (dx0, dx1) = delta2[..b * nin].split_at_mut(rows * nin);
            let side = |out: std::ops::Range<usize>,
                        gw: &mut [f32],
                        gb: &mut [f32],
                        r: std::ops::Range<usize>,
                        dx: &mut [f32]| {
                let m = out.len();
                matmul((m, nin, b), gw, nin, false, (&dy[out.start..], 1, nout), (x, nin, 1));
                col_sum_cols(gb, dy, nout, out.start);
                if i > 0 {
                    let dy_rows = &dy[r.start * nout..r.end * nout];
                    matmul((r.len(), nin, nout), dx, nin, false, (dy_rows, nout, 1), (weights, nin, 1));
                    relu_grad(dx, &x[r.start * nin..r.end * nin]);
                }
            };
            pair.join(|| side(0..half_out, gw0, gb0, 0..rows, dx0), || side(half_out..nout, gw1, gb1, rows..b, dx1));
            std::mem::swap(delta, delta2);
        }
    }
}

/// Rows of a [`Tape`]: every buffer restricted to the same samples.
pub struct TapeRows<'a> {
    pub batch: usize,
    acts: Vec<&'a mut [f32]>,
    delta: &'a mut [f32],
    delta2: &'a mut [f32],
}

impl TapeRows<'_> {
    pub fn input_mut(&mut self) -> &mut [f32] {
        self.acts[0]
    }
    pub fn output(&self) -> &[f32] {
        self.acts.last().unwrap()
    }
}

/// Activations and gradient scratch for one network at one batch size.
#[derive(Debug, Clone)]
pub struct Tape {
    pub batch: usize,
    /// `acts[0]` is the input, `acts[i + 1]` the output of layer `i`.
    acts: Vec<Vec<f32>>,
    delta: Vec<f32>,
    delta2: Vec<f32>,
}

impl Tape {
    pub fn new(mlp: &Mlp, batch: usize) -> Self {
        let widest = *mlp.sizes.iter().max().unwrap();
        Tape {
            batch,
            acts: mlp.sizes.iter().map(|&w| vec![0.0; batch * w]).collect(),
            delta: vec![0.0; batch * widest],
            delta2: vec![0.0; batch * widest],
        }
    }
    pub fn input_mut(&mut self) -> &mut [f32] {
        &mut self.acts[0]
    }
    pub fn input(&self) -> &[f32] {
        &self.acts[0]
    }
    pub fn output(&self) -> &[f32] {
        self.acts.last().unwrap()
    }

    /// All rows.
    pub fn rows(&mut self) -> TapeRows<'_> {
        TapeRows {
            batch: self.batch,
            acts: self.acts.iter_mut().map(|a| &mut a[..]).collect(),
            delta: &mut self.delta,
            delta2: &mut self.delta2,
        }
    }

    /// Rows `[0, at)` and `[at, batch)`.
    pub fn split_rows(&mut self, at: usize) -> (TapeRows<'_>, TapeRows<'_>) {
        assert!(at <= self.batch, "split_rows: {at} > batch {}", self.batch);
        let (b, widest) = (self.batch, self.delta.len() / self.batch.max(1));
        let (mut lo, mut hi) = (Vec::with_capacity(self.acts.len()), Vec::with_capacity(self.acts.len()));
        for a in &mut self.acts {
            let width = a.len() / b.max(1);
            let (l, h) = a.split_at_mut(at * width);
            lo.push(l);
            hi.push(h);
        }
        let (d0, d1) = self.delta.split_at_mut(at * widest);
        let (e0, e1) = self.delta2.split_at_mut(at * widest);
        (
            TapeRows { batch: at, acts: lo, delta: d0, delta2: e0 },
            TapeRows { batch: b - at, acts: hi, delta: d1, delta2: e1 },
        )
    }
}

simd_fn! {
    fn relu(y: &mut [f32]) {
        for v in y {
            *v = if *v > 0.0 { *v } else { 0.0 };
        }
    }
}

simd_fn! {
    /// d ⊙= 1[x > 0], where x is the ReLU output that fed the layer.
    fn relu_grad(d: &mut [f32], x: &[f32]) {
        for (g, &a) in d.iter_mut().zip(x) {
            *g = if a > 0.0 { *g } else { 0.0 };
        }
    }
}

simd_fn! {
    /// d ⊙= 1 − y², where y = tanh(z) is the layer output.
    fn tanh_grad(d: &mut [f32], y: &[f32]) {
        for (g, &t) in d.iter_mut().zip(y) {
            *g *= 1.0 - t * t;
        }
    }
}

fn col_sum(out: &mut [f32], m: &[f32], width: usize) {
    col_sum_cols(out, m, width, 0)
}

simd_fn! {
    /// out[j] = Σ_rows m[row, first + j] for a row-major `m` of `width` columns.
    fn col_sum_cols(out: &mut [f32], m: &[f32], width: usize, first: usize) {
        out.fill(0.0);
        let n = out.len();
        for row in m.chunks_exact(width) {
            for (o, &v) in out.iter_mut().zip(&row[first..first + n]) {
                *o += v;
            }
        }
    }
}

simd_fn! {
    /// Polyak averaging: target ← τ·source + (1 − τ)·target.
    pub fn soft_update(target: &mut [f32], source: &[f32], tau: f32) {
        for (t, &s) in target.iter_mut().zip(source) {
            *t = tau * s + (1.0 - tau) * *t;
        }
    }
}

simd_fn! {
    fn adam_kernel(p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], k: [f32; 5]) {
        let [b1, b2, step_size, bc2_sqrt, eps] = k;
        for (((p, &g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
            *m = b1 * *m + (1.0 - b1) * g;
            *v = b2 * *v + (1.0 - b2) * (g * g);
            *p -= step_size * (*m / (v.sqrt() / bc2_sqrt + eps));
        }
    }
}

/// Adam without weight decay, PyTorch's formulation:
/// `p -= lr/(1-β1ᵗ) · m / (√v/√(1-β2ᵗ) + ε)`.
#[derive(Debug, Clone)]
pub struct Adam {
    pub lr: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
    pub t: u32,
    m: Vec<f32>,
    v: Vec<f32>,
}

impl Adam {
    pub fn new(n_params: usize, lr: f32) -> Self {
        Adam { lr, beta1: 0.9, beta2: 0.999, eps: 1e-8, t: 0, m: vec![0.0; n_params], v: vec![0.0; n_params] }
    }

    /// The first and second moments (with `t`, all of the optimiser's state).
    pub fn moments(&self) -> (&[f32], &[f32]) {
        (&self.m, &self.v)
    }

    /// Puts saved moments back; false (and nothing changed) when their sizes are not this optimiser's.
    pub fn set_moments(&mut self, m: &[f32], v: &[f32], t: u32) -> bool {
        if m.len() != self.m.len() || v.len() != self.v.len() {
            return false;
        }
        self.m.copy_from_slice(m);
        self.v.copy_from_slice(v);
        self.t = t;
        true
    }

    pub fn step(&mut self, params: &mut [f32], grads: &[f32]) {
        assert!(params.len() == self.m.len() && grads.len() == self.m.len(), "Adam: size mismatch");
        let k = self.begin_step();
        adam_kernel(params, grads, &mut self.m, &mut self.v, k);
    }

    /// One step as two independent halves of the parameter vector (Adam is elementwise), for
    /// two threads: `[first half, second half]`; running both equals `step`.
    pub fn step_halves<'a>(&'a mut self, params: &'a mut [f32], grads: &'a [f32]) -> [AdamHalf<'a>; 2] {
        assert!(params.len() == self.m.len() && grads.len() == self.m.len(), "Adam: size mismatch");
        let k = self.begin_step();
        let mid = params.len() / 2;
        let (p0, p1) = params.split_at_mut(mid);
        let (g0, g1) = grads.split_at(mid);
        let (m0, m1) = self.m.split_at_mut(mid);
        let (v0, v1) = self.v.split_at_mut(mid);
        [AdamHalf { start: 0, p: p0, g: g0, m: m0, v: v0, k }, AdamHalf { start: mid, p: p1, g: g1, m: m1, v: v1, k }]
    }

    /// Advances t; the kernel constants with PyTorch's bias corrections.
    fn begin_step(&mut self) -> [f32; 5] {
        self.t += 1;
        let bc1 = 1.0 - (self.beta1 as f64).powi(self.t as i32);
        let bc2 = 1.0 - (self.beta2 as f64).powi(self.t as i32);
        [self.beta1, self.beta2, (self.lr as f64 / bc1) as f32, bc2.sqrt() as f32, self.eps]
    }
}

/// One half of an Adam step (see [`Adam::step_halves`]).
pub struct AdamHalf<'a> {
    /// Index of this half's first parameter.
    pub start: usize,
    p: &'a mut [f32],
    g: &'a [f32],
    m: &'a mut [f32],
    v: &'a mut [f32],
    k: [f32; 5],
}

impl<'a> AdamHalf<'a> {
    /// Applies the update; returns the updated parameters of this half.
    pub fn run(self) -> &'a [f32] {
        adam_kernel(self.p, self.g, self.m, self.v, self.k);
        self.p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Naive reference product, to pin down the strided gemm calls.
    fn naive(x: &[f32], w: &[f32], b: usize, nin: usize, nout: usize) -> Vec<f32> {
        let mut y = vec![0.0; b * nout];
        for r in 0..b {
            for j in 0..nout {
                y[r * nout + j] = (0..nin).map(|k| x[r * nin + k] * w[j * nin + k]).sum();
            }
        }
        y
    }

    #[test]
    fn forward_matches_naive_and_init_is_bounded() {
        let mut rng = Rng::new(1);
        let mlp = Mlp::new(&[5, 7, 3], Output::Tanh, &mut rng);
        let (w0, b0) = mlp.layer_ranges(0);
        assert!(mlp.params[w0.clone()].iter().all(|w| w.abs() <= 1.0 / 5f32.sqrt()));
        assert!(mlp.params[mlp.layer_ranges(1).0].iter().all(|w| w.abs() <= 1.0 / 7f32.sqrt()));
        let mut tape = Tape::new(&mlp, 4);
        tape.input_mut().iter_mut().for_each(|x| *x = rng.normal());
        let x = tape.input().to_vec();
        mlp.forward(&mut tape);
        let mut h = naive(&x, &mlp.params[w0], 4, 5, 7);
        for r in 0..4 {
            for j in 0..7 {
                h[r * 7 + j] = (h[r * 7 + j] + mlp.params[b0.start + j]).max(0.0);
            }
        }
        let (w1, b1) = mlp.layer_ranges(1);
        let mut y = naive(&h, &mlp.params[w1], 4, 7, 3);
        for r in 0..4 {
            for j in 0..3 {
                y[r * 3 + j] = (y[r * 3 + j] + mlp.params[b1.start + j]).tanh();
            }
        }
        for (a, b) in tape.output().iter().zip(&y) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
    }

    #[test]
    fn adam_first_step_moves_each_param_by_lr() {
        // With m̂ = g and v̂ = g², the first step is lr·sign(g) (up to ε).
        let mut p = vec![1.0, 1.0, 1.0];
        let mut adam = Adam::new(3, 0.1);
        adam.step(&mut p, &[2.0, -0.5, 0.0]);
        assert!((p[0] - 0.9).abs() < 1e-6 && (p[1] - 1.1).abs() < 1e-6 && p[2] == 1.0, "{p:?}");
        let mut t = vec![0.0, 10.0];
        soft_update(&mut t, &[1.0, 0.0], 0.25);
        assert_eq!(t, vec![0.25, 7.5]);
    }
}
