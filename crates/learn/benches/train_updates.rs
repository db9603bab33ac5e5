//! train/td3bc/b256-o40-a10: TD3+BC updates per second, fused kernels vs the candle oracle vs a
//! PyTorch peer (benches/peers/td3bc_torch.py), the jit-compiled JAX peer (benches/peers/td3bc_jax.py),
//! each on 2 threads, 1 thread and (JAX) 2 cores with XLA's Eigen pool off, and GFLOP/s against the
//! f32 peak.
//!
//! The PyTorch peer runs in `.deps/bench-venv`, the JAX peer in `.deps/jax-venv`. The bench
//! creates a venv (`pip install torch`, about 5 GB; `pip install jax[cpu] optax`, ~300 MB) only
//! when `CASSETTE_BENCH_TORCH=1` / `CASSETTE_BENCH_JAX=1`; if the venv already exists it is used;
//! otherwise the peer is skipped and says so. Env: `BENCH_SECONDS` (default 3) per window,
//! `BENCH_WINDOWS` (default 3) interleaved windows per measurement.
use cassette_data::dataset::Episode;
use cassette_data::rng::Rng;
use cassette_learn::train::Learner;
use cassette_learn::train::buffer::{Batch, ReplayBuffer};
use cassette_learn::train::td3_bc::{Td3Bc, Td3BcConfig};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

// The tests' candle oracle; the bench times its TD3+BC update only.
#[allow(dead_code)]
#[path = "../tests/oracle/mod.rs"]
mod oracle;
use oracle::CandleTd3Bc;

const OBS: usize = 40;
const ACT: usize = 10;
const BATCH: usize = 256;

fn buffer() -> ReplayBuffer {
    let mut rng = Rng::new(0);
    let n = 20_000;
    // Fields are drawn in the order written.
    let ep = Episode {
        observations: (0..n * OBS).map(|_| rng.normal()).collect(),
        next_observations: (0..n * OBS).map(|_| rng.normal()).collect(),
        actions: (0..n * ACT).map(|_| rng.uniform(-1.0, 1.0)).collect(),
        rewards: (0..n).map(|_| rng.normal()).collect(),
        terminals: (0..n).map(|_| rng.below(100) == 0).collect(),
        timeouts: vec![false; n],
        ..Default::default()
    };
    ReplayBuffer::from_episodes(OBS, ACT, [&ep]).expect("synthetic buffer")
}

/// Runs `f` for about `secs` seconds (after a warm-up) and returns calls per second.
fn rate(secs: f64, warmup: usize, mut f: impl FnMut()) -> f64 {
    for _ in 0..warmup {
        f();
    }
    let (t0, mut n) = (Instant::now(), 0u64);
    while t0.elapsed() < Duration::from_secs_f64(secs) || n < 10 {
        for _ in 0..10 {
            f();
        }
        n += 10;
    }
    n as f64 / t0.elapsed().as_secs_f64()
}

/// Measured single-core f32 FMA throughput (GFLOP/s): 12 independent 16-lane FMA chains.
#[cfg(target_arch = "x86_64")]
fn measured_core_peak() -> Option<f64> {
    use std::arch::x86_64::*;
    if !is_x86_feature_detected!("avx512f") {
        return None;
    }
    #[target_feature(enable = "avx512f")]
    unsafe fn kernel(iters: u64) -> f32 {
        let (a, b) = (_mm512_set1_ps(0.999_999), _mm512_set1_ps(1e-7));
        let mut acc = [_mm512_set1_ps(1.0); 12];
        for _ in 0..iters {
            for r in acc.iter_mut() {
                *r = _mm512_fmadd_ps(*r, a, b);
            }
        }
        acc.iter().map(|&r| _mm512_reduce_add_ps(r)).sum()
    }
    let iters = 20_000_000u64;
    let t0 = Instant::now();
    let sink = unsafe { kernel(iters) };
    let dt = t0.elapsed().as_secs_f64();
    std::hint::black_box(sink);
    Some((iters * 12 * 16 * 2) as f64 / dt / 1e9)
}
#[cfg(not(target_arch = "x86_64"))]
fn measured_core_peak() -> Option<f64> {
    None
}

/// Nominal peak from lscpu: cores × AVX-512 FMA units (2 on Xeon server cores) × 16 lanes × 2
/// flops × GHz (max MHz if reported, else the current clock).
fn nominal_peak() -> Option<(f64, String)> {
    let out = String::from_utf8(Command::new("lscpu").output().ok()?.stdout).ok()?;
    let field = |k: &str| {
        out.lines().find(|l| l.starts_with(k)).and_then(|l| l.split(':').nth(1)).map(|s| s.trim().to_string())
    };
    let cores: f64 = field("CPU(s)")?.parse().ok()?;
    let mhz: f64 = field("CPU max MHz").and_then(|s| s.parse().ok()).or_else(|| {
        let info = std::fs::read_to_string("/proc/cpuinfo").ok()?;
        info.lines().find(|l| l.starts_with("cpu MHz"))?.split(':').nth(1)?.trim().parse().ok()
    })?;
    let avx512 = field("Flags").is_some_and(|f| f.contains("avx512f"));
    let (lanes, units) = if avx512 { (16.0, 2.0) } else { (8.0, 2.0) };
    let model = field("Model name").unwrap_or_default();
    let peak = cores * units * lanes * 2.0 * mhz / 1000.0;
    Some((
        peak,
        format!("{model}: {cores} cores × {units} FMA units × {lanes} f32 lanes × 2 × {:.2} GHz", mhz / 1000.0),
    ))
}

/// A Python peer of the fused update, each in its own venv created on demand.
#[derive(Clone, Copy)]
enum Peer {
    /// The authors' reference algorithm in PyTorch (.deps/bench-venv, CASSETTE_BENCH_TORCH=1).
    Torch,
    /// A jit-compiled update with jax[cpu] + optax (.deps/jax-venv, CASSETTE_BENCH_JAX=1).
    Jax,
}

impl Peer {
    fn name(self) -> &'static str {
        match self {
            Peer::Torch => "pytorch",
            Peer::Jax => "jax",
        }
    }
    /// (venv, the variable that allows creating it, packages, script, size note)
    fn setup(self) -> (&'static str, &'static str, &'static [&'static str], &'static str, &'static str) {
        match self {
            Peer::Torch => (
                ".deps/bench-venv",
                "CASSETTE_BENCH_TORCH",
                &["torch", "numpy"],
                "benches/peers/td3bc_torch.py",
                "pip install torch, ~5 GB",
            ),
            Peer::Jax => (
                ".deps/jax-venv",
                "CASSETTE_BENCH_JAX",
                &["jax[cpu]", "optax", "numpy"],
                "benches/peers/td3bc_jax.py",
                "pip install jax[cpu] optax, ~300 MB",
            ),
        }
    }
}

fn python_peer(repo: &Path, peer: Peer, run: &PeerRun) -> Result<f64, String> {
    let (venv, allow, packages, script, size) = peer.setup();
    let venv = repo.join(venv);
    let python = venv.join("bin/python");
    if !python.exists() {
        if std::env::var(allow).as_deref() != Ok("1") {
            return Err(format!("skipped: {} does not exist; set {allow}=1 to create it ({size})", venv.display()));
        }
        eprintln!("creating {} and installing {} (several minutes)...", venv.display(), packages.join(" "));
        let ok =
            Command::new("python3").arg("-m").arg("venv").arg(&venv).status().map_err(|e| e.to_string())?.success()
                && Command::new(&python)
                    .args(["-m", "pip", "install", "--quiet"])
                    .args(packages)
                    .status()
                    .map_err(|e| e.to_string())?
                    .success();
        if !ok {
            return Err(format!("venv creation or pip install {} failed", packages.join(" ")));
        }
    }
    let script = repo.join(script);
    let secs: f64 = std::env::var("BENCH_SECONDS").ok().and_then(|s| s.parse().ok()).unwrap_or(3.0);
    let mut cmd = Command::new(&python);
    cmd.arg(&script).args([
        "--threads",
        &run.threads.to_string(),
        "--updates",
        &format!("{}", (secs * 100.0).max(100.0) as u64),
    ]);
    if let Some((key, value)) = run.env {
        cmd.env(key, value);
    }
    let out = cmd.output().map_err(|e| format!("running {}: {e}", script.display()))?;
    if !out.status.success() {
        return Err(format!("peer failed: {}", String::from_utf8_lossy(&out.stderr)));
    }
    let line = String::from_utf8_lossy(&out.stdout);
    let v: serde_json::Value = serde_json::from_str(line.trim()).map_err(|e| format!("peer output {line:?}: {e}"))?;
    v["updates_per_s"].as_f64().ok_or_else(|| "peer printed no updates_per_s".into())
}

/// One configuration a peer is measured in.
struct PeerRun {
    label: &'static str,
    threads: usize,
    /// An environment variable set for this configuration only.
    env: Option<(&'static str, &'static str)>,
}

impl Peer {
    /// The configurations measured: both cores, one core, and for JAX also both cores with XLA's
    /// Eigen pool off (on some machines XLA's default two-core run is slower than one core).
    fn runs(self) -> Vec<PeerRun> {
        let mut runs = vec![
            PeerRun { label: "2 threads", threads: 2, env: None },
            PeerRun { label: "1 thread ", threads: 1, env: None },
        ];
        if let Peer::Jax = self {
            runs.push(PeerRun {
                label: "2 cores, eigen pool off",
                threads: 2,
                env: Some(("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false")),
            });
        }
        runs
    }
}

/// Median of a few numbers.
fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) }
}

fn main() {
    cassette_data::tune_allocator(); // as the CLI does
    // candle's gemm reads these per call; 1 thread is its fastest setting on a 2-core box.
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        // SAFETY: set before any other thread exists.
        unsafe { std::env::set_var("RAYON_NUM_THREADS", "1") };
    }
    let secs: f64 = std::env::var("BENCH_SECONDS").ok().and_then(|s| s.parse().ok()).unwrap_or(3.0);
    let windows: usize = std::env::var("BENCH_WINDOWS").ok().and_then(|s| s.parse().ok()).unwrap_or(3).max(1);
    let repo = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."));
    let buf = buffer();
    println!("train/td3bc/b{BATCH}-o{OBS}-a{ACT}");

    // The four measurements take turns, window by window, so that a noisy neighbour on this VM
    // slows all of them alike; each figure is the median of its windows.
    let mut learners: Vec<Td3Bc> =
        [1, 2].map(|threads| Td3Bc::new(OBS, ACT, Td3BcConfig { threads, ..Default::default() })).into();
    let (c, ca) = learners[0].macs_per_update();
    let flops = (c + ca) as f64; // two updates = one critic-only + one with the actor: 2·MACs/2
    let mut fused: [Vec<f64>; 2] = Default::default();
    // Per peer: updates/s windows for each of its configurations, or why it was skipped.
    let peers = [Peer::Jax, Peer::Torch];
    let mut peer_ups: Vec<Vec<Vec<f64>>> = peers.iter().map(|p| vec![Vec::new(); p.runs().len()]).collect();
    let mut peer_skip: Vec<Option<String>> = vec![None; peers.len()];
    for _ in 0..windows {
        for (i, l) in learners.iter_mut().enumerate() {
            fused[i].push(rate(secs, 20, || {
                std::hint::black_box(l.train_step(&buf));
            }));
        }
        for (p, &peer) in peers.iter().enumerate() {
            if peer_skip[p].is_some() {
                continue;
            }
            for (i, run) in peer.runs().iter().enumerate() {
                match python_peer(&repo, peer, run) {
                    Ok(ups) => peer_ups[p][i].push(ups),
                    Err(why) => peer_skip[p] = Some(why),
                }
            }
        }
    }
    let results: Vec<(usize, f64, f64)> = fused
        .iter()
        .enumerate()
        .map(|(i, v)| {
            let ups = median(v.clone());
            (i + 1, ups, ups * flops / 1e9)
        })
        .collect();
    let fused_windows: Vec<String> =
        fused.iter().map(|v| v.iter().map(|x| format!("{x:.0}")).collect::<Vec<_>>().join(", ")).collect();

    let mut fused = Td3Bc::new(OBS, ACT, Td3BcConfig::default());
    let mut oracle = CandleTd3Bc::from_fused(&fused).expect("candle oracle");
    let (mut rng, mut batch, noise) = (Rng::new(1), Batch::new(BATCH, OBS, ACT), vec![0.05f32; BATCH * ACT]);
    let candle_ups = rate(secs.min(3.0), 3, || {
        buf.sample(&mut rng, &mut batch);
        std::hint::black_box(oracle.update(&batch, &noise).expect("candle update"));
    });
    let _ = fused.train_step(&buf);

    let peak = nominal_peak();
    let core_peak = measured_core_peak();
    println!("  median of {windows} interleaved windows of {secs} s each");
    for &(threads, ups, gflops) in &results {
        let mut line = format!(
            "  fused  {threads} thread{}: {ups:8.1} updates/s  {gflops:6.1} GFLOP/s",
            if threads > 1 { "s" } else { " " }
        );
        if let Some(p) = core_peak {
            line += &format!(
                "  ({:.0}% of measured {:.0} GFLOP/s × {threads} core)",
                100.0 * gflops / (p * threads as f64),
                p * threads as f64
            );
        }
        println!("{line}  (windows: {})", fused_windows[threads - 1]);
    }
    println!(
        "  candle 1 thread : {candle_ups:8.1} updates/s  (op by op, RAYON_NUM_THREADS={})",
        std::env::var("RAYON_NUM_THREADS").unwrap_or_default()
    );
    match &peak {
        Some((p, how)) => println!("  f32 peak (nominal): {p:.0} GFLOP/s = {how}"),
        None => println!("  f32 peak (nominal): unknown (lscpu unavailable)"),
    }
    if let Some(p) = core_peak {
        println!("  f32 peak (measured FMA loop): {p:.0} GFLOP/s per core");
    }
    // 2 threads against 2 threads is the reference comparison; 1 against 1 is the
    // like-for-like check of the kernels alone; the best configuration is what a user of the peer
    // would pick on this machine.
    // The target at 2 threads: ≥ 1.5x the jit-compiled JAX update (the best CPU peer), ≥ 2x PyTorch.
    for (p, &peer) in peers.iter().enumerate() {
        let name = peer.name();
        if peer_ups[p][0].is_empty() {
            println!("  {name} peer {}", peer_skip[p].as_deref().unwrap_or("gave no measurement"));
            continue;
        }
        let mut best: Option<(f64, &str)> = None;
        for (i, run) in peer.runs().iter().enumerate() {
            if peer_ups[p][i].is_empty() {
                continue;
            }
            let t = median(peer_ups[p][i].clone());
            if best.is_none_or(|(b, _)| t > b) {
                best = Some((t, run.label));
            }
            println!(
                "  {name} {}: {t:8.1} updates/s  (windows: {})",
                run.label,
                peer_ups[p][i].iter().map(|v| format!("{v:.0}")).collect::<Vec<_>>().join(", ")
            );
            if run.env.is_some() {
                continue;
            }
            let (_, ours, _) = results[run.threads - 1];
            let target = match (peer, run.threads) {
                (Peer::Jax, 2) => " (target ≥ 1.5x)",
                (Peer::Torch, 2) => " (target ≥ 2x)",
                _ => "",
            };
            println!("    ratio fused({0}t)/{name}({0}t): {1:.2}x{target}", run.threads, ours / t);
        }
        if let Some((b, label)) = best {
            println!("    ratio fused(2t)/{name} at its best here ({}): {:.2}x", label.trim(), results[1].1 / b);
        }
    }
    if let Ok(load) = std::fs::read_to_string("/proc/loadavg") {
        println!("  load average during the run: {}", load.split_whitespace().take(3).collect::<Vec<_>>().join(" "));
    }
}
