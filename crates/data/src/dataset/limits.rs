//! `inspect --deep`: what limits a dataset for training, found in one streaming pass. Duplicate
//! episodes, constant or unused (always zero) dimensions, how often actions sit at their range ends,
//! reward outliers, how the (speed, turn rate) command grid is covered, and the episode length
//! and return distributions, and how many actions the data holds near each state
//! (`action_coverage.rs`). These show the "limited coverage" problem before anyone trains on the
//! data. Ranges come from the manifest stats, so one pass suffices; `write_coverage_png` draws the grid.
use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

use serde::Serialize;
use sha2::{Digest, Sha256};

use super::action_coverage::{ActionCoverage, CoverageOptions, CoverageScan};
use super::reader::Dataset;
use super::stats::{Stats, nearest_rank};
use crate::error::{Error, Result};
use crate::record::{DatasetSpec, Episode};

#[derive(Debug, Clone, PartialEq)]
pub struct DeepOptions {
    /// Cells of the command grid along speed and along turn rate.
    pub grid: (usize, usize),
    /// A reward more than this many standard deviations from the mean is an outlier.
    pub outlier_std: f64,
    /// An action value within this share of its dimension's range from either end counts as saturated.
    pub saturation_margin: f64,
    /// Outlier rows listed (all are counted).
    pub max_examples: usize,
    pub action_coverage: CoverageOptions,
}

impl Default for DeepOptions {
    fn default() -> Self {
        DeepOptions {
            grid: (10, 10),
            outlier_std: 6.0,
            saturation_margin: 0.01,
            max_examples: 10,
            action_coverage: CoverageOptions::default(),
        }
    }
}

/// A dimension that never changes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ConstantDim {
    pub index: usize,
    pub name: String,
    pub value: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Saturation {
    /// Share of all action values at a range end.
    pub share: f64,
    pub per_dim: Vec<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OutlierRow {
    pub episode: u64,
    pub row: u64,
    pub reward: f32,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Outliers {
    pub mean: f64,
    pub std: f64,
    pub count: u64,
    pub examples: Vec<OutlierRow>,
}

/// Transitions per (speed, turn rate) cell; `counts[i][j]` is speed bin i, turn bin j.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Coverage {
    pub speed_edges: Vec<f64>,
    pub turn_edges: Vec<f64>,
    pub counts: Vec<Vec<u64>>,
    /// Share of cells holding at least one transition.
    pub occupied_share: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Lengths {
    pub min: u64,
    pub max: u64,
    pub mean: f64,
    pub p10: u64,
    pub p50: u64,
    pub p90: u64,
    /// (lowest length, highest length, episodes) per bin, ten equal-width bins.
    pub histogram: Vec<(u64, u64, u64)>,
}

/// Episode returns (sums of rewards).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Returns {
    pub min: f64,
    pub p10: f64,
    pub p50: f64,
    pub p90: f64,
    pub max: f64,
    pub mean: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DeepReport {
    pub episodes: u64,
    pub transitions: u64,
    /// Groups (two or more) of episode ids whose observations, actions and rewards are identical.
    pub duplicates: Vec<Vec<u64>>,
    pub constant_observations: Vec<ConstantDim>,
    /// Observation dimensions that are always exactly zero (a subset of the constant ones).
    pub unused_observations: Vec<usize>,
    pub constant_actions: Vec<ConstantDim>,
    pub action_saturation: Saturation,
    pub reward_outliers: Outliers,
    pub coverage: Coverage,
    pub lengths: Lengths,
    pub returns: Returns,
    /// Actions near each state; `None` with too few transitions to measure.
    pub action_coverage: Option<ActionCoverage>,
    /// Parts that failed to read (their episodes are left out of everything above).
    pub unreadable: Vec<String>,
}

pub fn deep_inspect(dir: &Path) -> Result<DeepReport> {
    deep_inspect_with(dir, &DeepOptions::default())
}

fn edges(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    let hi = if hi > lo { hi } else { lo + 1e-6 };
    (0..=n).map(|i| lo + (hi - lo) * i as f64 / n as f64).collect()
}

fn bin(x: f64, e: &[f64]) -> usize {
    let n = e.len() - 1;
    let t = (x - e[0]) / (e[n] - e[0]);
    ((t * n as f64).floor().max(0.0) as usize).min(n - 1)
}

pub fn deep_inspect_with(dir: &Path, opts: &DeepOptions) -> Result<DeepReport> {
    let ds = Dataset::open(dir)?;
    let mut scan = DeepScan::new(&ds, opts);
    for ep in ds.episodes() {
        match ep {
            Ok(ep) => scan.add(&ep),
            Err(e) => scan.unreadable.push(e.to_string()),
        }
    }
    Ok(scan.finish())
}

/// The running state of the one pass; ranges and reward moments come from the manifest stats.
struct DeepScan<'a> {
    spec: &'a DatasetSpec,
    stats: &'a Stats,
    opts: &'a DeepOptions,
    speed_edges: Vec<f64>,
    turn_edges: Vec<f64>,
    counts: Vec<Vec<u64>>,
    /// Episode ids by the hash of their observations, actions and rewards.
    hashes: BTreeMap<[u8; 32], Vec<u64>>,
    obs_min: Vec<f32>,
    obs_max: Vec<f32>,
    obs_nonzero: Vec<bool>,
    saturated: Vec<u64>,
    outliers: Outliers,
    lengths: Vec<u64>,
    returns: Vec<f64>,
    actions_near: CoverageScan,
    unreadable: Vec<String>,
}

impl<'a> DeepScan<'a> {
    fn new(ds: &'a Dataset, opts: &'a DeepOptions) -> Self {
        let (spec, st) = (&ds.manifest.spec, &ds.manifest.stats);
        let (od, ad) = (spec.obs_dim(), spec.act_dim());
        let (gs, gt) = (opts.grid.0.max(1), opts.grid.1.max(1));
        DeepScan {
            spec,
            stats: st,
            opts,
            speed_edges: edges(st.command_speed.min, st.command_speed.max, gs),
            turn_edges: edges(st.command_turn_rate.min, st.command_turn_rate.max, gt),
            counts: vec![vec![0u64; gt]; gs],
            hashes: BTreeMap::new(),
            obs_min: vec![f32::INFINITY; od],
            obs_max: vec![f32::NEG_INFINITY; od],
            obs_nonzero: vec![false; od],
            saturated: vec![0u64; ad],
            outliers: Outliers { mean: st.rewards.mean, std: st.rewards.std, count: 0, examples: Vec::new() },
            lengths: Vec::new(),
            returns: Vec::new(),
            actions_near: CoverageScan::new(spec, st, &opts.action_coverage),
            unreadable: Vec::new(),
        }
    }

    fn add(&mut self, ep: &Episode) {
        self.hash(ep);
        self.observation_ranges(ep);
        self.saturation(ep);
        self.reward_outliers(ep);
        self.command_cells(ep);
        self.lengths.push(ep.len() as u64);
        self.returns.push(ep.rewards.iter().map(|&r| f64::from(r)).sum());
        self.actions_near.add(ep);
    }

    /// Identical episodes hash alike, so duplicates need no second pass.
    fn hash(&mut self, ep: &Episode) {
        let mut h = Sha256::new();
        for buf in [&ep.observations, &ep.actions, &ep.rewards] {
            for x in buf.iter() {
                h.update(x.to_le_bytes());
            }
        }
        self.hashes.entry(h.finalize().into()).or_default().push(ep.episode_id);
    }

    /// Per-dimension min, max and "ever non-zero", for constant and unused observations.
    fn observation_ranges(&mut self, ep: &Episode) {
        for row in ep.observations.chunks_exact(self.spec.obs_dim()) {
            for (d, &x) in row.iter().enumerate() {
                self.obs_min[d] = self.obs_min[d].min(x);
                self.obs_max[d] = self.obs_max[d].max(x);
                self.obs_nonzero[d] |= x != 0.0;
            }
        }
    }

    /// Action values within the margin of their dimension's range ends.
    fn saturation(&mut self, ep: &Episode) {
        let (amin, amax) = (&self.stats.actions.min, &self.stats.actions.max);
        for row in ep.actions.chunks_exact(self.spec.act_dim()) {
            for (d, &x) in row.iter().enumerate() {
                let margin = self.opts.saturation_margin * (amax[d] - amin[d]);
                let x = f64::from(x);
                self.saturated[d] += u64::from(amax[d] > amin[d] && (x <= amin[d] + margin || x >= amax[d] - margin));
            }
        }
    }

    /// Rewards more than `outlier_std` deviations from the mean: all counted, the first few kept.
    fn reward_outliers(&mut self, ep: &Episode) {
        let (rmean, rstd, out) = (self.outliers.mean, self.outliers.std, &mut self.outliers);
        for (t, &r) in ep.rewards.iter().enumerate() {
            if rstd > 0.0 && (f64::from(r) - rmean).abs() > self.opts.outlier_std * rstd {
                out.count += 1;
                if out.examples.len() < self.opts.max_examples {
                    out.examples.push(OutlierRow { episode: ep.episode_id, row: t as u64, reward: r });
                }
            }
        }
    }

    /// Transitions per (speed, turn rate) cell; non-finite commands fall in none.
    fn command_cells(&mut self, ep: &Episode) {
        for (s, r) in ep.command_speed.iter().zip(&ep.command_turn_rate) {
            if s.is_finite() && r.is_finite() {
                self.counts[bin(f64::from(*s), &self.speed_edges)][bin(f64::from(*r), &self.turn_edges)] += 1;
            }
        }
    }

    /// The report; with no readable episode, nothing is called constant or unused.
    fn finish(self) -> DeepReport {
        let (spec, od, ad) = (self.spec, self.spec.obs_dim(), self.spec.act_dim());
        let (amin, amax) = (&self.stats.actions.min, &self.stats.actions.max);
        let none_read = self.lengths.is_empty();
        let transitions: u64 = self.lengths.iter().sum();
        let n_act = transitions * ad as u64;
        let constant_observations = if none_read {
            Vec::new()
        } else {
            (0..od)
                .filter(|&d| self.obs_min[d] == self.obs_max[d])
                .map(|d| ConstantDim {
                    index: d,
                    name: spec.observations[d].name.clone(),
                    value: f64::from(self.obs_min[d]),
                })
                .collect()
        };
        let constant_actions = (0..ad)
            .filter(|&d| !none_read && amin[d] == amax[d])
            .map(|d| ConstantDim { index: d, name: spec.actions[d].name.clone(), value: amin[d] })
            .collect();
        let (gs, gt) = (self.counts.len(), self.counts.first().map_or(0, Vec::len));
        let occupied = self.counts.iter().flatten().filter(|&&c| c > 0).count();
        let saturated = &self.saturated;
        DeepReport {
            episodes: self.lengths.len() as u64,
            transitions,
            duplicates: self.hashes.into_values().filter(|ids| ids.len() > 1).collect(),
            unused_observations: if none_read {
                Vec::new()
            } else {
                (0..od).filter(|&d| !self.obs_nonzero[d]).collect()
            },
            constant_observations,
            constant_actions,
            action_saturation: Saturation {
                share: if n_act > 0 { saturated.iter().sum::<u64>() as f64 / n_act as f64 } else { 0.0 },
                per_dim: saturated
                    .iter()
                    .map(|&s| if transitions > 0 { s as f64 / transitions as f64 } else { 0.0 })
                    .collect(),
            },
            reward_outliers: self.outliers,
            coverage: Coverage {
                speed_edges: self.speed_edges,
                turn_edges: self.turn_edges,
                counts: self.counts,
                occupied_share: occupied as f64 / (gs * gt) as f64,
            },
            lengths: length_stats(self.lengths),
            returns: return_stats(self.returns),
            action_coverage: self.actions_near.finish(),
            unreadable: self.unreadable,
        }
    }
}

fn length_stats(mut v: Vec<u64>) -> Lengths {
    if v.is_empty() {
        return Lengths { min: 0, max: 0, mean: 0.0, p10: 0, p50: 0, p90: 0, histogram: Vec::new() };
    }
    v.sort_unstable();
    let (min, max) = (v[0], v[v.len() - 1]);
    let pct = |p: f64| nearest_rank(&v, p);
    let bins = 10u64;
    let width = ((max - min) / bins + 1).max(1);
    let mut histogram: Vec<(u64, u64, u64)> =
        (0..bins).map(|i| (min + i * width, min + (i + 1) * width - 1, 0)).collect();
    for &x in &v {
        histogram[(((x - min) / width) as usize).min(bins as usize - 1)].2 += 1;
    }
    histogram.retain(|b| b.0 <= max);
    Lengths {
        min,
        max,
        mean: v.iter().sum::<u64>() as f64 / v.len() as f64,
        p10: pct(0.1),
        p50: pct(0.5),
        p90: pct(0.9),
        histogram,
    }
}

fn return_stats(mut v: Vec<f64>) -> Returns {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return Returns { min: 0.0, p10: 0.0, p50: 0.0, p90: 0.0, max: 0.0, mean: 0.0 };
    }
    v.sort_by(f64::total_cmp);
    let pct = |p: f64| nearest_rank(&v, p);
    Returns {
        min: v[0],
        p10: pct(0.1),
        p50: pct(0.5),
        p90: pct(0.9),
        max: v[v.len() - 1],
        mean: v.iter().sum::<f64>() / v.len() as f64,
    }
}

/// Draws the coverage grid as a PNG heat map: speed bins left to right, turn-rate bins bottom to top,
/// black for empty cells and dark blue to yellow for log-scaled counts. No text (no font needed); the
/// bin edges are in the report.
pub fn write_coverage_png(c: &Coverage, path: &Path) -> Result<()> {
    use plotters::prelude::*;
    const CELL: u32 = 32;
    let (gs, gt) = (c.counts.len() as u32, c.counts.first().map_or(0, Vec::len) as u32);
    let size = (gs * CELL + 2 * CELL, gt * CELL + 2 * CELL);
    let max = c.counts.iter().flatten().copied().max().unwrap_or(0).max(1) as f64;
    let err = |e: String| Error::invalid(path, "png", e);
    crate::plot::write_png(path, size, |rgb| {
        let root = BitMapBackend::with_buffer(rgb, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        for (i, row) in c.counts.iter().enumerate() {
            for (j, &n) in row.iter().enumerate() {
                let color = if n == 0 {
                    RGBColor(0, 0, 0)
                } else {
                    let t = (1.0 + n as f64).ln() / (1.0 + max).ln();
                    RGBColor((40.0 + 215.0 * t) as u8, (30.0 + 200.0 * t) as u8, (120.0 * (1.0 - t)) as u8 + 20)
                };
                let x = CELL + i as u32 * CELL;
                let y = CELL + (gt - 1 - j as u32) * CELL;
                let rect = Rectangle::new(
                    [(x as i32, y as i32), ((x + CELL - 1) as i32, (y + CELL - 1) as i32)],
                    color.filled(),
                );
                root.draw(&rect).map_err(|e| err(e.to_string()))?;
            }
        }
        root.present().map_err(|e| err(e.to_string()))
    })
}

impl fmt::Display for DeepReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "deep check: {} episodes, {} transitions", self.episodes, self.transitions)?;
        writeln!(
            f,
            "  duplicate episodes: {}",
            if self.duplicates.is_empty() { "none".into() } else { format!("{:?}", self.duplicates) }
        )?;
        let names =
            |v: &[ConstantDim]| v.iter().map(|d| format!("{}={}", d.name, d.value)).collect::<Vec<_>>().join(", ");
        writeln!(
            f,
            "  constant observations: {}",
            if self.constant_observations.is_empty() { "none".into() } else { names(&self.constant_observations) }
        )?;
        writeln!(f, "  unused (always 0) observations: {:?}", self.unused_observations)?;
        writeln!(
            f,
            "  constant actions: {}",
            if self.constant_actions.is_empty() { "none".into() } else { names(&self.constant_actions) }
        )?;
        writeln!(f, "  action saturation: {:.1}% of values at a range end", 100.0 * self.action_saturation.share)?;
        let o = &self.reward_outliers;
        writeln!(f, "  reward outliers (> {:.3} from mean {:.4}): {}", o.std, o.mean, o.count)?;
        for e in &o.examples {
            writeln!(f, "    episode {}, row {}: reward {}", e.episode, e.row, e.reward)?;
        }
        let c = &self.coverage;
        writeln!(
            f,
            "  command coverage: {:.0}% of {}x{} cells (speed [{:.2}, {:.2}], turn rate [{:.2}, {:.2}])",
            100.0 * c.occupied_share,
            c.counts.len(),
            c.counts.first().map_or(0, Vec::len),
            c.speed_edges[0],
            c.speed_edges[c.speed_edges.len() - 1],
            c.turn_edges[0],
            c.turn_edges[c.turn_edges.len() - 1]
        )?;
        let l = &self.lengths;
        writeln!(
            f,
            "  episode length: min {} p10 {} median {} p90 {} max {} (mean {:.1})",
            l.min, l.p10, l.p50, l.p90, l.max, l.mean
        )?;
        let r = &self.returns;
        writeln!(
            f,
            "  episode return: min {:.2} p10 {:.2} median {:.2} p90 {:.2} max {:.2} (mean {:.2})",
            r.min, r.p10, r.p50, r.p90, r.max, r.mean
        )?;
        match &self.action_coverage {
            None => writeln!(f, "  actions near each state: too few transitions to measure")?,
            Some(c) => {
                writeln!(
                    f,
                    "  actions near each state ({} nearest neighbours of {} states, {:.2} std apart per dimension): {:.0}% of the states hold more than one action; spread at zero distance {:.1}% of the range (median; p10 {:.1}%, p90 {:.1}%), {:.1}% over all the data",
                    c.neighbours,
                    c.queries,
                    c.neighbour_distance,
                    100.0 * c.multi_action_share,
                    100.0 * c.spread_median,
                    100.0 * c.spread_p10,
                    100.0 * c.spread_p90,
                    100.0 * c.global_spread
                )?;
                for l in &c.by_noise_level {
                    writeln!(
                        f,
                        "    at action_noise {:.3}: {:.0}% hold more than one action, spread {:.1}% ({} states)",
                        l.action_noise,
                        100.0 * l.multi_action_share,
                        100.0 * l.spread_median,
                        l.queries
                    )?;
                }
                if let Some(w) = c.warning() {
                    writeln!(f, "  {w}")?;
                }
                if c.too_sparse {
                    writeln!(
                        f,
                        "  too few transitions to tell how many actions a state holds: its nearest neighbours lie {:.2} std apart per dimension (over {})",
                        c.neighbour_distance,
                        crate::dataset::action_coverage::MAX_NEIGHBOUR_DISTANCE
                    )?;
                }
            }
        }
        for u in &self.unreadable {
            writeln!(f, "  unreadable: {u}")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::synthetic::{synthetic_episode, synthetic_spec};
    use crate::dataset::{DatasetWriter, ManifestMeta, WriteMode};

    #[test]
    fn finds_duplicates_constant_dims_outliers_and_coverage() {
        let dir = tempfile::tempdir().unwrap();
        let spec = synthetic_spec(5, 2, false);
        let w = DatasetWriter::create(dir.path(), spec.clone(), WriteMode::New).unwrap();
        for id in 0..6u64 {
            let mut ep = synthetic_episode(&spec, id % 5, 10 + id as usize);
            if id == 5 {
                ep = synthetic_episode(&spec, 1, 11); // same content as episode 1
                ep.episode_id = 5;
                ep.command_speed = vec![0.1; 11];
            }
            for row in ep.observations.chunks_exact_mut(5) {
                row[2] = 0.0;
                row[4] = 0.5;
            }
            for row in ep.next_observations.chunks_exact_mut(5) {
                row[2] = 0.0;
                row[4] = 0.5;
            }
            if id == 3 {
                ep.rewards[4] = 1e4;
            }
            w.write_episode(&ep).unwrap();
        }
        w.finish(ManifestMeta { name: "deep".into(), ..Default::default() }).unwrap();
        let r = deep_inspect(dir.path()).unwrap();
        assert_eq!((r.episodes, r.transitions), (6, 10 + 11 + 12 + 13 + 14 + 11));
        assert_eq!(r.duplicates, vec![vec![1, 5]]);
        let idx: Vec<_> = r.constant_observations.iter().map(|d| d.index).collect();
        assert_eq!(idx, vec![2, 4]);
        assert_eq!(r.unused_observations, vec![2]);
        assert_eq!(r.reward_outliers.count, 1);
        assert_eq!((r.reward_outliers.examples[0].episode, r.reward_outliers.examples[0].row), (3, 4));
        let total: u64 = r.coverage.counts.iter().flatten().sum();
        assert_eq!(total, r.transitions);
        assert!(r.coverage.occupied_share > 0.0 && r.coverage.occupied_share < 0.2, "{}", r.coverage.occupied_share);
        assert_eq!((r.lengths.min, r.lengths.max), (10, 14));
        assert!(r.action_saturation.share > 0.0 && r.action_saturation.share < 0.5);
        assert!(
            r.returns.min <= r.returns.p50 && r.returns.p50 <= r.returns.max && r.returns.max > 1e3,
            "{:?}",
            r.returns
        );
        let c = r.action_coverage.as_ref().expect("71 transitions are enough to measure");
        assert_eq!((c.neighbours, c.queries), (16, 71));
        assert!(c.by_noise_level.is_empty());
        assert!(r.to_string().contains("actions near each state (16 nearest neighbours of 71 states"), "{r}");
        let png = dir.path().join("coverage.png");
        write_coverage_png(&r.coverage, &png).unwrap();
        assert!(std::fs::read(&png).unwrap().starts_with(b"\x89PNG"));
        assert!(r.to_string().contains("duplicate episodes: [[1, 5]]"));
    }
}
