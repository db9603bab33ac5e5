//! The test oracle: the TD3+BC and BC updates written op by op with candle-core tensors and
//! autograd (`Var` + `backward()`), started from the same weights as a fused learner. It is
//! deliberately plain (every op allocates) and several times slower; the fused path in `nn.rs`
//! must reproduce it. Set `RAYON_NUM_THREADS=1` to keep candle's gemm off the thread pool.
use candle_core::{Device, Result, Tensor, Var, backprop::GradStore};
use cassette_learn::train::Metrics;
use cassette_learn::train::buffer::Batch;
use cassette_learn::train::nn::{Mlp, Output};
use cassette_learn::train::td3_bc::{Td3Bc, Td3BcConfig};

/// A candle copy of an [`Mlp`]: one `Var` per weight `[out, in]` and bias `[out]`.
pub struct CandleMlp {
    layers: Vec<(Var, Var)>,
    output: Output,
}

impl CandleMlp {
    pub fn from_mlp(m: &Mlp) -> Result<Self> {
        let dev = Device::Cpu;
        let layers = (0..m.layers())
            .map(|i| {
                let (w, b) = m.layer_ranges(i);
                let (nin, nout) = (m.sizes[i], m.sizes[i + 1]);
                Ok((Var::from_slice(&m.params[w], (nout, nin), &dev)?, Var::from_slice(&m.params[b], nout, &dev)?))
            })
            .collect::<Result<_>>()?;
        Ok(CandleMlp { layers, output: m.output })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mut h = x.clone();
        for (i, (w, b)) in self.layers.iter().enumerate() {
            h = h.matmul(&w.as_tensor().t()?)?.broadcast_add(b.as_tensor())?;
            if i + 1 < self.layers.len() {
                h = h.relu()?;
            } else if self.output == Output::Tanh {
                h = h.tanh()?;
            }
        }
        Ok(h)
    }

    pub fn vars(&self) -> Vec<&Var> {
        self.layers.iter().flat_map(|(w, b)| [w, b]).collect()
    }

    /// The parameters flattened in `Mlp::params` order, for comparison with the fused path.
    pub fn flat_params(&self) -> Result<Vec<f32>> {
        let mut out = vec![];
        for v in self.vars() {
            out.extend(v.as_tensor().flatten_all()?.to_vec1::<f32>()?);
        }
        Ok(out)
    }

    /// target ← τ·source + (1 − τ)·target
    fn soft_update_from(&self, source: &CandleMlp, tau: f64) -> Result<()> {
        for (t, s) in self.vars().into_iter().zip(source.vars()) {
            t.set(&((s.as_tensor() * tau)? + (t.as_tensor() * (1.0 - tau))?)?)?;
        }
        Ok(())
    }
}

/// Adam written with tensor ops, same formulation as `nn::Adam`.
pub struct CandleAdam {
    lr: f64,
    t: i32,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
}

impl CandleAdam {
    pub fn new(vars: &[&Var], lr: f32) -> Result<Self> {
        let zeros = vars.iter().map(|v| v.as_tensor().zeros_like()).collect::<Result<Vec<_>>>()?;
        Ok(CandleAdam { lr: lr as f64, t: 0, m: zeros.clone(), v: zeros })
    }

    pub fn step(&mut self, vars: &[&Var], grads: &GradStore) -> Result<()> {
        let (b1, b2, eps) = (0.9f32 as f64, 0.999f32 as f64, 1e-8f32 as f64);
        self.t += 1;
        let step_size = (self.lr / (1.0 - b1.powi(self.t))) as f32 as f64;
        let bc2_sqrt = ((1.0 - b2.powi(self.t)).sqrt()) as f32 as f64;
        for (i, var) in vars.iter().enumerate() {
            let Some(g) = grads.get(var.as_tensor()) else { continue };
            self.m[i] = ((&self.m[i] * b1)? + (g * (1.0 - b1))?)?;
            self.v[i] = ((&self.v[i] * b2)? + (g.sqr()? * (1.0 - b2))?)?;
            let denom = ((self.v[i].sqrt()? / bc2_sqrt)? + eps)?;
            let upd = ((&self.m[i] / &denom)? * step_size)?;
            var.set(&(var.as_tensor() - upd)?)?;
        }
        Ok(())
    }
}

/// TD3+BC (or TD3 with `alpha: None`) in candle ops.
pub struct CandleTd3Bc {
    pub cfg: Td3BcConfig,
    od: usize,
    ad: usize,
    step: u64,
    pub actor: CandleMlp,
    actor_target: CandleMlp,
    pub critic1: CandleMlp,
    pub critic2: CandleMlp,
    critic1_target: CandleMlp,
    critic2_target: CandleMlp,
    actor_adam: CandleAdam,
    critic_adam: [CandleAdam; 2],
}

fn tensor(x: &[f32], rows: usize, cols: usize) -> Result<Tensor> {
    Tensor::from_slice(x, (rows, cols), &Device::Cpu)
}

fn scalar(t: &Tensor) -> Result<f32> {
    t.to_scalar::<f32>()
}

impl CandleTd3Bc {
    /// Copies the current weights of a fused learner (call before either is updated).
    pub fn from_fused(f: &Td3Bc) -> Result<Self> {
        let (od, ad) = (f.actor.in_dim(), f.actor.out_dim());
        let actor = CandleMlp::from_mlp(&f.actor)?;
        let critic1 = CandleMlp::from_mlp(&f.critic1)?;
        let critic2 = CandleMlp::from_mlp(&f.critic2)?;
        Ok(CandleTd3Bc {
            actor_adam: CandleAdam::new(&actor.vars(), f.cfg.actor_lr)?,
            critic_adam: [
                CandleAdam::new(&critic1.vars(), f.cfg.critic_lr)?,
                CandleAdam::new(&critic2.vars(), f.cfg.critic_lr)?,
            ],
            actor_target: CandleMlp::from_mlp(&f.actor_target)?,
            critic1_target: CandleMlp::from_mlp(&f.critic1_target)?,
            critic2_target: CandleMlp::from_mlp(&f.critic2_target)?,
            actor,
            critic1,
            critic2,
            cfg: f.cfg.clone(),
            od,
            ad,
            step: 0,
        })
    }

    /// One update; mirrors `Td3Bc::update`.
    pub fn update(&mut self, batch: &Batch, noise: &[f32]) -> Result<Metrics> {
        self.step += 1;
        let (b, od, ad, cfg) = (batch.size, self.od, self.ad, &self.cfg);
        let s = tensor(&batch.obs, b, od)?;
        let a = tensor(&batch.act, b, ad)?;
        let s2 = tensor(&batch.next_obs, b, od)?;
        let r = tensor(&batch.reward, b, 1)?;
        let nd = tensor(&batch.not_done, b, 1)?;
        let mut m = Metrics { step: self.step, ..Default::default() };

        let next_a = (self.actor_target.forward(&s2)? + tensor(noise, b, ad)?)?.clamp(-1f32, 1f32)?;
        let s2a = Tensor::cat(&[&s2, &next_a], 1)?;
        let q_next = self.critic1_target.forward(&s2a)?.minimum(&self.critic2_target.forward(&s2a)?)?;
        let y = (&r + ((&nd * &q_next)? * cfg.discount as f64)?)?.detach();

        let sa = Tensor::cat(&[&s, &a], 1)?;
        let q1 = self.critic1.forward(&sa)?;
        let q2 = self.critic2.forward(&sa)?;
        let loss = ((&q1 - &y)?.sqr()?.mean_all()? + (&q2 - &y)?.sqr()?.mean_all()?)?;
        m.critic_loss = Some(scalar(&loss)?);
        m.q_mean = Some(scalar(&q1.mean_all()?)?);
        m.target_q_mean = Some(scalar(&y.mean_all()?)?);
        let grads = loss.backward()?;
        self.critic_adam[0].step(&self.critic1.vars(), &grads)?;
        self.critic_adam[1].step(&self.critic2.vars(), &grads)?;

        if !self.step.is_multiple_of(cfg.policy_freq) {
            return Ok(m);
        }
        let pi = self.actor.forward(&s)?;
        let q = self.critic1.forward(&Tensor::cat(&[&s, &pi], 1)?)?;
        let bc = (&pi - &a)?.sqr()?.mean_all()?;
        let loss = match cfg.alpha {
            Some(alpha) => {
                let lambda = alpha / scalar(&q.abs()?.mean_all()?)?; // a plain number: detached
                m.lambda = Some(lambda);
                ((q.mean_all()? * -(lambda as f64))? + &bc)?
            }
            None => q.mean_all()?.neg()?,
        };
        m.actor_loss = Some(scalar(&loss)?);
        m.bc_loss = Some(scalar(&bc)?);
        let grads = loss.backward()?;
        self.actor_adam.step(&self.actor.vars(), &grads)?;
        let tau = cfg.tau as f64;
        self.critic1_target.soft_update_from(&self.critic1, tau)?;
        self.critic2_target.soft_update_from(&self.critic2, tau)?;
        self.actor_target.soft_update_from(&self.actor, tau)?;
        Ok(m)
    }
}

/// BC in candle ops.
pub struct CandleBc {
    pub actor: CandleMlp,
    adam: CandleAdam,
}

impl CandleBc {
    pub fn from_fused(f: &cassette_learn::train::bc::Bc) -> Result<Self> {
        let actor = CandleMlp::from_mlp(&f.actor)?;
        Ok(CandleBc { adam: CandleAdam::new(&actor.vars(), f.cfg.lr)?, actor })
    }

    pub fn update(&mut self, batch: &Batch) -> Result<f32> {
        let ad = self.actor.layers.last().map(|(w, _)| w.as_tensor().dims()[0]).unwrap_or(0);
        let od = self.actor.layers[0].0.as_tensor().dims()[1];
        let s = tensor(&batch.obs, batch.size, od)?;
        let a = tensor(&batch.act, batch.size, ad)?;
        let loss = (self.actor.forward(&s)? - a)?.sqr()?.mean_all()?;
        let grads = loss.backward()?;
        self.adam.step(&self.actor.vars(), &grads)?;
        scalar(&loss)
    }
}
