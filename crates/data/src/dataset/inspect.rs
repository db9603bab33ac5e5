//! `inspect`: read a whole dataset once and list every rule it breaks, each with the part file,
//! episode and row, plus a summary of what is in it. Broken data is reported, not returned as `Err`;
//! `Err` means the dataset could not be opened at all (no readable manifest).
use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

use serde::Serialize;

use super::batch::PartEpisode;
use super::manifest::{DATA_DIR, MANIFEST_FILE};
use super::reader::{Dataset, read_part_steps};
use crate::error::Result;
use crate::record::{DatasetSpec, Episode};

/// One broken rule. `episode`/`row` are absent when the problem is with a whole file or count.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Violation {
    pub part: String,
    pub episode: Option<u64>,
    pub row: Option<u64>,
    pub reason: String,
}

/// What the data holds, counted from the parts (not copied from the manifest).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct InspectSummary {
    pub name: String,
    pub dir: String,
    pub schema_version: u32,
    pub observation_layout: String,
    pub parts: u64,
    pub episodes: u64,
    pub transitions: u64,
    pub terminals: u64,
    pub timeouts: u64,
    /// Share of episodes that end in a terminal.
    pub terminal_share: f64,
    pub obs_dim: usize,
    pub act_dim: usize,
    pub reward_terms: Vec<String>,
    /// [min, max] over finite values.
    pub command_speed: [f64; 2],
    pub command_turn_rate: [f64; 2],
    pub mean_reward: f64,
    /// Rewards summed per episode (finite rewards only).
    pub episode_return: EpisodeReturns,
    pub bytes: u64,
}

/// The episodes' returns: D4RL's measure of a dataset's quality.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct EpisodeReturns {
    pub mean: f64,
    pub median: f64,
    pub min: f64,
    pub max: f64,
    /// The mean as D4RL's normalised score, where the observation layout is an environment
    /// with D4RL references (`cassette envs`).
    pub normalised_mean: Option<f64>,
}

impl EpisodeReturns {
    fn of(mut returns: Vec<f64>, layout: &str) -> EpisodeReturns {
        if returns.is_empty() {
            return EpisodeReturns::default();
        }
        returns.sort_by(f64::total_cmp);
        let n = returns.len();
        let mean = returns.iter().sum::<f64>() / n as f64;
        let median = if n % 2 == 1 { returns[n / 2] } else { 0.5 * (returns[n / 2 - 1] + returns[n / 2]) };
        let normalised_mean = crate::score::d4rl_reference(layout).map(|r| r.normalise(mean));
        EpisodeReturns { mean, median, min: returns[0], max: returns[n - 1], normalised_mean }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct InspectReport {
    pub summary: InspectSummary,
    pub violations: Vec<Violation>,
}

impl InspectReport {
    pub fn is_ok(&self) -> bool {
        self.violations.is_empty()
    }
}

/// Checks every part of the dataset in `dir` against the format rules and its manifest.
pub fn inspect(dir: &Path) -> Result<InspectReport> {
    let ds = Dataset::open(dir)?;
    let spec = &ds.manifest.spec;
    let mut v: Vec<Violation> = Vec::new();
    let mut s = InspectSummary {
        name: ds.manifest.name.clone(),
        dir: dir.display().to_string(),
        schema_version: ds.manifest.schema_version,
        observation_layout: spec.observation_layout.clone(),
        obs_dim: spec.obs_dim(),
        act_dim: spec.act_dim(),
        reward_terms: spec.reward_terms.clone(),
        ..Default::default()
    };
    let (mut speed, mut turn) = ([f64::INFINITY, f64::NEG_INFINITY], [f64::INFINITY, f64::NEG_INFINITY]);
    let (mut reward_sum, mut reward_n) = (0.0f64, 0u64);
    let mut returns = Vec::new();
    // episode id -> (part, rows)
    let mut found: BTreeMap<u64, (String, u64)> = BTreeMap::new();

    for path in ds.parts()? {
        let part = format!("{DATA_DIR}/{}", path.file_name().and_then(|n| n.to_str()).unwrap_or_default());
        s.parts += 1;
        s.bytes += std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
        let episodes = match read_part_steps(&path, spec) {
            Ok(e) => e,
            Err(e) => {
                v.push(Violation { part, episode: None, row: None, reason: e.to_string() });
                continue;
            }
        };
        for pe in episodes {
            let ep = &pe.episode;
            let id = ep.episode_id;
            if let Some((other, _)) = found.get(&id) {
                let reason = format!("duplicate episode id, also in {other}");
                v.push(Violation { part: part.clone(), episode: Some(id), row: None, reason });
                continue;
            }
            found.insert(id, (part.clone(), ep.len() as u64));
            check_episode(spec, &pe, &part, &mut v);
            s.episodes += 1;
            s.transitions += ep.len() as u64;
            s.terminals += u64::from(ep.terminals.last() == Some(&true));
            s.timeouts += u64::from(ep.timeouts.last() == Some(&true));
            for (range, col) in [(&mut speed, &ep.command_speed), (&mut turn, &ep.command_turn_rate)] {
                for &x in col.iter().filter(|x| x.is_finite()) {
                    range[0] = range[0].min(f64::from(x));
                    range[1] = range[1].max(f64::from(x));
                }
            }
            let mut episode_return = 0.0;
            for &r in ep.rewards.iter().filter(|r| r.is_finite()) {
                episode_return += f64::from(r);
                reward_n += 1;
            }
            reward_sum += episode_return;
            returns.push(episode_return);
        }
    }
    let finite = |r: [f64; 2]| if r[0] <= r[1] { r } else { [0.0, 0.0] };
    s.command_speed = finite(speed);
    s.command_turn_rate = finite(turn);
    s.mean_reward = if reward_n > 0 { reward_sum / reward_n as f64 } else { 0.0 };
    s.episode_return = EpisodeReturns::of(returns, &s.observation_layout);
    s.terminal_share = if s.episodes > 0 { s.terminals as f64 / s.episodes as f64 } else { 0.0 };
    check_manifest(&ds, &s, &found, &mut v);
    Ok(InspectReport { summary: s, violations: v })
}

/// Records one violation for the first row matching a rule, with the count of further rows.
fn flag(
    v: &mut Vec<Violation>,
    part: &str,
    ep: u64,
    mut rows: impl Iterator<Item = usize>,
    reason: impl Fn(usize) -> String,
) {
    if let Some(first) = rows.next() {
        let more = rows.count();
        let mut reason = reason(first);
        if more > 0 {
            reason.push_str(&format!(" (and {more} later rows of this episode)"));
        }
        v.push(Violation { part: part.to_string(), episode: Some(ep), row: Some(first as u64), reason });
    }
}

fn check_episode(spec: &DatasetSpec, pe: &PartEpisode, part: &str, v: &mut Vec<Violation>) {
    let ep: &Episode = &pe.episode;
    let (id, n, od) = (ep.episode_id, ep.len(), spec.obs_dim());
    let steps = &pe.steps;
    flag(v, part, id, (0..n).filter(|&t| steps[t] as usize != t).take(1), |t| {
        format!("step is {}, expected {t} (steps must count from 0 without gaps)", steps[t])
    });
    // Bit-equal or equal (so 0.0 == -0.0); NaNs are reported by the finiteness check instead.
    let same = |a: &f32, b: &f32| a == b || a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan());
    let differs = |t: usize| {
        let (next, obs) = (&ep.next_observations[t * od..(t + 1) * od], &ep.observations[(t + 1) * od..(t + 2) * od]);
        next.iter().zip(obs).position(|(a, b)| !same(a, b))
    };
    flag(v, part, id, (0..n.saturating_sub(1)).filter(|&t| differs(t).is_some()), |t| {
        let d = differs(t).unwrap_or(0);
        format!(
            "next_observations[{d}] is {}, but observations[{d}] of row {} is {}",
            ep.next_observations[t * od + d],
            t + 1,
            ep.observations[(t + 1) * od + d]
        )
    });
    let mut f32_cols: Vec<(String, &[f32], usize)> = vec![
        ("observations".into(), &ep.observations, od),
        ("actions".into(), &ep.actions, spec.act_dim()),
        ("next_observations".into(), &ep.next_observations, od),
        ("rewards".into(), &ep.rewards, 1),
        ("command_speed".into(), &ep.command_speed, 1),
        ("command_turn_rate".into(), &ep.command_turn_rate, 1),
    ];
    for (name, c) in spec.reward_terms.iter().zip(&ep.reward_terms) {
        f32_cols.push((format!("reward_terms.{name}"), c, 1));
    }
    for (name, flat, dim) in f32_cols {
        let bad = |t: usize| flat[t * dim..(t + 1) * dim].iter().position(|x| !x.is_finite());
        flag(v, part, id, (0..n).filter(|&t| bad(t).is_some()), |t| {
            let d = bad(t).unwrap_or(0);
            format!("{name}[{d}] is {}", flat[t * dim + d])
        });
    }
    let mut f64_cols: Vec<(&str, &[f64], usize)> = vec![("time", &ep.time, 1)];
    if let (Some(q), Some(d)) = (&ep.qpos, spec.qpos_dim) {
        f64_cols.push(("qpos", q, d));
    }
    if let (Some(q), Some(d)) = (&ep.qvel, spec.qvel_dim) {
        f64_cols.push(("qvel", q, d));
    }
    for (name, flat, dim) in f64_cols {
        let bad = |t: usize| flat[t * dim..(t + 1) * dim].iter().position(|x| !x.is_finite());
        flag(v, part, id, (0..n).filter(|&t| bad(t).is_some()), |t| {
            let d = bad(t).unwrap_or(0);
            format!("{name}[{d}] is {}", flat[t * dim + d])
        });
    }
    let (term, tout) = (&ep.terminals, &ep.timeouts);
    flag(v, part, id, (0..n).filter(|&t| term[t] && tout[t]), |_| "terminals and timeouts are both true".into());
    flag(v, part, id, (0..n.saturating_sub(1)).filter(|&t| term[t] || tout[t]), |t| {
        let which = if term[t] { "terminals" } else { "timeouts" };
        format!("{which} is true before the last row ({})", n - 1)
    });
    if n > 0 && !term[n - 1] && !tout[n - 1] {
        flag(v, part, id, std::iter::once(n - 1), |_| "the last row is neither terminal nor timeout".into());
    }
}

/// The manifest must list exactly the episodes found, with their rows and parts, and the same counts.
fn check_manifest(ds: &Dataset, s: &InspectSummary, found: &BTreeMap<u64, (String, u64)>, v: &mut Vec<Violation>) {
    let m = &ds.manifest;
    let at = |part: &str, episode: Option<u64>, reason: String| Violation {
        part: part.to_string(),
        episode,
        row: None,
        reason,
    };
    let mut listed = BTreeMap::new();
    for e in &m.episodes {
        if listed.insert(e.episode_id, e).is_some() {
            v.push(at(MANIFEST_FILE, Some(e.episode_id), "manifest.json lists this episode twice".into()));
        }
    }
    for (id, e) in &listed {
        match found.get(id) {
            None => v.push(at(&e.part, Some(*id), "listed in manifest.json but not found in any part".into())),
            Some((part, rows)) => {
                if *part != e.part {
                    v.push(at(part, Some(*id), format!("manifest.json says this episode is in {}", e.part)));
                }
                if *rows != e.rows {
                    v.push(at(part, Some(*id), format!("has {rows} rows, manifest.json says {}", e.rows)));
                }
            }
        }
    }
    for (id, (part, _)) in found {
        if !listed.contains_key(id) {
            v.push(at(part, Some(*id), "episode is not listed in manifest.json".into()));
        }
    }
    let c = &m.counts;
    for (what, got, want) in [
        ("episodes", s.episodes, c.episodes),
        ("transitions", s.transitions, c.transitions),
        ("terminals", s.terminals, c.terminals),
        ("timeouts", s.timeouts, c.timeouts),
    ] {
        if got != want {
            v.push(at(MANIFEST_FILE, None, format!("counts.{what} is {want}, the parts hold {got}")));
        }
    }
}

impl fmt::Display for Violation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.part)?;
        if let Some(e) = self.episode {
            write!(f, ": episode {e}")?;
        }
        if let Some(r) = self.row {
            write!(f, ", row {r}")?;
        }
        write!(f, ": {}", self.reason)
    }
}

impl fmt::Display for InspectReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = &self.summary;
        writeln!(f, "dataset {:?} at {} (schema_version {})", s.name, s.dir, s.schema_version)?;
        writeln!(
            f,
            "  {} parts, {} episodes, {} transitions, {:.1} MB on disk",
            s.parts,
            s.episodes,
            s.transitions,
            s.bytes as f64 / 1e6
        )?;
        writeln!(f, "  observations: {} ({}), actions: {}", s.obs_dim, s.observation_layout, s.act_dim)?;
        writeln!(f, "  reward terms: {}", s.reward_terms.join(", "))?;
        writeln!(
            f,
            "  command_speed [{:.3}, {:.3}], command_turn_rate [{:.3}, {:.3}]",
            s.command_speed[0], s.command_speed[1], s.command_turn_rate[0], s.command_turn_rate[1]
        )?;
        writeln!(
            f,
            "  mean reward {:.4}; terminals {} ({:.1}% of episodes), timeouts {}",
            s.mean_reward,
            s.terminals,
            100.0 * s.terminal_share,
            s.timeouts
        )?;
        let r = &s.episode_return;
        let normalised = r.normalised_mean.map(|n| format!(" ({n:.1} D4RL-normalised)")).unwrap_or_default();
        writeln!(
            f,
            "  episode return: mean {:.1}{normalised}, median {:.1}, min {:.1}, max {:.1}",
            r.mean, r.median, r.min, r.max
        )?;
        if self.is_ok() {
            writeln!(f, "ok: no violations")
        } else {
            writeln!(f, "{} violations:", self.violations.len())?;
            for v in &self.violations {
                writeln!(f, "  {v}")?;
            }
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::manifest::ManifestMeta;
    use crate::dataset::reader::part_path;
    use crate::dataset::synthetic::{synthetic_episode, synthetic_spec};
    use crate::dataset::writer::DatasetWriter;
    use crate::output::WriteMode;

    fn build(dir: &Path, edit: impl Fn(&mut Episode)) {
        let spec = synthetic_spec(6, 2, true);
        let w = DatasetWriter::create(dir, spec.clone(), WriteMode::New).unwrap();
        for id in 0..4 {
            let mut ep = synthetic_episode(&spec, id, 12);
            edit(&mut ep);
            w.write_episode(&ep).unwrap();
        }
        w.finish(ManifestMeta { name: "inspect-test".into(), ..Default::default() }).unwrap();
    }

    fn find<'a>(r: &'a InspectReport, text: &str) -> &'a Violation {
        r.violations.iter().find(|v| v.reason.contains(text)).unwrap_or_else(|| panic!("no {text:?} in\n{r}"))
    }

    #[test]
    fn clean_dataset_passes_with_summary() {
        let dir = tempfile::tempdir().unwrap();
        build(dir.path(), |_| {});
        let r = inspect(dir.path()).unwrap();
        assert!(r.is_ok(), "{r}");
        let s = &r.summary;
        assert_eq!((s.episodes, s.transitions, s.terminals, s.timeouts, s.parts), (4, 48, 2, 2, 4));
        assert_eq!((s.obs_dim, s.act_dim, s.terminal_share), (6, 2, 0.5));
        assert!(s.bytes > 0 && s.mean_reward > 0.0);
        let text = r.to_string();
        assert!(text.contains("48 transitions") && text.contains("ok: no violations"), "{text}");
        // Episode returns: the mean return is the mean reward times the mean length (12 rows each).
        let er = &s.episode_return;
        assert!((er.mean - 12.0 * s.mean_reward).abs() < 1e-9 && er.min <= er.median && er.median <= er.max, "{er:?}");
        assert!(text.contains("episode return: mean"), "{text}");
    }

    #[test]
    fn episode_returns_are_normalised_where_the_layout_has_d4rl_references() {
        let r = EpisodeReturns::of(vec![3234.3, -20.272305, 100.0], "hopper");
        assert_eq!((r.min, r.median, r.max), (-20.272305, 100.0, 3234.3));
        let want = 100.0 * ((3234.3 - 20.272305 + 100.0) / 3.0 + 20.272305) / (3234.3 + 20.272305);
        assert!((r.normalised_mean.unwrap() - want).abs() < 1e-9);
        let r = EpisodeReturns::of(vec![4.0, 1.0, 2.0, 3.0], "cassie");
        assert_eq!((r.mean, r.median, r.normalised_mean), (2.5, 2.5, None));
        assert_eq!(EpisodeReturns::of(vec![], "hopper"), EpisodeReturns::default());
    }

    #[test]
    fn shuffled_next_observations_and_nan_are_found_by_row() {
        let dir = tempfile::tempdir().unwrap();
        build(dir.path(), |ep| {
            if ep.episode_id == 2 {
                let od = 6;
                let (a, b) = ep.next_observations.split_at_mut(4 * od);
                a[3 * od..].swap_with_slice(&mut b[..od]); // swap rows 3 and 4
                ep.actions[7 * 2 + 1] = f32::NAN;
            }
        });
        let r = inspect(dir.path()).unwrap();
        let v = find(&r, "next_observations[");
        assert_eq!((v.part.as_str(), v.episode, v.row), ("data/part-00002.parquet", Some(2), Some(3)));
        assert!(v.reason.contains("and 1 later rows"), "{}", v.reason);
        let v = find(&r, "actions[1] is NaN");
        assert_eq!((v.episode, v.row), (Some(2), Some(7)));
        assert_eq!(r.violations.len(), 2, "{r}");
        assert!(r.to_string().contains("data/part-00002.parquet: episode 2, row 7: actions[1] is NaN"));
    }

    #[test]
    fn end_flags_are_checked() {
        let dir = tempfile::tempdir().unwrap();
        build(dir.path(), |ep| match ep.episode_id {
            0 => ep.timeouts[4] = true,
            1 => ep.timeouts[11] = true, // ep 1 is terminal: now both
            2 => ep.timeouts[11] = false,
            _ => {}
        });
        let r = inspect(dir.path()).unwrap();
        assert_eq!(find(&r, "timeouts is true before the last row").row, Some(4));
        assert_eq!(find(&r, "both true").episode, Some(1));
        let v = find(&r, "neither terminal nor timeout");
        assert_eq!((v.episode, v.row), (Some(2), Some(11)));
    }

    #[test]
    fn manifest_mismatch_and_duplicates_are_found() {
        let dir = tempfile::tempdir().unwrap();
        build(dir.path(), |_| {});
        std::fs::copy(part_path(dir.path(), 1), part_path(dir.path(), 9)).unwrap();
        std::fs::remove_file(part_path(dir.path(), 3)).unwrap();
        let r = inspect(dir.path()).unwrap();
        let v = find(&r, "duplicate episode id");
        assert_eq!((v.part.as_str(), v.episode), ("data/part-00009.parquet", Some(1)));
        assert_eq!(find(&r, "not found in any part").episode, Some(3));
        assert_eq!(find(&r, "counts.episodes").part, "manifest.json");
    }

    #[test]
    fn corrupt_part_is_a_violation() {
        let dir = tempfile::tempdir().unwrap();
        build(dir.path(), |_| {});
        std::fs::write(part_path(dir.path(), 0), b"PAR1 not really").unwrap();
        let r = inspect(dir.path()).unwrap();
        let v = r.violations.iter().find(|v| v.part == "data/part-00000.parquet" && v.episode.is_none()).unwrap();
        assert!(v.reason.contains("parquet"), "{}", v.reason);
    }
}
