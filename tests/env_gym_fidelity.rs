//! Hopper, Walker2d and HalfCheetah against Python gymnasium 1.4.0, step by step: gymnasium's
//! Hopper-v5, Walker2d-v5 (xml_file = D4RL's walker2d.xml) and HalfCheetah-v5 run from random states
//! set with `unwrapped.set_state` and random actions (tests/py/gym_trace.py); cassette's
//! environments are set to the same states and given the same actions, and their observations,
//! rewards, terminations and x positions must agree to 1e-6 over 5 runs of 1,000 steps.
mod common;

use cassette::env;
use serde_json::Value;
use std::process::Command;

const TOL: f64 = 1e-6;

fn floats(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

fn gymnasium_trace(gym_id: &str, xml: &str) -> Value {
    let xml = common::assets().join(xml);
    let out = Command::new(common::python())
        .arg(format!("{}/tests/py/gym_trace.py", common::ROOT))
        .arg(gym_id)
        .arg(&xml)
        .args(["5", "1000", "11"])
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e} (run `make deps`)", common::python().display()));
    assert!(
        out.status.success(),
        "gym_trace.py failed (is gymnasium==1.4.0 in the venv? run `make deps`):\n{}",
        common::stderr(&out)
    );
    serde_json::from_slice(&out.stdout).expect("gym_trace.py prints JSON")
}

fn agrees_with_gymnasium(id: &str, gym_id: &str, xml: &str) {
    let trace = gymnasium_trace(gym_id, xml);
    assert_eq!(trace["gymnasium"], "1.4.0");
    let mut env = env::EnvId::parse(id).unwrap().make(&common::assets()).unwrap();
    assert!((env.spec().dt - trace["dt"].as_f64().unwrap()).abs() < 1e-15);
    let (mut worst, mut steps, mut terminations) = (0.0f64, 0, 0);
    for (k, run) in trace["runs"].as_array().unwrap().iter().enumerate() {
        // gymnasium's script resets before each run: mj_resetData also clears the solver's warm
        // start, which the next steps start from.
        env.reset(k as u64);
        let mut states = run["states"].as_array().unwrap().iter().peekable();
        for (i, action) in run["actions"].as_array().unwrap().iter().enumerate() {
            if let Some(s) = states.next_if(|s| s["step"].as_u64() == Some(i as u64)) {
                env.set_state(&floats(&s["qpos"]), &floats(&s["qvel"])).unwrap();
            }
            let out = env.step(&floats(action)).unwrap();
            let want_obs = floats(&run["obs"][i]);
            let got = env.observation();
            assert_eq!(got.len(), want_obs.len());
            let err = got
                .iter()
                .zip(&want_obs)
                .map(|(a, b)| (a - b).abs())
                .chain([
                    (out.reward - run["rewards"][i].as_f64().unwrap()).abs(),
                    (env.qpos()[0] - run["x"][i].as_f64().unwrap()).abs(),
                ])
                .fold(0.0, f64::max);
            let want_term = run["terminated"][i].as_bool().unwrap();
            assert!(
                err <= TOL && out.terminated == want_term,
                "{id} run {k} step {i}: deviation {err:e}, terminated {} vs gymnasium {want_term}\n cassette  {got:?} reward {}\n gymnasium {want_obs:?} reward {}",
                out.terminated,
                out.reward,
                run["rewards"][i]
            );
            worst = worst.max(err);
            steps += 1;
            terminations += usize::from(want_term);
        }
    }
    eprintln!("{id}: {steps} steps, {terminations} terminations, largest deviation {worst:e}");
    assert_eq!(steps, 5000);
}

#[test]
fn hopper_matches_gymnasium_hopper_v5() {
    agrees_with_gymnasium("hopper", "Hopper-v5", "gymnasium/hopper.xml");
}

#[test]
fn walker2d_matches_gymnasium_walker2d_v5_with_the_d4rl_model() {
    agrees_with_gymnasium("walker2d", "Walker2d-v5", "gymnasium/walker2d.xml");
}

#[test]
fn halfcheetah_matches_gymnasium_halfcheetah_v5() {
    agrees_with_gymnasium("halfcheetah", "HalfCheetah-v5", "gymnasium/half_cheetah.xml");
}
