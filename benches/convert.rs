//! convert/mcap/60s: throughput of `cassette convert` (decode, resample, leg kinematics, force
//! estimate, reward relabelling, Parquet dataset) against the Python `mcap` + `mcap-ros2-support`
//! decoder resampling the same streams and writing the per-step table with pyarrow
//! (benches/peers/convert_mcap.py), on the same generated log in one run. Prints messages/s,
//! MB/s and the ratio.
//!
//! convert/mcap/1GB (only with CASSETTE_BENCH_1GB=1; about a minute): an uncompressed log of at
//! least 1 GB, converted in a child process that reports its peak resident memory (VmHWM), to
//! show the conversion streams in bounded memory.
//!
//! `cargo bench --bench convert` (the Python peer needs `.deps/venv`; assets from
//! $CASSETTE_ASSETS or ../shared/assets).
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use cassette::convert::{self, ConvertOptions, recipe::ConvertRecipe, synthetic};
use cassette::mcap::Compression;
use cassette::output::WriteMode;
use cassette::progress::Silent;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn assets() -> PathBuf {
    std::env::var_os("CASSETTE_ASSETS").map(PathBuf::from).unwrap_or_else(|| format!("{ROOT}/../shared/assets").into())
}

fn recipe() -> (ConvertRecipe, String) {
    let text = std::fs::read_to_string(format!("{ROOT}/converters/cassie-ros2.toml")).unwrap();
    // The synthetic log has no `cassette` metadata record.
    let text = format!("observation_layout = \"apex49\"\ncontrol_hz = 33.333333333333336\n{text}");
    (ConvertRecipe::parse(Path::new("cassie-ros2.toml"), &text).unwrap(), text)
}

fn cassette_convert(log: &Path, out: &Path) -> convert::ConvertSummary {
    let (recipe, recipe_text) = recipe();
    let opts = ConvertOptions {
        logs: vec![log.to_path_buf()],
        recipe,
        recipe_text,
        recipe_path: "cassie-ros2.toml".into(),
        out: out.to_path_buf(),
        assets: assets(),
        mode: WriteMode::Force,
        skip_bad: false,
        truth: None,
        reuse: Vec::new(),
    };
    convert::convert(&opts, &Silent).unwrap()
}

fn peak_rss_kb() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap_or(0)
}

fn main() {
    cassette::tune_allocator(); // as the CLI does
    // Child mode of the 1 GB run: convert, then report the peak memory of this process alone.
    if let Ok(log) = std::env::var("CASSETTE_BENCH_CHILD_LOG") {
        let out = PathBuf::from(std::env::var("CASSETTE_BENCH_CHILD_OUT").unwrap());
        let s = cassette_convert(Path::new(&log), &out);
        println!("{} {} {} {}", s.messages, s.seconds, s.transitions, peak_rss_kb());
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let log = tmp.path().join("bench.mcap");
    let w = synthetic::write_log(&log, 60.0, Compression::Zstd).unwrap();
    let mb = w.bytes as f64 / 1e6;
    let s = cassette_convert(&log, &tmp.path().join("ds"));
    let (ours, ours_mb) = (s.messages as f64 / s.seconds, mb / s.seconds);
    println!(
        "convert/mcap/60s cassette: {} messages ({mb:.1} MB, zstd) in {:.2} s: {ours:>9.0} msg/s {ours_mb:>7.1} MB/s ({} steps)",
        s.messages, s.seconds, s.transitions
    );

    let python = Path::new(ROOT).join(".deps/venv/bin/python");
    let t0 = Instant::now();
    let peer = Command::new(&python)
        .arg(format!("{ROOT}/benches/peers/convert_mcap.py"))
        .arg(&log)
        .arg(tmp.path().join("peer.parquet"))
        .output();
    match peer {
        Ok(o) if o.status.success() => {
            let wall = t0.elapsed().as_secs_f64();
            let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
            let secs = j["seconds"].as_f64().unwrap();
            let n = j["messages"].as_f64().unwrap();
            println!(
                "convert/mcap/60s python mcap+mcap-ros2-support+pyarrow: {n:.0} messages in {secs:.2} s ({wall:.2} s with interpreter start): {:>9.0} msg/s {:>7.1} MB/s",
                n / secs,
                mb / secs
            );
            println!("convert/mcap/60s ratio cassette/python: {:.1}x (messages/s)", ours / (n / secs));
        }
        Ok(o) => println!("convert/mcap/60s python peer failed: {}", String::from_utf8_lossy(&o.stderr)),
        Err(e) => println!("convert/mcap/60s python peer not run ({e}); run `make deps` for .deps/venv"),
    }

    if std::env::var_os("CASSETTE_BENCH_1GB").is_some() {
        let big = tmp.path().join("big.mcap");
        // About 1.1 kB per 2 kHz sample triple uncompressed: 500 s of log is over 1 GB.
        let t = Instant::now();
        let w = synthetic::write_log(&big, 500.0, Compression::None).unwrap();
        println!(
            "convert/mcap/1GB generated {:.2} GB ({} messages) in {:.1} s",
            w.bytes as f64 / 1e9,
            w.messages,
            t.elapsed().as_secs_f64()
        );
        let o = Command::new(std::env::current_exe().unwrap())
            .env("CASSETTE_BENCH_CHILD_LOG", &big)
            .env("CASSETTE_BENCH_CHILD_OUT", tmp.path().join("big-ds"))
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&o.stdout);
        let v: Vec<f64> = text.split_whitespace().filter_map(|x| x.parse().ok()).collect();
        if v.len() == 4 {
            println!(
                "convert/mcap/1GB cassette: {:.0} messages in {:.1} s: {:.0} msg/s {:.1} MB/s, {} steps, peak RSS {:.0} MB",
                v[0],
                v[1],
                v[0] / v[1],
                w.bytes as f64 / 1e6 / v[1],
                v[2],
                v[3] / 1024.0
            );
        } else {
            println!("convert/mcap/1GB child failed: {text} {}", String::from_utf8_lossy(&o.stderr));
        }
    } else {
        println!("convert/mcap/1GB skipped (CASSETTE_BENCH_1GB=1 runs it: peak memory on a >= 1 GB log)");
    }
}
