//! TD3+BC (Fujimoto & Gu, 2021, "A Minimalist Approach to Offline Reinforcement Learning"),
//! following the authors' reference implementation step for step. With `alpha: None` the BC
//! term is off and this is offline TD3 (see `td3.rs`).
//!
//! One update, in the paper's order:
//! 1. critic target  y = r + γ·not_done·min(Q1', Q2')(s', clip(π'(s') + clip(ε, ±c), ±1)),
//!    ε ~ N(0, σ²); no gradient flows through y.
//! 2. critic loss    mean (Q1(s,a) − y)² + mean (Q2(s,a) − y)²; one Adam step on both critics.
//! 3. every `policy_freq` updates: λ = α / mean|Q1(s, π(s))| (detached), actor loss
//!    −λ·mean Q1(s, π(s)) + mean (π(s) − a)², using the critic *just updated* in step 2;
//!    one Adam step on the actor; then Polyak-average the critic targets and the actor target.
//!
//! Traps, named: timeouts are not terminal (the buffer builds not_done from terminals only);
//! target networks move only on delayed steps; max_action is 1 because actions are scaled to
//! [-1, 1] by the buffer; the critic gradient computed in step 3 is discarded (only the actor
//! moves), so it is never computed here.
use crate::train::buffer::{Batch, ReplayBuffer};
use crate::train::fork_join::Pair;
use crate::train::nn::{Adam, Mlp, Output, Tape, TapeRows, soft_update};
use crate::train::{Learner, Metrics, concat_rows};
use cassette_data::rng::Rng;
use serde::{Deserialize, Serialize};

/// Hyperparameters; the defaults are the paper's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Td3BcConfig {
    /// Hidden layer widths of the actor and of each critic (ReLU between layers).
    pub hidden: Vec<usize>,
    /// Adam learning rate of the actor.
    pub actor_lr: f32,
    /// Adam learning rate of the critics.
    pub critic_lr: f32,
    /// Transitions per minibatch.
    pub batch_size: usize,
    /// Discount γ.
    pub discount: f32,
    /// Polyak coefficient τ of the target networks.
    pub tau: f32,
    /// Std of the Gaussian noise added to the target policy's action (target policy smoothing).
    pub policy_noise: f32,
    /// That noise is clipped to ±noise_clip.
    pub noise_clip: f32,
    /// The actor and the targets update once every `policy_freq` critic updates.
    pub policy_freq: u64,
    /// BC weight α in λ = α / mean|Q|; `None` turns the BC term off (plain TD3).
    pub alpha: Option<f32>,
    /// Seeds initialisation, minibatch sampling and target noise.
    pub seed: u64,
    /// 1 runs everything on the caller's thread; 2 or more runs each update on two threads: the
    /// twin critics side by side, the actor's work split by batch rows. Bit-identical either way.
    /// Not saved with the config: it does not change the numbers, so checkpoints compare.
    #[serde(skip)]
    pub threads: usize,
}

/// The critics' discount γ (the paper's), for TD3+BC and TD3 alike.
pub const DISCOUNT: f64 = 0.99;

impl Default for Td3BcConfig {
    fn default() -> Self {
        Td3BcConfig {
            hidden: vec![256, 256],
            actor_lr: 3e-4,
            critic_lr: 3e-4,
            batch_size: 256,
            discount: DISCOUNT as f32,
            tau: 0.005,
            policy_noise: 0.2,
            noise_clip: 0.5,
            policy_freq: 2,
            alpha: Some(2.5),
            seed: 0,
            threads: 1,
        }
    }
}

/// Builds `[input, hidden.., output]`.
pub(crate) fn widths(input: usize, hidden: &[usize], output: usize) -> Vec<usize> {
    std::iter::once(input).chain(hidden.iter().copied()).chain(std::iter::once(output)).collect()
}

const NET_NAMES: [&str; 6] = ["actor", "actor_target", "critic1", "critic2", "critic1_target", "critic2_target"];
const ADAM_NAMES: [&str; 3] = ["actor_adam", "critic1_adam", "critic2_adam"];

/// A learner's whole state (`Td3Bc::state`): the six networks and the three Adam states as named
/// vectors, the update count, the Adam step counts and the sampling and noise streams.
#[derive(Debug, Clone, PartialEq)]
pub struct LearnerState {
    pub step: u64,
    pub tensors: Vec<(String, Vec<f32>)>,
    pub adam_t: [u32; 3],
    pub rngs: [[u64; 4]; 2],
}

/// Why a saved learner state does not fit this learner.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RestoreError {
    /// The state has no tensor of this name.
    Missing(String),
    /// A network's parameter count differs.
    Size { name: &'static str, saved: usize, want: usize },
    /// An optimiser's moments differ in size.
    Moments(&'static str),
}

impl std::fmt::Display for RestoreError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RestoreError::Missing(name) => write!(f, "no tensor {name}"),
            RestoreError::Size { name, saved, want } => write!(f, "{name} has {saved} parameters, this learner {want}"),
            RestoreError::Moments(name) => write!(f, "{name}: its moments are not this learner's size"),
        }
    }
}

impl std::error::Error for RestoreError {}

/// A TD3+BC learner with every buffer it needs preallocated.
pub struct Td3Bc {
    pub cfg: Td3BcConfig,
    obs_dim: usize,
    act_dim: usize,
    step: u64,
    pub actor: Mlp,
    pub actor_target: Mlp,
    pub critic1: Mlp,
    pub critic2: Mlp,
    pub critic1_target: Mlp,
    pub critic2_target: Mlp,
    actor_adam: Adam,
    critic1_adam: Adam,
    critic2_adam: Adam,
    sample_rng: Rng,
    noise_rng: Rng,
    batch: Batch,
    noise: Vec<f32>,
    w: Work,
    pair: Pair,
}

/// Tapes, gradients and small per-batch vectors.
struct Work {
    actor: Tape,
    actor_target: Tape,
    c1: Tape,
    c2: Tape,
    c1_target: Tape,
    c2_target: Tape,
    g_actor: Vec<f32>,
    g_c1: Vec<f32>,
    g_c2: Vec<f32>,
    target: Vec<f32>,
    d_q1: Vec<f32>,
    d_q2: Vec<f32>,
    d_critic_in: Vec<f32>,
    d_pi: Vec<f32>,
}

impl Td3Bc {
    pub fn new(obs_dim: usize, act_dim: usize, cfg: Td3BcConfig) -> Self {
        let mut rng = Rng::new(cfg.seed);
        let actor = Mlp::new(&widths(obs_dim, &cfg.hidden, act_dim), Output::Tanh, &mut rng.fork(1));
        let cw = widths(obs_dim + act_dim, &cfg.hidden, 1);
        let critic1 = Mlp::new(&cw, Output::Linear, &mut rng.fork(2));
        let critic2 = Mlp::new(&cw, Output::Linear, &mut rng.fork(3));
        let (sample_rng, noise_rng) = (rng.fork(4), rng.fork(5));
        let b = cfg.batch_size;
        // Every matmul runs on one thread; the parallelism is coarser (see `Pair`): gemm's own
        // splitting of 256-wide products costs more than it gains on two cores.
        let tape = |m: &Mlp| Tape::new(m, b);
        let w = Work {
            actor: tape(&actor),
            actor_target: tape(&actor),
            c1: tape(&critic1),
            c2: tape(&critic2),
            c1_target: tape(&critic1),
            c2_target: tape(&critic2),
            g_actor: vec![0.0; actor.params.len()],
            g_c1: vec![0.0; critic1.params.len()],
            g_c2: vec![0.0; critic2.params.len()],
            target: vec![0.0; b],
            d_q1: vec![0.0; b],
            d_q2: vec![0.0; b],
            d_critic_in: vec![0.0; b * (obs_dim + act_dim)],
            d_pi: vec![0.0; b * act_dim],
        };
        Td3Bc {
            actor_adam: Adam::new(actor.params.len(), cfg.actor_lr),
            critic1_adam: Adam::new(critic1.params.len(), cfg.critic_lr),
            critic2_adam: Adam::new(critic2.params.len(), cfg.critic_lr),
            actor_target: actor.clone(),
            critic1_target: critic1.clone(),
            critic2_target: critic2.clone(),
            actor,
            critic1,
            critic2,
            sample_rng,
            noise_rng,
            batch: Batch::new(b, obs_dim, act_dim),
            noise: vec![0.0; b * act_dim],
            obs_dim,
            act_dim,
            step: 0,
            w,
            pair: Pair::new(cfg.threads),
            cfg,
        }
    }

    /// Updates done so far.
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// Everything the next update depends on besides the buffer, to continue a run bit for bit.
    pub fn state(&self) -> LearnerState {
        let mut tensors: Vec<(String, Vec<f32>)> =
            self.nets().iter().map(|(n, m)| (n.to_string(), m.params.clone())).collect();
        for (name, adam) in self.adams() {
            let (m, v) = adam.moments();
            tensors.push((format!("{name}.m"), m.to_vec()));
            tensors.push((format!("{name}.v"), v.to_vec()));
        }
        let t = [self.actor_adam.t, self.critic1_adam.t, self.critic2_adam.t];
        LearnerState { step: self.step, tensors, adam_t: t, rngs: [self.sample_rng.state(), self.noise_rng.state()] }
    }

    /// Puts a saved state back into a learner built with the same dims and config; the error
    /// names the first tensor that is missing or has another size.
    pub fn restore(&mut self, s: &LearnerState) -> std::result::Result<(), RestoreError> {
        let get = |name: &str| {
            s.tensors
                .iter()
                .find(|(n, _)| n == name)
                .map(|(_, v)| v.as_slice())
                .ok_or_else(|| RestoreError::Missing(name.to_string()))
        };
        let mut nets = [
            &mut self.actor,
            &mut self.actor_target,
            &mut self.critic1,
            &mut self.critic2,
            &mut self.critic1_target,
            &mut self.critic2_target,
        ];
        for (net, name) in nets.iter_mut().zip(NET_NAMES) {
            let v = get(name)?;
            if v.len() != net.params.len() {
                return Err(RestoreError::Size { name, saved: v.len(), want: net.params.len() });
            }
            net.params.copy_from_slice(v);
        }
        let adams = [&mut self.actor_adam, &mut self.critic1_adam, &mut self.critic2_adam];
        for ((adam, name), t) in adams.into_iter().zip(ADAM_NAMES).zip(s.adam_t) {
            if !adam.set_moments(get(&format!("{name}.m"))?, get(&format!("{name}.v"))?, t) {
                return Err(RestoreError::Moments(name));
            }
        }
        self.sample_rng = Rng::from_state(s.rngs[0]);
        self.noise_rng = Rng::from_state(s.rngs[1]);
        self.step = s.step;
        Ok(())
    }

    fn nets(&self) -> [(&'static str, &Mlp); 6] {
        let m =
            [&self.actor, &self.actor_target, &self.critic1, &self.critic2, &self.critic1_target, &self.critic2_target];
        std::array::from_fn(|i| (NET_NAMES[i], m[i]))
    }

    fn adams(&self) -> impl Iterator<Item = (&'static str, &Adam)> {
        ADAM_NAMES.into_iter().zip([&self.actor_adam, &self.critic1_adam, &self.critic2_adam])
    }

    /// Multiply-adds of one critic-only update and of one update with the delayed actor step
    /// (what this implementation computes; for GFLOP/s).
    pub fn macs_per_update(&self) -> (u64, u64) {
        let b = self.cfg.batch_size as u64;
        let (a, c) = (self.actor.macs() as u64, self.critic1.macs() as u64);
        let c_in = (self.obs_dim + self.act_dim) as u64 * self.cfg.hidden[0] as u64;
        let critic = a + 2 * c + 2 * c + 2 * (2 * c - c_in); // π'(s'), targets, fwd, bwd
        let a_in = self.obs_dim as u64 * self.cfg.hidden[0] as u64;
        let actor = a + c + c + (2 * a - a_in); // π(s), Q1 fwd, Q1 bwd to input, actor bwd
        (b * critic, b * (critic + actor))
    }

    /// Draws the clipped target-policy noise for the current batch.
    fn draw_noise(&mut self) {
        let (s, c) = (self.cfg.policy_noise, self.cfg.noise_clip);
        for n in &mut self.noise {
            *n = (self.noise_rng.normal() * s).clamp(-c, c);
        }
    }

    /// One update on a given batch and given (already clipped) target noise. `train_step` is
    /// `sample + draw noise + update`; tests call this directly to feed two implementations.
    pub fn update(&mut self, batch: &Batch, noise: &[f32]) -> Metrics {
        self.step += 1;
        let mut m = Metrics { step: self.step, ..Default::default() };
        self.critic_step(batch, noise, &mut m, true);
        if !self.step.is_multiple_of(self.cfg.policy_freq) {
            return m;
        }
        // The actor sees the critic *after* this update's critic step, as in the reference.
        self.actor_grads(batch, &mut m);
        self.actor_step_and_targets();
        m
    }

    /// Steps 1–2: the Bellman target, the gradients of the twin-critic loss and (if `apply`)
    /// one Adam step per critic. Each critic runs on its own side of the pair.
    fn critic_step(&mut self, batch: &Batch, noise: &[f32], m: &mut Metrics, apply: bool) {
        let (od, ad, b) = (self.obs_dim, self.act_dim, self.cfg.batch_size);
        let (bf, discount, pair, w) = (b as f32, self.cfg.discount, &mut self.pair, &mut self.w);

        // 1. Critic target (no gradients): smoothed target action, twin-min, masked bootstrap.
        w.actor_target.input_mut().copy_from_slice(&batch.next_obs);
        let actor_target = &self.actor_target;
        let (mut lo, mut hi) = w.actor_target.split_rows(b / 2);
        pair.join(|| actor_target.forward_rows(&mut lo), || actor_target.forward_rows(&mut hi));
        let next_act = &mut w.d_pi; // scratch until the actor step
        for ((a, &p), &n) in next_act.iter_mut().zip(w.actor_target.output()).zip(noise) {
            *a = (p + n).clamp(-1.0, 1.0);
        }
        concat_rows(w.c1_target.input_mut(), &batch.next_obs, od, next_act, ad);
        w.c2_target.input_mut().copy_from_slice(w.c1_target.input());
        let (c1t, c2t) = (&self.critic1_target, &self.critic2_target);
        let (t1, t2) = (&mut w.c1_target, &mut w.c2_target);
        pair.join(|| c1t.forward(t1), || c2t.forward(t2));
        let (q1t, q2t) = (w.c1_target.output(), w.c2_target.output());
        for i in 0..b {
            w.target[i] = batch.reward[i] + batch.not_done[i] * discount * q1t[i].min(q2t[i]);
        }

        // 2. Critic regression on the dataset action; the MSE gradient is 2(Q − y)/B per critic.
        concat_rows(w.c1.input_mut(), &batch.obs, od, &batch.act, ad);
        w.c2.input_mut().copy_from_slice(w.c1.input());
        let target = &w.target;
        let (c1, c2, adam1, adam2) =
            (&mut self.critic1, &mut self.critic2, &mut self.critic1_adam, &mut self.critic2_adam);
        let ((tape1, d1, g1), (tape2, d2, g2)) =
            ((&mut w.c1, &mut w.d_q1, &mut w.g_c1), (&mut w.c2, &mut w.d_q2, &mut w.g_c2));
        let fit = |critic: &mut Mlp, adam: &mut Adam, tape: &mut Tape, d: &mut [f32], g: &mut [f32]| {
            let loss = regress(critic, tape, target, d, g);
            if apply {
                adam.step(&mut critic.params, g);
            }
            loss
        };
        let (l1, l2) = pair.join(|| fit(c1, adam1, tape1, d1, g1), || fit(c2, adam2, tape2, d2, g2));
        m.critic_loss = Some(l1 + l2);
        m.q_mean = Some(w.c1.output().iter().sum::<f32>() / bf);
        m.target_q_mean = Some(w.target.iter().sum::<f32>() / bf);
    }

    /// Step 3: λ and the gradient of the actor loss through Q1 (critic gradients not needed).
    /// Everything but λ and the parameter gradients is per sample, so each side of the pair
    /// takes half of the batch's rows.
    fn actor_grads(&mut self, batch: &Batch, m: &mut Metrics) {
        let (od, ad, b) = (self.obs_dim, self.act_dim, self.cfg.batch_size);
        let (bf, alpha, pair, w) = (b as f32, self.cfg.alpha, &mut self.pair, &mut self.w);
        let (actor, critic, half) = (&self.actor, &self.critic1, b / 2);
        w.actor.input_mut().copy_from_slice(&batch.obs);
        {
            let ((mut a0, mut a1), (mut q0, mut q1)) = (w.actor.split_rows(half), w.c1.split_rows(half));
            let (obs0, obs1) = batch.obs.split_at(half * od);
            let policy_q = |a: &mut TapeRows, q: &mut TapeRows, obs: &[f32]| {
                actor.forward_rows(a);
                concat_rows(q.input_mut(), obs, od, a.output(), ad);
                critic.forward_rows(q);
            };
            pair.join(|| policy_q(&mut a0, &mut q0, obs0), || policy_q(&mut a1, &mut q1, obs1));
        }
        let q = w.c1.output();
        let q_mean = q.iter().sum::<f32>() / bf;
        // λ is a constant of the loss (detached): no gradient flows through mean|Q|.
        let (lambda, bc_weight) = match alpha {
            Some(alpha) => (alpha / (q.iter().map(|v| v.abs()).sum::<f32>() / bf), 1.0),
            None => (1.0, 0.0),
        };
        w.d_q1.fill(-lambda / bf);
        let n_act = (b * ad) as f32;
        let (q0, q1) = w.c1.split_rows(half);
        let (dq0, dq1) = w.d_q1.split_at(half);
        let (din0, din1) = w.d_critic_in.split_at_mut(half * (od + ad));
        let (pi, (dpi0, dpi1)) = (w.actor.output(), w.d_pi.split_at_mut(half * ad));
        let (act0, act1) = batch.act.split_at(half * ad);
        // ∂/∂π of −λ·mean Q (the action columns of ∂Q/∂input) plus the BC term; returns Σ error².
        let grad_pi = |mut q: TapeRows, dq: &[f32], d_in: &mut [f32], d_pi: &mut [f32], pi: &[f32], act: &[f32]| {
            critic.backward_rows(&mut q, dq, None, Some(d_in));
            let mut sq = 0.0f32;
            for (i, (row, d_in_row)) in d_pi.chunks_exact_mut(ad).zip(d_in.chunks_exact(od + ad)).enumerate() {
                for j in 0..ad {
                    let e = pi[i * ad + j] - act[i * ad + j];
                    sq += e * e;
                    row[j] = d_in_row[od + j] + bc_weight * 2.0 * e / n_act;
                }
            }
            sq
        };
        let (pi0, pi1) = pi.split_at(half * ad);
        let (s0, s1) =
            pair.join(|| grad_pi(q0, dq0, din0, dpi0, pi0, act0), || grad_pi(q1, dq1, din1, dpi1, pi1, act1));
        let mse = (s0 + s1) / n_act;
        m.actor_loss = Some(-lambda * q_mean + bc_weight * mse);
        m.bc_loss = Some(mse);
        m.lambda = alpha.map(|_| lambda);
        self.actor.backward_split(&mut w.actor, &w.d_pi, &mut w.g_actor, pair);
    }

    /// Step 3's Adam step on the actor, then Polyak averaging of all three targets.
    fn actor_step_and_targets(&mut self) {
        let tau = self.cfg.tau;
        let [h0, h1] = self.actor_adam.step_halves(&mut self.actor.params, &self.w.g_actor);
        let (at0, at1) = self.actor_target.params.split_at_mut(h1.start);
        let (c1t, c2t) = (&mut self.critic1_target.params, &mut self.critic2_target.params);
        let (c1, c2) = (&self.critic1.params, &self.critic2.params);
        self.pair.join(
            || {
                soft_update(at0, h0.run(), tau);
                soft_update(c1t, c1, tau);
            },
            || {
                soft_update(at1, h1.run(), tau);
                soft_update(c2t, c2, tau);
            },
        );
    }

    /// Gradients left by the last loss evaluation: (actor, critic1, critic2), which the gradient
    /// checks compare with finite differences.
    pub fn grads(&self) -> (&[f32], &[f32], &[f32]) {
        (&self.w.g_actor, &self.w.g_c1, &self.w.g_c2)
    }

    /// Evaluates the losses and their gradients without stepping anything (see [`Td3Bc::grads`]).
    pub fn loss_grads(&mut self, batch: &Batch, noise: &[f32]) -> Metrics {
        let mut m = Metrics::default();
        self.critic_step(batch, noise, &mut m, false);
        self.actor_grads(batch, &mut m);
        m
    }

    /// Samples a minibatch and target noise from the learner's seeded streams, then updates.
    pub fn sample_and_update(&mut self, buffer: &ReplayBuffer) -> Metrics {
        let mut batch = std::mem::replace(&mut self.batch, Batch::new(0, 0, 0));
        buffer.sample(&mut self.sample_rng, &mut batch);
        self.draw_noise();
        let noise = std::mem::take(&mut self.noise);
        let m = self.update(&batch, &noise);
        self.noise = noise;
        self.batch = batch;
        m
    }
}

/// One critic's regression onto `target`: forward, loss mean (Q − y)², gradient 2(Q − y)/B, backward.
fn regress(critic: &Mlp, tape: &mut Tape, target: &[f32], d_q: &mut [f32], grads: &mut [f32]) -> f32 {
    critic.forward(tape);
    let bf = target.len() as f32;
    let mut loss = 0.0f32;
    for ((d, &q), &y) in d_q.iter_mut().zip(tape.output()).zip(target) {
        let e = q - y;
        loss += e * e;
        *d = 2.0 * e / bf;
    }
    critic.backward(tape, d_q, Some(grads), None);
    loss / bf
}

impl Learner for Td3Bc {
    fn algo(&self) -> &'static str {
        if self.cfg.alpha.is_some() { "td3bc" } else { "td3" }
    }
    fn seed(&self) -> u64 {
        self.cfg.seed
    }
    fn config_json(&self) -> String {
        serde_json::to_string(&self.cfg).unwrap_or_default()
    }
    fn train_step(&mut self, buffer: &ReplayBuffer) -> Metrics {
        self.sample_and_update(buffer)
    }
    fn actor(&self) -> &Mlp {
        &self.actor
    }
    fn critics(&self) -> Option<[&Mlp; 2]> {
        Some([&self.critic1, &self.critic2])
    }
}
