//! Cross-module checks of the learners: analytic gradients against finite differences (f64),
//! the fused path against the candle oracle, hand-computed TD3+BC numbers, determinism.
mod oracle;

use cassette_data::dataset::Episode;
use cassette_data::rng::Rng;
use cassette_learn::train::bc::{Bc, BcConfig};
use cassette_learn::train::buffer::{Batch, ReplayBuffer};
use cassette_learn::train::nn::{Mlp, Output};
use cassette_learn::train::td3_bc::{Td3Bc, Td3BcConfig};
use cassette_learn::train::{Learner, td3};
use oracle::{CandleBc, CandleTd3Bc};

/// Naive f64 forward pass of one sample, independent of the fused kernels.
fn forward64(m: &Mlp, p: &[f64], x: &[f64]) -> Vec<f64> {
    let mut h = x.to_vec();
    for i in 0..m.layers() {
        let (w, b) = m.layer_ranges(i);
        let (nin, nout) = (m.sizes[i], m.sizes[i + 1]);
        let mut y: Vec<f64> = (0..nout)
            .map(|j| p[b.start + j] + (0..nin).map(|k| p[w.start + j * nin + k] * h[k]).sum::<f64>())
            .collect();
        if i + 1 < m.layers() {
            y.iter_mut().for_each(|v| *v = v.max(0.0));
        } else if m.output == Output::Tanh {
            y.iter_mut().for_each(|v| *v = v.tanh());
        }
        h = y;
    }
    h
}

fn to64(x: &[f32]) -> Vec<f64> {
    x.iter().map(|&v| v as f64).collect()
}

/// Central differences of `loss` at `p`, compared entry by entry with `analytic`.
fn check_grad(name: &str, p: &[f32], analytic: &[f32], loss: impl Fn(&[f64]) -> f64) {
    let base = to64(p);
    let h = 1e-6;
    let mut worst = 0.0f64;
    for i in 0..p.len() {
        let (mut up, mut dn) = (base.clone(), base.clone());
        up[i] += h;
        dn[i] -= h;
        let num = (loss(&up) - loss(&dn)) / (2.0 * h);
        let err = (analytic[i] as f64 - num).abs() / (1.0 + num.abs());
        worst = worst.max(err);
        assert!(err < 1e-4, "{name}: param {i}: analytic {} vs numeric {num}", analytic[i]);
    }
    assert!(worst.is_finite());
}

fn random_batch(rng: &mut Rng, b: usize, od: usize, ad: usize) -> Batch {
    let mut batch = Batch::new(b, od, ad);
    batch.obs.iter_mut().chain(batch.next_obs.iter_mut()).for_each(|x| *x = rng.normal());
    batch.act.iter_mut().for_each(|x| *x = rng.uniform(-1.0, 1.0));
    batch.reward.iter_mut().for_each(|x| *x = rng.normal());
    batch.not_done.iter_mut().for_each(|x| *x = if rng.below(4) == 0 { 0.0 } else { 1.0 });
    batch
}

fn tiny_td3bc(alpha: Option<f32>) -> (Td3Bc, Batch, Vec<f32>) {
    let (od, ad, b) = (3, 2, 5);
    let cfg = Td3BcConfig { hidden: vec![6, 5], batch_size: b, alpha, seed: 5, ..Default::default() };
    let mut learner = Td3Bc::new(od, ad, cfg);
    // Decouple the targets from the online nets so a mix-up of the two would show.
    let mut rng = Rng::new(77);
    for p in learner.critic1_target.params.iter_mut().chain(learner.actor_target.params.iter_mut()) {
        *p += 0.05 * rng.normal();
    }
    let batch = random_batch(&mut rng, b, od, ad);
    let noise: Vec<f32> = (0..b * ad).map(|_| (0.2 * rng.normal()).clamp(-0.5, 0.5)).collect();
    (learner, batch, noise)
}

fn rows(x: &[f32], w: usize) -> impl Iterator<Item = Vec<f64>> + '_ {
    x.chunks_exact(w).map(to64)
}

#[test]
fn critic_loss_gradient_matches_finite_differences() {
    let (mut l, batch, noise) = tiny_td3bc(Some(2.5));
    l.loss_grads(&batch, &noise);
    let (od, ad, b) = (3, 2, batch.size);
    // The target in f64, from the target networks (a constant of the loss).
    let y: Vec<f64> = (0..b)
        .map(|i| {
            let s2 = to64(&batch.next_obs[i * od..(i + 1) * od]);
            let pi = forward64(&l.actor_target, &to64(&l.actor_target.params), &s2);
            let a2: Vec<f64> =
                pi.iter().zip(&noise[i * ad..(i + 1) * ad]).map(|(p, &n)| (p + n as f64).clamp(-1.0, 1.0)).collect();
            let x = [s2, a2].concat();
            let q1 = forward64(&l.critic1_target, &to64(&l.critic1_target.params), &x)[0];
            let q2 = forward64(&l.critic2_target, &to64(&l.critic2_target.params), &x)[0];
            batch.reward[i] as f64 + batch.not_done[i] as f64 * 0.99f32 as f64 * q1.min(q2)
        })
        .collect();
    let sa: Vec<Vec<f64>> = rows(&batch.obs, od).zip(rows(&batch.act, ad)).map(|(s, a)| [s, a].concat()).collect();
    let mse = |m: &Mlp, p: &[f64]| {
        sa.iter().zip(&y).map(|(x, y)| (forward64(m, p, x)[0] - y).powi(2)).sum::<f64>() / b as f64
    };
    let (_, g1, g2) = l.grads();
    check_grad("critic1", &l.critic1.params, g1, |p| mse(&l.critic1, p));
    check_grad("critic2", &l.critic2.params, g2, |p| mse(&l.critic2, p));
}

#[test]
fn td3bc_and_td3_actor_gradients_match_finite_differences() {
    for alpha in [Some(2.5), None] {
        let (mut l, batch, noise) = tiny_td3bc(alpha);
        let m = l.loss_grads(&batch, &noise);
        let (od, ad, b) = (3, 2, batch.size);
        let c1 = to64(&l.critic1.params);
        let lambda = m.lambda.unwrap_or(1.0) as f64; // held fixed: λ is detached
        let loss = |p: &[f64]| {
            let mut total = 0.0;
            for (s, a) in rows(&batch.obs, od).zip(rows(&batch.act, ad)) {
                let pi = forward64(&l.actor, p, &s);
                let q = forward64(&l.critic1, &c1, &[s, pi.clone()].concat())[0];
                let bc: f64 = pi.iter().zip(&a).map(|(p, a)| (p - a).powi(2)).sum::<f64>() / ad as f64;
                total += -lambda * q + if alpha.is_some() { bc } else { 0.0 };
            }
            total / b as f64
        };
        let (ga, _, _) = l.grads();
        check_grad(if alpha.is_some() { "td3bc actor" } else { "td3 actor" }, &l.actor.params, ga, loss);
    }
}

#[test]
fn bc_gradient_matches_finite_differences() {
    let cfg = BcConfig { hidden: vec![6, 5], batch_size: 5, seed: 3, ..Default::default() };
    let mut bc = Bc::new(3, 2, cfg);
    let batch = random_batch(&mut Rng::new(8), 5, 3, 2);
    bc.loss_grads(&batch);
    let loss = |p: &[f64]| {
        let mut t = 0.0;
        for (s, a) in rows(&batch.obs, 3).zip(rows(&batch.act, 2)) {
            t += forward64(&bc.actor, p, &s).iter().zip(&a).map(|(p, a)| (p - a).powi(2)).sum::<f64>();
        }
        t / 10.0
    };
    check_grad("bc", &bc.actor.params, bc.grads(), loss);
}

/// Sets a one-layer (linear) network's parameters.
fn set(m: &mut Mlp, params: &[f32]) {
    m.params.copy_from_slice(params);
}

#[test]
fn td3bc_target_and_lambda_match_hand_computation() {
    // obs 1, act 1, no hidden layer: π(s) = tanh(0.5 s), Q1 = s + 2a + 0.5, Q2 = s + a.
    let cfg = Td3BcConfig { hidden: vec![], batch_size: 3, critic_lr: 0.0, ..Default::default() };
    let mut l = Td3Bc::new(1, 1, cfg);
    for m in [&mut l.actor, &mut l.actor_target] {
        set(m, &[0.5, 0.0]);
    }
    for m in [&mut l.critic1, &mut l.critic1_target] {
        set(m, &[1.0, 2.0, 0.5]);
    }
    for m in [&mut l.critic2, &mut l.critic2_target] {
        set(m, &[1.0, 1.0, 0.0]);
    }
    let batch = Batch {
        size: 3,
        obs: vec![0.0, 1.0, -2.0],
        act: vec![0.5, -0.5, 1.0],
        next_obs: vec![1.0, 2.0, 0.0],
        reward: vec![1.0, 0.0, 2.0],
        not_done: vec![1.0, 1.0, 0.0], // the third transition is terminal
    };
    let noise = [0.1, 0.5, -0.3];
    l.update(&batch, &noise); // step 1: critic only
    let m = l.update(&batch, &noise); // step 2: critic (lr 0: unchanged) + actor

    // Target: a' = clip(tanh(0.5 s') + ε, ±1) = [tanh .5 + .1, clip(tanh 1 + .5) = 1, -.3]
    let t = |x: f64| x.tanh();
    let a2 = [t(0.5) + 0.1, 1.0, -0.3];
    let q1n = [1.0 + 2.0 * a2[0] + 0.5, 2.0 + 2.0 + 0.5, 0.0 + 2.0 * a2[2] + 0.5];
    let q2n = [1.0 + a2[0], 2.0 + 1.0, 0.0 + a2[2]];
    let y: Vec<f64> =
        (0..3).map(|i| [1.0, 0.0, 2.0][i] + 0.99f32 as f64 * [1.0, 1.0, 0.0][i] * q1n[i].min(q2n[i])).collect();
    assert!((y[0] - (1.0 + 0.99 * 1.562117)).abs() < 1e-5 && (y[1] - 2.97).abs() < 1e-5 && y[2] == 2.0);
    let y_mean = y.iter().sum::<f64>() / 3.0;
    assert!((m.target_q_mean.unwrap() as f64 - y_mean).abs() < 1e-5, "{m:?} vs {y_mean}");
    let q1 = [0.0 + 1.0 + 0.5, 1.0 - 1.0 + 0.5, -2.0 + 2.0 + 0.5];
    let q2 = [0.5, 0.5, -1.0];
    let closs: f64 = (0..3).map(|i| (q1[i] - y[i]).powi(2) + (q2[i] - y[i]).powi(2)).sum::<f64>() / 3.0;
    assert!((m.critic_loss.unwrap() as f64 - closs).abs() < 1e-4, "{m:?} vs {closs}");

    // λ = 2.5 / mean|Q1(s, π(s))| with π(s) = [0, tanh .5, tanh -1].
    let pi = [0.0, t(0.5), t(-1.0)];
    let qpi = [0.5, 1.0 + 2.0 * pi[1] + 0.5, -2.0 + 2.0 * pi[2] + 0.5];
    let lambda = 2.5 / (qpi.iter().map(|q: &f64| q.abs()).sum::<f64>() / 3.0);
    assert!((lambda - 1.26105).abs() < 1e-4);
    assert!((m.lambda.unwrap() as f64 - lambda).abs() < 1e-5, "{m:?} vs {lambda}");
    let bc = (0..3).map(|i| (pi[i] - [0.5, -0.5, 1.0][i]).powi(2)).sum::<f64>() / 3.0;
    let aloss = -lambda * qpi.iter().sum::<f64>() / 3.0 + bc;
    assert!((m.actor_loss.unwrap() as f64 - aloss).abs() < 1e-5, "{m:?} vs {aloss}");
}

/// A synthetic obs-40 / act-10 dataset: a noisy linear-tanh behaviour policy.
fn synthetic_buffer(seed: u64) -> ReplayBuffer {
    let (od, ad) = (40, 10);
    let mut rng = Rng::new(seed);
    let k: Vec<f32> = (0..od * ad).map(|_| 0.3 * rng.normal()).collect();
    let episodes: Vec<Episode> = (0..4)
        .map(|e| {
            let n = 100;
            let mut ep = Episode { episode_id: e, ..Default::default() };
            let mut s: Vec<f32> = (0..od).map(|_| rng.normal()).collect();
            for t in 0..n {
                let a: Vec<f32> = (0..ad)
                    .map(|j| (0..od).map(|i| k[j * od + i] * s[i]).sum::<f32>().tanh() + 0.1 * rng.normal())
                    .collect();
                let s2: Vec<f32> = s.iter().map(|x| 0.9 * x + 0.3 * rng.normal()).collect();
                ep.observations.extend(&s);
                ep.actions.extend(&a);
                ep.next_observations.extend(&s2);
                ep.rewards.push(-a.iter().map(|x| x * x).sum::<f32>() + s[0]);
                ep.terminals.push(e % 2 == 0 && t + 1 == n);
                ep.timeouts.push(e % 2 == 1 && t + 1 == n);
                s = s2;
            }
            ep
        })
        .collect();
    ReplayBuffer::from_episodes(od, ad, &episodes).unwrap()
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

#[test]
fn fused_td3bc_matches_candle_after_100_updates() {
    let buffer = synthetic_buffer(1);
    let cfg = Td3BcConfig { batch_size: 32, seed: 2, ..Default::default() };
    let mut fused = Td3Bc::new(40, 10, cfg);
    let mut oracle = CandleTd3Bc::from_fused(&fused).unwrap();
    let (mut rng, mut batch) = (Rng::new(3), Batch::new(32, 40, 10));
    let mut noise = vec![0.0; 32 * 10];
    for step in 0..100 {
        buffer.sample(&mut rng, &mut batch);
        noise.iter_mut().for_each(|n| *n = (0.2 * rng.normal()).clamp(-0.5, 0.5));
        let (mf, mc) = (fused.update(&batch, &noise), oracle.update(&batch, &noise).unwrap());
        let close = |a: Option<f32>, b: Option<f32>| match (a, b) {
            (Some(a), Some(b)) => (a - b).abs() <= 1e-4 * (1.0 + b.abs()),
            (a, b) => a.is_none() && b.is_none(),
        };
        assert!(
            close(mf.critic_loss, mc.critic_loss) && close(mf.lambda, mc.lambda) && close(mf.actor_loss, mc.actor_loss),
            "step {step}: {mf:?} vs {mc:?}"
        );
    }
    let d_actor = max_diff(&fused.actor.params, &oracle.actor.flat_params().unwrap());
    let d_c1 = max_diff(&fused.critic1.params, &oracle.critic1.flat_params().unwrap());
    let d_c2 = max_diff(&fused.critic2.params, &oracle.critic2.flat_params().unwrap());
    // A ReLU pre-activation within rounding of zero can switch a hidden unit on in one path and off
    // in the other (the kernels sum in different orders); that unit's row then drifts by ~1e-4
    // under Adam. Allow that for at most a few parameters, never a drift of the network as a whole.
    let spread =
        |a: &[f32], b: &[f32]| a.iter().zip(b).filter(|(x, y)| (*x - *y).abs() > 1e-4).count() as f64 / a.len() as f64;
    let s_c2 = spread(&fused.critic2.params, &oracle.critic2.flat_params().unwrap());
    assert!(d_actor < 1e-4 && d_c1 < 1e-4, "max |Δ|: actor {d_actor}, critic1 {d_c1}");
    assert!(d_c2 < 1e-3 && s_c2 < 0.005, "critic2: max |Δ| {d_c2}, share of parameters off by > 1e-4: {s_c2}");
    // The weights did move, so the agreement is not trivial.
    assert!(max_diff(&fused.actor.params, &Td3Bc::new(40, 10, fused.cfg.clone()).actor.params) > 1e-3);
}

#[test]
fn fused_bc_matches_candle_after_100_updates() {
    let buffer = synthetic_buffer(4);
    let mut fused = Bc::new(40, 10, BcConfig { batch_size: 32, seed: 6, ..Default::default() });
    let mut oracle = CandleBc::from_fused(&fused).unwrap();
    let (mut rng, mut batch) = (Rng::new(5), Batch::new(32, 40, 10));
    let (mut first, mut last) = (0.0, 0.0);
    for step in 0..100 {
        buffer.sample(&mut rng, &mut batch);
        let (lf, lc) = (fused.update(&batch).bc_loss.unwrap(), oracle.update(&batch).unwrap());
        assert!((lf - lc).abs() < 1e-4, "step {step}: {lf} vs {lc}");
        if step == 0 {
            first = lf;
        }
        last = lf;
    }
    let d = max_diff(&fused.actor.params, &oracle.actor.flat_params().unwrap());
    assert!(d < 1e-4, "max |Δ| {d}");
    assert!(last < 0.7 * first, "BC should fit the behaviour policy: {first} → {last}");
}

#[test]
fn same_seed_gives_identical_weights() {
    let buffer = synthetic_buffer(9);
    let run = |seed: u64| {
        let mut l = td3::new(40, 10, Td3BcConfig { batch_size: 16, hidden: vec![32, 32], seed, ..Default::default() });
        let mut last = None;
        for _ in 0..20 {
            last = l.train_step(&buffer).critic_loss;
        }
        (l.actor.params.clone(), l.critic2_target.params.clone(), last)
    };
    let (a, b) = (run(1), run(1));
    assert_eq!(a, b, "bitwise identical for one seed");
    assert_ne!(a.0, run(2).0);
    let mut l = Td3Bc::new(40, 10, Td3BcConfig { batch_size: 16, hidden: vec![32, 32], ..Default::default() });
    let metrics: Vec<_> = (0..2).map(|_| l.train_step(&buffer)).collect();
    assert!(metrics[0].actor_loss.is_none() && metrics[1].actor_loss.is_some(), "policy delay 2");
    let names: Vec<&str> = metrics[1].named().map(|(k, _)| k).collect();
    assert_eq!(names, ["losses/critic", "losses/actor", "losses/bc", "q/mean", "q/target_mean", "lambda"]);
    assert_eq!((l.algo(), td3::new(40, 10, td3::config()).algo()), ("td3bc", "td3"));
}

#[test]
fn two_threads_give_the_same_weights_as_one() {
    let buffer = synthetic_buffer(3);
    let run = |threads: usize| {
        let mut l =
            Td3Bc::new(40, 10, Td3BcConfig { batch_size: 32, hidden: vec![64, 64], threads, ..Default::default() });
        let losses: Vec<_> = (0..30).map(|_| l.train_step(&buffer).critic_loss).collect();
        (l.actor.params.clone(), l.critic1.params.clone(), l.critic2.params.clone(), losses)
    };
    assert_eq!(run(1), run(2), "bitwise identical");
    let bc = |threads: usize| {
        // An odd batch: the two halves differ in size.
        let mut l = Bc::new(40, 10, BcConfig { batch_size: 33, hidden: vec![64, 64], threads, ..Default::default() });
        let losses: Vec<_> = (0..30).map(|_| l.train_step(&buffer).bc_loss).collect();
        (l.actor.params.clone(), losses)
    };
    assert_eq!(bc(1), bc(2), "BC bitwise identical");
}

#[test]
fn a_state_of_another_learner_is_refused_by_name() {
    use cassette_learn::train::td3_bc::RestoreError;
    let small = Td3Bc::new(40, 10, Td3BcConfig { hidden: vec![32, 32], ..Default::default() });
    let mut big = Td3Bc::new(40, 10, Td3BcConfig { hidden: vec![64, 64], ..Default::default() });
    let want = big.actor.params.len();
    let e = big.restore(&small.state()).unwrap_err();
    assert_eq!(e, RestoreError::Size { name: "actor", saved: small.actor.params.len(), want });
    assert_eq!(e.to_string(), format!("actor has {} parameters, this learner {want}", small.actor.params.len()));
    let mut state = small.state();
    state.tensors.retain(|(n, _)| n != "critic2");
    let mut same = Td3Bc::new(40, 10, Td3BcConfig { hidden: vec![32, 32], ..Default::default() });
    assert_eq!(same.restore(&state).unwrap_err(), RestoreError::Missing("critic2".into()));
}
