//! The expert recipe's pushes (up to 90 N for 0.2 s, any horizontal direction) change the gait
//! but do not knock the apex expert over, at standstill or at full speed.
use cassette::collect::Expert;
use cassette::policy::control::ControlSpec;
use cassette::rollout::{EpisodePlan, Push};
use cassette::rollout::{Outcome, run_plan};
use common::assets;

mod common;

#[test]
fn recipe_pushes_change_the_gait_without_falls() {
    let policy = cassette::policy::load_policy(assets().join(cassette::assets::APEX_POLICY)).unwrap();
    let expert = Expert { policy, control: ControlSpec::apex(), phase_add: 2.0 };
    let (mut env, mut behaviour) = expert.into_env(&assets(), ControlSpec::apex().layout).unwrap();
    for speed in [0.0, 3.0] {
        let plan = |push| EpisodePlan {
            episode_id: 0,
            command_speed: speed,
            command_turn_rate: 0.0,
            policy_steps: 140,
            push,
            acting_speed: None,
            command_change: None,
        };
        let Outcome::Done(calm) = run_plan(&mut env, &mut behaviour, &plan(None), None).unwrap() else { panic!() };
        for angle in [0.0f64, 90.0, 180.0, 270.0] {
            let a = angle.to_radians();
            let push = Push { start_step: 60, force: [90.0 * a.cos(), 90.0 * a.sin(), 0.0], sim_steps: 400 };
            let Outcome::Done(ep) = run_plan(&mut env, &mut behaviour, &plan(Some(push)), None).unwrap() else {
                panic!()
            };
            assert!(!ep.terminals.iter().any(|&t| t), "90 N at {angle}° fell at {speed} m/s");
            assert_eq!(ep.perturbed.iter().filter(|&&p| p).count(), 7, "0.2 s of pushing = 7 policy steps");
            let t = 70;
            let moved: f32 = (0..49).map(|i| (ep.observations[t * 49 + i] - calm.observations[t * 49 + i]).abs()).sum();
            assert!(moved > 0.5, "a push at {angle}° should change the gait (difference {moved})");
        }
    }
}
