//! The clock offset between a client and the server, and the delays between them, from the
//! timestamps already on the wire, without assuming the two clocks agree on anything.
//!
//! Every exchange gives one side an NTP quad: t₁ it sent (its clock), t₂ the other side
//! received and t₃ it replied (the other's clock), t₄ the reply arrived (its clock again). With
//! θ = client clock − server clock and `up` / `down` the one-way delays client → server and
//! server → client, the two transits each quad holds are
//!
//! * `up_raw`   = up − θ   (the client's send → the server's receive, read across the clocks),
//! * `down_raw` = down + θ (the server's send → the client's receive),
//!
//! whichever side measured (the side only says which of t₂ − t₁ and t₄ − t₃ is which). Their
//! sum is the round trip δ = up + down, the other side's hold t₃ − t₂ taken out; their
//! half-difference is NTP's offset θ̂ = θ + (down − up)/2. So:
//!
//! * **Known exactly**: δ, and bounds on θ: each delay is ≥ 0, so θ ∈ [−up_raw, down_raw] =
//!   θ̂ ± δ/2 whatever the paths ([`Estimate::offset_bound_ns`]). Also how each direction's
//!   delay *varies*: a transit minus another of the same direction cancels θ (the drift between
//!   two exchanges is negligible), so jitter and queueing are seen per direction.
//! * **Not knowable** without synchronised clocks: how δ splits into `up` and `down`. Any split
//!   fits the quads equally well with another θ. Taking it symmetric (`up = down = δ/2`, as
//!   NTP does) biases θ̂ by exactly (down − up)/2: a path 30 ms up / 10 ms down reads the client
//!   clock 10 ms behind where it is.
//!
//! The estimator keeps the last [`WINDOW`] exchanges and reports, NTP-style, the θ̂ of the one
//! with the smallest δ (the least queueing: the tightest bound, the least noise); the drift is
//! the least-squares slope of θ̂ over the last [`BLOCKS`] one-second blocks, each represented
//! by its own minimum-δ exchange. Fixed-size state, nothing allocated after construction, time
//! only as the quads carry it.

/// Exchanges the offset filter, the median round trip and the delay variation look back over
/// (a second at 1 kHz: long enough for one exchange to have dodged the queues and for a
/// median to ride out a busy moment of either host, short enough for the drift within it to
/// stay far below the noise: 100 ppm moves the offset 0.1 ms in a second).
pub const WINDOW: usize = 1024;
/// Length of a drift block on the measuring side's clock (ns).
pub const BLOCK_NS: u64 = 1_000_000_000;
/// Blocks the drift is fitted over: a minute, since an offset known to a fraction of a
/// millisecond needs tens of seconds to resolve a few ppm.
pub const BLOCKS: usize = 64;
/// Blocks before a drift is reported: fewer give a slope that is mostly noise.
pub const MIN_BLOCKS: usize = 4;

/// Transits beyond this (ns, about 146 years) are refused, so that no sum or difference of
/// two can overflow.
const MAX_TRANSIT: i128 = 1 << 62;

/// Whose clock t₁ and t₄ are on: who sent first and measured.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    /// The server: t₁ a server sample's send time (echoed by the master), t₂ its arrival at
    /// the client, t₃ the master sample echoing it, t₄ that master sample's arrival.
    Server,
    /// The client: t₁ a master sample's send time (echoed by the server), t₂ its arrival at the
    /// server, t₃ the server sample echoing it, t₄ that server sample's arrival.
    Client,
}

/// One exchange's timestamps (ns): t₁ and t₄ on the measuring side's clock, t₂ and t₃ on the
/// other's, two unrelated epochs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Quad {
    pub t1: u64,
    pub t2: u64,
    pub t3: u64,
    pub t4: u64,
}

/// Why a quad was refused: no real exchange can have produced it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rejected {
    /// t₁ = 0: nothing was echoed (a sample sent before the first of the other side's).
    NoEcho,
    /// The reply arrived before the request left (t₄ < t₁), or the other side replied before
    /// it received (t₃ < t₂, or a hold longer than its clock has run).
    Backwards,
    /// The other side held the request longer than the whole round trip took.
    HoldExceedsRoundTrip,
    /// A transit of more than a century: clocks no pair of running hosts has.
    OutOfRange,
}

impl Rejected {
    pub const ALL: [Rejected; 4] =
        [Rejected::NoEcho, Rejected::Backwards, Rejected::HoldExceedsRoundTrip, Rejected::OutOfRange];

    /// A short name for counters and logs.
    pub fn reason(self) -> &'static str {
        match self {
            Rejected::NoEcho => "no_echo",
            Rejected::Backwards => "backwards",
            Rejected::HoldExceedsRoundTrip => "hold_exceeds_round_trip",
            Rejected::OutOfRange => "out_of_range",
        }
    }
}

/// How much a direction's delay rises above its smallest in the window (ns): queueing and
/// jitter, measured without any assumption about the clocks.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Variation {
    pub p50_ns: f64,
    pub p99_ns: f64,
}

/// What the window says (ns unless named otherwise).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimate {
    /// θ̂ = client clock − server clock, from the window's minimum-delay exchange. Biased by
    /// (down − up)/2 on an asymmetric path; see the module's introduction.
    pub offset_ns: f64,
    /// Half that exchange's round trip: the true offset is within this of `offset_ns`, with no
    /// assumption about the paths.
    pub offset_bound_ns: f64,
    /// The client clock's rate relative to the server's, in parts per million (positive: the
    /// client's runs fast); `None` before [`MIN_BLOCKS`] blocks.
    pub drift_ppm: Option<f64>,
    /// The median round trip over the window, holds taken out: a typical one, which a few
    /// exchanges stuck behind a descheduled thread or a burst do not move, as they would a mean.
    pub rtt_ns: f64,
    /// Client → server, assuming a symmetric path (`rtt_ns / 2`): only the sum is observable.
    pub up_ns: f64,
    /// Server → client, assuming a symmetric path (`rtt_ns / 2`).
    pub down_ns: f64,
    /// RFC 3550's interarrival jitter of each direction: the smoothed |change| of its transit
    /// from one packet to the next.
    pub up_jitter_ns: f64,
    pub down_jitter_ns: f64,
    pub up_variation: Variation,
    pub down_variation: Variation,
    /// Exchanges in the window.
    pub exchanges: usize,
}

/// As people read it, in ms to the µs: what the server logs and the client prints.
impl std::fmt::Display for Estimate {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let ms = |ns: f64| ns / 1e6;
        write!(f, "offset {:+.3} ms ± {:.3}", ms(self.offset_ns), ms(self.offset_bound_ns))?;
        match self.drift_ppm {
            Some(d) => write!(f, ", drift {d:+.1} ppm")?,
            None => write!(f, ", drift not yet known")?,
        }
        write!(
            f,
            ", one way {:.3} ms each (symmetric estimate), jitter up {:.3} down {:.3} ms, delay variation p99 up {:.3} down {:.3} ms",
            ms(self.up_ns),
            ms(self.up_jitter_ns),
            ms(self.down_jitter_ns),
            ms(self.up_variation.p99_ns),
            ms(self.down_variation.p99_ns)
        )
    }
}

/// One accepted exchange, as the window keeps it.
#[derive(Clone, Copy, Debug, Default)]
struct Transits {
    up_raw: i64,
    down_raw: i64,
}

impl Transits {
    fn rtt(self) -> i64 {
        self.up_raw + self.down_raw
    }

    /// 2θ̂, kept whole: θ̂ itself may be a half nanosecond.
    fn two_offset(self) -> i64 {
        self.down_raw - self.up_raw
    }
}

/// A drift block's representative: its minimum-δ exchange, at the middle of its round trip.
#[derive(Clone, Copy, Debug, Default)]
struct Point {
    at_ns: u64,
    rtt: i64,
    two_offset: i64,
}

/// RFC 3550 §6.4.1's jitter of one direction. A repeated send time is the same packet echoed
/// again (the other side had nothing newer): it is not a new transit and must not count as
/// zero change.
#[derive(Clone, Copy, Debug, Default)]
struct Jitter {
    last: Option<(u64, i64)>,
    value: f64,
}

impl Jitter {
    fn add(&mut self, sent: u64, transit: i64) {
        match self.last {
            Some((s, _)) if s == sent => return,
            Some((_, before)) => self.value += ((transit - before).abs() as f64 - self.value) / 16.0,
            None => {}
        }
        self.last = Some((sent, transit));
    }
}

/// The offset, drift and delays of one client–server pair, from one side's quads.
#[derive(Clone, Debug)]
pub struct ClockEstimator {
    side: Side,
    window: [Transits; WINDOW],
    /// Where the next exchange goes, and how many the window holds.
    next: usize,
    len: usize,
    block_start: Option<u64>,
    block_best: Option<Point>,
    blocks: [Point; BLOCKS],
    blocks_next: usize,
    blocks_len: usize,
    up_jitter: Jitter,
    down_jitter: Jitter,
    accepted: u64,
    rejected: [u64; Rejected::ALL.len()],
}

impl ClockEstimator {
    pub fn new(side: Side) -> Self {
        Self {
            side,
            window: [Transits::default(); WINDOW],
            next: 0,
            len: 0,
            block_start: None,
            block_best: None,
            blocks: [Point::default(); BLOCKS],
            blocks_next: 0,
            blocks_len: 0,
            up_jitter: Jitter::default(),
            down_jitter: Jitter::default(),
            accepted: 0,
            rejected: [0; Rejected::ALL.len()],
        }
    }

    pub fn side(&self) -> Side {
        self.side
    }

    /// Takes one exchange, or refuses it (and counts why).
    pub fn feed(&mut self, q: Quad) -> Result<(), Rejected> {
        let r = self.take(q);
        if let Err(why) = r {
            self.rejected[why as usize] += 1;
        }
        r
    }

    /// As [`feed`](Self::feed), for the server's quads: the master sample says when it was sent
    /// (t₃) and how long the client had held the echoed sample, t₂ = t₃ − hold.
    pub fn feed_held(&mut self, t1: u64, t3: u64, hold: u64, t4: u64) -> Result<(), Rejected> {
        match t3.checked_sub(hold) {
            Some(t2) => self.feed(Quad { t1, t2, t3, t4 }),
            // Echoed before the client's clock started: no exchange did that.
            None if t1 != 0 => {
                self.rejected[Rejected::Backwards as usize] += 1;
                Err(Rejected::Backwards)
            }
            None => self.feed(Quad { t1, t2: 0, t3, t4 }),
        }
    }

    fn take(&mut self, q: Quad) -> Result<(), Rejected> {
        if q.t1 == 0 {
            return Err(Rejected::NoEcho);
        }
        if q.t4 < q.t1 || q.t3 < q.t2 {
            return Err(Rejected::Backwards);
        }
        if q.t3 - q.t2 > q.t4 - q.t1 {
            return Err(Rejected::HoldExceedsRoundTrip);
        }
        let out = q.t2 as i128 - q.t1 as i128;
        let back = q.t4 as i128 - q.t3 as i128;
        if out.abs() > MAX_TRANSIT || back.abs() > MAX_TRANSIT {
            return Err(Rejected::OutOfRange);
        }
        let (out, back) = (out as i64, back as i64);
        let t = match self.side {
            Side::Server => Transits { up_raw: back, down_raw: out },
            Side::Client => Transits { up_raw: out, down_raw: back },
        };
        let (up_sent, down_sent) = match self.side {
            Side::Server => (q.t3, q.t1),
            Side::Client => (q.t1, q.t3),
        };
        self.up_jitter.add(up_sent, t.up_raw);
        self.down_jitter.add(down_sent, t.down_raw);
        self.window[self.next] = t;
        self.next = (self.next + 1) % WINDOW;
        self.len = (self.len + 1).min(WINDOW);
        self.block(q.t1 + (q.t4 - q.t1) / 2, t);
        self.accepted += 1;
        Ok(())
    }

    /// Keeps the block's minimum-δ exchange; a block [`BLOCK_NS`] long is closed into the
    /// drift history.
    fn block(&mut self, at_ns: u64, t: Transits) {
        let start = *self.block_start.get_or_insert(at_ns);
        if at_ns.saturating_sub(start) >= BLOCK_NS {
            if let Some(best) = self.block_best.take() {
                self.blocks[self.blocks_next] = best;
                self.blocks_next = (self.blocks_next + 1) % BLOCKS;
                self.blocks_len = (self.blocks_len + 1).min(BLOCKS);
            }
            self.block_start = Some(at_ns);
        }
        let p = Point { at_ns, rtt: t.rtt(), two_offset: t.two_offset() };
        if self.block_best.is_none_or(|b| p.rtt <= b.rtt) {
            self.block_best = Some(p);
        }
    }

    /// Exchanges taken so far.
    pub fn accepted(&self) -> u64 {
        self.accepted
    }

    /// Quads refused so far, for every reason.
    pub fn rejected(&self) -> u64 {
        self.rejected.iter().sum()
    }

    /// Quads refused so far for `why`.
    pub fn rejected_for(&self, why: Rejected) -> u64 {
        self.rejected[why as usize]
    }

    /// What the window says; `None` before the first exchange.
    pub fn estimate(&self) -> Option<Estimate> {
        let w = &self.window[..self.len];
        // The newest of equally fast exchanges: the offset follows the drift.
        let best = (0..self.len).map(|age| w[(self.next + WINDOW - 1 - age) % WINDOW]).min_by_key(|t| t.rtt())?;
        let rtt_ns = median(w, Transits::rtt);
        Some(Estimate {
            offset_ns: best.two_offset() as f64 / 2.0,
            offset_bound_ns: best.rtt() as f64 / 2.0,
            drift_ppm: self.drift_ppm(),
            rtt_ns,
            up_ns: rtt_ns / 2.0,
            down_ns: rtt_ns / 2.0,
            up_jitter_ns: self.up_jitter.value,
            down_jitter_ns: self.down_jitter.value,
            up_variation: variation(w, |t| t.up_raw),
            down_variation: variation(w, |t| t.down_raw),
            exchanges: w.len(),
        })
    }

    /// The least-squares slope of θ̂ against the measuring side's clock over the closed blocks.
    /// Over a few ppm the two time axes differ by parts in 10¹¹: either serves.
    fn drift_ppm(&self) -> Option<f64> {
        if self.blocks_len < MIN_BLOCKS {
            return None;
        }
        let points = &self.blocks[..self.blocks_len];
        // Relative to one point: absolute nanoseconds would lose their last digits in an f64.
        let origin = points[0];
        let xy = |p: &Point| {
            ((p.at_ns as i128 - origin.at_ns as i128) as f64 * 1e-9, (p.two_offset - origin.two_offset) as f64 / 2.0)
        };
        let n = points.len() as f64;
        let (sx, sy) = points.iter().map(xy).fold((0.0, 0.0), |(a, b), (x, y)| (a + x, b + y));
        let (mx, my) = (sx / n, sy / n);
        let (sxy, sxx) =
            points.iter().map(xy).fold((0.0, 0.0), |(a, b), (x, y)| (a + (x - mx) * (y - my), b + (x - mx) * (x - mx)));
        // ns of offset per s of time is 10⁻⁹ per 10⁻⁶: a thousandth of a ppm.
        (sxx > 0.0).then(|| sxy / sxx * 1e-3)
    }
}

/// One figure of every exchange in the window, sorted, on the stack.
fn sorted(w: &[Transits], figure: impl Fn(Transits) -> i64) -> ([i64; WINDOW], usize) {
    let mut v = [0i64; WINDOW];
    for (slot, &t) in v.iter_mut().zip(w) {
        *slot = figure(t);
    }
    v[..w.len()].sort_unstable();
    (v, w.len())
}

/// The nearest-rank q-quantile of sorted values (at least one).
fn quantile(v: &[i64], q: f64) -> i64 {
    v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1]
}

fn median(w: &[Transits], figure: impl Fn(Transits) -> i64) -> f64 {
    let (v, n) = sorted(w, figure);
    quantile(&v[..n], 0.5) as f64
}

/// The quantiles of a direction's transits above their window minimum.
fn variation(w: &[Transits], transit: impl Fn(Transits) -> i64) -> Variation {
    let (v, n) = sorted(w, transit);
    let v = &v[..n];
    let above = |q: f64| (quantile(v, q) - v[0]) as f64;
    Variation { p50_ns: above(0.5), p99_ns: above(0.99) }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: i64 = 1_000_000;

    /// SplitMix64: a seeded source of jitter, the same on every run.
    struct Rng(u64);

    impl Rng {
        fn next(&mut self) -> u64 {
            self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            z ^ (z >> 31)
        }

        /// Uniform in [−a, a] (ns).
        fn jitter(&mut self, a: i64) -> i64 {
            (self.next() % (2 * a as u64 + 1)) as i64 - a
        }
    }

    /// The client's clock at true time `t` (the server's clock is the true time): 3.7 s ahead
    /// and 50 ppm fast.
    fn client_clock(t: u64) -> u64 {
        t + 3_700_000_000 + t / 20_000
    }

    fn true_offset_ns(t: u64) -> f64 {
        client_clock(t) as f64 - t as f64
    }

    /// A path between the two clocks: each direction's mean delay and its uniform jitter.
    struct Path {
        rng: Rng,
        up: i64,
        down: i64,
        jitter: i64,
    }

    impl Path {
        fn delay(&mut self, mean: i64) -> u64 {
            (mean + self.rng.jitter(self.jitter)) as u64
        }

        /// One exchange started at true time `t`, as `side` measures it; the other side holds
        /// the request up to a millisecond.
        fn exchange(&mut self, side: Side, t: u64, e: &mut ClockEstimator) {
            let hold = self.rng.next() % 1_000_000;
            match side {
                Side::Server => {
                    let arrives = t + self.delay(self.down);
                    let (t2, t3) = (client_clock(arrives), client_clock(arrives + hold));
                    let t4 = arrives + hold + self.delay(self.up);
                    e.feed_held(t, t3, t3 - t2, t4).unwrap();
                }
                Side::Client => {
                    let arrives = t + self.delay(self.up);
                    let t4 = client_clock(arrives + hold + self.delay(self.down));
                    e.feed(Quad { t1: client_clock(t), t2: arrives, t3: arrives + hold, t4 }).unwrap();
                }
            }
        }
    }

    /// Runs `n` exchanges a millisecond apart from true time `start`; returns the time after.
    fn run(path: &mut Path, side: Side, e: &mut ClockEstimator, start: u64, n: u64) -> u64 {
        for k in 0..n {
            path.exchange(side, start + k * 1_000_000, e);
        }
        start + n * 1_000_000
    }

    fn asymmetric(seed: u64) -> Path {
        Path { rng: Rng(seed), up: 30 * MS, down: 10 * MS, jitter: 5 * MS }
    }

    /// 30 ms up, 10 ms down, ±5 ms each, a client clock 3.7 s ahead and 50 ppm fast, seen from
    /// either end for 70 s at 1 kHz. The offset is off by the asymmetry's (up − down)/2 = 10 ms
    /// — the bias no quad can reveal — and otherwise within a millisecond; the true offset is
    /// inside the stated bound; the drift is within 5 ppm; the round trip within 1 ms of 40 ms,
    /// split evenly (the stated assumption). The variation is the jitter's: RFC 3550's J tends
    /// to E|Δ| = 2a/3 for uniform ±a jitter, and the rise above the window's minimum has a
    /// median near a and a 99th percentile near 2a.
    #[test]
    fn an_offset_drifting_clock_over_an_asymmetric_jittery_path() {
        for side in [Side::Server, Side::Client] {
            for seed in [1, 2, 3] {
                let mut e = ClockEstimator::new(side);
                let end = run(&mut asymmetric(seed), side, &mut e, 5_000_000_000, 70_000);
                let est = e.estimate().unwrap();
                let truth = true_offset_ns(end);
                let bias = -10.0 * MS as f64;
                let error = est.offset_ns - truth;
                assert!((error - bias).abs() < 1.0 * MS as f64, "{side:?} seed {seed}: offset off by {error} ns");
                assert!(error.abs() <= (30 - 10) as f64 / 2.0 * MS as f64 + 1.0 * MS as f64);
                assert!(error.abs() <= est.offset_bound_ns, "{side:?}: {error} outside ±{}", est.offset_bound_ns);
                let drift = est.drift_ppm.unwrap();
                assert!((drift - 50.0).abs() < 5.0, "{side:?} seed {seed}: drift {drift} ppm");
                assert!((est.rtt_ns - 40.0 * MS as f64).abs() < 1.0 * MS as f64, "rtt {}", est.rtt_ns);
                assert_eq!((est.up_ns, est.down_ns), (est.rtt_ns / 2.0, est.rtt_ns / 2.0));
                assert_eq!(est.exchanges, WINDOW);
                let expected_j = 2.0 * 5.0 * MS as f64 / 3.0;
                for (name, j, v) in
                    [("up", est.up_jitter_ns, est.up_variation), ("down", est.down_jitter_ns, est.down_variation)]
                {
                    assert!((j / expected_j - 1.0).abs() < 0.3, "{side:?} seed {seed}: {name} jitter {j} ns");
                    assert!((v.p50_ns / (5.0 * MS as f64) - 1.0).abs() < 0.3, "{name} p50 {}", v.p50_ns);
                    assert!((v.p99_ns / (10.0 * MS as f64) - 1.0).abs() < 0.3, "{name} p99 {}", v.p99_ns);
                }
                assert_eq!((e.accepted(), e.rejected()), (70_000, 0));
            }
        }
    }

    /// The up delay jumps from 30 to 130 ms: the up direction's jitter and variation show it,
    /// the down direction's do not. Once the window holds only the new path, the variation is
    /// the jitter's again, and the extra 100 ms shows where it can: in the round trip, split
    /// evenly by the symmetric estimates, and as 50 ms more offset bias.
    #[test]
    fn a_jump_in_the_up_delay_is_seen_in_the_up_variation_only() {
        for side in [Side::Server, Side::Client] {
            let mut path = asymmetric(7);
            let mut e = ClockEstimator::new(side);
            let t = run(&mut path, side, &mut e, 1_000_000_000, 5_000);
            let before = e.estimate().unwrap();
            path.up = 130 * MS;
            let t = run(&mut path, side, &mut e, t, 1);
            let just = e.estimate().unwrap();
            assert!(just.up_jitter_ns > before.up_jitter_ns + 5.0 * MS as f64, "{:?}", just);
            assert!((just.down_jitter_ns - before.down_jitter_ns).abs() < 1.0 * MS as f64, "{:?}", just);
            let t = run(&mut path, side, &mut e, t, 99);
            let after = e.estimate().unwrap();
            assert!(after.up_variation.p99_ns > 95.0 * MS as f64, "{side:?}: {:?}", after.up_variation);
            assert!(after.down_variation.p99_ns < 12.0 * MS as f64, "{side:?}: {:?}", after.down_variation);
            let t = run(&mut path, side, &mut e, t, WINDOW as u64);
            let settled = e.estimate().unwrap();
            assert!(settled.up_variation.p99_ns < 12.0 * MS as f64, "{:?}", settled.up_variation);
            assert!((settled.rtt_ns - 140.0 * MS as f64).abs() < 1.0 * MS as f64);
            assert_eq!(settled.up_ns, settled.down_ns);
            let error = settled.offset_ns - true_offset_ns(t);
            assert!((error + 60.0 * MS as f64).abs() < 1.0 * MS as f64, "offset off by {error} ns");
            assert!(error.abs() <= settled.offset_bound_ns);
        }
    }

    /// Quads no exchange can produce are refused, counted by reason, and change nothing.
    #[test]
    fn impossible_quads_are_refused_and_counted() {
        let mut e = ClockEstimator::new(Side::Server);
        let bad = [
            (Quad { t1: 0, t2: 5, t3: 6, t4: 10 }, Rejected::NoEcho),
            (Quad { t1: 100, t2: 5, t3: 6, t4: 99 }, Rejected::Backwards),
            (Quad { t1: 100, t2: 7, t3: 6, t4: 200 }, Rejected::Backwards),
            (Quad { t1: 100, t2: 5, t3: 106, t4: 200 }, Rejected::HoldExceedsRoundTrip),
            (Quad { t1: 1, t2: u64::MAX - 10, t3: u64::MAX - 9, t4: 3 }, Rejected::OutOfRange),
        ];
        for (q, why) in bad {
            assert_eq!(e.feed(q), Err(why), "{q:?}");
        }
        assert_eq!(e.feed_held(100, 50, 60, 200), Err(Rejected::Backwards), "held longer than the clock has run");
        assert_eq!(e.feed_held(0, 50, 0, 200), Err(Rejected::NoEcho));
        assert_eq!(e.estimate(), None);
        assert_eq!((e.accepted(), e.rejected()), (0, 7));
        assert_eq!(e.rejected_for(Rejected::Backwards), 3);
        assert_eq!(e.rejected_for(Rejected::NoEcho), 2);
        assert_eq!(e.rejected_for(Rejected::HoldExceedsRoundTrip), 1);
        assert_eq!(e.rejected_for(Rejected::OutOfRange), 1);
        // The hold may take the whole round trip (an instantaneous path), no more.
        assert_eq!(e.feed(Quad { t1: 100, t2: 5, t3: 105, t4: 200 }), Ok(()));
        let est = e.estimate().unwrap();
        assert_eq!((est.rtt_ns, est.offset_bound_ns), (0.0, 0.0));
        // down_raw = 5 − 100, up_raw = 200 − 105: θ̂ = (−95 − 95)/2.
        assert_eq!(est.offset_ns, -95.0);
        assert_eq!(est.drift_ppm, None);
        assert_eq!(
            est.to_string(),
            "offset -0.000 ms ± 0.000, drift not yet known, one way 0.000 ms each (symmetric estimate), \
             jitter up 0.000 down 0.000 ms, delay variation p99 up 0.000 down 0.000 ms"
        );
    }

    /// A server sample echoed by several master samples (the client sent faster than the
    /// server's samples came) is one downward transit, not several with no change.
    #[test]
    fn a_repeated_echo_is_one_packet_for_the_jitter() {
        let mut once = ClockEstimator::new(Side::Server);
        let mut repeated = ClockEstimator::new(Side::Server);
        let mut rng = Rng(11);
        for k in 1..=2_000u64 {
            let t1 = k * 1_000_000;
            let t2 = t1 + 10_000_000 + rng.next() % 4_000_000;
            let t4 = t1 + 40_000_000;
            once.feed_held(t1, t2 + 100, 100, t4).unwrap();
            for copy in 0..3 {
                repeated.feed_held(t1, t2 + 100 + copy, 100 + copy, t4 + copy).unwrap();
            }
        }
        let (a, b) = (once.estimate().unwrap(), repeated.estimate().unwrap());
        assert!((a.down_jitter_ns - b.down_jitter_ns).abs() < 0.05 * a.down_jitter_ns, "{a:?}\n{b:?}");
        assert!(a.down_jitter_ns > 1_000_000.0, "{a:?}");
    }
}
