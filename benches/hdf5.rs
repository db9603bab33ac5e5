//! hdf5/{export,import}/d4rl/<rows>: cassette's D4RL export and import against h5py writing and reading
//! the same arrays (same gzip level 4, same infos) in the same run, as a throughput ratio (target >= 1).
//! Export includes reading the cassette Parquet dataset; import includes writing one (zstd) plus the
//! manifest pass, so both ratios are conservative for cassette. Rows: CASSETTE_BENCH_ROWS (default 40000).
use std::path::Path;
use std::process::Command;
use std::time::Instant;

use cassette::dataset::synthetic::{synthetic_episode, synthetic_spec};
use cassette::dataset::{Dataset, DatasetWriter, ManifestMeta, WriteMode};
use cassette::interop::{self, ExportOptions, Format, ImportOptions};

const REPS: usize = 3;

fn best<T>(mut f: impl FnMut() -> T) -> (f64, T) {
    let mut out = None;
    let mut best = f64::INFINITY;
    for _ in 0..REPS {
        let t = Instant::now();
        let r = f();
        best = best.min(t.elapsed().as_secs_f64());
        out = Some(r);
    }
    (best, out.unwrap())
}

fn main() {
    let rows: usize = std::env::var("CASSETTE_BENCH_ROWS").ok().and_then(|s| s.parse().ok()).unwrap_or(40_000);
    let ep_len = 500;
    let tmp = tempfile::tempdir().unwrap();
    let src = tmp.path().join("src");
    // Cassie-sized rows: 49 observations, 10 actions, qpos 35 / qvel 32.
    let spec = synthetic_spec(49, 10, true);
    let w = DatasetWriter::create(&src, spec.clone(), WriteMode::New).unwrap();
    for id in 0..(rows / ep_len) as u64 {
        w.write_episode(&synthetic_episode(&spec, id, ep_len)).unwrap();
    }
    w.finish(ManifestMeta { name: "bench".into(), ..Default::default() }).unwrap();
    let rows = (rows / ep_len) * ep_len;

    let (read_s, _) = best(|| Dataset::open(&src).unwrap().episodes().map(|e| e.unwrap().len()).sum::<usize>());
    let file = tmp.path().join("bench.hdf5");
    let (export_s, sum) = best(|| interop::export(&src, Format::D4rl, &file, &ExportOptions::new().force(true)).unwrap());
    let back = tmp.path().join("back");
    let opts = ImportOptions::new().mode(WriteMode::Force);
    let (import_s, _) = best(|| interop::import(&file, Format::D4rl, &back, &opts).unwrap());
    // The HDF5 half of the import alone: every episode read and assembled, nothing written.
    let (hread_s, _) = best(|| {
        let r = interop::d4rl::D4rlReader::open(&file, &opts).unwrap();
        r.episodes().map(|e| e.unwrap().len()).sum::<usize>()
    });

    let py = Path::new(env!("CARGO_MANIFEST_DIR")).join(".deps/venv/bin/python");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/py/interop_check.py");
    let out = Command::new(&py).arg(&script).args(["bench-h5py", file.to_str().unwrap(), &REPS.to_string()]).output().expect("run the test venv's python");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let h: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let (hw, hr) = (h["write_s"].as_f64().unwrap(), h["read_s"].as_f64().unwrap());
    let mb = h["bytes"].as_f64().unwrap() / 1e6;

    let k = rows / 1000;
    let rate = |s: f64| rows as f64 / s / 1e3;
    println!("hdf5 bench: {rows} rows, {mb:.1} MB of arrays, file {:.1} MB, best of {REPS}", sum.bytes as f64 / 1e6);
    println!("dataset/read/parquet/{k}k            {:>8.1} ms  {:>8.0} krows/s", read_s * 1e3, rate(read_s));
    println!("hdf5/export/d4rl/{k}k (cassette)     {:>8.1} ms  {:>8.0} krows/s", export_s * 1e3, rate(export_s));
    println!("hdf5/write/h5py/{k}k                 {:>8.1} ms  {:>8.0} krows/s", hw * 1e3, rate(hw));
    println!("hdf5/import/d4rl/{k}k (cassette)     {:>8.1} ms  {:>8.0} krows/s", import_s * 1e3, rate(import_s));
    println!("hdf5/read/d4rl/{k}k (cassette reader) {:>7.1} ms  {:>8.0} krows/s", hread_s * 1e3, rate(hread_s));
    println!("hdf5/read/h5py/{k}k                  {:>8.1} ms  {:>8.0} krows/s", hr * 1e3, rate(hr));
    println!("ratio export / h5py write: {:.2}  (target >= 1)", hw / export_s);
    println!("ratio import / h5py read:  {:.2}  (target >= 1; import also writes a zstd Parquet dataset)", hr / import_s);
    println!("ratio cassette HDF5 reader / h5py read: {:.2}", hr / hread_s);
}
