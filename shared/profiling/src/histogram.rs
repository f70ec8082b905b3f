//! Fixed-size HDR histogram of nanosecond latencies and its percentile summary in microseconds.

use hdrhistogram::Histogram;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// Smallest value told apart from zero, ns.
pub const LOWEST_NS: u64 = 1;
/// Largest recordable value, ns (60 s); larger values are recorded as this and counted as saturated.
pub const HIGHEST_NS: u64 = 60_000_000_000;
/// Significant decimal digits kept (relative error ≤ 0.1 %).
pub const SIGNIFICANT_DIGITS: u8 = 3;

/// Percentiles of a latency distribution, µs.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq, Default)]
pub struct Distribution {
    pub p50: f64,
    pub p90: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
    pub count: u64,
}

impl Distribution {
    /// The summary of no samples: all zeros.
    pub const EMPTY: Distribution = Distribution {
        p50: 0.0,
        p90: 0.0,
        p99: 0.0,
        p999: 0.0,
        max: 0.0,
        count: 0,
    };
}

/// HDR histogram of nanosecond latencies, 1 ns .. 60 s, 3 significant digits.
///
/// All memory is taken in [`LatencyHistogram::new`]; [`LatencyHistogram::record`] never allocates, so it
/// may sit on a real-time hot path.
#[derive(Debug, Clone)]
pub struct LatencyHistogram {
    hist: Histogram<u64>,
    /// Exact extremes: the histogram only knows them to within its bucket width.
    min_ns: u64,
    max_ns: u64,
    /// Values above [`HIGHEST_NS`], recorded as [`HIGHEST_NS`].
    saturated: u64,
}

fn empty_hist() -> Histogram<u64> {
    // Constant, valid bounds: this cannot fail.
    Histogram::new_with_bounds(LOWEST_NS, HIGHEST_NS, SIGNIFICANT_DIGITS)
        .expect("constant histogram bounds are valid")
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl LatencyHistogram {
    pub fn new() -> Self {
        Self {
            hist: empty_hist(),
            min_ns: u64::MAX,
            max_ns: 0,
            saturated: 0,
        }
    }

    /// Records one value, ns. Never allocates and never panics; values above 60 s are clamped.
    #[inline]
    pub fn record(&mut self, ns: u64) {
        self.record_n(ns, 1);
    }

    /// Records `n` occurrences of one value, ns (clamped like [`record`](Self::record)).
    #[inline]
    pub fn record_n(&mut self, ns: u64, n: u64) {
        if n == 0 {
            return;
        }
        let v = if ns > HIGHEST_NS {
            self.saturated = self.saturated.saturating_add(n);
            HIGHEST_NS
        } else {
            ns
        };
        // `v` is in range, so this only indexes and adds (counters saturate); nothing is allocated.
        self.hist.saturating_record_n(v, n);
        self.min_ns = self.min_ns.min(ns);
        self.max_ns = self.max_ns.max(ns);
    }

    pub fn count(&self) -> u64 {
        self.hist.len()
    }

    pub fn is_empty(&self) -> bool {
        self.hist.is_empty()
    }

    /// Number of values that were above 60 s and recorded as 60 s.
    pub fn saturated(&self) -> u64 {
        self.saturated
    }

    /// Exact largest value recorded (before clamping), ns; 0 when empty.
    pub fn max_ns(&self) -> u64 {
        self.max_ns
    }

    /// Exact smallest value recorded, ns; 0 when empty.
    pub fn min_ns(&self) -> u64 {
        if self.is_empty() {
            0
        } else {
            self.min_ns
        }
    }

    /// Value at quantile `q` (0..=1), ns: the bucket's highest equivalent value, capped at the exact max.
    pub fn value_at_quantile_ns(&self, q: f64) -> u64 {
        if self.is_empty() {
            return 0;
        }
        self.hist.value_at_quantile(q).min(self.max_ns)
    }

    /// Percentile summary in µs.
    pub fn distribution_us(&self) -> Distribution {
        if self.is_empty() {
            return Distribution::EMPTY;
        }
        let us = |q: f64| self.value_at_quantile_ns(q) as f64 / 1e3;
        Distribution {
            p50: us(0.5),
            p90: us(0.9),
            p99: us(0.99),
            p999: us(0.999),
            max: self.max_ns as f64 / 1e3,
            count: self.count(),
        }
    }

    /// Adds every sample of `other` into `self`.
    pub fn merge(&mut self, other: &Self) {
        if other.is_empty() {
            return;
        }
        // Equal bounds make `add` a plain element-wise sum; should it ever refuse, add bucket by bucket.
        if self.hist.add(&other.hist).is_err() {
            for (v, n) in other.buckets() {
                self.hist.saturating_record_n(v, n);
            }
        }
        self.min_ns = self.min_ns.min(other.min_ns);
        self.max_ns = self.max_ns.max(other.max_ns);
        self.saturated = self.saturated.saturating_add(other.saturated);
    }

    /// The underlying HDR histogram (ns), for the standard log format.
    pub fn hdr(&self) -> &Histogram<u64> {
        &self.hist
    }

    /// Non-empty buckets as (highest equivalent value ns, count), in ascending value order.
    pub fn buckets(&self) -> impl Iterator<Item = (u64, u64)> + '_ {
        self.hist
            .iter_recorded()
            .map(|v| (v.value_iterated_to(), v.count_at_value()))
    }
}

/// On-disk form: the non-empty buckets, which re-record into exactly the same buckets.
#[derive(Serialize, Deserialize)]
struct HistogramRepr {
    count: u64,
    min_ns: u64,
    max_ns: u64,
    saturated: u64,
    /// (value ns, count) of each non-empty bucket.
    buckets: Vec<(u64, u64)>,
}

impl Serialize for LatencyHistogram {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        HistogramRepr {
            count: self.count(),
            min_ns: self.min_ns(),
            max_ns: self.max_ns,
            saturated: self.saturated,
            buckets: self.buckets().collect(),
        }
        .serialize(s)
    }
}

impl<'de> Deserialize<'de> for LatencyHistogram {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        let r = HistogramRepr::deserialize(d)?;
        let mut h = LatencyHistogram::new();
        let mut total: u64 = 0;
        for &(v, n) in &r.buckets {
            total = total
                .checked_add(n)
                .ok_or_else(|| D::Error::custom("histogram bucket counts overflow"))?;
            // The top bucket's value lies a little above 60 s; `record_n` refuses only what no bucket holds.
            h.hist.record_n(v, n).map_err(|_| {
                D::Error::custom(format!("histogram bucket value {v} ns is beyond 60 s"))
            })?;
        }
        if total != r.count {
            return Err(D::Error::custom(format!(
                "histogram count {} does not match its buckets' total {total}",
                r.count
            )));
        }
        if total > 0 {
            if r.min_ns > r.max_ns {
                return Err(D::Error::custom("histogram min_ns is above max_ns"));
            }
            h.min_ns = r.min_ns;
            h.max_ns = r.max_ns;
        }
        h.saturated = r.saturated.min(total);
        Ok(h)
    }
}
