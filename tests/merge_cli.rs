//! `cassette merge` end to end: weights honoured in what pyarrow reads, JSON summary, refusal to
//! overwrite, and a mismatch error that names the fields.
mod common;

use std::path::Path;
use std::process::Command;

use cassette::dataset::synthetic::{synthetic_episode, synthetic_spec};
use cassette::dataset::{DatasetSpec, DatasetWriter, ManifestMeta, Source, WriteMode};
use common::{cassette, python, stderr, stdout};

fn build(dir: &Path, n: u64, source: Source, spec: &DatasetSpec) {
    let w = DatasetWriter::create(dir, spec.clone(), WriteMode::New).unwrap();
    for id in 0..n {
        let mut ep = synthetic_episode(spec, id, 8 + (id * 5 % 30) as usize);
        ep.source = Some(source);
        w.write_episode(&ep).unwrap();
    }
    w.finish(ManifestMeta { name: source.as_str().into(), ..Default::default() }).unwrap();
}

const CHECK: &str = r#"
import glob, json, sys
import pyarrow as pa, pyarrow.parquet as pq
d = sys.argv[1]
t = pa.concat_tables([pq.read_table(f) for f in sorted(glob.glob(d + "/data/part-*.parquet"))])
m = json.load(open(d + "/manifest.json"))
src = t.column("source").to_pylist()
print(json.dumps({"rows": t.num_rows, "sim": src.count("sim"), "hardware": src.count("hardware"),
                  "names": t.schema.names, "transitions": m["counts"]["transitions"],
                  "parents": [p["name"] for p in m["parents"]],
                  "provenance": [p["manifest_sha256"] for p in m["extra"]["merge"]["provenance"]]}))
"#;

#[test]
fn merge_honours_weights_as_pyarrow_reads_them() {
    let tmp = tempfile::tempdir().unwrap();
    let (sim, hw, out) = (tmp.path().join("sim"), tmp.path().join("hw"), tmp.path().join("mix"));
    build(&sim, 120, Source::Sim, &synthetic_spec(5, 2, true));
    build(&hw, 60, Source::Hardware, &synthetic_spec(5, 2, false));
    let args = [
        "merge",
        sim.to_str().unwrap(),
        hw.to_str().unwrap(),
        "--weights",
        "0.7,0.3",
        "--out",
        out.to_str().unwrap(),
        "--seed",
        "4",
        "--json",
    ];
    let o = cassette(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let s: serde_json::Value = serde_json::from_str(stdout(&o).trim()).unwrap();
    let share = s["inputs"][0]["share"].as_f64().unwrap();
    assert!((share - 0.7).abs() < 0.01, "{s}");

    let py = Command::new(python()).args(["-c", CHECK, out.to_str().unwrap()]).output().unwrap();
    assert!(py.status.success(), "{}", String::from_utf8_lossy(&py.stderr));
    let v: serde_json::Value = serde_json::from_slice(&py.stdout).unwrap();
    let (ns, nh) = (v["sim"].as_f64().unwrap(), v["hardware"].as_f64().unwrap());
    assert!((ns / (ns + nh) - 0.7).abs() < 0.01, "{v}");
    assert_eq!(v["rows"], v["transitions"]);
    assert_eq!(v["rows"], s["transitions"]);
    assert_eq!(v["parents"], serde_json::json!(["sim", "hardware"]));
    assert_eq!(v["provenance"].as_array().unwrap().len(), 2);
    assert!(!v["names"].as_array().unwrap().iter().any(|n| n == "qpos"), "hardware has no qpos: {v}");

    // Existing output: refused without --force, replaced with it.
    let o = cassette(&args);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("--force"), "{}", stderr(&o));
    let mut forced = args.to_vec();
    forced.push("--force");
    assert!(cassette(&forced).status.success());

    // Text output names each input with its share.
    let o = cassette(&[
        "merge",
        sim.to_str().unwrap(),
        hw.to_str().unwrap(),
        "--weights",
        "1,1",
        "--by",
        "episodes",
        "--out",
        tmp.path().join("eq").to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("share 50.00%"), "{}", stdout(&o));
}

#[test]
fn mismatched_layouts_are_refused_naming_the_fields() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    build(&a, 4, Source::Sim, &synthetic_spec(5, 2, false));
    build(&b, 4, Source::Sim, &synthetic_spec(7, 3, false));
    let o = cassette(&[
        "merge",
        a.to_str().unwrap(),
        b.to_str().unwrap(),
        "--weights",
        "0.5,0.5",
        "--out",
        tmp.path().join("m").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    for want in ["observation_layout", "observations: 7 vs 5 dims", "actions: 3 vs 2 dims", "cannot be merged"] {
        assert!(e.contains(want), "{want}: {e}");
    }
    let o = cassette(&["merge", a.to_str().unwrap(), b.to_str().unwrap(), "--weights", "1", "--out", "x"]);
    assert!(stderr(&o).contains("one weight per dataset"), "{}", stderr(&o));
}
