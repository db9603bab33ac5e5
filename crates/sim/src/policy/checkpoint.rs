//! Actor checkpoints written by cassette's trainer (format "cassette-actor-v1"), read and written
//! here only (the trainer's `train::checkpoint` hands its networks to [`to_bytes`]):
//! safetensors with f32 `actor.{i}.weight` [out, in] / `actor.{i}.bias` [out] (ReLU between layers),
//! `obs_mean`, `obs_std` (input is (obs - obs_mean) / obs_std), `action_low`, `action_high`
//! (action = low + (tanh(last) + 1) / 2 · (high - low)), and a string metadata map.
//! Other tensors (the critics) may be present and are ignored here.
use super::mlp::{Linear, Mlp, act_input};
use super::{Policy, PolicyInfo, PolicyKind};
use cassette_data::error::{Error, IoContext, Result};
use safetensors::{Dtype, SafeTensors, tensor::TensorView};
use std::collections::HashMap;
use std::path::Path;

pub const FORMAT: &str = "cassette-actor-v1";

/// One dense layer's parameters, weight row-major [out, inp].
#[derive(Debug, Clone, PartialEq)]
pub struct LayerWeights {
    pub weight: Vec<f32>,
    pub bias: Vec<f32>,
    pub out: usize,
    pub inp: usize,
}

/// Everything the actor needs to run.
#[derive(Debug, Clone, PartialEq)]
pub struct ActorWeights {
    pub layers: Vec<LayerWeights>,
    pub obs_mean: Vec<f32>,
    /// Already includes the +1e-3 the trainer adds.
    pub obs_std: Vec<f32>,
    pub action_low: Vec<f32>,
    pub action_high: Vec<f32>,
}

/// The checkpoint's string metadata.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckpointMeta {
    pub observation_layout: String,
    pub observation_names: Vec<String>,
    pub action_names: Vec<String>,
    pub algo: String,
    pub seed: u64,
    /// The training config, stored as JSON text.
    pub config: serde_json::Value,
}

/// A tensor stored beside the actor (e.g. `critic1.0.weight`).
#[derive(Debug, Clone, Copy)]
pub struct ExtraTensor<'a> {
    pub name: &'a str,
    pub shape: &'a [usize],
    pub data: &'a [f32],
}

/// f32s as little-endian bytes, safetensors' F32 layout.
pub fn le_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// Writes a checkpoint (atomically: a temporary file in the same folder, fsync, then a rename).
pub fn save(path: impl AsRef<Path>, actor: &ActorWeights, meta: &CheckpointMeta, extra: &[ExtraTensor]) -> Result<()> {
    let path = path.as_ref();
    cassette_data::output::write_file(path, &to_bytes(path, actor, meta, extra)?)
}

/// The checkpoint file's bytes. `path` only labels errors.
pub fn to_bytes(path: &Path, actor: &ActorWeights, meta: &CheckpointMeta, extra: &[ExtraTensor]) -> Result<Vec<u8>> {
    let mut owned: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
    for (i, l) in actor.layers.iter().enumerate() {
        owned.push((format!("actor.{i}.weight"), vec![l.out, l.inp], le_bytes(&l.weight)));
        owned.push((format!("actor.{i}.bias"), vec![l.out], le_bytes(&l.bias)));
    }
    for (name, v) in [
        ("obs_mean", &actor.obs_mean),
        ("obs_std", &actor.obs_std),
        ("action_low", &actor.action_low),
        ("action_high", &actor.action_high),
    ] {
        owned.push((name.to_string(), vec![v.len()], le_bytes(v)));
    }
    for e in extra {
        owned.push((e.name.to_string(), e.shape.to_vec(), le_bytes(e.data)));
    }
    let mut views = Vec::with_capacity(owned.len());
    for (name, shape, bytes) in &owned {
        let view = TensorView::new(Dtype::F32, shape.clone(), bytes)
            .map_err(|e| Error::invalid(path, name, format!("cannot store tensor: {e}")))?;
        views.push((name.clone(), view));
    }
    let json = |v: &[String]| serde_json::to_string(v).expect("a list of strings is JSON");
    let info: HashMap<String, String> = [
        ("format", FORMAT.to_string()),
        ("activation", "relu".to_string()),
        ("output", "tanh".to_string()),
        ("observation_layout", meta.observation_layout.clone()),
        ("observation_names", json(&meta.observation_names)),
        ("action_names", json(&meta.action_names)),
        ("algo", meta.algo.clone()),
        ("seed", meta.seed.to_string()),
        ("config", meta.config.to_string()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    let bytes =
        safetensors::serialize(views, Some(info)).map_err(|e| Error::invalid(path, "safetensors", e.to_string()))?;
    Ok(with_sorted_header(bytes))
}

/// The same file with its JSON header's keys in sorted order. safetensors writes the metadata
/// from a HashMap, whose order changes from run to run; sorted, the same weights give the same
/// bytes (a study's run and the `train` of the same unit compare by sha256).
fn with_sorted_header(bytes: Vec<u8>) -> Vec<u8> {
    let n = u64::from_le_bytes(bytes[..8].try_into().expect("8-byte length")) as usize;
    let header: serde_json::Map<String, serde_json::Value> =
        serde_json::from_slice(&bytes[8..8 + n]).expect("safetensors wrote JSON");
    let sorted = |m: &serde_json::Map<String, serde_json::Value>| -> String {
        let mut keys: Vec<&String> = m.keys().collect();
        keys.sort();
        let fields: Vec<String> =
            keys.iter().map(|k| format!("{}:{}", serde_json::Value::from(k.as_str()), m[k.as_str()])).collect();
        format!("{{{}}}", fields.join(","))
    };
    let mut keys: Vec<&String> = header.keys().collect();
    keys.sort();
    let fields: Vec<String> = keys
        .iter()
        .map(|k| {
            let v = match &header[k.as_str()] {
                serde_json::Value::Object(m) => sorted(m),
                other => other.to_string(),
            };
            format!("{}:{v}", serde_json::Value::from(k.as_str()))
        })
        .collect();
    let mut json = format!("{{{}}}", fields.join(",")).into_bytes();
    // The data starts 8-byte aligned, as safetensors pads it (with spaces).
    while json.len() % 8 != 0 {
        json.push(b' ');
    }
    let mut out = Vec::with_capacity(8 + json.len() + bytes.len() - 8 - n);
    out.extend_from_slice(&(json.len() as u64).to_le_bytes());
    out.extend_from_slice(&json);
    out.extend_from_slice(&bytes[8 + n..]);
    out
}

/// Reads a checkpoint's actor weights and metadata.
pub fn read(path: impl AsRef<Path>) -> Result<(ActorWeights, CheckpointMeta)> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).at(path)?;
    read_bytes(path, &bytes)
}

pub fn read_bytes(path: &Path, bytes: &[u8]) -> Result<(ActorWeights, CheckpointMeta)> {
    let st_err = |e: safetensors::SafeTensorError| Error::invalid(path, "safetensors", e.to_string());
    let (_, header) = SafeTensors::read_metadata(bytes).map_err(st_err)?;
    let st = SafeTensors::deserialize(bytes).map_err(st_err)?;
    let empty = HashMap::new();
    let md = header.metadata().as_ref().unwrap_or(&empty);
    let text = |k: &str| md.get(k).cloned().ok_or_else(|| Error::missing(path, format!("__metadata__.{k}"), ""));
    let format = text("format")?;
    if format != FORMAT {
        return Err(Error::invalid(path, "__metadata__.format", format!("{format:?}, this reader knows {FORMAT:?}")));
    }
    for (k, want) in [("activation", "relu"), ("output", "tanh")] {
        if let Some(v) = md.get(k).filter(|v| *v != want) {
            return Err(Error::invalid(
                path,
                format!("__metadata__.{k}"),
                format!("{v:?}, only {want:?} is supported"),
            ));
        }
    }
    let list = |k: &str| -> Result<Vec<String>> {
        serde_json::from_str(&text(k)?)
            .map_err(|e| Error::invalid(path, format!("__metadata__.{k}"), format!("not a JSON list of strings: {e}")))
    };
    let meta = CheckpointMeta {
        observation_layout: text("observation_layout")?,
        observation_names: list("observation_names")?,
        action_names: list("action_names")?,
        algo: text("algo")?,
        seed: text("seed")?.parse().map_err(|_| Error::invalid(path, "__metadata__.seed", "not an integer"))?,
        config: serde_json::from_str(&text("config")?)
            .map_err(|e| Error::invalid(path, "__metadata__.config", format!("not JSON: {e}")))?,
    };
    let tensor = |name: &str| -> Result<Option<(Vec<usize>, Vec<f32>)>> {
        let Ok(t) = st.tensor(name) else { return Ok(None) };
        if t.dtype() != Dtype::F32 {
            return Err(Error::invalid(path, name, format!("dtype {:?}, want F32", t.dtype())));
        }
        let data = t.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
        Ok(Some((t.shape().to_vec(), data)))
    };
    let need = |name: &str| tensor(name)?.ok_or_else(|| Error::missing(path, name, ""));
    let mut layers = Vec::new();
    while let Some((wshape, weight)) = tensor(&format!("actor.{}.weight", layers.len()))? {
        let i = layers.len();
        let (bshape, bias) = need(&format!("actor.{i}.bias"))?;
        let l = Linear::new(path, &format!("actor.{i}"), (&wshape, &weight), (&bshape, &bias))?;
        layers.push(LayerWeights { weight, bias, out: l.out, inp: l.inp });
    }
    if layers.is_empty() {
        return Err(Error::missing(path, "actor.0.weight", "no actor layers"));
    }
    let vector = |name: &str, len: usize| -> Result<Vec<f32>> {
        let (shape, data) = need(name)?;
        if shape != [len] {
            return Err(Error::invalid(path, name, format!("shape {shape:?}, expected [{len}]")));
        }
        Ok(data)
    };
    let (obs_dim, act_dim) = (layers[0].inp, layers[layers.len() - 1].out);
    let actor = ActorWeights {
        obs_mean: vector("obs_mean", obs_dim)?,
        obs_std: vector("obs_std", obs_dim)?,
        action_low: vector("action_low", act_dim)?,
        action_high: vector("action_high", act_dim)?,
        layers,
    };
    Ok((actor, meta))
}

/// A trained actor run as an expert policy.
#[derive(Debug, Clone)]
pub struct ActorCheckpoint {
    pub meta: CheckpointMeta,
    obs_mean: Vec<f32>,
    obs_std: Vec<f32>,
    low: Vec<f32>,
    high: Vec<f32>,
    mlp: Mlp,
    x: Vec<f32>,
    info: PolicyInfo,
}

impl ActorCheckpoint {
    pub fn open(path: impl AsRef<Path>) -> Result<ActorCheckpoint> {
        let path = path.as_ref();
        let (actor, meta) = read(path)?;
        Self::new(path, actor, meta)
    }

    pub fn new(path: &Path, actor: ActorWeights, meta: CheckpointMeta) -> Result<ActorCheckpoint> {
        let layers = actor
            .layers
            .iter()
            .enumerate()
            .map(|(i, l)| Linear::new(path, &format!("actor.{i}"), (&[l.out, l.inp], &l.weight), (&[l.out], &l.bias)))
            .collect::<Result<Vec<_>>>()?;
        let mlp = Mlp::new(path, layers)?;
        if actor.obs_mean.len() != mlp.inp() || actor.obs_std.len() != mlp.inp() {
            return Err(Error::invalid(
                path,
                "obs_mean",
                format!("normaliser length differs from the {} inputs", mlp.inp()),
            ));
        }
        if actor.action_low.len() != mlp.out() || actor.action_high.len() != mlp.out() {
            return Err(Error::invalid(
                path,
                "action_low",
                format!("action bounds length differs from the {} outputs", mlp.out()),
            ));
        }
        let mut notes = vec![
            ("algo".to_string(), meta.algo.clone()),
            ("observation_layout".to_string(), meta.observation_layout.clone()),
        ];
        notes.push(("seed".to_string(), meta.seed.to_string()));
        let info = PolicyInfo {
            kind: PolicyKind::Checkpoint,
            path: path.to_path_buf(),
            obs_dim: mlp.inp(),
            act_dim: mlp.out(),
            layers: mlp.widths(),
            recurrent: false,
            notes,
        };
        Ok(ActorCheckpoint {
            meta,
            x: vec![0.0; mlp.inp()],
            obs_mean: actor.obs_mean,
            obs_std: actor.obs_std,
            low: actor.action_low,
            high: actor.action_high,
            mlp,
            info,
        })
    }

    pub fn info(&self) -> &PolicyInfo {
        &self.info
    }
}

impl Policy for ActorCheckpoint {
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
        act_input("checkpoint", &self.info, obs, action, &self.obs_mean, &self.obs_std, &mut self.x);
        self.mlp.forward(&self.x, action);
        action.iter_mut().for_each(|a| *a = a.tanh());
        cassette_data::record::unit_to_action(&self.low, &self.high, action);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn sample(obs: usize, hidden: usize, act: usize) -> (ActorWeights, CheckpointMeta) {
        let mut x = 1u32;
        let mut rnd = |n: usize, scale: f32| -> Vec<f32> {
            (0..n)
                .map(|_| {
                    x = x.wrapping_mul(1664525).wrapping_add(1013904223);
                    ((x >> 8) as f32 / (1u32 << 24) as f32 - 0.5) * scale
                })
                .collect()
        };
        let layer = |inp: usize, out: usize, r: &mut dyn FnMut(usize, f32) -> Vec<f32>| LayerWeights {
            weight: r(out * inp, 0.8),
            bias: r(out, 0.2),
            out,
            inp,
        };
        let layers = vec![layer(obs, hidden, &mut rnd), layer(hidden, hidden, &mut rnd), layer(hidden, act, &mut rnd)];
        let actor = ActorWeights {
            layers,
            obs_mean: rnd(obs, 1.0),
            obs_std: rnd(obs, 0.5).iter().map(|v| v.abs() + 0.1).collect(),
            action_low: vec![-0.5; act],
            action_high: (0..act).map(|i| 0.5 + i as f32 * 0.1).collect(),
        };
        let meta = CheckpointMeta {
            observation_layout: "apex49".into(),
            observation_names: (0..obs).map(|i| format!("o{i}")).collect(),
            action_names: (0..act).map(|i| format!("a{i}")).collect(),
            algo: "td3_bc".into(),
            seed: 7,
            config: serde_json::json!({"alpha": 2.5, "batch": 256}),
        };
        (actor, meta)
    }

    #[test]
    fn the_same_weights_give_the_same_bytes() {
        let (actor, meta) = sample(5, 8, 3);
        let first = to_bytes(Path::new("a"), &actor, &meta, &[]).unwrap();
        // safetensors' metadata map has a new order in every HashMap; the file must not.
        for _ in 0..8 {
            assert!(to_bytes(Path::new("a"), &actor, &meta, &[]).unwrap() == first);
        }
        let (back, back_meta) = read_bytes(Path::new("a"), &first).unwrap();
        assert_eq!((back.layers[0].weight.clone(), back_meta.seed), (actor.layers[0].weight.clone(), 7));
        let st = SafeTensors::deserialize(&first).unwrap();
        assert_eq!(st.names().len(), 3 * 2 + 4);
    }

    #[test]
    fn save_then_load_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("actor.safetensors");
        let (actor, meta) = sample(5, 8, 3);
        let critic = [0.25f32; 6];
        save(&p, &actor, &meta, &[ExtraTensor { name: "critic1.0.weight", shape: &[2, 3], data: &critic }]).unwrap();
        let (a2, m2) = read(&p).unwrap();
        assert_eq!(a2, actor);
        assert_eq!(m2, meta);
        // The policy computes what the formula says, by hand for one input.
        let mut pol = ActorCheckpoint::open(&p).unwrap();
        assert_eq!((pol.obs_dim(), pol.act_dim(), pol.info().layers.clone()), (5, 3, vec![8, 8, 3]));
        let obs = [0.3, -1.0, 2.0, 0.0, 0.7];
        let mut h: Vec<f64> =
            (0..5).map(|i| (obs[i] as f64 - actor.obs_mean[i] as f64) / actor.obs_std[i] as f64).collect();
        for (k, l) in actor.layers.iter().enumerate() {
            h = (0..l.out)
                .map(|o| {
                    let s = l.bias[o] as f64 + (0..l.inp).map(|i| l.weight[o * l.inp + i] as f64 * h[i]).sum::<f64>();
                    if k + 1 < actor.layers.len() { s.max(0.0) } else { s }
                })
                .collect();
        }
        let mut a = [0.0f32; 3];
        pol.act(&obs, &mut a);
        for j in 0..3 {
            let (lo, hi) = (actor.action_low[j] as f64, actor.action_high[j] as f64);
            let want = lo + (h[j].tanh() + 1.0) / 2.0 * (hi - lo);
            assert!((a[j] as f64 - want).abs() < 1e-5, "action {j}: {} vs {want}", a[j]);
        }
    }

    #[test]
    fn wrong_format_and_bad_bytes_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.safetensors");
        let (actor, meta) = sample(2, 4, 2);
        save(&p, &actor, &meta, &[]).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        for n in [0, 7, 8, 20, bytes.len() - 1] {
            assert!(read_bytes(&p, &bytes[..n]).is_err(), "cut at {n}");
        }
        let mut other = HashMap::new();
        other.insert("format".to_string(), "pt".to_string());
        let w = le_bytes(&[1.0]);
        let v = TensorView::new(Dtype::F32, vec![1], &w).unwrap();
        safetensors::serialize_to_file([("w", v)], Some(other), &p).unwrap();
        let e = read(&p).unwrap_err().to_string();
        assert!(e.contains("cassette-actor-v1") && e.contains("x.safetensors"), "{e}");
    }
}
