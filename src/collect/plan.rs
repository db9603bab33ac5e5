//! Expands a recipe into one `EpisodePlan` per episode. Each plan depends only on the recipe,
//! the seed and its episode id, so workers, shards and resumed runs produce the same episodes.
use super::recipe::Recipe;
use cassette_data::rng::Rng;
use cassette_sim::env::cassie::CommandChange;
use cassette_sim::rollout::{EpisodePlan, Push};

/// Timing of the control loop, which turns seconds and gait cycles into steps.
#[derive(Debug, Clone, Copy)]
pub struct Timing {
    pub control_dt: f64,
    pub sim_dt: f64,
    /// Policy steps per gait cycle.
    pub cycle_steps: usize,
}

/// Most policy steps in one episode (about 100 minutes at 33 Hz): one episode is held in memory.
pub const MAX_EPISODE_STEPS: usize = 200_000;

/// Policy steps of every episode of `recipe` (saturating: absurd recipes give a huge number, not
/// an overflow; `collect::recipe_plans` refuses those).
pub fn episode_steps(recipe: &Recipe, timing: Timing) -> usize {
    let warmup = (recipe.episode.warmup_seconds / timing.control_dt).round() as usize;
    warmup.saturating_add(recipe.episode.gait_cycles.saturating_mul(timing.cycle_steps))
}

pub fn plans(recipe: &Recipe, timing: Timing) -> Vec<EpisodePlan> {
    let speeds = recipe.grid.speeds.expand();
    let turns = recipe.grid.turn_rates.expand();
    let policy_steps = episode_steps(recipe, timing);
    let mut out = Vec::new();
    for &speed in &speeds {
        for &turn in &turns {
            for _ in 0..recipe.grid.episodes_per_command {
                let episode_id = out.len() as u64;
                let mut rng = Rng::for_item(recipe.seed, episode_id);
                let push = draw_push(recipe, timing, &mut rng, policy_steps);
                let acting_speed = draw_relabel(recipe, episode_id).map(|offset| speed + offset);
                let command_change = draw_command_change(recipe, timing, episode_id, policy_steps);
                out.push(EpisodePlan {
                    episode_id,
                    command_speed: speed,
                    command_turn_rate: turn,
                    policy_steps,
                    push,
                    acting_speed,
                    command_change,
                });
            }
        }
    }
    out
}

/// Salt of the relabel stream, so adding `[relabel]` leaves the pushes as they were.
const RELABEL_SALT: u64 = 0x7e1a_be1;

/// The speed offset of episode `episode_id`'s expert command, when `[relabel]` picks it.
fn draw_relabel(recipe: &Recipe, episode_id: u64) -> Option<f64> {
    let r = recipe.relabel.as_ref()?;
    let mut rng = Rng::for_item(recipe.seed ^ RELABEL_SALT, episode_id);
    let (u, offset) = (rng.unit_f64(), rng.range(r.speed_offset[0], r.speed_offset[1]));
    (u < r.share).then_some(offset)
}

/// Salt of the command-change stream.
const COMMAND_CHANGE_SALT: u64 = 0xc0_33a_d;

/// The command episode `episode_id` switches to, when `[command_change]` picks it.
fn draw_command_change(recipe: &Recipe, timing: Timing, episode_id: u64, policy_steps: usize) -> Option<CommandChange> {
    let c = recipe.command_change.as_ref()?;
    let mut rng = Rng::for_item(recipe.seed ^ COMMAND_CHANGE_SALT, episode_id);
    let (u, at, speed, turn_rate) = (
        rng.unit_f64(),
        rng.range(c.at[0], c.at[1]),
        rng.range(c.speed[0], c.speed[1]),
        rng.range(c.turn_rate[0], c.turn_rate[1]),
    );
    (u < c.share).then(|| CommandChange {
        at_step: ((at / timing.control_dt).round() as usize).min(policy_steps.saturating_sub(1)),
        speed,
        turn_rate,
        ramp_steps: (c.ramp_seconds / timing.control_dt).round() as usize,
    })
}

fn draw_push(recipe: &Recipe, timing: Timing, rng: &mut Rng, policy_steps: usize) -> Option<Push> {
    let p = &recipe.push;
    // Always draw the same numbers so a change of probability does not reshuffle the pushes.
    let (u, mag, angle, start) = (
        rng.unit_f64(),
        rng.range(p.force[0], p.force[1]),
        rng.range(0.0, std::f64::consts::TAU),
        rng.range(p.start[0], p.start[1]),
    );
    if u >= p.probability || p.force[1] <= 0.0 {
        return None;
    }
    let start_step = ((start / timing.control_dt).round() as usize).min(policy_steps.saturating_sub(1));
    Some(Push {
        start_step,
        force: [mag * angle.cos(), mag * angle.sin(), 0.0],
        sim_steps: (p.duration / timing.sim_dt).round() as usize,
    })
}

/// Parses `I/N` (a shard of a sweep, 0-based).
pub fn parse_shard(s: &str) -> Option<(usize, usize)> {
    let (i, n) = s.split_once('/')?;
    let (i, n) = (i.trim().parse().ok()?, n.trim().parse().ok()?);
    (n > 0 && i < n).then_some((i, n))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::collect::recipe::*;

    fn recipe(prob: f64) -> Recipe {
        Recipe {
            name: "t".into(),
            description: String::new(),
            seed: 5,
            env: None,
            expert: ExpertSpec { policy: "p".into(), phase_add: None },
            observation: ObservationSpec { layout: "apex49".into() },
            grid: Grid {
                speeds: Values::List(vec![0.0, 1.0]),
                turn_rates: Values::List(vec![0.0, 0.2]),
                episodes_per_command: 2,
            },
            episode: EpisodeSpec { warmup_seconds: 1.0, gait_cycles: 5 },
            push: PushSpec { probability: prob, force: [40.0, 80.0], duration: 0.2, start: [0.5, 1.0] },
            hardware_log: None,
            exploration: None,
            relabel: None,
            degrade: None,
            command_change: None,
        }
    }
    const T: Timing = Timing { control_dt: 0.03, sim_dt: 0.0005, cycle_steps: 18 };

    #[test]
    fn grid_ids_and_lengths() {
        let p = plans(&recipe(0.5), T);
        assert_eq!(p.len(), 8);
        assert!(p.iter().enumerate().all(|(i, e)| e.episode_id == i as u64));
        assert_eq!(p[0].policy_steps, 33 + 90);
        assert_eq!((p[2].command_speed, p[2].command_turn_rate), (0.0, 0.2));
    }

    #[test]
    fn pushes_are_deterministic_and_bounded() {
        let a = plans(&recipe(1.0), T);
        assert_eq!(a, plans(&recipe(1.0), T));
        for e in &a {
            let push = e.push.as_ref().unwrap();
            let mag = push.force[0].hypot(push.force[1]);
            assert!((40.0..=80.0).contains(&mag));
            assert_eq!(push.sim_steps, 400);
        }
        assert!(plans(&recipe(0.0), T).iter().all(|e| e.push.is_none()));
    }

    #[test]
    fn relabel_commands_a_share_of_experts_off_the_recorded_speed_and_keeps_the_pushes() {
        let plain = plans(&recipe(0.5), T);
        let mut r = recipe(0.5);
        r.grid.speeds = Values::List(vec![1.5, 2.0]);
        r.grid.episodes_per_command = 50;
        let before = plans(&r, T);
        r.relabel = Some(RelabelSpec { share: 0.5, speed_offset: [-1.0, -0.5] });
        let p = plans(&r, T);
        assert!(
            p.iter().zip(&before).all(|(a, b)| a.push == b.push && a.command_speed == b.command_speed),
            "pushes and commands unchanged"
        );
        let relabelled: Vec<&EpisodePlan> = p.iter().filter(|e| e.acting_speed.is_some()).collect();
        assert!((60..140).contains(&relabelled.len()), "about half of 200: {}", relabelled.len());
        assert!(relabelled.iter().all(|e| (-1.0..=-0.5).contains(&(e.acting_speed.unwrap() - e.command_speed))));
        assert_eq!(p, plans(&r, T), "deterministic");
        assert!(plain.iter().all(|e| e.acting_speed.is_none()));
    }

    #[test]
    fn shard_syntax() {
        assert_eq!(parse_shard("1/4"), Some((1, 4)));
        assert_eq!(parse_shard("4/4"), None);
        assert_eq!(parse_shard("x"), None);
    }
}
