//! Latency statistics of the loop: preallocated histograms whose tail is the measurement.
//!
//! A mean hides what matters in a real-time loop: the one tick in ten thousand that woke
//! 400 us late. So every latency goes into an HDR histogram (3 significant digits, 1 ns to
//! 1 s) sized once at construction, next to an exact maximum and count, since a histogram
//! bucket only knows a value to within 0.1 % and a value past 1 s is clamped to 1 s.
//!
//! # Real-time contract
//! [`LatencyHistogram::new`] and [`LoopStats::new`] allocate (about 160 KB per histogram);
//! every `record*` method afterwards allocates nothing, takes no lock, makes no system call and
//! cannot fail. [`LoopStats::summary`] and [`LatencyHistogram::buckets`] read the whole
//! histogram and allocate: call them after the loop, or from another thread on a copy.

use std::fmt;

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

use crate::periodic::Wake;

/// Lowest value the histograms tell apart, ns.
const LOWEST_NS: u64 = 1;
/// Highest value the histograms track, ns (1 s); larger values are clamped to it.
const HIGHEST_NS: u64 = 1_000_000_000;
/// Significant decimal digits of every bucket (0.1 % resolution).
const SIGFIG: u8 = 3;

/// One latency distribution in nanoseconds: an HDR histogram plus an exact max, count and sum.
#[derive(Clone, Debug)]
pub struct LatencyHistogram {
    hist: Histogram<u64>,
    max_ns: u64,
    count: u64,
    /// Exact sum for the mean (u128: no overflow in any realistic run).
    sum_ns: u128,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl LatencyHistogram {
    /// An empty histogram for 1 ns to 1 s at 3 significant digits; allocates its buckets now.
    pub fn new() -> Self {
        LatencyHistogram {
            hist: Histogram::new_with_bounds(LOWEST_NS, HIGHEST_NS, SIGFIG)
                .expect("constant bounds 1 ns..1 s at 3 digits are valid"),
            max_ns: 0,
            count: 0,
            sum_ns: 0,
        }
    }

    /// Records one value; values above 1 s go into the top bucket, but `max_ns` and the mean
    /// stay exact. Allocation-free.
    #[inline]
    pub fn record(&mut self, ns: u64) {
        self.hist.saturating_record(ns);
        self.max_ns = self.max_ns.max(ns);
        self.count += 1;
        self.sum_ns += u128::from(ns);
    }

    /// Values recorded.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// The largest value recorded, exact (0 when empty).
    pub fn max_ns(&self) -> u64 {
        self.max_ns
    }

    /// The exact mean, ns (0 when empty).
    pub fn mean_ns(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.sum_ns as f64 / self.count as f64
        }
    }

    /// The value at quantile `q` (0..=1), ns: the top of the histogram bucket holding it
    /// (within 0.1 % above the true value), never above the exact max. 0 when empty.
    pub fn value_at_quantile_ns(&self, q: f64) -> u64 {
        if self.count == 0 {
            return 0;
        }
        self.hist.value_at_quantile(q).min(self.max_ns)
    }

    /// p50, p99, p99.9, p99.99, max and mean in microseconds, with the count.
    pub fn percentiles(&self) -> Percentiles {
        let us = |ns: u64| ns as f64 / 1_000.0;
        Percentiles {
            count: self.count,
            p50_us: us(self.value_at_quantile_ns(0.5)),
            p99_us: us(self.value_at_quantile_ns(0.99)),
            p999_us: us(self.value_at_quantile_ns(0.999)),
            p9999_us: us(self.value_at_quantile_ns(0.9999)),
            max_us: us(self.max_ns),
            mean_us: self.mean_ns() / 1_000.0,
        }
    }

    /// Counts in log-2 buckets for plotting: `(upper_ns, count)` where the first bucket holds
    /// values below 1 us (`upper_ns` = 1000), and each next one the values from the previous
    /// upper bound up to twice it (2000, 4000, ...), up to the bucket holding the largest
    /// value. Empty when nothing was recorded. Allocates.
    pub fn buckets(&self) -> Vec<(u64, u64)> {
        if self.count == 0 {
            return Vec::new();
        }
        self.hist
            .iter_log(1_000, 2.0)
            .map(|v| (v.value_iterated_to() + 1, v.count_since_last_iteration()))
            .collect()
    }

    /// The underlying HDR histogram (values clamped to 1 ns..=1 s), e.g. to merge or export.
    pub fn histogram(&self) -> &Histogram<u64> {
        &self.hist
    }
}

/// A summary of one distribution, in microseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Percentiles {
    /// Values recorded.
    pub count: u64,
    /// Median.
    pub p50_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
    /// 99.9th percentile.
    pub p999_us: f64,
    /// 99.99th percentile.
    pub p9999_us: f64,
    /// Exact maximum.
    pub max_us: f64,
    /// Exact mean.
    pub mean_us: f64,
}

/// Writes `rows` as the table [`StatsSummary`] prints, so that callers with histograms of
/// their own print them the same way.
pub fn write_table(f: &mut impl fmt::Write, rows: &[(&str, &Percentiles)]) -> fmt::Result {
    writeln!(
        f,
        "{:<20}{:>9}{:>9}{:>9}{:>9}{:>9}{:>9}{:>9}  (us)",
        "", "count", "p50", "p99", "p99.9", "p99.99", "max", "mean"
    )?;
    for (label, p) in rows {
        writeln!(
            f,
            "{:<20}{:>9}{:>9.1}{:>9.1}{:>9.1}{:>9.1}{:>9.1}{:>9.1}",
            label, p.count, p.p50_us, p.p99_us, p.p999_us, p.p9999_us, p.max_us, p.mean_us
        )?;
    }
    Ok(())
}

/// The latency record of a control loop: the three latencies of every tick plus the overrun
/// and skip counts. Build it before the loop; record every tick.
#[derive(Clone, Debug, Default)]
pub struct LoopStats {
    lateness: LatencyHistogram,
    compute: LatencyHistogram,
    sample_to_command: LatencyHistogram,
    ticks: u64,
    overruns: u64,
    skipped: u64,
}

impl LoopStats {
    /// Empty statistics; allocates the histograms now.
    pub fn new() -> Self {
        Self::default()
    }

    /// Records one wake-up of the periodic runner: its lateness, whether it overran and the
    /// periods it skipped, and counts the tick. Allocation-free.
    #[inline]
    pub fn record_wake(&mut self, wake: &Wake) {
        self.record_lateness(wake.lateness_ns);
        if wake.overrun {
            self.record_overrun(wake.skipped);
        }
    }

    /// Records a tick's wake-up lateness and counts the tick, for loops that do not use
    /// [`crate::Periodic`]. Allocation-free.
    #[inline]
    pub fn record_lateness(&mut self, ns: u64) {
        self.lateness.record(ns);
        self.ticks += 1;
    }

    /// Records an overrun after which `skipped_periods` whole periods were skipped (may be 0).
    #[inline]
    pub fn record_overrun(&mut self, skipped_periods: u64) {
        self.overruns += 1;
        self.skipped += skipped_periods;
    }

    /// Records a tick's compute time (wake-up to end of work). Allocation-free.
    #[inline]
    pub fn record_compute(&mut self, ns: u64) {
        self.compute.record(ns);
    }

    /// Records the time from a sample's arrival to the command computed from it.
    /// Allocation-free.
    #[inline]
    pub fn record_sample_to_command(&mut self, ns: u64) {
        self.sample_to_command.record(ns);
    }

    /// Wake-up lateness (woke - deadline).
    pub fn lateness(&self) -> &LatencyHistogram {
        &self.lateness
    }

    /// Tick compute time.
    pub fn compute(&self) -> &LatencyHistogram {
        &self.compute
    }

    /// Sample-to-command latency.
    pub fn sample_to_command(&self) -> &LatencyHistogram {
        &self.sample_to_command
    }

    /// Ticks recorded (by [`Self::record_wake`] or [`Self::record_lateness`]).
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// Overruns recorded.
    pub fn overruns(&self) -> u64 {
        self.overruns
    }

    /// Periods skipped after overruns.
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// The percentiles of every histogram and the counters. Allocates; not for the hot path.
    pub fn summary(&self) -> StatsSummary {
        StatsSummary {
            ticks: self.ticks,
            overruns: self.overruns,
            skipped_periods: self.skipped,
            wake_lateness: self.lateness.percentiles(),
            compute: self.compute.percentiles(),
            sample_to_command: self.sample_to_command.percentiles(),
        }
    }
}

/// What a run's latency report stores (JSON) and prints (a table).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StatsSummary {
    /// Ticks run.
    pub ticks: u64,
    /// Ticks whose work ended after the next deadline.
    pub overruns: u64,
    /// Periods skipped after overruns.
    pub skipped_periods: u64,
    /// Wake-up lateness.
    pub wake_lateness: Percentiles,
    /// Tick compute time.
    pub compute: Percentiles,
    /// Sample-to-command latency.
    pub sample_to_command: Percentiles,
}

impl StatsSummary {
    /// Pretty JSON of the summary.
    pub fn to_json_pretty(&self) -> String {
        // Plain numeric fields: serialization cannot fail (non-finite floats become null).
        serde_json::to_string_pretty(self).expect("a summary of numbers always serializes")
    }
}

impl fmt::Display for StatsSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write_table(
            f,
            &[
                ("wake-up lateness", &self.wake_lateness),
                ("compute", &self.compute),
                ("sample-to-command", &self.sample_to_command),
            ],
        )?;
        writeln!(
            f,
            "ticks {}, overruns {}, skipped periods {}",
            self.ticks, self.overruns, self.skipped_periods
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const US: u64 = 1_000;

    fn one_to_thousand_us() -> LatencyHistogram {
        let mut h = LatencyHistogram::new();
        for v in 1..=1000 {
            h.record(v * US);
        }
        h
    }

    fn close(actual: f64, expected: f64) -> bool {
        // 3 significant digits: a bucket is at most 0.1 % wide, plus rounding of the rank.
        (actual - expected).abs() <= expected * 0.002 + 1e-9
    }

    #[test]
    fn percentiles_of_one_to_a_thousand_us() {
        let p = one_to_thousand_us().percentiles();
        assert_eq!(p.count, 1000);
        assert!(close(p.p50_us, 500.0), "{p:?}");
        assert!(close(p.p99_us, 990.0), "{p:?}");
        assert!(close(p.p999_us, 999.0), "{p:?}");
        assert!(close(p.p9999_us, 1000.0), "{p:?}");
        assert_eq!(p.max_us, 1000.0);
        assert_eq!(p.mean_us, 500.5);
        assert!(p.p50_us <= p.p99_us && p.p99_us <= p.p999_us && p.p999_us <= p.p9999_us);
        assert!(p.p9999_us <= p.max_us);
    }

    #[test]
    fn an_empty_histogram_summarizes_to_zeros() {
        let h = LatencyHistogram::new();
        assert_eq!(h.percentiles(), Percentiles::default());
        assert!(h.buckets().is_empty());
    }

    #[test]
    fn values_beyond_a_second_saturate_but_max_and_mean_stay_exact() {
        let mut h = LatencyHistogram::new();
        h.record(0);
        h.record(5_000_000_000);
        assert_eq!(h.count(), 2);
        assert_eq!(h.max_ns(), 5_000_000_000);
        assert_eq!(h.mean_ns(), 2_500_000_000.0);
        let top = h.value_at_quantile_ns(1.0);
        assert!(
            (HIGHEST_NS..=HIGHEST_NS + HIGHEST_NS / 500).contains(&top),
            "{top}"
        );
    }

    #[test]
    fn buckets_double_from_one_us_and_hold_every_value() {
        let h = one_to_thousand_us();
        let b = h.buckets();
        assert_eq!(b[0].0, 1_000);
        for w in b.windows(2) {
            assert_eq!(w[1].0, 2 * w[0].0, "{b:?}");
        }
        assert_eq!(b.iter().map(|&(_, c)| c).sum::<u64>(), 1000);
        // 1..=1000 us: the last bucket's upper bound is the first power-of-two multiple of
        // 1 us above 1000 us.
        assert_eq!(b.last().unwrap().0, 1_024_000);
        // 1 us exactly sits in [1 us, 2 us).
        assert_eq!(b[0].1, 0);
        assert_eq!(b[1].1, 1);
    }

    #[test]
    fn loop_stats_count_ticks_overruns_and_skips() {
        let mut s = LoopStats::new();
        let wake = |lateness_ns, skipped, overrun| Wake {
            deadline_ns: 0,
            woke_ns: lateness_ns,
            lateness_ns,
            skipped,
            index: 0,
            overrun,
        };
        s.record_wake(&wake(10 * US, 0, false));
        s.record_wake(&wake(20 * US, 2, true));
        s.record_wake(&wake(30 * US, 0, true));
        s.record_compute(100 * US);
        s.record_sample_to_command(300 * US);
        let sum = s.summary();
        assert_eq!(
            (sum.ticks, sum.overruns, sum.skipped_periods),
            (3, 2, 2),
            "{sum:?}"
        );
        assert_eq!(sum.wake_lateness.count, 3);
        assert_eq!(sum.wake_lateness.max_us, 30.0);
        assert_eq!(sum.compute.max_us, 100.0);
        assert_eq!(sum.sample_to_command.count, 1);

        let json: serde_json::Value = serde_json::from_str(&sum.to_json_pretty()).unwrap();
        assert_eq!(json["overruns"], 2);
        assert_eq!(json["wake_lateness"]["max_us"], 30.0);
        assert!(json["compute"]["p9999_us"].is_number());
        let back: StatsSummary = serde_json::from_str(&sum.to_json_pretty()).unwrap();
        assert_eq!(back, sum);
    }

    #[test]
    fn the_table_has_a_header_and_one_aligned_row_per_histogram() {
        let mut s = LoopStats::new();
        for v in 1..=1000 {
            s.record_lateness(v * US);
        }
        let text = s.summary().to_string();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 5, "{text}");
        assert!(
            lines[0].contains("count") && lines[0].contains("p99.99"),
            "{text}"
        );
        assert!(lines[0].ends_with("(us)"), "{text}");
        assert!(lines[1].starts_with("wake-up lateness"), "{text}");
        assert!(
            lines[1].contains(" 1000 ") && lines[1].contains("1000.0"),
            "{text}"
        );
        assert!(lines[2].starts_with("compute"), "{text}");
        assert!(lines[3].starts_with("sample-to-command"), "{text}");
        assert_eq!(lines[4], "ticks 1000, overruns 0, skipped periods 0");
        // Columns line up: every row as long as the header without its unit.
        for row in &lines[1..4] {
            assert_eq!(row.len(), lines[0].len() - "  (us)".len(), "{text}");
        }
    }
}
