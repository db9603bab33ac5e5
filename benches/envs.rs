//! envs/hopper/random: cassette's Hopper steps per second with uniform random actions against
//! Python gymnasium's Hopper-v5 (benches/peers/gym_hopper.py), in interleaved rounds, medians; the
//! same trajectory replayed as bare mj_steps shows how much of a step is physics, which neither
//! side can avoid.
//! Target: 10x gymnasium.
//! envs/hopper/online-td3 (with CASSETTE_BENCH_ONLINE=STEPS): online TD3 with the default
//! networks, wall time per 100k steps after the random start steps, and the share of updates.
//! envs/maze2d-umaze/controller: D4RL's generation loop (waypoint controller + physics, no
//! writing) in steps per second. Target: 50k steps/s, so that a 1M-step dataset with Parquet
//! writing fits in 20 s.
//! envs/maze2d-umaze/dataset: `collect collectors/d4rl/maze2d-umaze.toml` end to end (1M steps:
//! controller, physics, Parquet parts, manifest) on 2 workers, 3 rounds, median. Target: <= 20 s.
use cassette::env::maze2d::{D4rlRun, Layout};
use cassette::env::{EnvId, Physics};
use cassette::rng::Rng;
use cassette::train::online::{self, OnlineConfig};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

const ROUNDS: usize = 5;
const HOPPER_STEPS: usize = 20_000;
const MAZE_STEPS: usize = 200_000;

fn assets() -> PathBuf {
    cassette::assets::resolve_dir(None)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The start state of an episode and the step it began at, for the bare-physics replay.
type Start = (usize, Vec<f64>, Vec<f64>);

fn random_actions(steps: usize, seed: u64) -> Vec<[f64; 3]> {
    let mut rng = Rng::new(seed);
    (0..steps).map(|_| [0; 3].map(|_| rng.range(-1.0, 1.0))).collect()
}

/// cassette's hopper with random actions, resetting after each episode; returns steps/s and the
/// episodes' starts.
fn cassette_hopper(actions: &[[f64; 3]], seed: u64) -> (f64, Vec<Start>) {
    let mut env = EnvId::Hopper.make(&assets()).unwrap();
    let start = |env: &dyn cassette::env::Env, i| (i, env.qpos().to_vec(), env.qvel().to_vec());
    env.reset(seed);
    let mut starts = vec![start(&*env, 0)];
    let t = Instant::now();
    for (i, a) in actions.iter().enumerate() {
        let out = env.step(a).unwrap();
        if out.terminated || out.truncated {
            env.reset(seed + starts.len() as u64);
            starts.push(start(&*env, i + 1));
        }
    }
    (actions.len() as f64 / t.elapsed().as_secs_f64(), starts)
}

/// The same trajectory as bare physics: the same starts and actions, four mj_steps per step and
/// nothing else, which is the floor for any implementation of the environment.
fn raw_hopper(actions: &[[f64; 3]], starts: &[Start]) -> f64 {
    let mut p = Physics::from_file(&assets().join("gymnasium/hopper.xml")).unwrap();
    let mut next = starts.iter().peekable();
    let t = Instant::now();
    for (i, a) in actions.iter().enumerate() {
        if let Some((_, q, v)) = next.next_if(|s| s.0 == i) {
            p.reset();
            p.set_state(q, v).unwrap();
        }
        p.step(a, 4);
    }
    actions.len() as f64 / t.elapsed().as_secs_f64()
}

fn gymnasium_hopper(steps: usize, seed: u64) -> Option<f64> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = Command::new(root.join(".deps/venv/bin/python"))
        .arg(root.join("benches/peers/gym_hopper.py"))
        .arg(assets().join("gymnasium/hopper.xml"))
        .args([steps.to_string(), seed.to_string()])
        .output()
        .ok()?;
    if !out.status.success() {
        eprintln!("gymnasium peer failed (run `make deps`): {}", String::from_utf8_lossy(&out.stderr));
        return None;
    }
    serde_json::from_slice::<serde_json::Value>(&out.stdout).ok()?["steps_per_s"].as_f64()
}

fn maze_controller(steps: usize, seed: u64) -> f64 {
    let mut run = D4rlRun::new(Layout::Umaze, seed, None).unwrap();
    let t = Instant::now();
    let mut switches = 0;
    for _ in 0..steps {
        switches += usize::from(run.next_row().unwrap().goal_switch);
    }
    assert!(switches > 0);
    steps as f64 / t.elapsed().as_secs_f64()
}

/// Online TD3 on hopper for `steps` steps (the first fifth random), evaluating every fifth.
fn online_td3(steps: u64) {
    struct Timing {
        start: Instant,
        start_steps: u64,
        start_phase: f64,
    }
    impl online::OnlineHooks for Timing {
        fn progress(&mut self, done: u64, _: &online::OnlineSummary) {
            if done == self.start_steps {
                self.start_phase = self.start.elapsed().as_secs_f64();
            }
        }
        fn evaluated(
            &mut self,
            ev: &online::Evaluation,
            _: &cassette::train::td3_bc::Td3Bc,
            _: usize,
        ) -> cassette::Result<()> {
            println!(
                "  step {:>8}  return {:>8.1}  normalised {:>6.1}",
                ev.step,
                ev.mean_return,
                ev.normalised.unwrap_or(f64::NAN)
            );
            Ok(())
        }
    }
    let (mut e, mut ev) = (EnvId::Hopper.make(&assets()).unwrap(), EnvId::Hopper.make(&assets()).unwrap());
    let cfg = OnlineConfig { steps, start_steps: steps / 5, eval_every: steps / 5, ..OnlineConfig::default() };
    let mut timing = Timing { start: Instant::now(), start_steps: cfg.start_steps, start_phase: 0.0 };
    let mut run = online::OnlineRun::new(&*e, &cfg).unwrap();
    run.run(&mut *e, &mut *ev, &mut timing).unwrap();
    let (s, start_phase) = (run.summary().clone(), timing.start_phase);
    let learning = steps - cfg.start_steps;
    let per_100k = (s.seconds - start_phase) * 100_000.0 / learning as f64;
    println!(
        "envs/hopper/online-td3: {steps} steps ({} random first) in {:.1} s; {:.0} s per 100k learning steps, {:.0}% of them in updates, {:.0}% in evaluations",
        cfg.start_steps,
        s.seconds,
        per_100k,
        100.0 * s.update_seconds / (s.seconds - start_phase),
        100.0 * s.eval_seconds / s.seconds
    );
}

fn main() {
    if let Some(steps) = std::env::var("CASSETTE_BENCH_ONLINE").ok().and_then(|v| v.parse().ok()) {
        online_td3(steps);
        return;
    }
    let (mut ours, mut theirs, mut raw) = (Vec::new(), Vec::new(), Vec::new());
    for round in 0..ROUNDS as u64 {
        let actions = random_actions(HOPPER_STEPS, round);
        let (sps, starts) = cassette_hopper(&actions, round);
        ours.push(sps);
        if let Some(g) = gymnasium_hopper(HOPPER_STEPS, round) {
            theirs.push(g);
        }
        raw.push(raw_hopper(&actions, &starts));
    }
    let (ours, raw) = (median(ours), median(raw));
    println!("envs/hopper/random: {HOPPER_STEPS} steps x {ROUNDS} interleaved rounds, medians");
    println!("  cassette hopper                  {ours:>10.0} steps/s");
    println!(
        "  bare mj_step x4 (same model)     {raw:>10.0} steps/s   physics = {:.0}% of a cassette step",
        100.0 * ours / raw
    );
    if theirs.is_empty() {
        println!("  gymnasium Hopper-v5              (peer unavailable)");
    } else {
        let g = median(theirs);
        println!(
            "  gymnasium Hopper-v5 (Python)     {g:>10.0} steps/s   cassette = {:.2}x gymnasium (target >= 10x)",
            ours / g
        );
        // Time per step beyond the physics both sides share.
        let (over_ours, over_g) = (1e6 / ours - 1e6 / raw, 1e6 / g - 1e6 / raw);
        let ours_txt =
            if over_ours < 0.5 { "< 0.5 us (within noise)".to_string() } else { format!("{over_ours:.1} us") };
        println!("  per step beyond the physics      cassette {ours_txt}, gymnasium {over_g:.1} us");
        println!("  (both step the same libmujoco; the ratio cannot pass gymnasium's step time / its physics time)");
    }
    let maze: Vec<f64> = (0..3).map(|r| maze_controller(MAZE_STEPS, r)).collect();
    let m = median(maze);
    println!("envs/maze2d-umaze/controller: {MAZE_STEPS} steps x 3 rounds, median");
    println!(
        "  waypoint controller + physics    {m:>10.0} steps/s   1M steps in {:.1} s (target >= 50000 steps/s)",
        1e6 / m
    );
    let builds: Vec<(f64, usize)> = (0..3).map(|_| maze_dataset()).collect();
    let rows = builds[0].1;
    let s = median(builds.into_iter().map(|b| b.0).collect());
    println!("envs/maze2d-umaze/dataset: collectors/d4rl/maze2d-umaze.toml, 2 workers, 3 rounds, median");
    println!(
        "  {rows} transitions in {s:.1} s = {:.0} steps/s end to end   {:.2}x the 20 s budget",
        rows as f64 / s,
        s / 20.0
    );
}

/// Builds the shipped maze2d-umaze recipe once into a temporary folder: seconds and rows.
fn maze_dataset() -> (f64, usize) {
    use cassette::collect::{self, CollectOptions, recipe::CollectRecipe};
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("collectors/d4rl/maze2d-umaze.toml");
    let (recipe, recipe_text) = CollectRecipe::load(&path).unwrap();
    let out = tempfile::tempdir().unwrap();
    let opts = CollectOptions {
        recipe,
        recipe_text,
        recipe_path: path,
        out: out.path().join("ds"),
        assets: assets(),
        workers: 2,
        max_episodes: None,
        shard: None,
        mode: cassette::output::WriteMode::New,
        hardware_log: None,
    };
    let t = Instant::now();
    let s = collect::collect(&opts, &cassette::progress::Silent).unwrap();
    assert!(s.complete);
    (t.elapsed().as_secs_f64(), s.collected_steps)
}
