//! Interop: a dataset written by cassette reads in pyarrow with the documented Arrow types and the
//! same values, and in polars. Uses the project venv (`make deps` builds it).
use std::path::{Path, PathBuf};
use std::process::Command;

use cassette::dataset::synthetic::{synthetic_episode, synthetic_spec};
use cassette::dataset::{DatasetWriter, Episode, ManifestMeta, WriteMode};
use serde_json::json;

fn python() -> PathBuf {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join(".deps/venv/bin/python");
    assert!(p.exists(), "{} is missing; run `make deps` to build the Python venv", p.display());
    p
}

const CHECK: &str = r#"
import glob, json, sys
import numpy as np, pyarrow as pa, pyarrow.parquet as pq, polars as pl

d = sys.argv[1]
want = json.load(open(sys.argv[2]))
manifest = json.load(open(d + "/manifest.json"))
spec = manifest["spec"]
files = sorted(glob.glob(d + "/data/part-*.parquet"))
assert len(files) == manifest["counts"]["episodes"], files
t = pa.concat_tables([pq.read_table(f) for f in files])

f32 = pa.field("item", pa.float32(), nullable=False)
f64 = pa.field("item", pa.float64(), nullable=False)
types = {
    "episode_id": pa.uint64(), "step": pa.uint32(), "time": pa.float64(),
    "observations": pa.list_(f32, 49), "actions": pa.list_(f32, 10), "next_observations": pa.list_(f32, 49),
    "rewards": pa.float32(),
    "reward_terms": pa.struct([pa.field(n, pa.float32(), nullable=False) for n in spec["reward_terms"]]),
    "terminals": pa.bool_(), "timeouts": pa.bool_(), "command_speed": pa.float32(),
    "command_turn_rate": pa.float32(), "perturbed": pa.bool_(), "source": pa.string(),
    "qpos": pa.list_(f64, 35), "qvel": pa.list_(f64, 32),
}
assert t.schema.names == list(types), t.schema.names
for name, ty in types.items():
    field = t.schema.field(name)
    assert field.type == ty, (name, str(field.type), str(ty))
    assert not field.nullable, name
assert str(t.schema.field("observations").type) == "fixed_size_list<item: float not null>[49]"

for meta in [pq.read_metadata(files[0]).metadata, pq.read_schema(files[0]).metadata, t.schema.metadata]:
    assert meta[b"cassette.schema_version"] == b"1", meta
    assert json.loads(meta[b"cassette.spec"]) == spec

def flat(col):
    return t.column(col).combine_chunks().flatten().to_numpy()

assert t.num_rows == want["rows"] == manifest["counts"]["transitions"]
for col in ["episode_id", "step", "terminals", "timeouts", "perturbed"]:
    assert t.column(col).to_pylist() == want[col], col
for col in ["observations", "actions", "next_observations"]:
    assert np.array_equal(flat(col), np.array(want[col], dtype=np.float32)), col
for col in ["qpos", "qvel"]:
    assert np.array_equal(flat(col), np.array(want[col], dtype=np.float64)), col
for col in ["rewards", "command_speed", "command_turn_rate"]:
    assert np.array_equal(t.column(col).to_numpy(), np.array(want[col], dtype=np.float32)), col
assert np.array_equal(t.column("time").to_numpy(), np.array(want["time"])), "time"
terms = t.column("reward_terms").combine_chunks()
for i, name in enumerate(spec["reward_terms"]):
    got = terms.field(name).to_numpy()
    assert np.array_equal(got, np.array(want["reward_terms"][i], dtype=np.float32)), name
assert set(t.column("source").to_pylist()) == {"sim"}

df = pl.read_parquet(files)
assert df.height == t.num_rows
assert df.schema["observations"] == pl.Array(pl.Float32, 49), df.schema["observations"]
assert df.schema["reward_terms"] == pl.Struct({n: pl.Float32 for n in spec["reward_terms"]}), df.schema["reward_terms"]
assert df.schema["episode_id"] == pl.UInt64 and df.schema["source"] == pl.String
assert np.array_equal(df["rewards"].to_numpy(), t.column("rewards").to_numpy())
assert np.array_equal(df["observations"].to_numpy().ravel(), flat("observations"))
print("ok", t.num_rows)
"#;

/// The rows of `eps` as JSON columns, in file order.
fn expected(eps: &[Episode]) -> serde_json::Value {
    let cat = |f: &dyn Fn(&Episode) -> Vec<serde_json::Value>| eps.iter().flat_map(f).collect::<Vec<_>>();
    let v = |x: &[f32]| x.iter().map(|&a| json!(a as f64)).collect::<Vec<_>>();
    let terms: Vec<_> = (0..eps[0].reward_terms.len()).map(|k| cat(&|e| v(&e.reward_terms[k]))).collect();
    json!({
        "rows": eps.iter().map(Episode::len).sum::<usize>(),
        "episode_id": cat(&|e| vec![json!(e.episode_id); e.len()]),
        "step": cat(&|e| (0..e.len()).map(|t| json!(t)).collect()),
        "time": cat(&|e| e.time.iter().map(|&t| json!(t)).collect()),
        "observations": cat(&|e| v(&e.observations)),
        "actions": cat(&|e| v(&e.actions)),
        "next_observations": cat(&|e| v(&e.next_observations)),
        "rewards": cat(&|e| v(&e.rewards)),
        "reward_terms": terms,
        "terminals": cat(&|e| e.terminals.iter().map(|&b| json!(b)).collect()),
        "timeouts": cat(&|e| e.timeouts.iter().map(|&b| json!(b)).collect()),
        "perturbed": cat(&|e| e.perturbed.iter().map(|&b| json!(b)).collect()),
        "command_speed": cat(&|e| v(&e.command_speed)),
        "command_turn_rate": cat(&|e| v(&e.command_turn_rate)),
        "qpos": cat(&|e| e.qpos.as_ref().unwrap().iter().map(|&q| json!(q)).collect()),
        "qvel": cat(&|e| e.qvel.as_ref().unwrap().iter().map(|&q| json!(q)).collect()),
    })
}

#[test]
fn pyarrow_and_polars_read_a_written_dataset() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    let spec = synthetic_spec(49, 10, true);
    let eps: Vec<Episode> = (0..3).map(|id| synthetic_episode(&spec, id, 25 + 10 * id as usize)).collect();
    let w = DatasetWriter::create(&dir, spec, WriteMode::New).unwrap();
    for ep in &eps {
        w.write_episode(ep).unwrap();
    }
    w.finish(ManifestMeta { name: "interop".into(), ..Default::default() }).unwrap();
    let want = tmp.path().join("want.json");
    std::fs::write(&want, expected(&eps).to_string()).unwrap();

    let out = Command::new(python()).arg("-c").arg(CHECK).arg(&dir).arg(&want).output().unwrap();
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "python check failed:\n{stdout}\n{stderr}");
    assert!(stdout.starts_with("ok 105"), "{stdout}");
}
