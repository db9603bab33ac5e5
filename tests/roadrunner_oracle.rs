//! Value-by-value comparison of cassette's roadrunner control loop with an independent Python
//! loop (tests/py/roadrunner_oracle.py: numpy LSTM + mujoco), for both roadrunner policies.
use cassette::collect::Expert;
use cassette::policy::control::ControlSpec;
use cassette::rollout::EpisodePlan;
use cassette::rollout::{Outcome, run_plan};
use common::assets;

mod common;

fn compare(file: &str, speed: f64, turn: f64) {
    let steps = 50usize;
    let policy = assets().join(file);
    let loaded = cassette::policy::load(&policy).unwrap();
    let control = ControlSpec::for_policy(&loaded.info).unwrap();
    let dim = control.layout.dim();
    let clock = if dim == 44 { "1" } else { "0" };
    let args = [
        assets().display().to_string(),
        policy.display().to_string(),
        steps.to_string(),
        speed.to_string(),
        turn.to_string(),
        clock.to_string(),
    ];
    let (obs, act, qpos) = common::run_oracle("roadrunner_oracle.py", &args);

    let phase_add = control.phase_add;
    let layout = control.layout;
    let expert = Expert { policy: loaded.policy, control, phase_add };
    let (mut env, mut behaviour) = expert.into_env(&assets(), layout).unwrap();
    let plan = EpisodePlan {
        episode_id: 0,
        command_speed: speed,
        command_turn_rate: turn,
        policy_steps: steps,
        push: None,
        acting_speed: None,
        command_change: None,
    };
    let Outcome::Done(ep) = run_plan(&mut env, &mut behaviour, &plan, None).unwrap() else { panic!("diverged") };
    assert_eq!(ep.len(), steps);

    let mut worst = (0.0f64, 0.0f64, 0.0f64);
    for t in 0..steps {
        for i in 0..dim {
            let d = (ep.observations[t * dim + i] as f64 - obs[t][i]).abs() / obs[t][i].abs().max(1.0);
            worst.0 = worst.0.max(d);
            assert!(
                d < 1e-4,
                "{file} step {t}, observation {i}: cassette {} vs reference {}",
                ep.observations[t * dim + i],
                obs[t][i]
            );
        }
        for i in 0..10 {
            let d = (ep.actions[t * 10 + i] as f64 - act[t][i]).abs();
            worst.1 = worst.1.max(d);
            assert!(
                d < 1e-4,
                "{file} step {t}, action {i}: cassette {} vs reference {}",
                ep.actions[t * 10 + i],
                act[t][i]
            );
        }
        for i in 0..35 {
            let d = (ep.qpos.as_ref().unwrap()[t * 35 + i] - qpos[t][i]).abs();
            worst.2 = worst.2.max(d);
            assert!(
                d < 1e-5,
                "{file} step {t}, qpos {i}: cassette {} vs reference {}",
                ep.qpos.as_ref().unwrap()[t * 35 + i],
                qpos[t][i]
            );
        }
    }
    eprintln!(
        "{file}: worst differences over {steps} policy steps: obs {:.2e} (relative), action {:.2e}, qpos {:.2e}",
        worst.0, worst.1, worst.2
    );
}

#[test]
fn locomotion_env_loop_matches_the_python_reference() {
    compare("policies/roadrunner/LocomotionEnv-10-27-17-03.actor.pt", 1.0, 0.3);
}

#[test]
fn locomotion_clock_env_loop_matches_the_python_reference() {
    compare("policies/roadrunner/LocomotionClockEnv-11-06-18-08.actor.pt", 1.5, 0.2);
}
