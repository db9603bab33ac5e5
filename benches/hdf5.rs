//! hdf5/{export,import}/d4rl/<rows>: cassette's D4RL export and import against h5py writing and reading
//! the same arrays (every dataset of the exported file, gzip level 4, the same chunk shapes) in the same
//! run, as throughput ratios (target >= 1). The two sides alternate round by round, so a noisy machine
//! slows both; the medians over the rounds are compared.
//! Export includes reading the cassette Parquet dataset; import includes writing one (zstd) and its
//! manifest, so both ratios are conservative for cassette.
//! Rows: CASSETTE_BENCH_ROWS (default 40000); rounds: CASSETTE_BENCH_ROUNDS (default 9).
use std::path::Path;
use std::process::Command;
use std::time::Instant;

use cassette::dataset::synthetic::{synthetic_episode, synthetic_spec};
use cassette::dataset::{Dataset, DatasetWriter, ManifestMeta, WriteMode};
use cassette::interop::{self, ExportOptions, Format, ImportOptions};

fn timed<T>(f: impl FnOnce() -> T) -> (f64, T) {
    let t = Instant::now();
    let r = f();
    (t.elapsed().as_secs_f64(), r)
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    if n % 2 == 1 { s[n / 2] } else { 0.5 * (s[n / 2 - 1] + s[n / 2]) }
}

fn env(name: &str, default: usize) -> usize {
    std::env::var(name).ok().and_then(|s| s.parse().ok()).unwrap_or(default)
}

fn main() {
    cassette::tune_allocator(); // as the CLI does
    let rows = env("CASSETTE_BENCH_ROWS", 40_000);
    let rounds = env("CASSETTE_BENCH_ROUNDS", 9).max(1);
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

    let file = tmp.path().join("bench.hdf5");
    let back = tmp.path().join("back");
    let iopts = ImportOptions::new().mode(WriteMode::Force);
    let py = Path::new(env!("CARGO_MANIFEST_DIR")).join(".deps/venv/bin/python");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/py/interop_check.py");
    let (mut read, mut export, mut import, mut hread, mut hw, mut hr) =
        (vec![], vec![], vec![], vec![], vec![], vec![]);
    let (mut file_mb, mut h5py_file_mb, mut mb) = (0.0, 0.0, 0.0);
    for _ in 0..rounds {
        read.push(timed(|| Dataset::open(&src).unwrap().episodes().map(|e| e.unwrap().len()).sum::<usize>()).0);
        let (t, sum) = timed(|| interop::export(&src, Format::D4rl, &file, &ExportOptions::new().force(true)).unwrap());
        export.push(t);
        file_mb = sum.bytes as f64 / 1e6;
        import.push(timed(|| interop::import(&file, Format::D4rl, &back, &iopts).unwrap()).0);
        // The HDF5 half of the import alone: every episode read and assembled, nothing written.
        hread.push(
            timed(|| {
                let r = interop::d4rl::D4rlReader::open(&file, &iopts).unwrap();
                r.episodes().map(|e| e.unwrap().len()).sum::<usize>()
            })
            .0,
        );
        let out = Command::new(&py)
            .arg(&script)
            .args(["bench-h5py", file.to_str().unwrap(), "1"])
            .output()
            .expect("run the test venv's python");
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let h: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        hw.push(h["write_s"][0].as_f64().unwrap());
        hr.push(h["read_s"][0].as_f64().unwrap());
        mb = h["bytes"].as_f64().unwrap() / 1e6;
        h5py_file_mb = h["file_bytes"].as_f64().unwrap() / 1e6;
    }

    let k = rows / 1000;
    let rate = |s: f64| rows as f64 / s / 1e3;
    let line = |name: &str, v: &[f64]| {
        let m = median(v);
        println!("{name:<40} {:>8.1} ms  {:>8.0} krows/s", m * 1e3, rate(m));
    };
    println!(
        "hdf5 bench: {rows} rows, {mb:.1} MB of arrays; files: cassette {file_mb:.1} MB, h5py {h5py_file_mb:.1} MB; median of {rounds} rounds"
    );
    line(&format!("dataset/read/parquet/{k}k"), &read);
    line(&format!("hdf5/export/d4rl/{k}k (cassette)"), &export);
    line(&format!("hdf5/write/h5py/{k}k"), &hw);
    line(&format!("hdf5/import/d4rl/{k}k (cassette)"), &import);
    line(&format!("hdf5/read/d4rl/{k}k (cassette reader)"), &hread);
    line(&format!("hdf5/read/h5py/{k}k"), &hr);
    let ratios = |peer: &[f64], ours: &[f64]| {
        peer.iter().zip(ours).map(|(p, o)| format!("{:.2}", p / o)).collect::<Vec<_>>().join(" ")
    };
    println!(
        "ratio export / h5py write: {:.2}  (target >= 1; per round: {})",
        median(&hw) / median(&export),
        ratios(&hw, &export)
    );
    println!(
        "ratio import / h5py read:  {:.2}  (target >= 1; import also writes a zstd Parquet dataset; per round: {})",
        median(&hr) / median(&import),
        ratios(&hr, &import)
    );
    println!(
        "ratio cassette HDF5 reader / h5py read: {:.2}  (per round: {})",
        median(&hr) / median(&hread),
        ratios(&hr, &hread)
    );
}
