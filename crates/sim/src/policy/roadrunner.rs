//! The roadrunner LSTM experts: a stacked `nn.LSTM` (`lstm.*_l{k}`, PyTorch gate order i, f, g, o)
//! then the linear `means` layer (no tanh). The hidden and cell states carry over between `act` calls
//! and are zeroed by `reset`.
//!
//! The files also hold Welford input statistics (`welford_state_mean`, `welford_state_mean_diff`,
//! `welford_state_n`); roadrunner divides by sqrt(mean_diff / n). In the public files they are 0, 1 and 1
//! (identity), and they are applied as stored so a file with real statistics still runs right.
use super::mlp::{Linear, dot};
use super::pickle::Value;
use super::torch::TorchFile;
use super::{Policy, PolicyInfo, PolicyKind};
use cassette_data::error::{Error, Result};
use std::path::Path;

#[derive(Debug, Clone)]
struct LstmLayer {
    /// [4H, inp] and [4H, H], row-major.
    w_ih: Vec<f32>,
    w_hh: Vec<f32>,
    /// bias_ih + bias_hh.
    bias: Vec<f32>,
    inp: usize,
}

#[derive(Debug, Clone)]
pub struct RoadrunnerLstm {
    layers: Vec<LstmLayer>,
    hidden: usize,
    out: Linear,
    in_mean: Vec<f32>,
    in_std: Vec<f32>,
    /// Per layer: h then c, each `hidden` long.
    h: Vec<Vec<f32>>,
    c: Vec<Vec<f32>>,
    x: Vec<f32>,
    gates: Vec<f32>,
    info: PolicyInfo,
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

impl RoadrunnerLstm {
    pub fn open(path: impl AsRef<Path>) -> Result<RoadrunnerLstm> {
        Self::from_torch(&TorchFile::open(path)?)
    }

    pub fn from_torch(f: &TorchFile) -> Result<RoadrunnerLstm> {
        let path = f.path.as_path();
        let hh0 = f.require("lstm.weight_hh_l0")?;
        let hidden = hh0.shape.get(1).copied().unwrap_or(0);
        if hidden == 0 {
            return Err(Error::invalid(path, "lstm.weight_hh_l0", format!("shape {:?}, want [4H, H]", hh0.shape)));
        }
        let mut layers = Vec::new();
        while f.get(&format!("lstm.weight_ih_l{}", layers.len())).is_some() {
            let k = layers.len();
            let w_ih = f.require(&format!("lstm.weight_ih_l{k}"))?;
            let inp = w_ih.shape.get(1).copied().unwrap_or(0);
            if w_ih.shape != [4 * hidden, inp] || inp == 0 || (k > 0 && inp != hidden) {
                return Err(Error::invalid(
                    path,
                    format!("lstm.weight_ih_l{k}"),
                    format!("shape {:?}, want [{}, in]", w_ih.shape, 4 * hidden),
                ));
            }
            let w_hh = f.require_shape(&format!("lstm.weight_hh_l{k}"), &[4 * hidden, hidden])?;
            let b_ih = f.require_shape(&format!("lstm.bias_ih_l{k}"), &[4 * hidden])?;
            let b_hh = f.require_shape(&format!("lstm.bias_hh_l{k}"), &[4 * hidden])?;
            let bias = b_ih.data.iter().zip(&b_hh.data).map(|(a, b)| a + b).collect();
            layers.push(LstmLayer { w_ih: w_ih.data.clone(), w_hh: w_hh.data.clone(), bias, inp });
        }
        let (w, b) = (f.require("means.weight")?, f.require("means.bias")?);
        let out = Linear::new(path, "means", (&w.shape, &w.data), (&b.shape, &b.data))?;
        if out.inp != hidden {
            return Err(Error::invalid(
                path,
                "means.weight",
                format!("takes {} inputs, the LSTM gives {hidden}", out.inp),
            ));
        }
        let obs_dim = layers[0].inp;
        if let Some(n) = f.root.get("obs_dim").and_then(Value::as_int)
            && n as usize != obs_dim
        {
            return Err(Error::invalid(path, "obs_dim", format!("says {n}, lstm.weight_ih_l0 takes {obs_dim}")));
        }
        let (in_mean, in_std) = welford(f, obs_dim)?;
        let mut notes = Vec::new();
        if let Some(Value::Str(s)) = f.root.get("model_class_name") {
            notes.push(("model_class_name".to_string(), s.clone()));
        }
        let n = layers.len();
        let info = PolicyInfo {
            kind: PolicyKind::Roadrunner,
            path: f.path.clone(),
            obs_dim,
            act_dim: out.out,
            layers: std::iter::repeat_n(hidden, n).chain([out.out]).collect(),
            recurrent: true,
            notes,
        };
        Ok(RoadrunnerLstm {
            h: vec![vec![0.0; hidden]; n],
            c: vec![vec![0.0; hidden]; n],
            x: vec![0.0; obs_dim],
            gates: vec![0.0; 4 * hidden],
            layers,
            hidden,
            out,
            in_mean,
            in_std,
            info,
        })
    }

    pub fn info(&self) -> &PolicyInfo {
        &self.info
    }
}

/// Per-input mean and std from the stored Welford statistics (broadcasting length-1 tensors).
fn welford(f: &TorchFile, obs_dim: usize) -> Result<(Vec<f32>, Vec<f32>)> {
    let widen = |name: &str, default: f32| -> Result<Vec<f32>> {
        match f.get(name) {
            None => Ok(vec![default; obs_dim]),
            Some(t) if t.data.len() == 1 => Ok(vec![t.data[0]; obs_dim]),
            Some(t) if t.data.len() == obs_dim => Ok(t.data.clone()),
            Some(t) => Err(Error::invalid(&f.path, name, format!("{} values for {obs_dim} inputs", t.data.len()))),
        }
    };
    let mean = widen("welford_state_mean", 0.0)?;
    let diff = widen("welford_state_mean_diff", 1.0)?;
    let n = f.root.get("welford_state_n").and_then(Value::as_float).unwrap_or(1.0) as f32;
    let std: Vec<f32> = diff.iter().map(|d| (d / n).sqrt()).collect();
    if let Some(i) = std.iter().position(|s| !(s.is_finite() && *s > 0.0)) {
        return Err(Error::invalid(&f.path, "welford_state_mean_diff", format!("input {i} has std {}", std[i])));
    }
    Ok((mean, std))
}

impl Policy for RoadrunnerLstm {
    fn obs_dim(&self) -> usize {
        self.info.obs_dim
    }
    fn act_dim(&self) -> usize {
        self.info.act_dim
    }
    fn reset(&mut self) {
        self.h.iter_mut().chain(self.c.iter_mut()).for_each(|v| v.fill(0.0));
    }
    /// # Panics
    /// If `obs` or `action` has the wrong length (a caller bug, checked once at setup).
    fn act(&mut self, obs: &[f32], action: &mut [f32]) {
        super::mlp::act_input("roadrunner", &self.info, obs, action, &self.in_mean, &self.in_std, &mut self.x);
        let hd = self.hidden;
        for k in 0..self.layers.len() {
            let l = &self.layers[k];
            // Layer k reads the new hidden state of layer k-1 (already updated this step).
            let (below, here) = self.h.split_at_mut(k);
            let input: &[f32] = if k == 0 { &self.x } else { &below[k - 1] };
            let h = &mut here[0];
            for (g, gate) in self.gates.iter_mut().enumerate() {
                *gate =
                    l.bias[g] + dot(&l.w_ih[g * l.inp..(g + 1) * l.inp], input) + dot(&l.w_hh[g * hd..(g + 1) * hd], h);
            }
            let c = &mut self.c[k];
            for j in 0..hd {
                let i = sigmoid(self.gates[j]);
                let f = sigmoid(self.gates[hd + j]);
                let g = self.gates[2 * hd + j].tanh();
                let o = sigmoid(self.gates[3 * hd + j]);
                c[j] = f * c[j] + i * g;
                h[j] = o * c[j].tanh();
            }
        }
        let top = &self.h[self.layers.len() - 1];
        self.out.forward(top, action);
    }
}
