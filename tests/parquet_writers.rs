//! Parts that other tools wrote with the documented column types are read as cassette's own:
//! pyarrow (a plain read-and-write-back; nullable, variable-list, dictionary-encoded gzip parts
//! split into small row groups; brotli and LZ4), polars and DuckDB. Every reader (episodes,
//! the replay-buffer loader, `inspect`) gives back the same values. Uses the project venv.
use std::path::{Path, PathBuf};
use std::process::Command;

use cassette::dataset::synthetic::{synthetic_episode, synthetic_spec};
use cassette::dataset::{Dataset, DatasetWriter, Episode, ManifestMeta, WriteMode};
use cassette::train::ReplayBuffer;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn python() -> PathBuf {
    let p = Path::new(ROOT).join(".deps/venv/bin/python");
    assert!(p.exists(), "{} is missing; run `make deps` to build the Python venv", p.display());
    p
}

fn write_dataset(dir: &Path) -> Vec<Episode> {
    let spec = synthetic_spec(7, 3, true);
    let w = DatasetWriter::create(dir, spec.clone(), WriteMode::New).unwrap();
    let eps: Vec<Episode> = (0..4).map(|id| synthetic_episode(&spec, id, 17 + 5 * id as usize)).collect();
    for ep in &eps {
        w.write_episode(ep).unwrap();
    }
    w.finish(ManifestMeta { name: "writers".into(), ..Default::default() }).unwrap();
    eps
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to.join("data")).unwrap();
    std::fs::copy(from.join("manifest.json"), to.join("manifest.json")).unwrap();
    for e in std::fs::read_dir(from.join("data")).unwrap() {
        let p = e.unwrap().path();
        std::fs::copy(&p, to.join("data").join(p.file_name().unwrap())).unwrap();
    }
}

#[test]
fn parts_rewritten_by_pyarrow_polars_and_duckdb_read_back_the_same() {
    let dir = tempfile::tempdir().unwrap();
    let original = dir.path().join("original");
    let eps = write_dataset(&original);
    let want = ReplayBuffer::from_dataset(&Dataset::open(&original).unwrap(), 1).unwrap();
    for tool in ["pyarrow", "pyarrow-variants", "pyarrow-codecs", "polars-zstd", "polars-uncompressed", "duckdb"] {
        let ds = dir.path().join(tool);
        copy_dir(&original, &ds);
        let out = Command::new(python())
            .arg(format!("{ROOT}/tests/py/rewrite_parts.py"))
            .arg(tool)
            .arg(&ds)
            .output()
            .unwrap();
        assert!(out.status.success(), "{tool}: {}", String::from_utf8_lossy(&out.stderr));
        let part = ds.join("data/part-00000.parquet");
        assert_ne!(
            std::fs::read(&part).unwrap(),
            std::fs::read(original.join("data/part-00000.parquet")).unwrap(),
            "{tool} rewrote nothing"
        );

        let d = Dataset::open(&ds).unwrap();
        let back: Vec<Episode> = d.episodes().collect::<Result<_, _>>().unwrap_or_else(|e| panic!("{tool}: {e}"));
        assert_eq!(back, eps, "{tool}: episodes differ");
        let buf = ReplayBuffer::from_dataset(&d, 2).unwrap_or_else(|e| panic!("{tool}: {e}"));
        assert_eq!(
            (buf.obs, buf.act, buf.reward, buf.not_done),
            (want.obs.clone(), want.act.clone(), want.reward.clone(), want.not_done.clone()),
            "{tool}: replay buffer differs"
        );
        let r = Command::new(env!("CARGO_BIN_EXE_cassette")).arg("inspect").arg(&ds).output().unwrap();
        assert!(
            r.status.success(),
            "{tool}: inspect failed:\n{}{}",
            String::from_utf8_lossy(&r.stdout),
            String::from_utf8_lossy(&r.stderr)
        );
    }
}

/// What other writers may vary is accepted; what changes the data is not: nulls, and a list row
/// of the wrong length, are refused naming the part and the column.
#[test]
fn nulls_and_wrong_list_lengths_from_other_writers_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let ds = dir.path().join("ds");
    write_dataset(&ds);
    let script = r#"
import sys, pyarrow as pa, pyarrow.parquet as pq
p = sys.argv[1] + "/data/part-00001.parquet"
t = pq.read_table(p)
i = t.schema.get_field_index(sys.argv[2])
if sys.argv[2] == "rewards":
    col = pa.array([None] + t.column(i).to_pylist()[1:], pa.float32())
else:
    rows = t.column(i).to_pylist()
    rows[3] = rows[3][:-1]
    col = pa.array(rows, pa.list_(pa.float32()))
t = t.set_column(i, pa.field(sys.argv[2], col.type, nullable=True), col)
pq.write_table(t, p)
"#;
    for (column, words) in [("rewards", "null"), ("actions", "row 3 has 2 values")] {
        let out = Command::new(python()).arg("-c").arg(script).arg(&ds).arg(column).output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let e = Dataset::open(&ds)
            .unwrap()
            .episodes()
            .find_map(Result::err)
            .expect("the damaged part is refused")
            .to_string();
        assert!(e.contains("part-00001.parquet") && e.contains(column) && e.contains(words), "{e}");
        write_dataset(&{
            std::fs::remove_dir_all(&ds).unwrap();
            ds.clone()
        });
    }
}
