//! Resampling one message stream onto control times, in bounded memory.
//!
//! A [`Stream`] keeps the last `window` samples sorted by stamp (jittered arrivals are inserted
//! in place and counted). A control time t is answered once the stream has a sample at or after
//! t: with the bracketing samples a (t_a ≤ t) and b (t_b ≥ t),
//! - `Linear`: a + (b − a)·(t − t_a)/(t_b − t_a), quaternion parts normalised (b's sign aligned
//!   to a's first, so the shorter arc is taken);
//! - `Nearest`: whichever of a, b is closer;
//! - `Hold`: a (zero-order hold, for commands).
//!
//! The value is *stale* when t_b − t_a exceeds the gap limit (sensors only), or when the stream
//! has no sample after t and must be closed with the last one it has (end of file or a dropout).
//!
//! A sample holding NaN or an infinity is never interpolated: it is counted and its stamp kept as
//! part of a *non-finite run*. A control time whose stale gap holds such a run is reported as
//! [`Lookup::NonFinite`]: the sensor said it had no value there, so nothing may be held across,
//! except within the gap limit of a finite sample. Such a run answers as soon as it reaches past
//! the control time, without waiting for the next finite sample.
use std::collections::VecDeque;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Interp {
    Linear,
    Nearest,
    Hold,
}

/// The answer for one control time.
#[derive(Debug, Clone, PartialEq)]
pub enum Lookup {
    /// Not answerable yet: no sample at or after t so far.
    Pending,
    /// No sample at all (the stream never produced one).
    Missing,
    Value {
        values: Vec<f64>,
        stale: bool,
    },
    /// The finite samples around t are further apart than the gap limit and non-finite samples
    /// lie between them; `since` is the stamp of the last finite sample before t, if any.
    NonFinite {
        since: Option<f64>,
    },
}

#[derive(Debug, Clone)]
pub struct Stream {
    pub width: usize,
    interp: Interp,
    /// Offsets of 4-value quaternions inside a sample, normalised after interpolation.
    quats: Vec<usize>,
    window: usize,
    max_gap: f64,
    samples: VecDeque<(f64, Vec<f64>)>,
    /// Samples that arrived with a stamp earlier than the newest one (reordered in place).
    pub reordered: u64,
    /// Samples that arrived too late even for the window (dropped, counted).
    pub too_late: u64,
    /// Samples forgotten from the front: lookups before them are no longer exact.
    evicted_until: Option<f64>,
    /// Samples with a NaN or infinity (not kept), and the stamp spans of their runs.
    pub non_finite: u64,
    bad_runs: VecDeque<(f64, f64)>,
}

impl Stream {
    pub fn new(width: usize, interp: Interp, quats: Vec<usize>, window: usize, max_gap: f64) -> Stream {
        Stream {
            width,
            interp,
            quats,
            window,
            max_gap,
            samples: VecDeque::with_capacity(window + 1),
            reordered: 0,
            too_late: 0,
            evicted_until: None,
            non_finite: 0,
            bad_runs: VecDeque::new(),
        }
    }

    /// Adds a sample that held NaN or an infinity: only its stamp is kept, in a run with the
    /// non-finite samples next to it (no finite sample stamped in between).
    pub fn push_non_finite(&mut self, t: f64) {
        self.non_finite += 1;
        if self.evicted_until.is_some_and(|e| t < e) {
            return;
        }
        let newest_finite = self.latest().unwrap_or(f64::NEG_INFINITY);
        match self.bad_runs.back_mut() {
            Some(run) if run.1 >= newest_finite && t >= newest_finite => *run = (run.0.min(t), run.1.max(t)),
            _ => self.bad_runs.push_back((t, t)),
        }
        if self.bad_runs.len() > self.window {
            self.bad_runs.pop_front();
        }
    }

    /// Whether a non-finite run lies strictly between finite stamps `ta` and `tb`.
    fn bad_between(&self, ta: f64, tb: f64) -> bool {
        self.bad_runs.iter().any(|&(s, e)| s > ta && e < tb)
    }

    /// Adds one sample (length `width`).
    pub fn push(&mut self, t: f64, values: Vec<f64>) {
        debug_assert_eq!(values.len(), self.width);
        if self.evicted_until.is_some_and(|e| t < e) {
            self.too_late += 1;
            return;
        }
        match self.samples.back() {
            Some((last, _)) if t < *last => {
                self.reordered += 1;
                let at = self.samples.partition_point(|(s, _)| *s <= t);
                self.samples.insert(at, (t, values));
            }
            _ => self.samples.push_back((t, values)),
        }
        if self.samples.len() > self.window {
            let (t0, _) = self.samples.pop_front().expect("non-empty");
            self.evicted_until = Some(t0);
        }
    }

    /// Newest stamp seen.
    pub fn latest(&self) -> Option<f64> {
        self.samples.back().map(|(t, _)| *t)
    }

    /// The value at control time `t`. With `closing`, a time past the last sample is answered
    /// with the last sample (stale) instead of `Pending`.
    pub fn at(&self, t: f64, closing: bool) -> Lookup {
        let Some((last_t, last)) = self.samples.back() else {
            let bad = self.bad_runs.front().is_some_and(|&(s, _)| s <= t);
            let long_bad_start = self.bad_runs.back().is_some_and(|&(s, e)| s <= t && t <= e && e - s > self.max_gap);
            return if (bad && closing) || long_bad_start {
                Lookup::NonFinite { since: None }
            } else {
                Lookup::Missing
            };
        };
        if t > *last_t {
            // Non-finite samples already past t answer now: waiting for a finite one would only
            // let the other streams' windows run past t.
            if let Some(end) = self.bad_runs.back().filter(|&&(s, _)| s > *last_t).map(|&(_, e)| e)
                && end - last_t > self.max_gap
            {
                if t - last_t <= self.max_gap {
                    return Lookup::Value { values: last.clone(), stale: false };
                }
                if t <= end {
                    return Lookup::NonFinite { since: Some(*last_t) };
                }
            }
            if !closing {
                return Lookup::Pending;
            }
            if t - last_t > self.max_gap && self.bad_between(*last_t, f64::INFINITY) {
                return Lookup::NonFinite { since: Some(*last_t) };
            }
            // Within half a gap of the last sample is still a fresh value.
            let stale = self.interp != Interp::Hold && t - last_t > self.max_gap;
            return Lookup::Value { values: last.clone(), stale };
        }
        let i = self.samples.partition_point(|(s, _)| *s < t);
        let (tb, b) = &self.samples[i];
        if i == 0 || *tb == t {
            // t is at or before the oldest sample kept: exact hit, or nothing before it.
            let before_start = *tb > t;
            if before_start && i == 0 && self.evicted_until.is_none() && self.bad_between(f64::NEG_INFINITY, *tb) {
                return Lookup::NonFinite { since: None };
            }
            let stale = before_start && self.interp != Interp::Hold;
            if before_start && self.interp == Interp::Hold {
                // A command stamped just after its step still applies to it.
                return Lookup::Value { values: b.clone(), stale: tb - t > self.max_gap };
            }
            return Lookup::Value { values: b.clone(), stale };
        }
        let (ta, a) = &self.samples[i - 1];
        if tb - ta > self.max_gap && self.bad_between(*ta, *tb) {
            // Within the gap limit of a finite sample its value still holds, as for a dropout.
            if t - ta <= self.max_gap {
                return Lookup::Value { values: a.clone(), stale: false };
            }
            if tb - t <= self.max_gap {
                return Lookup::Value { values: b.clone(), stale: false };
            }
            return Lookup::NonFinite { since: Some(*ta) };
        }
        let stale = self.interp != Interp::Hold && tb - ta > self.max_gap;
        let values = match self.interp {
            Interp::Hold => a.clone(),
            Interp::Nearest => {
                if t - ta <= tb - t {
                    a.clone()
                } else {
                    b.clone()
                }
            }
            Interp::Linear => self.lerp(a, b, (t - ta) / (tb - ta)),
        };
        Lookup::Value { values, stale }
    }

    fn lerp(&self, a: &[f64], b: &[f64], u: f64) -> Vec<f64> {
        let mut out: Vec<f64> = a.iter().zip(b).map(|(x, y)| x + (y - x) * u).collect();
        for &q in &self.quats {
            let dot: f64 = (0..4).map(|k| a[q + k] * b[q + k]).sum();
            if dot < 0.0 {
                for k in 0..4 {
                    out[q + k] = a[q + k] + (-b[q + k] - a[q + k]) * u;
                }
            }
            let n = (0..4).map(|k| out[q + k].powi(2)).sum::<f64>().sqrt();
            if n > 0.0 {
                (0..4).for_each(|k| out[q + k] /= n);
            }
        }
        out
    }

    /// Drops samples no longer needed for times at or after `t` (keeps one before it).
    pub fn forget_before(&mut self, t: f64) {
        while self.samples.len() > 1 && self.samples[1].0 <= t {
            let (t0, _) = self.samples.pop_front().expect("len > 1");
            self.evicted_until = Some(t0);
        }
        let front = self.samples.front().map_or(f64::NEG_INFINITY, |(s, _)| *s);
        while self.bad_runs.front().is_some_and(|&(_, e)| e < front) {
            self.bad_runs.pop_front();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linear_between_samples_with_stale_gaps_and_reordering() {
        let mut s = Stream::new(1, Interp::Linear, vec![], 8, 0.01);
        s.push(0.0, vec![0.0]);
        assert_eq!(s.at(0.002, false), Lookup::Pending);
        s.push(0.004, vec![4.0]);
        s.push(0.002, vec![2.5]); // jittered: arrives late, slots in
        assert_eq!(s.reordered, 1);
        assert_eq!(s.at(0.003, false), Lookup::Value { values: vec![3.25], stale: false });
        s.push(0.1, vec![10.0]);
        assert!(matches!(s.at(0.05, false), Lookup::Value { stale: true, .. }));
        assert_eq!(s.at(0.2, true), Lookup::Value { values: vec![10.0], stale: true });
        assert_eq!(Stream::new(1, Interp::Linear, vec![], 8, 0.01).at(0.0, true), Lookup::Missing);
    }

    #[test]
    fn a_long_run_of_non_finite_samples_is_reported_not_interpolated() {
        let mut s = Stream::new(1, Interp::Linear, vec![], 8, 0.01);
        s.push(0.0, vec![0.0]);
        s.push_non_finite(0.002); // one bad sample inside the gap limit: interpolated over
        s.push(0.004, vec![4.0]);
        assert_eq!(s.at(0.002, false), Lookup::Value { values: vec![2.0], stale: false });
        for k in 1..=50 {
            s.push_non_finite(0.004 + 0.002 * k as f64);
        }
        assert_eq!(s.at(0.05, true), Lookup::NonFinite { since: Some(0.004) });
        // Answered before any finite sample follows: within the gap limit the last value holds.
        assert_eq!(s.at(0.05, false), Lookup::NonFinite { since: Some(0.004) });
        assert_eq!(s.at(0.01, false), Lookup::Value { values: vec![4.0], stale: false });
        assert_eq!(s.at(0.2, false), Lookup::Pending);
        s.push(0.2, vec![1.0]);
        assert_eq!(s.at(0.195, false), Lookup::Value { values: vec![1.0], stale: false });
        assert_eq!(s.at(0.05, false), Lookup::NonFinite { since: Some(0.004) });
        assert_eq!(s.non_finite, 51);
        // A plain dropout (no non-finite samples) stays a stale value.
        s.push(0.5, vec![1.0]);
        assert!(matches!(s.at(0.3, false), Lookup::Value { stale: true, .. }));
    }

    #[test]
    fn quaternions_interpolate_on_the_short_arc_and_stay_unit() {
        let mut s = Stream::new(4, Interp::Linear, vec![0], 8, 1.0);
        s.push(0.0, vec![0.0, 0.0, 0.0, 1.0]);
        s.push(1.0, vec![0.0, 0.0, -0.3826834, -0.9238795]); // 45° about z, sign flipped
        let Lookup::Value { values: q, .. } = s.at(0.5, false) else { panic!() };
        let n: f64 = q.iter().map(|x| x * x).sum();
        assert!((n - 1.0).abs() < 1e-9 && q[3] > 0.9 && q[2] > 0.0, "{q:?}");
    }

    #[test]
    fn hold_keeps_the_last_command() {
        let mut s = Stream::new(1, Interp::Hold, vec![], 8, 0.01);
        s.push(0.0, vec![1.0]);
        s.push(1.0, vec![2.0]);
        assert_eq!(s.at(0.99, false), Lookup::Value { values: vec![1.0], stale: false });
        assert_eq!(s.at(1.0, false), Lookup::Value { values: vec![2.0], stale: false });
    }
}
