//! What the evaluator aims at, read from a dataset: its observation layout and control loop, its
//! command grid, the episode length per command and the expert's return per command (R_expert).
use std::collections::BTreeMap;

use cassette_data::dataset::{Dataset, Episode};
use cassette_data::error::{Error, Result};
use cassette_sim::policy::control::ControlSpec;
use cassette_sim::sim::observe::Layout;

/// One command of the dataset's grid and what its episodes scored.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct CommandTarget {
    pub speed: f64,
    pub turn_rate: f64,
    /// Policy steps of an evaluation episode: the longest dataset episode of this command.
    pub steps: usize,
    /// Mean undiscounted return of the dataset's episodes with this command (R_expert): of its
    /// episodes without exploration when it has any (`[exploration]` recipes), else of all.
    pub expert_return: f64,
    pub expert_episodes: usize,
}

#[derive(Debug, Clone, Default)]
struct CommandAccum {
    speed: f64,
    turn_rate: f64,
    max_len: usize,
    episodes: usize,
    return_sum: f64,
    /// The same over episodes without exploration.
    clean_episodes: usize,
    clean_return_sum: f64,
}

/// Gathers per-command returns and the action bounds while episodes stream past, so the
/// evaluator needs no second pass over the data.
#[derive(Debug, Clone, Default)]
pub struct TargetScan {
    // Keyed by the command in micro-units, so equal f32 commands group exactly.
    by_command: BTreeMap<(i64, i64), CommandAccum>,
    action_low: Vec<f32>,
    action_high: Vec<f32>,
    /// Indices of the infos that mark an episode as not the expert's own (exploration, relabelled
    /// commands, a degraded expert) where non-zero.
    not_clean: Vec<usize>,
}

impl TargetScan {
    /// A scan of a dataset of `spec`: episodes recorded with exploration, a relabelled or changing
    /// command or a degraded expert do not count toward R_expert (they would lower the bar the policy is
    /// scored against).
    pub fn for_spec(spec: &cassette_data::record::DatasetSpec) -> Self {
        let marks = cassette_data::record::QUALITY_INFOS;
        let not_clean =
            spec.infos.iter().enumerate().filter(|(_, c)| marks.contains(&c.name.as_str())).map(|(i, _)| i).collect();
        TargetScan { not_clean, ..Default::default() }
    }

    fn explored(&self, ep: &Episode) -> bool {
        self.not_clean.iter().any(|&i| ep.infos.get(i).is_some_and(|c| c.iter().any(|&v| v != 0.0)))
    }

    pub fn add(&mut self, ep: &Episode) {
        // An episode whose command changes is not the expert's return for its first command.
        let changed = ep.command_speed.windows(2).chain(ep.command_turn_rate.windows(2)).any(|w| w[0] != w[1]);
        let explored = self.explored(ep) || changed;
        let (Some(&speed), Some(&turn)) = (ep.command_speed.first(), ep.command_turn_rate.first()) else {
            return;
        };
        let key = ((speed as f64 * 1e6).round() as i64, (turn as f64 * 1e6).round() as i64);
        let c = self.by_command.entry(key).or_insert_with(|| CommandAccum {
            speed: speed as f64,
            turn_rate: turn as f64,
            ..Default::default()
        });
        let ret = ep.rewards.iter().map(|&r| r as f64).sum::<f64>();
        c.max_len = c.max_len.max(ep.len());
        c.episodes += 1;
        c.return_sum += ret;
        if !explored {
            c.clean_episodes += 1;
            c.clean_return_sum += ret;
        }

        let ad = ep.actions.len() / ep.len().max(1);
        if self.action_low.len() != ad {
            self.action_low = vec![f32::INFINITY; ad];
            self.action_high = vec![f32::NEG_INFINITY; ad];
        }
        for row in ep.actions.chunks_exact(ad.max(1)) {
            for (j, &a) in row.iter().enumerate() {
                if a.is_finite() {
                    self.action_low[j] = self.action_low[j].min(a);
                    self.action_high[j] = self.action_high[j].max(a);
                }
            }
        }
    }
}

/// Everything the evaluator needs to replay a dataset's conditions.
#[derive(Debug, Clone)]
pub struct EvalTargets {
    pub layout: Layout,
    pub control: ControlSpec,
    pub phase_add: f64,
    /// Steps at the start of each episode not counted in the speed-tracking error.
    pub warmup_steps: usize,
    pub commands: Vec<CommandTarget>,
    /// The dataset's action range; the random baseline draws uniformly inside it.
    pub action_low: Vec<f32>,
    pub action_high: Vec<f32>,
}

impl EvalTargets {
    /// `max_commands` thins a dense grid (e.g. a hardware log with many commands) evenly.
    pub fn new(ds: &Dataset, scan: TargetScan, max_commands: usize) -> Result<EvalTargets> {
        let m = &ds.manifest;
        let path = cassette_data::dataset::manifest::Manifest::path(&ds.dir);
        let layout = Layout::parse(&m.spec.observation_layout).map_err(|_| {
            Error::invalid(
                &path,
                "spec.observation_layout",
                format!(
                    "is {:?}, which no Cassie simulator observation matches; the evaluator can only run \
                     datasets recorded with a known layout (apex49, roadrunner38, roadrunner-clock44)",
                    m.spec.observation_layout
                ),
            )
        })?;
        let control = ControlSpec::for_layout(layout);
        let dt = 1.0 / m.spec.sim_hz.unwrap_or(2000.0);
        let hz = control.control_hz(dt);
        if (hz - m.spec.control_hz).abs() > 1e-3 * hz {
            return Err(Error::invalid(
                &path,
                "spec.control_hz",
                format!("is {}, but the {} control loop runs at {hz:.3} Hz", m.spec.control_hz, layout.name()),
            ));
        }
        let recipe_f64 =
            |section: &str, key: &str| m.recipe.get(section).and_then(|s| s.get(key)).and_then(|v| v.as_f64());
        let phase_add = recipe_f64("expert", "phase_add").unwrap_or(control.phase_add);
        let warmup_steps = (recipe_f64("episode", "warmup_seconds").unwrap_or(2.0) * hz).round() as usize;

        // Where some commands have clean episodes, the others are not scored: their only
        // R_expert would come from sub-optimal behaviour, a lower bar.
        let any_clean = scan.by_command.values().any(|c| c.clean_episodes > 0);
        let mut commands: Vec<CommandTarget> = scan
            .by_command
            .into_values()
            .filter(|c| c.max_len > 0 && (c.clean_episodes > 0 || !any_clean))
            .map(|c| {
                let (sum, n) = if c.clean_episodes > 0 {
                    (c.clean_return_sum, c.clean_episodes)
                } else {
                    (c.return_sum, c.episodes)
                };
                CommandTarget {
                    speed: c.speed,
                    turn_rate: c.turn_rate,
                    steps: c.max_len,
                    expert_return: sum / n as f64,
                    expert_episodes: n,
                }
            })
            .collect();
        if commands.is_empty() {
            return Err(Error::invalid(&path, "episodes", "the dataset has no episodes with a command to evaluate"));
        }
        if commands.len() > max_commands.max(1) {
            let n = commands.len();
            let k = max_commands.max(1);
            commands = (0..k).map(|i| commands[i * (n - 1) / (k - 1).max(1)].clone()).collect();
        }
        Ok(EvalTargets {
            layout,
            control,
            phase_add,
            warmup_steps,
            commands,
            action_low: scan.action_low,
            action_high: scan.action_high,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cassette_data::record::{Dim, InfoColumn};

    fn episode(ret_per_step: f32, noise: f64) -> Episode {
        let n = 4;
        Episode {
            rewards: vec![ret_per_step; n],
            command_speed: vec![1.0; n],
            command_turn_rate: vec![0.0; n],
            actions: vec![0.0; n * 2],
            infos: vec![vec![noise; n], vec![0.0; n]],
            ..Default::default()
        }
    }

    #[test]
    fn episodes_with_exploration_do_not_lower_the_expert_return() {
        let mut spec = cassette_data::dataset::synthetic::synthetic_spec(3, 2, false);
        spec.infos = ["action_noise", "random_action"].map(|n| InfoColumn::new(n, vec![Dim::new("x", "")])).to_vec();
        let mut scan = TargetScan::for_spec(&spec);
        scan.add(&episode(1.0, 0.0));
        scan.add(&episode(0.5, 0.1));
        let c = scan.by_command.values().next().unwrap();
        assert_eq!((c.clean_episodes, c.clean_return_sum, c.episodes), (1, 4.0, 2));
        // Without the infos (any other dataset) every episode counts.
        let mut plain = TargetScan::default();
        plain.add(&episode(1.0, 0.0));
        plain.add(&episode(0.5, 0.1));
        assert_eq!(plain.by_command.values().next().unwrap().clean_episodes, 2);
    }
}
