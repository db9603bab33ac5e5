//! collect/apex/expert: collector simulation steps per second (expert inference, reward,
//! logging, Parquet writing) beside a raw mj_step loop of the same model, measured in one run.
//! Targets: one worker costs at most 10% over raw physics; two workers reach 1.8x one worker.
//! Also exploration's cost: speed-only with and without `[exploration]`, interleaved
//! round by round, and the action-coverage diagnostic on the explored data against its collect
//! time; target: each under 10% of collect time.
use cassette::collect::{self, CollectOptions, recipe::Recipe};
use cassette::output::WriteMode;
use cassette::progress::Silent;
use cassette::rollout;
use cassette::sim::{CassieSim, Health};
use std::path::{Path, PathBuf};
use std::time::Instant;

fn assets() -> PathBuf {
    cassette::assets::resolve_dir(None)
}

/// Raw physics: mj_step with a fixed control, resetting to standing on a fall (as the reference does).
fn raw_steps_per_second(steps: usize) -> f64 {
    let mut sim = CassieSim::load(&assets().join("agility_cassie")).unwrap();
    let t = Instant::now();
    let mut n = 0;
    while n < steps {
        sim.step_raw(2000);
        n += 2000;
        if sim.health() != Health::Ok {
            sim.reset_standing();
        }
    }
    n as f64 / t.elapsed().as_secs_f64()
}

fn collect_steps_per_second(recipe: &Path, workers: usize) -> (f64, usize) {
    let out = tempfile::tempdir().unwrap();
    let (per_s, steps, _) = collect_into(recipe, workers, &out.path().join("ds"));
    (per_s, steps)
}

/// Collects `recipe` into `out`: sim steps per second, sim steps, seconds.
fn collect_into(recipe: &Path, workers: usize, out: &Path) -> (f64, usize, f64) {
    let (recipe_parsed, text) = Recipe::load(recipe).unwrap();
    let opts = CollectOptions {
        recipe: cassette::collect::recipe::CollectRecipe::Cassie(recipe_parsed),
        recipe_text: text,
        recipe_path: recipe.to_path_buf(),
        out: out.to_path_buf(),
        assets: assets(),
        workers,
        max_episodes: None,
        shard: None,
        mode: WriteMode::New,
        hardware_log: None,
    };
    let s = collect::collect(&opts, &Silent).unwrap();
    (s.collected_steps as f64 * 60.0 / s.seconds, s.collected_steps * 60, s.seconds)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// speed-only as shipped, with `[exploration]` switched on at level 0 (the injection and its
/// recorded columns, on the expert's own trajectory) and at 10% noise plus 5% random actions (which
/// also changes the physics: stumbles, more contacts). 1 worker, three interleaved rounds: median
/// steps/s of each, then the diagnostic's time (reading included) over the noisy data against the
/// median collect time of that data.
fn exploration_cost() -> ([f64; 3], f64, f64) {
    let plain = Path::new(env!("CARGO_MANIFEST_DIR")).join("collectors/speed-only.toml");
    let dir = tempfile::tempdir().unwrap();
    let base = std::fs::read_to_string(&plain).unwrap();
    let variant = |name: &str, section: &str| {
        let path = dir.path().join(name);
        std::fs::write(&path, format!("{base}\n[exploration]\n{section}\n")).unwrap();
        path
    };
    let recipes = [
        plain.clone(),
        variant("level0.toml", "action_noise = [0.0]\nepsilon = 0.0"),
        variant("noise.toml", "action_noise = [0.1]\nepsilon = 0.05"),
    ];
    let (mut rates, mut secs) = ([vec![], vec![], vec![]], vec![]);
    for r in 0..3 {
        for (i, recipe) in recipes.iter().enumerate() {
            let (per_s, _, s) = collect_into(recipe, 1, &dir.path().join(format!("{i}-{r}")));
            rates[i].push(per_s);
            if i == 2 {
                secs.push(s);
            }
        }
    }
    let t = Instant::now();
    let ds = cassette::dataset::Dataset::open(&dir.path().join("2-0")).unwrap();
    let spec = &ds.manifest.spec;
    let mut scan = cassette::dataset::action_coverage::CoverageScan::new(spec, &ds.manifest.stats, &Default::default());
    ds.episodes().for_each(|e| scan.add(&e.unwrap()));
    assert!(scan.finish().is_some());
    (rates.map(median), t.elapsed().as_secs_f64(), median(secs))
}

/// The rollouts alone (expert, reward, recording in memory), without start-up or Parquet writing.
fn rollout_steps_per_second(recipe: &Path) -> f64 {
    let (r, _) = Recipe::load(recipe).unwrap();
    let expert = collect::load_expert(&r, &assets()).unwrap();
    let (control, phase_add) = (expert.control.clone(), expert.phase_add);
    let layout = cassette::sim::observe::Layout::parse(&r.observation.layout).unwrap();
    let (mut env, mut behaviour) = expert.into_env(&assets(), layout).unwrap();
    let plans = collect::recipe_plans(&r, &control, phase_add, env.sim().timestep(), recipe).unwrap();
    let t = Instant::now();
    let mut steps = 0;
    for p in &plans {
        if let rollout::Outcome::Done(ep) = rollout::run_plan(&mut env, &mut behaviour, p, None).unwrap() {
            steps += ep.len() * control.sim_steps;
        }
    }
    steps as f64 / t.elapsed().as_secs_f64()
}

fn python_reference() -> Option<serde_json::Value> {
    let py = Path::new(env!("CARGO_MANIFEST_DIR")).join(".deps/venv/bin/python");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/reference/apex_loop.py");
    let out = std::process::Command::new(py).arg(script).arg(assets()).arg("20").output().ok()?;
    serde_json::from_slice(&out.stdout).ok()
}

fn main() {
    cassette::tune_allocator(); // as the CLI does
    let recipe = Path::new(env!("CARGO_MANIFEST_DIR")).join("collectors/expert.toml");
    let (one, sim_steps) = collect_steps_per_second(&recipe, 1);
    let raw = raw_steps_per_second(sim_steps);
    let (two, _) = collect_steps_per_second(&recipe, 2);
    let rollout = rollout_steps_per_second(&recipe);
    println!("collect/apex/expert: {sim_steps} sim steps per run");
    println!("  raw mj_step (1 thread)         {raw:>10.0} steps/s");
    println!(
        "  cassette collect, 1 worker     {one:>10.0} steps/s   overhead vs raw {:+.1}% (target <= +10%)",
        100.0 * (raw / one - 1.0)
    );
    println!(
        "  rollouts only, 1 thread       {rollout:>10.0} steps/s   overhead vs raw {:+.1}%",
        100.0 * (raw / rollout - 1.0)
    );
    println!(
        "  cassette collect, 2 workers    {two:>10.0} steps/s   scaling {:.2}x one worker (target >= 1.8x)",
        two / one
    );
    let ([plain, level0, noisy], diag_s, collect_s) = exploration_cost();
    println!("  speed-only, 1 worker           {plain:>10.0} steps/s   (median of 3, interleaved)");
    println!(
        "  + [exploration] at level 0     {level0:>10.0} steps/s   injection and its columns cost {:+.1}% (target < +10%)",
        100.0 * (plain / level0 - 1.0)
    );
    println!(
        "  + 10% noise, 5% random actions {noisy:>10.0} steps/s   {:+.1}% (the noisy gait's own physics included)",
        100.0 * (plain / noisy - 1.0)
    );
    println!(
        "  action-coverage diagnostic     {diag_s:>10.2} s         = {:.1}% of that data's {collect_s:.1} s collect (target < 10%)",
        100.0 * diag_s / collect_s
    );
    if let Some(py) = python_reference() {
        let p = py["python_collect_steps_per_s"].as_f64().unwrap_or(f64::NAN);
        println!("  python reference loop (numpy)  {p:>10.0} steps/s   cassette 1 worker = {:.2}x python", one / p);
        println!(
            "  python raw mj_step(nstep=2000) {:>10.0} steps/s",
            py["raw_mj_step_per_s"].as_f64().unwrap_or(f64::NAN)
        );
    }
}
