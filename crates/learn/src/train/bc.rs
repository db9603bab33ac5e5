//! Behaviour cloning: the TD3+BC actor alone (256-256 ReLU, tanh output in the scaled action
//! space), regressed onto the dataset actions with MSE and Adam. It needs no rewards, so it is
//! the first thing to learn on any dataset and the floor the RL learners should beat.
use crate::train::buffer::{Batch, ReplayBuffer};
use crate::train::fork_join::Pair;
use crate::train::nn::{Adam, Mlp, Output, Tape};
use crate::train::td3_bc::widths;
use crate::train::{Learner, Metrics};
use cassette_data::rng::Rng;
use serde::{Deserialize, Serialize};

/// Hyperparameters; the defaults match the TD3+BC actor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BcConfig {
    /// Hidden layer widths of the actor (ReLU between layers).
    pub hidden: Vec<usize>,
    /// Adam learning rate.
    pub lr: f32,
    /// Transitions per minibatch.
    pub batch_size: usize,
    /// Seeds initialisation and minibatch sampling.
    pub seed: u64,
    /// 1 runs on the caller's thread; 2 or more splits each update over two threads (batch rows
    /// in the forward pass, gradient rows in the backward pass). Bit-identical either way.
    /// Not saved with the config: it does not change the numbers, so checkpoints compare.
    #[serde(skip)]
    pub threads: usize,
}

impl Default for BcConfig {
    fn default() -> Self {
        BcConfig { hidden: vec![256, 256], lr: 3e-4, batch_size: 256, seed: 0, threads: 1 }
    }
}

pub struct Bc {
    pub cfg: BcConfig,
    act_dim: usize,
    step: u64,
    pub actor: Mlp,
    adam: Adam,
    sample_rng: Rng,
    batch: Batch,
    tape: Tape,
    grads: Vec<f32>,
    d_pi: Vec<f32>,
    pair: Pair,
}

impl Bc {
    pub fn new(obs_dim: usize, act_dim: usize, cfg: BcConfig) -> Self {
        let mut rng = Rng::new(cfg.seed);
        // Same streams as TD3+BC: with equal seeds both start from the same actor.
        let actor = Mlp::new(&widths(obs_dim, &cfg.hidden, act_dim), Output::Tanh, &mut rng.fork(1));
        let (_, _) = (rng.fork(2), rng.fork(3));
        let sample_rng = rng.fork(4);
        let tape = Tape::new(&actor, cfg.batch_size);
        Bc {
            pair: Pair::new(cfg.threads),
            adam: Adam::new(actor.params.len(), cfg.lr),
            grads: vec![0.0; actor.params.len()],
            d_pi: vec![0.0; cfg.batch_size * act_dim],
            batch: Batch::new(cfg.batch_size, obs_dim, act_dim),
            tape,
            actor,
            sample_rng,
            act_dim,
            step: 0,
            cfg,
        }
    }

    /// One update on a given batch: loss = mean (π(s) − a)² over all action entries.
    pub fn update(&mut self, batch: &Batch) -> Metrics {
        self.step += 1;
        let mse = self.loss_grads(batch);
        let [lo, hi] = self.adam.step_halves(&mut self.actor.params, &self.grads);
        self.pair.join(|| lo.run(), || hi.run());
        Metrics { step: self.step, actor_loss: Some(mse), bc_loss: Some(mse), ..Default::default() }
    }

    /// The loss, with its gradient left for [`Bc::grads`]; nothing is stepped.
    pub fn loss_grads(&mut self, batch: &Batch) -> f32 {
        self.tape.input_mut().copy_from_slice(&batch.obs);
        let (actor, half) = (&self.actor, self.cfg.batch_size / 2);
        let (mut lo, mut hi) = self.tape.split_rows(half);
        self.pair.join(|| actor.forward_rows(&mut lo), || actor.forward_rows(&mut hi));
        let n = (self.cfg.batch_size * self.act_dim) as f32;
        let mut mse = 0.0f32;
        for ((d, &p), &a) in self.d_pi.iter_mut().zip(self.tape.output()).zip(&batch.act) {
            let e = p - a;
            mse += e * e;
            *d = 2.0 * e / n;
        }
        self.actor.backward_split(&mut self.tape, &self.d_pi, &mut self.grads, &mut self.pair);
        mse / n
    }

    /// The actor's gradients left by the last update (the gradient checks read them).
    pub fn grads(&self) -> &[f32] {
        &self.grads
    }
}

impl Learner for Bc {
    fn algo(&self) -> &'static str {
        "bc"
    }
    fn seed(&self) -> u64 {
        self.cfg.seed
    }
    fn config_json(&self) -> String {
        serde_json::to_string(&self.cfg).unwrap_or_default()
    }
    fn train_step(&mut self, buffer: &ReplayBuffer) -> Metrics {
        let mut batch = std::mem::replace(&mut self.batch, Batch::new(0, 0, 0));
        buffer.sample(&mut self.sample_rng, &mut batch);
        let m = self.update(&batch);
        self.batch = batch;
        m
    }
    fn actor(&self) -> &Mlp {
        &self.actor
    }
    fn critics(&self) -> Option<[&Mlp; 2]> {
        None
    }
}
