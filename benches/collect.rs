//! collect/apex/expert: collector simulation steps per second (expert inference, reward,
//! logging, Parquet writing) beside a raw mj_step loop of the same model, measured in one run.
//! Targets: one worker costs at most 10% over raw physics; two workers reach 1.8x one worker.
use cassette::collect::{self, CollectOptions, recipe::Recipe};
use cassette::progress::NoReport;
use cassette::rollout;
use cassette::output::WriteMode;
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
    let (recipe_parsed, text) = Recipe::load(recipe).unwrap();
    let out = tempfile::tempdir().unwrap();
    let opts = CollectOptions {
        recipe: cassette::collect::recipe::CollectRecipe::Cassie(recipe_parsed),
        recipe_text: text,
        recipe_path: recipe.to_path_buf(),
        out: out.path().join("ds"),
        assets: assets(),
        workers,
        max_episodes: None,
        shard: None,
        mode: WriteMode::New,
        hardware_log: None,
    };
    let s = collect::collect(&opts, &NoReport).unwrap();
    (s.collected_steps as f64 * 60.0 / s.seconds, s.collected_steps * 60)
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
    println!("  cassette collect, 1 worker     {one:>10.0} steps/s   overhead vs raw {:+.1}% (target <= +10%)", 100.0 * (raw / one - 1.0));
    println!("  rollouts only, 1 thread       {rollout:>10.0} steps/s   overhead vs raw {:+.1}%", 100.0 * (raw / rollout - 1.0));
    println!("  cassette collect, 2 workers    {two:>10.0} steps/s   scaling {:.2}x one worker (target >= 1.8x)", two / one);
    if let Some(py) = python_reference() {
        let p = py["python_collect_steps_per_s"].as_f64().unwrap_or(f64::NAN);
        println!("  python reference loop (numpy)  {p:>10.0} steps/s   cassette 1 worker = {:.2}x python", one / p);
        println!("  python raw mj_step(nstep=2000) {:>10.0} steps/s", py["raw_mj_step_per_s"].as_f64().unwrap_or(f64::NAN));
    }
}
