//! Action coverage: how many different actions the data holds near each state, known before
//! anyone trains. An offline critic learns Q(s, a) only along the actions the data tried at s; with
//! one action per state (a deterministic expert) it can only extrapolate, and TD3's actor climbs
//! that extrapolation. Measured on evenly spaced query transitions and each one's k
//! nearest neighbours in the observation space normalised by the dataset's stats (neighbours
//! within `window` steps of the query in its own episode are left out: they are the same visit,
//! not another try). Near states differ in action for two reasons: the states differ (a smooth
//! policy changes its action with the state) and the behaviour tried more than one action there.
//! Only the second is coverage. So per query, half the squared action difference to each
//! neighbour is fitted as `c0 + c1·h²` over the neighbours' squared distances h² (a variogram);
//! the intercept c0 is the action variance left at zero distance, and √c0, as a share of each
//! action's range, is the query's *spread at zero distance*. A deterministic behaviour gives about
//! 0, executed Gaussian noise of σ gives about σ.
use serde::Serialize;

use super::stats::Stats;
use crate::record::{ACTION_NOISE_INFO, DatasetSpec, Episode};

/// A state holds more than one action when its spread at zero distance exceeds this share of the
/// action range.
pub const MULTI_ACTION_SPREAD: f64 = 0.01;

/// The data holds one action per state when fewer than this share of its states hold more than
/// one. Measured on the shipped recipes (docs/inspect-merge-split.md, "inspect --deep"): 10-22% of the apex expert's
/// states pass `MULTI_ACTION_SPREAD` (the fit's own error), 62% and 78% of those explored with 5%
/// and 10% executed action noise, 91-92% of Maze2D's noisy and Hopper's random data.
pub const ONE_ACTION_SHARE: f64 = 0.3;

/// Neighbours farther than this (median, standard deviations per observation dimension) are not
/// near: the fit cannot tell the state's change from the behaviour's, and no verdict is given.
/// The shipped Cassie recipes' neighbours lie 0.2-0.5 apart.
pub const MAX_NEIGHBOUR_DISTANCE: f64 = 0.6;

#[derive(Debug, Clone, PartialEq)]
pub struct CoverageOptions {
    /// Query transitions, evenly spaced over the data.
    pub queries: usize,
    /// Nearest neighbours per query.
    pub neighbours: usize,
    /// Rows of the query's own episode within this many steps are not neighbours.
    pub window: u64,
    /// Threads of the neighbour search (the result does not depend on it).
    pub threads: usize,
}

impl Default for CoverageOptions {
    fn default() -> Self {
        CoverageOptions { queries: 2000, neighbours: 16, window: 2, threads: 2 }
    }
}

/// The queries made at one recorded noise level.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LevelSpread {
    pub action_noise: f64,
    pub queries: usize,
    /// Median spread at zero distance.
    pub spread_median: f64,
    /// Share of these states holding more than one action.
    pub multi_action_share: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ActionCoverage {
    pub queries: usize,
    pub neighbours: usize,
    /// Median distance from a query to its farthest neighbour, per √(observation dims): about 1
    /// means a whole standard deviation in every dimension, so "near" is not near.
    pub neighbour_distance: f64,
    /// Spread at zero distance (module doc; a share of each action's range, root mean square
    /// over the action dimensions): quantiles over the queries.
    pub spread_p10: f64,
    pub spread_median: f64,
    pub spread_p90: f64,
    /// Share of the queried states whose spread exceeds `MULTI_ACTION_SPREAD`.
    pub multi_action_share: f64,
    /// The actions' standard deviation over all the data, as the same share: what actions
    /// unrelated to the state would give.
    pub global_spread: f64,
    /// The queries at each `infos.action_noise` level, lowest first.
    pub by_noise_level: Vec<LevelSpread>,
    /// `neighbour_distance` is over `MAX_NEIGHBOUR_DISTANCE`: too few transitions to tell.
    pub too_sparse: bool,
    /// `multi_action_share` is under `ONE_ACTION_SHARE` (never when `too_sparse`).
    pub one_action_per_state: bool,
}

impl ActionCoverage {
    /// The sentence `validate` and `inspect --deep` give when the data holds one action per state.
    pub fn warning(&self) -> Option<String> {
        self.one_action_per_state.then(|| {
            format!(
                "one action per state: only {:.0}% of the states hold more than one action (their {} nearest neighbours' actions spread {:.1}% of the range at zero distance, median), so the critic can only extrapolate; add exploration to the behaviour (recipe [exploration])",
                100.0 * self.multi_action_share,
                self.neighbours,
                100.0 * self.spread_median
            )
        })
    }
}

/// A chunk of queries and where their neighbours go.
type Job<'a> = (&'a [usize], &'a mut [(f32, u32)]);

/// Gathers the rows (normalised observations, actions, where they came from) over one pass.
pub struct CoverageScan {
    opts: CoverageOptions,
    ad: usize,
    mean: Vec<f32>,
    inv_std: Vec<f32>,
    range: Vec<f64>,
    global_spread: f64,
    noise_info: Option<usize>,
    obs: Vec<f32>,
    act: Vec<f32>,
    /// Per row: index of its episode in the pass, step in the episode, noise level.
    episode: Vec<u32>,
    step: Vec<u32>,
    level: Vec<f32>,
    episodes: u32,
}

impl CoverageScan {
    pub fn new(spec: &DatasetSpec, stats: &Stats, opts: &CoverageOptions) -> Self {
        let (od, ad) = (spec.obs_dim(), spec.act_dim());
        let o = &stats.observations;
        // A constant (or unmeasured) dimension says nothing about nearness: weight 0.
        let inv_std = (0..od)
            .map(|d| o.std.get(d).filter(|s| s.is_finite() && **s > 1e-9).map_or(0.0, |s| (1.0 / s) as f32))
            .collect();
        let a = &stats.actions;
        let range: Vec<f64> = (0..ad).map(|d| a.max.get(d).zip(a.min.get(d)).map_or(0.0, |(hi, lo)| hi - lo)).collect();
        let shares: Vec<f64> =
            (0..ad).filter(|&d| range[d] > 0.0).map(|d| a.std.get(d).copied().unwrap_or(0.0) / range[d]).collect();
        CoverageScan {
            opts: opts.clone(),
            ad,
            mean: (0..od).map(|d| o.mean.get(d).copied().unwrap_or(0.0) as f32).collect(),
            inv_std,
            global_spread: root_mean_square(&shares),
            range,
            noise_info: spec.infos.iter().position(|c| c.name == ACTION_NOISE_INFO),
            obs: Vec::new(),
            act: Vec::new(),
            episode: Vec::new(),
            step: Vec::new(),
            level: Vec::new(),
            episodes: 0,
        }
    }

    /// Keeps the episode's rows; a row with a non-finite value is left out.
    pub fn add(&mut self, ep: &Episode) {
        let (od, ad) = (self.mean.len(), self.ad);
        if od == 0 || ad == 0 {
            return; // nothing to be near, or no action to spread: no measure
        }
        let noise = self.noise_info.and_then(|i| ep.infos.get(i));
        for (t, (o, a)) in ep.observations.chunks_exact(od).zip(ep.actions.chunks_exact(ad)).enumerate() {
            if !o.iter().chain(a).all(|x| x.is_finite()) {
                continue;
            }
            self.obs.extend(o.iter().zip(&self.mean).zip(&self.inv_std).map(|((x, m), s)| (x - m) * s));
            self.act.extend_from_slice(a);
            self.episode.push(self.episodes);
            self.step.push(t as u32);
            self.level.push(noise.and_then(|c| c.get(t)).map_or(0.0, |&v| v as f32));
        }
        self.episodes += 1;
    }

    fn rows(&self) -> usize {
        self.step.len()
    }

    /// The measure; `None` with too few rows for one query to have its neighbours.
    pub fn finish(self) -> Option<ActionCoverage> {
        let (n, k) = (self.rows(), self.opts.neighbours.max(2));
        if n <= k + 2 * self.opts.window as usize + 1 {
            return None;
        }
        let q = self.opts.queries.clamp(1, n);
        let queries: Vec<usize> = (0..q).map(|i| ((2 * i + 1) * n / (2 * q)).min(n - 1)).collect();
        let found = self.nearest(&queries, k);
        let od = self.mean.len().max(1);
        let (mut spreads, mut distances, mut levels) =
            (Vec::with_capacity(q), Vec::with_capacity(q), Vec::with_capacity(q));
        for (qi, &row) in queries.iter().enumerate() {
            let hits = &found[qi * k..(qi + 1) * k];
            if hits.iter().any(|h| h.1 == u32::MAX) {
                continue; // fewer than k rows outside the window
            }
            let h2: Vec<f64> = hits.iter().map(|h| self.squared_distance(row, h.1 as usize)).collect();
            distances.push((h2.iter().fold(0.0, |a: f64, &b| a.max(b)) / od as f64).sqrt());
            let s = self.spread_at_zero(row, hits.iter().map(|h| h.1 as usize), &h2);
            spreads.push(s);
            levels.push((self.level[row], s));
        }
        if spreads.is_empty() {
            return None;
        }
        let multi_action_share = share_above(&spreads, MULTI_ACTION_SPREAD);
        let neighbour_distance = quantile(&mut distances, 0.5);
        let too_sparse = neighbour_distance > MAX_NEIGHBOUR_DISTANCE;
        Some(ActionCoverage {
            queries: spreads.len(),
            neighbours: k,
            neighbour_distance,
            too_sparse,
            spread_p10: quantile(&mut spreads, 0.1),
            spread_median: quantile(&mut spreads, 0.5),
            spread_p90: quantile(&mut spreads, 0.9),
            multi_action_share,
            global_spread: self.global_spread,
            by_noise_level: if self.noise_info.is_some() { by_level(levels) } else { Vec::new() },
            one_action_per_state: !too_sparse && multi_action_share < ONE_ACTION_SHARE,
        })
    }

    /// Exact squared distance of two rows (the search's product form may round).
    fn squared_distance(&self, a: usize, b: usize) -> f64 {
        let od = self.mean.len();
        let (x, y) = (&self.obs[a * od..(a + 1) * od], &self.obs[b * od..(b + 1) * od]);
        x.iter().zip(y).map(|(p, q)| f64::from(p - q).powi(2)).sum()
    }

    /// √c0 of the least-squares fit ½·mean_d(Δa_d / range_d)² = c0 + c1·h² over the neighbours
    /// (c0 clamped at 0; with all h² equal, c0 is the mean).
    fn spread_at_zero(&self, query: usize, rows: impl Iterator<Item = usize>, h2: &[f64]) -> f64 {
        let ad = self.ad;
        let dims: Vec<usize> = (0..ad).filter(|&d| self.range[d] > 0.0).collect();
        if dims.is_empty() {
            return 0.0;
        }
        let qa = &self.act[query * ad..(query + 1) * ad];
        let y: Vec<f64> = rows
            .map(|r| {
                let a = &self.act[r * ad..(r + 1) * ad];
                0.5 * dims.iter().map(|&d| (f64::from(a[d] - qa[d]) / self.range[d]).powi(2)).sum::<f64>()
                    / dims.len() as f64
            })
            .collect();
        let m = y.len() as f64;
        let (mx, my) = (h2.iter().sum::<f64>() / m, y.iter().sum::<f64>() / m);
        let sxx: f64 = h2.iter().map(|x| (x - mx).powi(2)).sum();
        let sxy: f64 = h2.iter().zip(&y).map(|(x, v)| (x - mx) * (v - my)).sum();
        let slope = if sxx > 1e-12 * (1.0 + mx * mx) { sxy / sxx } else { 0.0 };
        (my - slope * mx).max(0.0).sqrt()
    }

    /// The k nearest rows of each query (squared distance, row; row u32::MAX where fewer exist),
    /// flat by query. Queries go in fixed chunks, candidates in blocks: one matrix product per
    /// (chunk, block) gives the dot products, and |q|² + |x|² − 2q·x the distances. Chunks are
    /// shared out over threads; a chunk's result does not depend on which thread ran it.
    fn nearest(&self, queries: &[usize], k: usize) -> Vec<(f32, u32)> {
        const CHUNK: usize = 128;
        let mut found = vec![(f32::INFINITY, u32::MAX); queries.len() * k];
        let od = self.mean.len().max(1);
        let norms: Vec<f32> = self.obs.chunks_exact(od).map(|r| r.iter().map(|x| x * x).sum()).collect();
        let threads = self.opts.threads.max(1);
        let mut work: Vec<Vec<Job<'_>>> = (0..threads).map(|_| Vec::new()).collect();
        for (i, job) in queries.chunks(CHUNK).zip(found.chunks_mut(CHUNK * k)).enumerate() {
            work[i % threads].push(job);
        }
        std::thread::scope(|s| {
            for jobs in work {
                let norms = &norms;
                s.spawn(move || jobs.into_iter().for_each(|(qs, out)| self.nearest_of(qs, k, norms, out)));
            }
        });
        found
    }

    fn nearest_of(&self, queries: &[usize], k: usize, norms: &[f32], out: &mut [(f32, u32)]) {
        const BLOCK: usize = 512;
        let (od, n, window, m) = (self.mean.len(), self.rows(), self.opts.window, queries.len());
        let qmat: Vec<f32> = queries.iter().flat_map(|&q| self.obs[q * od..(q + 1) * od].iter().copied()).collect();
        let mut dots = vec![0.0f32; m * BLOCK];
        let mut worst = vec![f32::INFINITY; m];
        for start in (0..n).step_by(BLOCK) {
            let b = (n - start).min(BLOCK);
            let block = &self.obs[start * od..(start + b) * od];
            crate::matmul::matmul((m, b, od), &mut dots, BLOCK, false, (&qmat, od, 1), (block, 1, od));
            for (qi, &q) in queries.iter().enumerate() {
                let (qn, qe, qt) = (norms[q], self.episode[q], u64::from(self.step[q]));
                let row = &dots[qi * BLOCK..qi * BLOCK + b];
                if !any_nearer(row, &norms[start..start + b], qn, worst[qi]) {
                    continue;
                }
                let top = &mut out[qi * k..(qi + 1) * k];
                for (j, &dot) in row.iter().enumerate() {
                    let c = start + j;
                    let d = (qn + norms[c] - 2.0 * dot).max(0.0);
                    if d >= worst[qi] || (self.episode[c] == qe && u64::from(self.step[c]).abs_diff(qt) <= window) {
                        continue;
                    }
                    // Replace the farthest kept row; ties keep the earlier row.
                    let far = (0..k).max_by(|&a, &b| top[a].0.total_cmp(&top[b].0).then(b.cmp(&a))).unwrap_or(0);
                    top[far] = (d, c as u32);
                    worst[qi] = top.iter().map(|h| h.0).fold(f32::NEG_INFINITY, f32::max);
                }
            }
        }
    }
}

/// Whether any candidate of a block lies nearer than `worst`: one pass without branches, so it
/// runs in vector lanes. Once the first neighbours are found, most blocks hold none.
fn any_nearer(dots: &[f32], norms: &[f32], qn: f32, worst: f32) -> bool {
    let (d8, n8) = (dots.chunks_exact(8), norms.chunks_exact(8));
    let tail = d8.remainder().iter().zip(n8.remainder()).any(|(&d, &n)| qn + n - 2.0 * d < worst);
    let mut lanes = [false; 8];
    for (d, n) in d8.zip(n8) {
        for i in 0..8 {
            lanes[i] |= qn + n[i] - 2.0 * d[i] < worst;
        }
    }
    tail || lanes.contains(&true)
}

fn share_above(xs: &[f64], t: f64) -> f64 {
    xs.iter().filter(|&&x| x > t).count() as f64 / xs.len().max(1) as f64
}

fn root_mean_square(xs: &[f64]) -> f64 {
    if xs.is_empty() { 0.0 } else { (xs.iter().map(|x| x * x).sum::<f64>() / xs.len() as f64).sqrt() }
}

fn quantile(xs: &mut [f64], p: f64) -> f64 {
    if xs.is_empty() {
        return 0.0;
    }
    xs.sort_by(f64::total_cmp);
    super::stats::nearest_rank(xs, p)
}

fn by_level(mut levels: Vec<(f32, f64)>) -> Vec<LevelSpread> {
    levels.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    let mut out = Vec::new();
    for group in levels.chunk_by(|a, b| a.0 == b.0) {
        let mut s: Vec<f64> = group.iter().map(|g| g.1).collect();
        let multi_action_share = share_above(&s, MULTI_ACTION_SPREAD);
        out.push(LevelSpread {
            action_noise: f64::from(group[0].0),
            queries: s.len(),
            spread_median: quantile(&mut s, 0.5),
            multi_action_share,
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::stats::StatsAccum;
    use crate::dataset::synthetic::{synthetic_episode, synthetic_spec};
    use crate::rng::Rng;

    /// Episodes that all visit the same states; the action is a function of the state plus
    /// N(0, sigma²) noise of the range.
    fn episodes(sigma: f32, seed: u64) -> (DatasetSpec, Vec<Episode>) {
        let spec = synthetic_spec(6, 2, false);
        let mut rng = Rng::new(seed);
        let eps = (0..8u64)
            .map(|id| {
                let mut ep = synthetic_episode(&spec, id, 200);
                for (t, (o, a)) in ep.observations.chunks_exact_mut(6).zip(ep.actions.chunks_exact_mut(2)).enumerate() {
                    let phase = t as f32 * 0.05;
                    o.iter_mut().enumerate().for_each(|(d, x)| *x = (phase + d as f32).sin() + 0.01 * rng.normal());
                    a[0] = phase.sin() + sigma * 2.0 * rng.normal();
                    a[1] = phase.cos() + sigma * 2.0 * rng.normal();
                }
                ep
            })
            .collect();
        (spec, eps)
    }

    fn measure(sigma: f32, threads: usize) -> ActionCoverage {
        let (spec, eps) = episodes(sigma, 7);
        let mut stats = StatsAccum::new(&spec);
        eps.iter().for_each(|e| stats.add(e));
        let stats = stats.finish();
        let mut scan =
            CoverageScan::new(&spec, &stats, &CoverageOptions { queries: 300, threads, ..CoverageOptions::default() });
        eps.iter().for_each(|e| scan.add(e));
        scan.finish().unwrap()
    }

    #[test]
    fn a_deterministic_behaviour_holds_one_action_per_state_and_noise_widens_it() {
        let clean = measure(0.0, 2);
        let noisy = measure(0.05, 2);
        assert!(
            clean.one_action_per_state && clean.spread_median < 0.005 && clean.multi_action_share < 0.1,
            "{clean:?}"
        );
        // N(0, (0.05·2)²) on a range of about 2 + 4·0.1: the spread at zero distance finds σ ≈ 4%.
        assert!(
            !noisy.one_action_per_state
                && (0.03..0.06).contains(&noisy.spread_median)
                && noisy.multi_action_share > 0.9,
            "{noisy:?}"
        );
        assert!(clean.global_spread > 0.2 && clean.neighbour_distance < 0.2, "{clean:?}");
        assert!(clean.warning().unwrap().starts_with("one action per state"));
        assert_eq!(noisy.warning(), None);
    }

    #[test]
    fn the_result_does_not_depend_on_the_thread_count() {
        assert_eq!(measure(0.05, 1), measure(0.05, 3));
    }

    #[test]
    fn too_few_rows_give_no_measure() {
        let spec = synthetic_spec(6, 2, false);
        let ep = synthetic_episode(&spec, 0, 10);
        let mut stats = StatsAccum::new(&spec);
        stats.add(&ep);
        let mut scan = CoverageScan::new(&spec, &stats.finish(), &CoverageOptions::default());
        scan.add(&ep);
        assert_eq!(scan.finish(), None);
    }
}
