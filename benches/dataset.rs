//! write/parquet/50k and read/parquet/50k: throughput of the dataset writer and reader on 100
//! synthetic episodes x 500 rows (obs 49, act 10, with and without qpos/qvel), and
//! coverage/1M: the action-coverage diagnostic of `inspect --deep` over 1M such transitions on 2
//! threads, against its budget of one minute. `cargo bench --bench dataset`.
use std::time::Instant;

use cassette::dataset::synthetic::{synthetic_episode, synthetic_spec};
use cassette::dataset::{Dataset, DatasetSpec, DatasetWriter, Episode, ManifestMeta, ParquetOptions, WriteMode};

/// Bytes of one row in memory (what the writer is fed).
fn row_bytes(spec: &DatasetSpec) -> usize {
    let fixed = 8 + 4 + 8 + 4 + 4 + 4 + 3 + 3; // id, step, time, reward, commands, flags, "sim"
    fixed
        + 4 * (2 * spec.obs_dim() + spec.act_dim() + spec.reward_terms.len())
        + 8 * (spec.qpos_dim.unwrap_or(0) + spec.qvel_dim.unwrap_or(0))
}

fn run(name: &str, spec: &DatasetSpec, eps: &[Episode], level: i32, threads: usize) {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    let rows: usize = eps.iter().map(Episode::len).sum();
    let t0 = Instant::now();
    let w = DatasetWriter::create_with(&dir, spec.clone(), WriteMode::New, ParquetOptions::new().zstd(level)).unwrap();
    std::thread::scope(|s| {
        for chunk in eps.chunks(eps.len().div_ceil(threads)) {
            let w = &w;
            s.spawn(move || chunk.iter().for_each(|ep| assert!(w.write_episode(ep).unwrap().bytes > 0)));
        }
    });
    let write = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let m = w.finish(ManifestMeta { name: "bench".into(), ..Default::default() }).unwrap();
    let finish = t1.elapsed().as_secs_f64();
    let t2 = Instant::now();
    let read: usize = Dataset::open(&dir).unwrap().episodes().map(|e| e.unwrap().len()).sum();
    let read_s = t2.elapsed().as_secs_f64();
    assert_eq!(read, rows);
    let raw = (rows * row_bytes(spec)) as f64 / 1e6;
    let disk = m.counts.bytes as f64 / 1e6;
    println!(
        "write/parquet/50k {name:<8} zstd {level} x{threads}: {:>7.0} rows/s, {:>6.1} MB/s in ({raw:.1} MB), {:>6.1} MB/s to disk ({disk:.1} MB, {:.2}x); finish {finish:.2}s; read/parquet/50k {:>7.0} rows/s",
        rows as f64 / write,
        raw / write,
        disk / write,
        raw / disk,
        rows as f64 / read_s,
    );
}

/// The nearest-neighbour pass over 2,000 episodes x 500 rows (episodes made as they are fed).
fn coverage_1m() {
    use cassette::dataset::action_coverage::{CoverageOptions, CoverageScan};
    let spec = synthetic_spec(49, 10, false);
    let mut stats = cassette::dataset::stats::StatsAccum::new(&spec);
    (0..2000).for_each(|id| stats.add(&synthetic_episode(&spec, id, 500)));
    let stats = stats.finish();
    let opts = CoverageOptions { threads: 2, ..CoverageOptions::default() };
    let mut scan = CoverageScan::new(&spec, &stats, &opts);
    let mut feed = 0.0;
    for id in 0..2000 {
        let ep = synthetic_episode(&spec, id, 500);
        let t = Instant::now();
        scan.add(&ep);
        feed += t.elapsed().as_secs_f64();
    }
    let t = Instant::now();
    let c = scan.finish().expect("a measure");
    let search = t.elapsed().as_secs_f64();
    let total = feed + search;
    println!(
        "coverage/1M: {} queries x {} neighbours over 1,000,000 rows (obs 49): {total:.1} s on 2 threads ({feed:.1} s gathering, {search:.1} s searching) = {:.1}x under the 60 s budget",
        c.queries,
        c.neighbours,
        60.0 / total
    );
}

fn main() {
    cassette::tune_allocator(); // as the CLI does
    coverage_1m();
    for with_q in [true, false] {
        let spec = synthetic_spec(49, 10, with_q);
        let eps: Vec<Episode> = (0..100).map(|id| synthetic_episode(&spec, id, 500)).collect();
        let name = if with_q { "sim+q" } else { "no-q" };
        for level in [1, 3, 6] {
            run(name, &spec, &eps, level, 1);
        }
        run(name, &spec, &eps, 3, 2);
    }
}
