//! The apex feed-forward expert: x = (obs - obs_mean) / obs_std, then ReLU MLP `actor_layers.*`,
//! then the linear `means` layer (no tanh). Read from the legacy torch file that pickles the module.
use super::mlp::{Linear, Mlp, act_input};
use super::torch::TorchFile;
use super::{Policy, PolicyInfo, PolicyKind};
use cassette_data::error::{Error, Result};
use std::path::Path;

#[derive(Debug, Clone)]
pub struct ApexMlp {
    obs_mean: Vec<f32>,
    obs_std: Vec<f32>,
    mlp: Mlp,
    x: Vec<f32>,
    info: PolicyInfo,
}

impl ApexMlp {
    pub fn open(path: impl AsRef<Path>) -> Result<ApexMlp> {
        Self::from_torch(&TorchFile::open(path)?)
    }

    /// Builds the policy from a file holding `actor_layers.{i}`, `means`, `obs_mean` and `obs_std`.
    pub fn from_torch(f: &TorchFile) -> Result<ApexMlp> {
        let path = f.path.as_path();
        let mut layers = Vec::new();
        let mut names: Vec<String> = (0..)
            .map(|i| format!("actor_layers.{i}"))
            .take_while(|n| f.get(&format!("{n}.weight")).is_some())
            .collect();
        names.push("means".into());
        for n in &names {
            let w = f.require(&format!("{n}.weight"))?;
            let b = f.require(&format!("{n}.bias"))?;
            layers.push(Linear::new(path, n, (&w.shape, &w.data), (&b.shape, &b.data))?);
        }
        let mlp = Mlp::new(path, layers)?;
        let obs_dim = mlp.inp();
        let obs_mean = f.require_shape("obs_mean", &[obs_dim])?.data.clone();
        let obs_std = f.require_shape("obs_std", &[obs_dim])?.data.clone();
        if let Some(i) = obs_std.iter().position(|s| !(s.is_finite() && *s != 0.0)) {
            return Err(Error::invalid(path, "obs_std", format!("element {i} is {}, cannot divide by it", obs_std[i])));
        }
        let state = match &f.root {
            super::pickle::Value::Build { state, .. } => Some(&**state),
            _ => None,
        };
        let mut notes = vec![("obs_mean_len".to_string(), obs_mean.len().to_string())];
        for key in ["env_name", "nonlinearity"] {
            let v = state.and_then(|s| s.get(key));
            let text = match v {
                Some(super::pickle::Value::Str(s)) => s.clone(),
                Some(super::pickle::Value::Global { module, name }) => format!("{module}.{name}"),
                _ => continue,
            };
            notes.push((key.to_string(), text));
        }
        let info = PolicyInfo {
            kind: PolicyKind::Apex,
            path: f.path.clone(),
            obs_dim,
            act_dim: mlp.out(),
            layers: mlp.widths(),
            recurrent: false,
            notes,
        };
        Ok(ApexMlp { obs_mean, obs_std, x: vec![0.0; obs_dim], mlp, info })
    }

    pub fn info(&self) -> &PolicyInfo {
        &self.info
    }
    pub fn obs_mean(&self) -> &[f32] {
        &self.obs_mean
    }
    pub fn obs_std(&self) -> &[f32] {
        &self.obs_std
    }
}

impl Policy for ApexMlp {
    fn obs_dim(&self) -> usize {
        self.info.obs_dim
    }
    fn act_dim(&self) -> usize {
        self.info.act_dim
    }
    fn reset(&mut self) {}
    /// # Panics
    /// If `obs` or `action` has the wrong length (a caller bug, checked once at setup).
    fn act(&mut self, obs: &[f32], action: &mut [f32]) {
        act_input("apex", &self.info, obs, action, &self.obs_mean, &self.obs_std, &mut self.x);
        self.mlp.forward(&self.x, action);
    }
}
