//! Timing statistics of a run: fixed-size histograms (allocated once, before
//! the first tick) from which the percentiles are read at the end; one per
//! stage of the haptic tick in [`StageHistograms`].

use hapticell_core::haptics::timing::{Stage, StageTimes};
use serde::Serialize;

/// Bins of 100 ns up to this many nanoseconds ...
const FINE_LIMIT_NS: u64 = 2_000_000;
const FINE_BIN_NS: u64 = 100;
/// ... then bins of 10 us up to one second; anything above lands in the
/// last bin (the exact maximum is kept separately).
const COARSE_LIMIT_NS: u64 = 1_000_000_000;
const COARSE_BIN_NS: u64 = 10_000;
const FINE_BINS: usize = (FINE_LIMIT_NS / FINE_BIN_NS) as usize;
const COARSE_BINS: usize = ((COARSE_LIMIT_NS - FINE_LIMIT_NS) / COARSE_BIN_NS) as usize + 1;

/// A histogram of durations: 100 ns resolution below 2 ms, 10 us above;
/// recording is O(1) and never allocates.
#[derive(Debug, Clone)]
pub struct Histogram {
    bins: Vec<u32>,
    count: u64,
    max_ns: u64,
    sum_ns: u128,
}

impl Default for Histogram {
    fn default() -> Self {
        Self::new()
    }
}

impl Histogram {
    /// An empty histogram (allocates its bins, about 480 KB).
    pub fn new() -> Self {
        Self {
            bins: vec![0; FINE_BINS + COARSE_BINS],
            count: 0,
            max_ns: 0,
            sum_ns: 0,
        }
    }

    fn bin(ns: u64) -> usize {
        if ns < FINE_LIMIT_NS {
            (ns / FINE_BIN_NS) as usize
        } else {
            let c = ((ns.min(COARSE_LIMIT_NS) - FINE_LIMIT_NS) / COARSE_BIN_NS) as usize;
            FINE_BINS + c.min(COARSE_BINS - 1)
        }
    }

    /// The upper edge of bin `b` (ns).
    fn upper_ns(b: usize) -> u64 {
        if b < FINE_BINS {
            (b as u64 + 1) * FINE_BIN_NS
        } else {
            FINE_LIMIT_NS + (b - FINE_BINS) as u64 * COARSE_BIN_NS + COARSE_BIN_NS
        }
    }

    /// Adds one duration (ns).
    #[inline]
    pub fn record(&mut self, ns: u64) {
        let b = Self::bin(ns);
        self.bins[b] = self.bins[b].saturating_add(1);
        self.count += 1;
        self.sum_ns += ns as u128;
        if ns > self.max_ns {
            self.max_ns = ns;
        }
    }

    /// Durations recorded.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// The largest duration recorded (ns), exact.
    pub fn max_ns(&self) -> u64 {
        self.max_ns
    }

    /// The mean (ns), 0 when empty.
    pub fn mean_ns(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.sum_ns as f64 / self.count as f64
        }
    }

    /// The `q`-quantile (0..=1) in ns: the upper edge of the bin holding it,
    /// capped by the exact maximum (so within one bin width above the true
    /// value). 0 when empty.
    pub fn quantile_ns(&self, q: f64) -> u64 {
        if self.count == 0 {
            return 0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0u64;
        for (b, &n) in self.bins.iter().enumerate() {
            seen += n as u64;
            if seen >= rank {
                if b == self.bins.len() - 1 {
                    return self.max_ns; // the overflow bin has no upper edge
                }
                return Self::upper_ns(b).min(self.max_ns);
            }
        }
        self.max_ns
    }

    /// p50, p99 and max in microseconds.
    pub fn summary_us(&self) -> Percentiles {
        Percentiles {
            p50: self.quantile_ns(0.50) as f64 / 1e3,
            p99: self.quantile_ns(0.99) as f64 / 1e3,
            max: self.max_ns as f64 / 1e3,
            mean: self.mean_ns() / 1e3,
        }
    }
}

/// The usual percentiles of a duration, in microseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Percentiles {
    /// Median (us).
    pub p50: f64,
    /// 99th percentile (us).
    pub p99: f64,
    /// Maximum (us).
    pub max: f64,
    /// Mean (us).
    pub mean: f64,
}

impl Percentiles {
    /// The percentiles of `samples` (any unit; the fields keep it), exact
    /// (nearest rank); sorts them. NaN everywhere when empty.
    ///
    /// ```
    /// use hapticell_rt::stats::Percentiles;
    /// let p = Percentiles::of(&mut [3.0, 1.0, 2.0, 10.0]);
    /// assert_eq!((p.p50, p.p99, p.max, p.mean), (2.0, 10.0, 10.0, 4.0));
    /// ```
    pub fn of(samples: &mut [f64]) -> Self {
        samples.sort_by(f64::total_cmp);
        let n = samples.len();
        Self {
            p50: nearest_rank(samples, 0.5),
            p99: nearest_rank(samples, 0.99),
            max: samples.last().copied().unwrap_or(f64::NAN),
            mean: samples.iter().sum::<f64>() / n as f64,
        }
    }
}

/// The `q`-quantile (0..=1) of sorted values by nearest rank; NaN when
/// empty.
pub fn nearest_rank(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let rank = ((q.clamp(0.0, 1.0) * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[rank - 1]
}

/// The median of `samples` (the mean of the middle two of an even count);
/// sorts them. NaN when empty.
///
/// ```
/// assert_eq!(hapticell_rt::stats::median(&mut [4.0, 1.0, 3.0, 2.0]), 2.5);
/// ```
pub fn median(samples: &mut [f64]) -> f64 {
    samples.sort_by(f64::total_cmp);
    let n = samples.len();
    match n {
        0 => f64::NAN,
        _ if n % 2 == 1 => samples[n / 2],
        _ => 0.5 * (samples[n / 2 - 1] + samples[n / 2]),
    }
}

/// One [`Histogram`] per stage of the haptic tick
/// ([`hapticell_core::haptics::timing::Stage`]); recording a tick's
/// [`StageTimes`] is O(1) and never allocates.
#[derive(Debug, Clone, Default)]
pub struct StageHistograms {
    stages: [Histogram; 5],
}

impl StageHistograms {
    /// Empty histograms (allocates their bins, about 2.4 MB).
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one tick's stage times (ns).
    #[inline]
    pub fn record(&mut self, t: &StageTimes) {
        for (h, s) in self.stages.iter_mut().zip(Stage::ALL) {
            h.record(t.get(s));
        }
    }

    /// The histogram of `stage`.
    pub fn stage(&self, stage: Stage) -> &Histogram {
        &self.stages[stage as usize]
    }

    /// Ticks recorded.
    pub fn count(&self) -> u64 {
        self.stages[0].count()
    }

    /// The percentiles of each stage (us).
    pub fn summary_us(&self) -> StagePercentiles {
        let p = |s| self.stage(s).summary_us();
        StagePercentiles {
            read: p(Stage::Read),
            collide: p(Stage::Collide),
            step: p(Stage::Step),
            react: p(Stage::React),
            render: p(Stage::Render),
        }
    }
}

/// The percentiles of each stage of the haptic tick, in microseconds
/// (`{"read": {"p50", "p99", "max", "mean"}, "collide": ..., ...}` in
/// JSON). A tick on which a stage did not run counts as zero for it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct StagePercentiles {
    /// The device read and the tool centre (us).
    pub read: Percentiles,
    /// Collision and contact engagement (us).
    pub collide: Percentiles,
    /// The network's step (us).
    pub step: Percentiles,
    /// Release rule and contact force (us).
    pub react: Percentiles,
    /// The force pipeline (us).
    pub render: Percentiles,
}

impl StagePercentiles {
    /// The percentiles of each stage's samples, in [`Stage::ALL`]'s order
    /// (sorts them).
    pub fn of(samples: &mut [Vec<f64>; 5]) -> Self {
        let [read, collide, step, react, render] = samples.each_mut().map(|v| Percentiles::of(v));
        Self {
            read,
            collide,
            step,
            react,
            render,
        }
    }

    /// The percentiles of `stage` (us).
    pub fn get(&self, stage: Stage) -> &Percentiles {
        match stage {
            Stage::Read => &self.read,
            Stage::Collide => &self.collide,
            Stage::Step => &self.step,
            Stage::React => &self.react,
            Stage::Render => &self.render,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_of_a_known_set() {
        let mut h = Histogram::new();
        for i in 1..=1000u64 {
            h.record(i * 1000); // 1 us .. 1000 us
        }
        assert_eq!(h.count(), 1000);
        assert_eq!(h.max_ns(), 1_000_000);
        let p50 = h.quantile_ns(0.5);
        assert!((500_000..=500_100).contains(&p50), "{p50}");
        let p99 = h.quantile_ns(0.99);
        assert!((990_000..=990_100).contains(&p99), "{p99}");
        assert_eq!(h.quantile_ns(1.0), 1_000_000);
        let s = h.summary_us();
        assert!((s.mean - 500.5).abs() < 1e-9);
    }

    #[test]
    fn coarse_range_and_overflow() {
        let mut h = Histogram::new();
        h.record(5_000_000);
        h.record(3_000_000_000);
        assert_eq!(h.max_ns(), 3_000_000_000);
        let p50 = h.quantile_ns(0.5);
        assert!((5_000_000..=5_010_000).contains(&p50), "{p50}");
        assert_eq!(h.quantile_ns(1.0), 3_000_000_000);
        assert_eq!(Histogram::new().quantile_ns(0.5), 0);
    }

    #[test]
    fn stage_histograms_keep_stages_apart() {
        let mut h = StageHistograms::new();
        for i in 1..=100u64 {
            h.record(&StageTimes {
                read_ns: 1_000,
                collide_ns: 0,
                step_ns: i * 10_000, // 10 us .. 1 ms
                react_ns: 2_000,
                render_ns: 3_000,
            });
        }
        assert_eq!(h.count(), 100);
        let s = h.summary_us();
        assert_eq!(s.read.max, 1.0);
        assert_eq!(s.collide, Percentiles::default());
        assert!((500.0..=500.1).contains(&s.step.p50), "{:?}", s.step);
        assert_eq!(s.step.max, 1000.0);
        assert_eq!(s.get(Stage::React).p99, 2.0);
        assert_eq!(s.render.mean, 3.0);
        let v = serde_json::to_value(s).unwrap();
        for name in ["read", "collide", "step", "react", "render"] {
            assert!(
                v[name]["p50"].is_number() && v[name]["p99"].is_number(),
                "{v}"
            );
        }
    }
}
