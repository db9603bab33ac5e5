//! Small deterministic specs and episodes for tests and benches. They obey every rule `inspect`
//! checks, so a test can break exactly one thing and look for that violation.
use crate::record::{DatasetSpec, Dim, Episode, Source};

/// A spec with `obs` observation and `act` action dims, three reward terms, and (if `with_q`) MuJoCo
/// Cassie-sized qpos/qvel (35/32).
pub fn synthetic_spec(obs: usize, act: usize, with_q: bool) -> DatasetSpec {
    DatasetSpec {
        observation_layout: format!("synthetic{obs}"),
        observations: (0..obs).map(|i| Dim::new(format!("obs{i}"), "rad")).collect(),
        actions: (0..act).map(|i| Dim::new(format!("act{i}"), "rad")).collect(),
        reward_terms: vec!["height".into(), "speed".into(), "energy".into()],
        qpos_dim: with_q.then_some(35),
        qvel_dim: with_q.then_some(32),
        control_hz: 40.0,
        sim_hz: with_q.then_some(2000.0),
        infos: Vec::new(),
    }
}

/// Cheap deterministic noise in [-1, 1) (a hash of the inputs), so values differ per cell.
fn noise(a: u64, b: u64) -> f32 {
    let mut x = a.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ b.wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    x ^= x >> 31;
    x = x.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x ^= x >> 29;
    (x >> 40) as f32 / (1u64 << 23) as f32 - 1.0
}

/// An episode of `len` (>= 1) transitions. Odd ids end in a fall (terminal), even ids in a timeout;
/// `next_observations[t] == observations[t+1]`.
pub fn synthetic_episode(spec: &DatasetSpec, episode_id: u64, len: usize) -> Episode {
    let (od, ad) = (spec.obs_dim(), spec.act_dim());
    // obs rows 0..=len; observations are rows 0..len, next_observations rows 1..=len.
    // Smooth signals plus sensor-like noise, so compression sees something like robot data.
    let states: Vec<f32> = (0..(len + 1) * od)
        .map(|i| {
            let (r, d) = ((i / od) as f32, (i % od) as f32);
            (0.1 * r * (1.0 + 0.3 * (d % 7.0)) + d + episode_id as f32).sin() + 0.01 * noise(episode_id, i as u64)
        })
        .collect();
    let terms: Vec<Vec<f32>> = (0..spec.reward_terms.len())
        .map(|k| (0..len).map(|t| noise(episode_id ^ 0xAB, (k * len + t) as u64) * 0.5 + 0.5).collect())
        .collect();
    let rewards = (0..len).map(|t| terms.iter().map(|c| c[t]).sum()).collect();
    let terminal = episode_id % 2 == 1;
    let last = |flag: bool| (0..len).map(|t| flag && t + 1 == len).collect::<Vec<bool>>();
    let speed = 0.1 * (episode_id % 20) as f32;
    let q = |dim: Option<usize>, salt: u64| {
        dim.map(|n| (0..len * n).map(|i| noise(episode_id ^ salt, i as u64) as f64 * 0.25).collect())
    };
    Episode {
        episode_id,
        source: Some(Source::Sim),
        time: (0..len).map(|t| t as f64 / spec.control_hz).collect(),
        observations: states[..len * od].to_vec(),
        next_observations: states[od..].to_vec(),
        actions: (0..len * ad).map(|i| noise(episode_id ^ 0x5A5A, i as u64)).collect(),
        rewards,
        reward_terms: terms,
        terminals: last(terminal),
        timeouts: last(!terminal),
        command_speed: vec![speed; len],
        command_turn_rate: vec![-0.2 + 0.02 * (episode_id % 21) as f32; len],
        perturbed: (0..len).map(|t| t % 50 == 7).collect(),
        qpos: q(spec.qpos_dim, 0x1111),
        qvel: q(spec.qvel_dim, 0x2222),
        infos: spec.infos.iter().enumerate().map(|(k, c)| q(Some(c.width()), 0x3333 + k as u64).unwrap()).collect(),
    }
}
