//! Scores beyond a clean start: the same policy on the dataset's commands with a push
//! in every episode, on commands between the dataset's (held out of it), and acting on the
//! state a robot's sensors and estimator would give it. The seed's BC
//! policies failed on hardware when they met states the data did not hold; these conditions show
//! how far a policy's score holds once it leaves the data.
use serde::Serialize;

use super::targets::{CommandTarget, EvalTargets};
use cassette_sim::env::cassie::Push;

/// Where an evaluation runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Condition {
    /// The dataset's commands from a clean start (what `train` and `validate` score).
    Clean,
    /// The same with one push per episode (`eval_push`).
    Pushes,
    /// Commands between the dataset's (`held_out`), from a clean start.
    HeldOutCommands,
    /// The dataset's commands from a clean start, the policy acting on the state as the
    /// hardware-log noise model and cassette's estimator give it (`estimated.rs`).
    EstimatedState,
}

impl Condition {
    pub fn name(self) -> &'static str {
        match self {
            Condition::Clean => "clean",
            Condition::Pushes => "pushes",
            Condition::HeldOutCommands => "held-out-commands",
            Condition::EstimatedState => "estimated-state",
        }
    }
}

/// Force of an evaluation push (N): the middle of the shipped recipes' 40-90 N.
pub const PUSH_FORCE: f64 = 65.0;
/// Its duration (s), as the recipes'.
pub const PUSH_SECONDS: f64 = 0.2;

/// The push of command `index`'s evaluation episode: `PUSH_FORCE` for `PUSH_SECONDS`, a third of
/// the way from the end of the warm-up to the episode's end, its direction turning by the golden
/// angle from one command to the next (so the pushes of a grid come from every side).
pub fn eval_push(index: usize, target: &CommandTarget, warmup_steps: usize, sim_dt: f64) -> Push {
    let start_step = warmup_steps.min(target.steps) + target.steps.saturating_sub(warmup_steps) / 3;
    let angle = (index as f64 + 1.0) * std::f64::consts::PI * (3.0 - 5f64.sqrt());
    Push {
        start_step,
        force: [PUSH_FORCE * angle.cos(), PUSH_FORCE * angle.sin(), 0.0],
        sim_steps: (PUSH_SECONDS / sim_dt).round() as usize,
    }
}

/// Targets on the commands halfway between the dataset's neighbours along speed (at each turn
/// rate), or along turn rate where every turn rate has one speed. R_expert there is the mean of
/// the two neighbours' (no episode of the dataset ran them); the length is the longer one's.
/// `None` for a dataset of one command.
pub fn held_out(targets: &EvalTargets) -> Option<EvalTargets> {
    let mut by_turn: Vec<&CommandTarget> = targets.commands.iter().collect();
    by_turn.sort_by(|a, b| a.turn_rate.total_cmp(&b.turn_rate).then(a.speed.total_cmp(&b.speed)));
    let mut commands: Vec<CommandTarget> =
        by_turn.windows(2).filter(|w| w[0].turn_rate == w[1].turn_rate).map(|w| between(w[0], w[1])).collect();
    if commands.is_empty() {
        commands = by_turn.windows(2).filter(|w| w[0].speed == w[1].speed).map(|w| between(w[0], w[1])).collect();
    }
    (!commands.is_empty()).then(|| EvalTargets { commands, ..targets.clone() })
}

fn between(a: &CommandTarget, b: &CommandTarget) -> CommandTarget {
    CommandTarget {
        speed: 0.5 * (a.speed + b.speed),
        turn_rate: 0.5 * (a.turn_rate + b.turn_rate),
        steps: a.steps.max(b.steps),
        expert_return: 0.5 * (a.expert_return + b.expert_return),
        expert_episodes: 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn targets_of(commands: Vec<CommandTarget>) -> EvalTargets {
        let layout = cassette_sim::sim::observe::Layout::parse("apex49").unwrap();
        let control = cassette_sim::policy::control::ControlSpec::for_layout(layout);
        EvalTargets {
            layout,
            phase_add: control.phase_add,
            control,
            warmup_steps: 40,
            commands,
            action_low: vec![0.0; 10],
            action_high: vec![1.0; 10],
        }
    }

    fn target(speed: f64, turn_rate: f64, expert_return: f64) -> CommandTarget {
        CommandTarget { speed, turn_rate, steps: 100, expert_return, expert_episodes: 2 }
    }

    #[test]
    fn held_out_commands_lie_between_the_datasets() {
        let t = targets_of(vec![
            target(0.0, 0.0, 10.0),
            target(1.0, 0.0, 20.0),
            target(2.0, 0.0, 40.0),
            target(0.0, 0.2, 5.0),
        ]);
        let h = held_out(&t).unwrap();
        let got: Vec<(f64, f64, f64)> = h.commands.iter().map(|c| (c.speed, c.turn_rate, c.expert_return)).collect();
        assert_eq!(got, vec![(0.5, 0.0, 15.0), (1.5, 0.0, 30.0)]);
        let turns = targets_of(vec![target(1.0, 0.0, 10.0), target(1.0, 0.2, 20.0)]);
        assert_eq!(held_out(&turns).unwrap().commands.iter().map(|c| c.turn_rate).collect::<Vec<_>>(), vec![0.1]);
        assert!(held_out(&targets_of(vec![target(1.0, 0.0, 10.0)])).is_none());
    }

    #[test]
    fn pushes_come_from_every_side_after_the_warm_up() {
        let t = target(1.0, 0.0, 10.0);
        let pushes: Vec<Push> = (0..8).map(|i| eval_push(i, &t, 40, 0.0005)).collect();
        assert!(pushes.iter().all(|p| p.start_step == 60 && p.sim_steps == 400));
        assert!(pushes.iter().all(|p| ((p.force[0].hypot(p.force[1])) - PUSH_FORCE).abs() < 1e-9));
        let quadrants: std::collections::BTreeSet<(bool, bool)> =
            pushes.iter().map(|p| (p.force[0] > 0.0, p.force[1] > 0.0)).collect();
        assert_eq!(quadrants.len(), 4);
    }
}
