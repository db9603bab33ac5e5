//! Saves a learner as a policy checkpoint ("cassette-actor-v1", read and written by
//! `policy::checkpoint`): the actor, the critics, the state normaliser and the action bounds, with
//! the observation/action spec, the algorithm, the seed and the config in `__metadata__`. The
//! policy module loads it as an expert.
use crate::train::Learner;
use crate::train::buffer::{ActionScale, Normalizer};
use crate::train::nn::Mlp;
use cassette_data::dataset::DatasetSpec;
use cassette_data::error::{Error, Result};
use cassette_sim::policy::checkpoint::{self, ActorWeights, CheckpointMeta, ExtraTensor, LayerWeights};
use std::path::Path;

fn layers(m: &Mlp) -> Vec<LayerWeights> {
    (0..m.layers())
        .map(|i| {
            let (w, b) = m.layer_ranges(i);
            LayerWeights {
                weight: m.params[w].to_vec(),
                bias: m.params[b].to_vec(),
                out: m.sizes[i + 1],
                inp: m.sizes[i],
            }
        })
        .collect()
}

/// The checkpoint as bytes. `path` only labels errors.
pub fn checkpoint_bytes(
    path: &Path,
    learner: &dyn Learner,
    normalizer: &Normalizer,
    action_scale: &ActionScale,
    spec: &DatasetSpec,
) -> Result<Vec<u8>> {
    let actor = learner.actor();
    let (od, ad) = (actor.in_dim(), actor.out_dim());
    let check = |field: &str, got: usize, want: usize| {
        if got == want {
            Ok(())
        } else {
            Err(Error::invalid(
                path,
                field,
                format!(
                    "has {got} entries but the actor has {want}; save with the buffer and spec the learner was trained on"
                ),
            ))
        }
    };
    check("spec.observations", spec.obs_dim(), od)?;
    check("spec.actions", spec.act_dim(), ad)?;
    check("obs_mean", normalizer.mean.len(), od)?;
    check("obs_std", normalizer.std.len(), od)?;
    check("action_low", action_scale.low.len(), ad)?;
    check("action_high", action_scale.high.len(), ad)?;

    let weights = ActorWeights {
        layers: layers(actor),
        obs_mean: normalizer.mean.clone(),
        obs_std: normalizer.std.clone(),
        action_low: action_scale.low.clone(),
        action_high: action_scale.high.clone(),
    };
    let names = |dims: &[cassette_data::dataset::Dim]| dims.iter().map(|d| d.name.clone()).collect();
    let config = learner.config_json();
    let meta = CheckpointMeta {
        observation_layout: spec.observation_layout.clone(),
        observation_names: names(&spec.observations),
        action_names: names(&spec.actions),
        algo: learner.algo().into(),
        seed: learner.seed(),
        config: serde_json::from_str(&config)
            .map_err(|e| Error::invalid(path, "__metadata__.config", format!("not JSON: {e}")))?,
    };
    // The critics ride along (the policy loader ignores them).
    let critics: Vec<(String, Vec<usize>, &[f32])> = learner
        .critics()
        .into_iter()
        .flat_map(|[c1, c2]| [("critic1", c1), ("critic2", c2)])
        .flat_map(|(prefix, m)| {
            (0..m.layers()).flat_map(move |i| {
                let (w, b) = m.layer_ranges(i);
                [
                    (format!("{prefix}.{i}.weight"), vec![m.sizes[i + 1], m.sizes[i]], &m.params[w]),
                    (format!("{prefix}.{i}.bias"), vec![m.sizes[i + 1]], &m.params[b]),
                ]
            })
        })
        .collect();
    let extra: Vec<ExtraTensor> = critics
        .iter()
        .map(|(name, shape, data)| ExtraTensor { name: name.as_str(), shape: shape.as_slice(), data })
        .collect();
    checkpoint::to_bytes(path, &weights, &meta, &extra)
}

/// Saves the learner's actor (and critics) with the normaliser, action bounds and dataset spec,
/// atomically (`output::write_file`), so a crash never leaves half a checkpoint.
pub fn save_checkpoint(
    path: &Path,
    learner: &dyn Learner,
    normalizer: &Normalizer,
    action_scale: &ActionScale,
    spec: &DatasetSpec,
) -> Result<()> {
    cassette_data::output::write_file(path, &checkpoint_bytes(path, learner, normalizer, action_scale, spec)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::td3_bc::{Td3Bc, Td3BcConfig};
    use cassette_data::dataset::Dim;
    use safetensors::{Dtype, SafeTensors};

    fn spec(od: usize, ad: usize) -> DatasetSpec {
        DatasetSpec {
            observation_layout: "test3".into(),
            observations: (0..od).map(|i| Dim::new(format!("o{i}"), "1")).collect(),
            actions: (0..ad).map(|i| Dim::new(format!("a{i}"), "rad")).collect(),
            reward_terms: vec![],
            qpos_dim: None,
            qvel_dim: None,
            control_hz: 40.0,
            sim_hz: Some(2000.0),
            infos: Vec::new(),
        }
    }

    #[test]
    fn checkpoint_has_the_documented_names_shapes_and_metadata() {
        let cfg = Td3BcConfig { hidden: vec![8, 6], batch_size: 4, seed: 11, ..Default::default() };
        let learner = Td3Bc::new(3, 2, cfg);
        let norm = Normalizer { mean: vec![1.0, 2.0, 3.0], std: vec![0.5, 1.0, 2.0] };
        let scale = ActionScale { low: vec![-1.0, 0.0], high: vec![1.0, 2.0] };
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("policy.safetensors");
        save_checkpoint(&path, &learner, &norm, &scale, &spec(3, 2)).unwrap();

        let bytes = std::fs::read(&path).unwrap();
        let st = SafeTensors::deserialize(&bytes).unwrap();
        let shape = |n: &str| st.tensor(n).unwrap().shape().to_vec();
        assert_eq!(shape("actor.0.weight"), vec![8, 3]);
        assert_eq!(shape("actor.1.weight"), vec![6, 8]);
        assert_eq!(shape("actor.2.weight"), vec![2, 6]);
        assert_eq!(shape("actor.2.bias"), vec![2]);
        assert_eq!(shape("critic1.0.weight"), vec![8, 5]);
        assert_eq!(shape("critic2.2.bias"), vec![1]);
        assert_eq!(shape("obs_std"), vec![3]);
        assert_eq!(shape("action_high"), vec![2]);
        assert!(st.names().iter().all(|n| st.tensor(n).unwrap().dtype() == Dtype::F32));
        let w: Vec<f32> = st
            .tensor("actor.1.weight")
            .unwrap()
            .data()
            .chunks(4)
            .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
            .collect();
        assert_eq!(&w[..], &learner.actor.params[learner.actor.layer_ranges(1).0]);
        let hi: Vec<f32> = st
            .tensor("action_high")
            .unwrap()
            .data()
            .chunks(4)
            .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
            .collect();
        assert_eq!(hi, vec![1.0, 2.0]);

        let (_, meta) = SafeTensors::read_metadata(&bytes).unwrap();
        let md = meta.metadata().as_ref().unwrap();
        assert_eq!(md["format"], "cassette-actor-v1");
        assert_eq!((md["activation"].as_str(), md["output"].as_str()), ("relu", "tanh"));
        assert_eq!(md["observation_layout"], "test3");
        assert_eq!(md["observation_names"], r#"["o0","o1","o2"]"#);
        assert_eq!(md["action_names"], r#"["a0","a1"]"#);
        assert_eq!((md["algo"].as_str(), md["seed"].as_str()), ("td3bc", "11"));
        let cfg: Td3BcConfig = serde_json::from_str(&md["config"]).unwrap();
        assert_eq!(cfg.hidden, vec![8, 6]);
    }

    #[test]
    fn mismatched_spec_is_an_error_not_a_bad_file() {
        let learner = Td3Bc::new(3, 2, Td3BcConfig { hidden: vec![4], batch_size: 2, ..Default::default() });
        let norm = Normalizer { mean: vec![0.0; 3], std: vec![1.0; 3] };
        let scale = ActionScale { low: vec![-1.0; 2], high: vec![1.0; 2] };
        let e = checkpoint_bytes(Path::new("x.safetensors"), &learner, &norm, &scale, &spec(4, 2)).unwrap_err();
        assert!(e.to_string().contains("spec.observations"), "{e}");
    }
}
