//! load/replay: a dataset on disk (Parquet parts) → the trainer's contiguous f32 replay buffer,
//! against pyarrow + numpy building the same arrays from the same files, in one run.
//! 200 synthetic episodes × 500 rows (obs 49, act 10, with qpos/qvel like a sim dataset).
//! `cargo bench --bench replay_load`.
use std::path::Path;
use std::process::Command;
use std::time::Instant;

use cassette::dataset::synthetic::{synthetic_episode, synthetic_spec};
use cassette::dataset::{Dataset, DatasetWriter, ManifestMeta, WriteMode};
use cassette::train::ReplayBuffer;

const REPS: usize = 5;

fn main() {
    cassette::tune_allocator(); // as the CLI does
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    let spec = synthetic_spec(49, 10, true);
    let w = DatasetWriter::create(&dir, spec.clone(), WriteMode::New).unwrap();
    for id in 0..200 {
        w.write_episode(&synthetic_episode(&spec, id, 500)).unwrap();
    }
    w.finish(ManifestMeta { name: "bench".into(), ..Default::default() }).unwrap();

    let mut best = f64::INFINITY;
    let mut rows = 0;
    for _ in 0..REPS {
        let t0 = Instant::now();
        let ds = Dataset::open(&dir).unwrap();
        let buf = ReplayBuffer::from_dataset(&ds, 2).unwrap();
        best = best.min(t0.elapsed().as_secs_f64());
        rows = buf.len();
    }
    let py = Path::new(env!("CARGO_MANIFEST_DIR")).join(".deps/venv/bin/python");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/peers/replay_load_pyarrow.py");
    let out =
        Command::new(&py).arg(&script).arg(&dir).arg(REPS.to_string()).output().expect("run `make deps` for the venv");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    let mut it = text.split_whitespace();
    let py_s: f64 = it.next().unwrap().parse().unwrap();
    let py_rows: usize = it.next().unwrap().parse().unwrap();
    assert_eq!(py_rows, rows);
    println!(
        "load/replay {rows} rows: cassette {:.0} rows/s ({:.3} s, normalised + scaled), pyarrow+numpy {:.0} rows/s ({:.3} s, raw arrays): ratio {:.2}x",
        rows as f64 / best,
        best,
        rows as f64 / py_s,
        py_s,
        py_s / best
    );
}
