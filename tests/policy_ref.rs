//! The Rust policy loaders against an independent numpy reference (tests/py/policy_ref.py), value by
//! value: apex (legacy torch), roadrunner (zip torch, a sequence of steps through the LSTM state) and a
//! checkpoint written by `checkpoint::save` and read back by numpy.
use cassette::policy::checkpoint::{self, ActorWeights, CheckpointMeta, LayerWeights};
use cassette::policy::{PolicyKind, load};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

const REPO: &str = env!("CARGO_MANIFEST_DIR");

fn assets() -> PathBuf {
    std::env::var_os("CASSETTE_ASSETS")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/assets")))
}

fn python(args: &[&str]) -> Value {
    let py = Path::new(REPO).join(".deps/venv/bin/python");
    let out = Command::new(&py)
        .arg(Path::new(REPO).join("tests/py/policy_ref.py"))
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e} (run `make deps`)", py.display()));
    assert!(out.status.success(), "policy_ref.py failed:\n{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("policy_ref.py prints JSON")
}

fn rows(v: &Value) -> Vec<Vec<f32>> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|r| r.as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32).collect())
        .collect()
}

/// Largest relative error, with values below 1e-2 in size compared on the 1e-2 scale.
fn check(what: &str, got: &[f32], want: &[f32], worst: &mut f64) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    for (j, (g, w)) in got.iter().zip(want).enumerate() {
        let rel = (*g as f64 - *w as f64).abs() / (w.abs() as f64).max(1e-2);
        *worst = worst.max(rel);
        assert!(rel <= 1e-4, "{what}[{j}]: rust {g} vs numpy {w} (relative {rel:.2e})");
    }
}

#[test]
fn torch_policies_match_numpy() {
    let cases = python(&["torch", assets().to_str().unwrap(), &format!("{REPO}/../shared/reference")]);
    let cases = cases.as_array().unwrap();
    assert_eq!(cases.len(), 4, "two apex and two roadrunner files");
    for case in cases {
        let file = case["file"].as_str().unwrap();
        let mut p = load(assets().join(file)).unwrap();
        let (inputs, outputs) = (rows(&case["inputs"]), rows(&case["outputs"]));
        let mut worst = 0f64;
        let mut action = vec![0f32; p.info.act_dim];
        match case["kind"].as_str().unwrap() {
            "apex" => {
                assert_eq!(p.info.kind, PolicyKind::Apex);
                assert_eq!((p.info.obs_dim, p.info.act_dim), (49, 10));
                assert!(p.info.notes.contains(&("obs_mean_len".into(), case["obs_mean_len"].to_string())));
            }
            _ => {
                assert_eq!(p.info.kind, PolicyKind::Roadrunner);
                assert_eq!(p.info.obs_dim as u64, case["obs_dim"].as_u64().unwrap());
                assert!(p.info.recurrent);
            }
        }
        for (t, (x, y)) in inputs.iter().zip(&outputs).enumerate() {
            p.policy.act(x, &mut action);
            check(&format!("{file} step {t}"), &action, y, &mut worst);
        }
        // After reset the sequence starts over from a zero state.
        p.policy.reset();
        for t in 0..3 {
            p.policy.act(&inputs[t], &mut action);
            check(&format!("{file} after reset, step {t}"), &action, &outputs[t], &mut worst);
        }
        eprintln!("{file}: worst relative error {worst:.2e}");
    }
}

#[test]
fn checkpoint_matches_numpy() {
    let (obs, hid, act) = (7, 16, 4);
    let mut x = 3u64;
    let mut rnd = |n: usize, s: f32| -> Vec<f32> {
        (0..n)
            .map(|_| {
                x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((x >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * s
            })
            .collect()
    };
    let mut layer =
        |inp: usize, out: usize| LayerWeights { weight: rnd(out * inp, 0.9), bias: rnd(out, 0.3), out, inp };
    let layers = vec![layer(obs, hid), layer(hid, hid), layer(hid, act)];
    let actor = ActorWeights {
        layers,
        obs_mean: rnd(obs, 2.0),
        obs_std: rnd(obs, 1.0).iter().map(|v| v.abs() + 0.2).collect(),
        action_low: vec![-1.0, -0.5, -2.0, 0.0],
        action_high: vec![1.0, 0.5, 1.0, 3.0],
    };
    let meta = CheckpointMeta {
        observation_layout: "test7".into(),
        observation_names: (0..obs).map(|i| format!("o{i}")).collect(),
        action_names: (0..act).map(|i| format!("a{i}")).collect(),
        algo: "td3_bc".into(),
        seed: 42,
        config: serde_json::json!({"alpha": 2.5}),
    };
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("actor.safetensors");
    checkpoint::save(&path, &actor, &meta, &[]).unwrap();
    let case = python(&["checkpoint", path.to_str().unwrap()]);
    assert_eq!(case["meta"]["algo"], "td3_bc");
    assert_eq!(case["meta"]["seed"], "42");
    let mut p = load(&path).unwrap();
    assert_eq!(p.info.kind, PolicyKind::Checkpoint);
    let mut a = vec![0f32; act];
    let mut worst = 0f64;
    for (t, (x, y)) in rows(&case["inputs"]).iter().zip(rows(&case["outputs"])).enumerate() {
        p.policy.act(x, &mut a);
        check(&format!("checkpoint step {t}"), &a, &y, &mut worst);
    }
    eprintln!("checkpoint: worst relative error {worst:.2e}");
}

#[test]
fn unknown_files_are_named_errors() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("weights.bin");
    std::fs::write(&p, b"GGUF\x03\x00\x00\x00more").unwrap();
    let e = load(&p).err().unwrap().to_string();
    assert!(e.contains("weights.bin") && e.contains("not a policy file") && e.contains("47 47 55 46"), "{e}");
    // A truncated policy is an error naming the file, not a panic.
    let bytes = std::fs::read(assets().join("policies/roadrunner/LocomotionEnv-10-27-17-03.actor.pt")).unwrap();
    let cut = dir.path().join("cut.pt");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    assert!(load(&cut).err().unwrap().to_string().contains("cut.pt"));
}
