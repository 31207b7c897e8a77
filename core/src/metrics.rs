//! Fixed-size latency histograms: constant memory however long a run is, no allocation after
//! construction, percentiles within 1/16 (6 %) of the true value.

/// Sub-buckets per power of two.
const SUB: usize = 16;
/// Powers of two covered: values up to 2⁴⁰ (≈ 18 minutes in ns).
const OCTAVES: usize = 40;

/// A log-linear histogram of u64 values (nanoseconds, typically): exact below 16, then 16
/// buckets per power of two.
#[derive(Clone, Debug)]
pub struct Histogram {
    counts: Box<[u64; SUB * (OCTAVES + 1)]>,
    n: u64,
    sum: u128,
    max: u64,
}

impl Default for Histogram {
    fn default() -> Self {
        Self::new()
    }
}

fn bucket(v: u64) -> usize {
    if v < SUB as u64 {
        return v as usize;
    }
    let octave = 63 - v.leading_zeros() as usize; // ≥ 4
    let shift = octave - 4;
    let sub = ((v >> shift) as usize) & (SUB - 1);
    ((octave - 3) * SUB + sub).min(SUB * (OCTAVES + 1) - 1)
}

/// The largest value that falls into bucket `b`.
fn bucket_top(b: usize) -> u64 {
    if b < SUB {
        return b as u64;
    }
    let octave = b / SUB + 3;
    let sub = (b % SUB) as u64;
    let shift = octave - 4;
    ((SUB as u64 + sub + 1) << shift) - 1
}

impl Histogram {
    pub fn new() -> Self {
        Self { counts: Box::new([0; SUB * (OCTAVES + 1)]), n: 0, sum: 0, max: 0 }
    }

    pub fn record(&mut self, v: u64) {
        self.counts[bucket(v)] += 1;
        self.n += 1;
        self.sum += v as u128;
        self.max = self.max.max(v);
    }

    pub fn count(&self) -> u64 {
        self.n
    }

    pub fn mean(&self) -> f64 {
        if self.n == 0 {
            0.0
        } else {
            self.sum as f64 / self.n as f64
        }
    }

    pub fn max(&self) -> u64 {
        self.max
    }

    /// What was recorded after `earlier` (a snapshot of the same histogram): counts and sum
    /// exactly; the maximum is this one's, which may predate `earlier`.
    pub fn since(&self, earlier: &Histogram) -> Histogram {
        let mut h = self.clone();
        for (c, e) in h.counts.iter_mut().zip(earlier.counts.iter()) {
            *c = c.saturating_sub(*e);
        }
        h.n = self.n.saturating_sub(earlier.n);
        h.sum = self.sum.saturating_sub(earlier.sum);
        h
    }

    /// Adds what `other` recorded (another thread's histogram of the same quantity).
    pub fn merge(&mut self, other: &Histogram) {
        for (c, o) in self.counts.iter_mut().zip(other.counts.iter()) {
            *c += *o;
        }
        self.n += other.n;
        self.sum += other.sum;
        self.max = self.max.max(other.max);
    }

    /// The q-quantile (0 ≤ q ≤ 1) by nearest rank, reported as its bucket's upper edge (never
    /// above the maximum seen).
    pub fn quantile(&self, q: f64) -> u64 {
        if self.n == 0 {
            return 0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.n as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (b, &c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return bucket_top(b).min(self.max);
            }
        }
        self.max
    }
}

/// The same buckets with atomic counters: recorded by the servo thread without locks or
/// allocation, read by any other thread (a snapshot may straddle a tick; counts never go back).
pub struct AtomicHistogram {
    counts: Box<[std::sync::atomic::AtomicU64]>,
    max: std::sync::atomic::AtomicU64,
}

impl Default for AtomicHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl AtomicHistogram {
    pub fn new() -> Self {
        Self {
            counts: (0..SUB * (OCTAVES + 1)).map(|_| std::sync::atomic::AtomicU64::new(0)).collect(),
            max: std::sync::atomic::AtomicU64::new(0),
        }
    }

    pub fn record(&self, v: u64) {
        use std::sync::atomic::Ordering::Relaxed;
        self.counts[bucket(v)].fetch_add(1, Relaxed);
        self.max.fetch_max(v, Relaxed);
    }

    /// A plain copy, for percentiles.
    pub fn snapshot(&self) -> Histogram {
        use std::sync::atomic::Ordering::Relaxed;
        let mut h = Histogram::new();
        for (b, c) in self.counts.iter().enumerate() {
            let c = c.load(Relaxed);
            h.counts[b] = c;
            h.n += c;
            h.sum += c as u128 * bucket_top(b) as u128;
        }
        h.max = self.max.load(Relaxed);
        h
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_cover_values_in_order_and_tightly() {
        let mut prev = 0;
        for v in (0..100_000u64).chain([1 << 30, (1 << 40) - 1]) {
            let b = bucket(v);
            assert!(b >= prev, "bucket order broke at {v}");
            prev = b;
            assert!(bucket_top(b) >= v, "{v} above its bucket's top {}", bucket_top(b));
            assert!((bucket_top(b) - v) as f64 <= v as f64 / 16.0 + 1.0, "bucket of {v} too wide");
        }
    }

    #[test]
    fn two_threads_histograms_merged_are_the_histogram_of_all_their_values() {
        let (mut odd, mut even, mut all) = (Histogram::new(), Histogram::new(), Histogram::new());
        for v in 1..=5_000u64 {
            if v % 2 == 1 { &mut odd } else { &mut even }.record(v * 7);
            all.record(v * 7);
        }
        odd.merge(&even);
        assert_eq!((odd.count(), odd.max(), odd.mean()), (all.count(), all.max(), all.mean()));
        for q in [0.0, 0.5, 0.9, 0.99, 1.0] {
            assert_eq!(odd.quantile(q), all.quantile(q), "q{q}");
        }
    }

    #[test]
    fn quantiles_are_within_six_percent() {
        let mut h = Histogram::new();
        for v in 1..=10_000u64 {
            h.record(v * 10);
        }
        for (q, want) in [(0.5, 50_000.0), (0.99, 99_000.0), (1.0, 100_000.0)] {
            let got = h.quantile(q) as f64;
            assert!((got - want).abs() <= want / 16.0, "q{q}: {got} vs {want}");
        }
        assert_eq!(h.max(), 100_000);
        assert!((h.mean() - 50_005.0).abs() < 1e-9);
        assert_eq!(Histogram::new().quantile(0.5), 0);
    }

    #[test]
    fn atomic_histogram_snapshot_agrees() {
        let a = AtomicHistogram::new();
        for v in [3u64, 1000, 1000, 250_000] {
            a.record(v);
        }
        let h = a.snapshot();
        assert_eq!(h.count(), 4);
        assert_eq!(h.max(), 250_000);
        assert!(h.quantile(0.5) >= 1000 && h.quantile(0.5) <= 1063);
    }
}
