//! One direction of a simulated network: each datagram sent at a tick arrives after the
//! direction's delay, jittered uniformly, or is lost; all drawn from a seeded generator, so a
//! run is reproducible. Datagrams overtake each other when the jitter exceeds the tick: the
//! receiver takes the newest sequence number it has (as the server's replay window and the
//! client's downlink do) and drops the older ones, counted.

use super::config::Direction;
use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// SplitMix64: small, fast, reproducible; enough for a link model.
#[derive(Clone, Debug)]
pub struct SplitMix(u64);

impl SplitMix {
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// What a direction did, counted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct LineStats {
    pub sent: u64,
    pub lost: u64,
    /// Arrived after a newer datagram had already been taken: dropped by the receiver.
    pub stale: u64,
    pub delivered: u64,
}

/// A datagram in flight: arrival tick, sequence number, payload.
struct InFlight<T> {
    arrival: u64,
    seq: u64,
    payload: T,
}

impl<T> PartialEq for InFlight<T> {
    fn eq(&self, o: &Self) -> bool {
        (self.arrival, self.seq) == (o.arrival, o.seq)
    }
}
impl<T> Eq for InFlight<T> {}
impl<T> PartialOrd for InFlight<T> {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl<T> Ord for InFlight<T> {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        (self.arrival, self.seq).cmp(&(o.arrival, o.seq))
    }
}

pub struct Line<T> {
    dir: Direction,
    h: f64,
    /// Ticks [a, b) whose datagrams are all lost.
    outage: Option<(u64, u64)>,
    rng: SplitMix,
    queue: BinaryHeap<Reverse<InFlight<T>>>,
    newest_taken: u64,
    pub stats: LineStats,
}

impl<T> Line<T> {
    /// A direction ticking every `h` seconds; `seed` its own stream of draws.
    pub fn new(dir: Direction, h: f64, seed: u64) -> Self {
        Self {
            dir,
            h,
            outage: None,
            rng: SplitMix::new(seed),
            queue: BinaryHeap::new(),
            newest_taken: 0,
            stats: LineStats::default(),
        }
    }

    /// Loses every datagram sent in [start, end) seconds.
    pub fn with_outage(mut self, outage_s: Option<[f64; 2]>) -> Self {
        self.outage = outage_s.map(|[a, b]| ((a / self.h).round() as u64, (b / self.h).round() as u64));
        self
    }

    /// Sends `payload` (sequence number `seq`, increasing from 1) at tick `k`. Sent at t_k, it
    /// arrives at t_k + d: the first tick j with t_j ≥ t_k + d takes it (d = 0: the same tick).
    pub fn send(&mut self, k: u64, seq: u64, payload: T) {
        self.stats.sent += 1;
        // Both draws are made for every datagram, so a direction's delays do not depend on
        // its loss setting.
        let (lost, u) = (self.rng.unit() < self.dir.loss, self.rng.unit());
        if lost || self.outage.is_some_and(|(a, b)| (a..b).contains(&k)) {
            self.stats.lost += 1;
            return;
        }
        let d = (self.dir.delay + self.dir.jitter * (2.0 * u - 1.0)).max(0.0);
        let arrival = k + (d / self.h - 1e-9).ceil().max(0.0) as u64;
        self.queue.push(Reverse(InFlight { arrival, seq, payload }));
    }

    /// The newest datagram that has arrived by tick `k` and is newer than any taken before;
    /// older arrivals are dropped.
    pub fn receive(&mut self, k: u64) -> Option<T> {
        let mut newest: Option<(u64, T)> = None;
        while self.queue.peek().is_some_and(|Reverse(f)| f.arrival <= k) {
            let Reverse(f) = self.queue.pop().expect("peeked");
            let newer = f.seq > self.newest_taken && newest.as_ref().is_none_or(|(s, _)| f.seq > *s);
            if newer {
                if newest.is_some() {
                    self.stats.stale += 1;
                }
                newest = Some((f.seq, f.payload));
            } else {
                self.stats.stale += 1;
            }
        }
        let (seq, payload) = newest?;
        self.newest_taken = seq;
        self.stats.delivered += 1;
        Some(payload)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_steady_delay_of_whole_ticks_delivers_every_datagram_that_many_ticks_later() {
        let mut line = Line::new(Direction { delay: 0.005, jitter: 0.0, loss: 0.0 }, 1e-3, 1);
        let mut got = Vec::new();
        for k in 0..100u64 {
            line.send(k, k + 1, k);
            if let Some(p) = line.receive(k) {
                got.push((k, p));
            }
        }
        assert_eq!(got.len(), 95);
        assert!(got.iter().all(|&(k, p)| k == p + 5), "{got:?}");
        assert_eq!(line.stats, LineStats { sent: 100, lost: 0, stale: 0, delivered: 95 });
    }

    #[test]
    fn loss_is_drawn_at_its_rate_and_jitter_stays_in_its_band_reproducibly() {
        let dir = Direction { delay: 0.05, jitter: 0.01, loss: 0.05 };
        let run = |seed| {
            let mut line = Line::new(dir, 1e-3, seed);
            let mut ages = Vec::new();
            for k in 0..20_000u64 {
                line.send(k, k + 1, k);
                if let Some(p) = line.receive(k) {
                    ages.push(k - p);
                }
            }
            (line.stats, ages)
        };
        let (stats, ages) = run(7);
        let lost = stats.lost as f64 / stats.sent as f64;
        assert!((lost - 0.05).abs() < 0.006, "lost {lost}");
        assert!(ages.iter().all(|a| (40..=60).contains(a)), "an age outside 50 ± 10 ms");
        // Jitter of ±10 ticks reorders: some arrivals are older than one already taken.
        assert!(stats.stale > 1000, "{stats:?}");
        let in_flight = stats.sent - stats.lost - stats.stale - stats.delivered;
        assert!(in_flight <= 61, "{in_flight} datagrams unaccounted for");
        assert_eq!(run(7).1, ages, "the same seed gives the same link");
        assert_ne!(run(8).1, ages, "another seed, another link");
    }
}
