//! Value-by-value comparison of cassette's apex control loop with the Python reference loop
//! (../shared/reference/apex_loop.py), run with the test venv's numpy + mujoco.
use cassette::collect::Expert;
use cassette::policy::control::ControlSpec;
use cassette::rollout::EpisodePlan;
use cassette::rollout::{Outcome, run_plan};
use common::{ROOT, assets};

mod common;

#[test]
fn apex_loop_matches_the_python_reference() {
    let (steps, speed, phase_add) = (40usize, 1.0, 1.5);
    let args = [
        format!("{ROOT}/../shared/reference"),
        assets().display().to_string(),
        steps.to_string(),
        speed.to_string(),
        phase_add.to_string(),
    ];
    let (obs, act, qpos) = common::run_oracle("apex_oracle.py", &args);

    let policy = cassette::policy::load_policy(assets().join(cassette::assets::APEX_POLICY)).unwrap();
    let expert = Expert { policy, control: ControlSpec::apex(), phase_add };
    let (mut env, mut behaviour) = expert.into_env(&assets(), ControlSpec::apex().layout).unwrap();
    let plan = EpisodePlan {
        episode_id: 0,
        command_speed: speed,
        command_turn_rate: 0.0,
        policy_steps: steps,
        push: None,
        acting_speed: None,
        command_change: None,
    };
    let Outcome::Done(ep) = run_plan(&mut env, &mut behaviour, &plan, None).unwrap() else { panic!("diverged") };
    assert_eq!(ep.len(), steps);

    let mut worst = (0.0f64, 0.0f64, 0.0f64);
    for t in 0..steps {
        for i in 0..49 {
            let d = (ep.observations[t * 49 + i] as f64 - obs[t][i]).abs() / obs[t][i].abs().max(1.0);
            worst.0 = worst.0.max(d);
            assert!(
                d < 2e-3,
                "step {t}, observation {i}: cassette {} vs reference {}",
                ep.observations[t * 49 + i],
                obs[t][i]
            );
        }
        for i in 0..10 {
            let d = (ep.actions[t * 10 + i] as f64 - act[t][i]).abs();
            worst.1 = worst.1.max(d);
            assert!(d < 2e-3, "step {t}, action {i}: cassette {} vs reference {}", ep.actions[t * 10 + i], act[t][i]);
        }
        for i in 0..35 {
            let d = (ep.qpos.as_ref().unwrap()[t * 35 + i] - qpos[t][i]).abs();
            worst.2 = worst.2.max(d);
            assert!(d < 1e-3, "step {t}, qpos {i}");
        }
    }
    eprintln!(
        "worst differences over {steps} policy steps: obs {:.2e} (relative), action {:.2e}, qpos {:.2e}",
        worst.0, worst.1, worst.2
    );
}
