//! A cassette safetensors checkpoint acts as a collector expert. The checkpoint here carries the
//! apex network with its last layer scaled by 1/10 and the action range ±10, so tanh(y/10)·10 ≈ y:
//! it must walk like apex (a policy our trainer writes is used the same way).
use cassette::policy::checkpoint::{ActorWeights, CheckpointMeta, LayerWeights, save};
use cassette::policy::torch::TorchFile;
use common::*;

mod common;

#[test]
fn a_checkpoint_policy_collects_like_the_expert_it_copies() {
    let tmp = tempfile::tempdir().unwrap();
    let f = TorchFile::open(assets().join(cassette::assets::APEX_POLICY)).unwrap();
    let layer = |name: &str, scale: f32| {
        let (w, b) = (f.require(&format!("{name}.weight")).unwrap(), f.require(&format!("{name}.bias")).unwrap());
        LayerWeights {
            weight: w.data.iter().map(|x| x * scale).collect(),
            bias: b.data.iter().map(|x| x * scale).collect(),
            out: w.shape[0],
            inp: w.shape[1],
        }
    };
    let actor = ActorWeights {
        layers: vec![layer("actor_layers.0", 1.0), layer("actor_layers.1", 1.0), layer("means", 0.1)],
        obs_mean: f.require("obs_mean").unwrap().data.clone(),
        obs_std: f.require("obs_std").unwrap().data.clone(),
        action_low: vec![-10.0; 10],
        action_high: vec![10.0; 10],
    };
    let layout = cassette::sim::observe::Layout::Apex49;
    let meta = CheckpointMeta {
        observation_layout: layout.name().into(),
        observation_names: layout.dims().into_iter().map(|d| d.name).collect(),
        action_names: (0..10).map(|i| format!("a{i}")).collect(),
        algo: "copy-of-apex".into(),
        seed: 0,
        config: serde_json::json!({}),
    };
    let ckpt = tmp.path().join("policy.safetensors");
    save(&ckpt, &actor, &meta, &[]).unwrap();

    let recipe = tmp.path().join("ckpt.toml");
    let text = std::fs::read_to_string(small_recipe(tmp.path(), 1)).unwrap();
    let policy_line = "policy = \"policies/apex/nodelta_neutral_StateEst_symmetry_speed0-3_freq1-2.actor.pt\"";
    std::fs::write(
        &recipe,
        text.replace(policy_line, &format!("policy = {:?}", ckpt.to_str().unwrap()))
            .replace("probability = 0.5", "probability = 0.0"),
    )
    .unwrap();
    let out = tmp.path().join("ds");
    let o = cassette(&["collect", recipe.to_str().unwrap(), "--out", out.to_str().unwrap(), "--json", "-q"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(s["fallen_episodes"], 0, "{s}");
    assert_eq!(s["collected_episodes"], 6);
    let manifest = std::fs::read_to_string(out.join("manifest.json")).unwrap();
    assert!(manifest.contains("policy.safetensors"), "the checkpoint's hash is recorded");
}
