//! Phase lock: the master sends each sample to arrive a margin before the server's servo tick
//! reads it, so that the force it gets back was computed from the sample it has just sent.
//!
//! Without it a master ticks at the server's rate but at an arbitrary phase: a sample waits in
//! the server for up to a whole period (half of one on average), and the force that comes back
//! is that much older than the operator's hand. With it, the wait is the margin.
//!
//! The server says in every server sample how long the master sample it answers waited for its
//! tick (`wait_ns`, both ends of the wait on the server's clock), so the lock needs no clock
//! synchronisation: [`PhaseLock`] steers the master's send times until that wait is the
//! margin. A wait is a position within the server's period, so the error is taken modulo the
//! period: a sample that just missed a tick (it waited almost a period) reads as slightly
//! late, and the master sends earlier. The lock follows the two clocks' drift as it comes.
//!
//! When the waits spread more than the margin (a link with jitter, a starved host: more than a
//! tenth of the samples would arrive after the tick that should take them, and wait a whole
//! period), a margin before the tick is the worst place to aim: the lock lets go of it and aims
//! the samples at the middle of the period instead, as far from the tick's edge as a period
//! allows, until the spread is back under half the margin. [`PhaseLock`] is pure: waits in,
//! shifts out.

/// Waits over which the spread is judged.
const WINDOW: usize = 64;
/// Waits per correction: each correction is the median of the waits that followed the last
/// one, so a shift is judged only by samples sent after it.
const STEP_EVERY: usize = 16;
/// Fraction of the median error corrected per step.
const GAIN: f64 = 0.5;

/// What the lock is doing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LockState {
    /// Steering toward the margin.
    Acquiring,
    /// The median wait within a quarter of the margin from it.
    Locked,
    /// Let go of the margin: the waits spread (median to p10) by this much, more than the
    /// margin; the samples are aimed at the middle of the period.
    Released { spread_ns: i64 },
}

impl std::fmt::Display for LockState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LockState::Acquiring => f.write_str("acquiring"),
            LockState::Locked => f.write_str("locked"),
            LockState::Released { spread_ns } => {
                write!(
                    f,
                    "released (waits spread {:.0} µs, over the margin: aimed mid-period)",
                    *spread_ns as f64 / 1e3
                )
            }
        }
    }
}

/// Steers a master's send phase so that its samples wait `margin_ns` in the server.
#[derive(Clone, Debug)]
pub struct PhaseLock {
    period_ns: i64,
    margin_ns: i64,
    /// The last waits' errors (wait − target, wrapped into ±period/2), a ring.
    errors: [i64; WINDOW],
    next: usize,
    /// The errors less the median of their step: the jitter, without the lock's own steering.
    residuals: [i64; WINDOW],
    res_len: usize,
    res_next: usize,
    since_step: usize,
    shift_ns: i64,
    state: LockState,
    /// Corrections made, and their total (ns), for the report.
    pub steps: u64,
    pub shifted_ns: i64,
}

impl PhaseLock {
    /// A lock for a server ticking every `period_ns`, aiming at waits of `margin_ns` (clamped into
    /// the period).
    pub fn new(period_ns: u64, margin_ns: u64) -> Self {
        let period_ns = period_ns.max(1) as i64;
        Self {
            period_ns,
            margin_ns: (margin_ns as i64).clamp(0, period_ns - 1),
            errors: [0; WINDOW],
            next: 0,
            residuals: [0; WINDOW],
            res_len: 0,
            res_next: 0,
            since_step: 0,
            shift_ns: 0,
            state: LockState::Acquiring,
            steps: 0,
            shifted_ns: 0,
        }
    }

    pub fn state(&self) -> LockState {
        self.state
    }

    /// `e` wrapped into [−period/2, period/2).
    fn wrap(&self, e: i64) -> i64 {
        (e + self.period_ns / 2).rem_euclid(self.period_ns) - self.period_ns / 2
    }

    /// The wait aimed at: the margin, or mid-period once released.
    fn target(&self) -> i64 {
        match self.state {
            LockState::Released { .. } => self.period_ns / 2,
            _ => self.margin_ns,
        }
    }

    /// One server sample's `wait_ns` for a master sample not seen before.
    pub fn observe(&mut self, wait_ns: i64) {
        self.errors[self.next] = self.wrap(wait_ns - self.target());
        self.next = (self.next + 1) % WINDOW;
        self.since_step += 1;
        if self.since_step < STEP_EVERY {
            return;
        }
        let n = self.since_step.min(WINDOW);
        let recent = self.recent_median(n);
        for i in 0..n {
            let e = self.errors[(self.next + WINDOW - 1 - i) % WINDOW];
            self.residuals[self.res_next] = self.wrap(e - recent);
            self.res_next = (self.res_next + 1) % WINDOW;
            self.res_len = (self.res_len + 1).min(WINDOW);
        }
        self.since_step = 0;
        let (spread, target) = (self.spread(), self.target());
        let released = matches!(self.state, LockState::Released { .. });
        let release =
            if released { spread * 2 > self.margin_ns } else { spread > self.margin_ns && self.res_len == WINDOW };
        let next = if release { LockState::Released { spread_ns: spread } } else { LockState::Acquiring };
        self.state = next;
        // The recent errors, against the target of the state it is now in.
        let error = self.wrap(recent + target - self.target());
        // Never more than a quarter period at once: one tick of the master moves, not skips.
        let step = ((error as f64 * GAIN) as i64).clamp(-self.period_ns / 4, self.period_ns / 4);
        self.shift_ns += step;
        self.steps += 1;
        self.shifted_ns += step;
        if !release && error.abs() * 4 <= self.margin_ns.max(1) {
            self.state = LockState::Locked;
        }
    }

    /// How much later (ns; negative: earlier) the master's next send should be than its last
    /// period alone would put it; taken once.
    pub fn take_shift(&mut self) -> i64 {
        std::mem::take(&mut self.shift_ns)
    }

    /// The median of the last `n` errors.
    fn recent_median(&self, n: usize) -> i64 {
        let mut v = [0i64; WINDOW];
        for (i, slot) in v.iter_mut().take(n).enumerate() {
            *slot = self.errors[(self.next + WINDOW - 1 - i) % WINDOW];
        }
        let v = &mut v[..n];
        v.sort_unstable();
        v[n / 2]
    }

    /// How much later than the median of their step the latest tenth of the window's samples
    /// arrived: the median residual minus its tenth percentile (a late sample waits less). Over the margin, more
    /// than a tenth of the samples aimed at the margin would miss their tick.
    fn spread(&self) -> i64 {
        let mut v = self.residuals;
        let v = &mut v[..self.res_len];
        v.sort_unstable();
        let at = |q: f64| v[((q * (v.len() - 1) as f64).round() as usize).min(v.len() - 1)];
        at(0.5) - at(0.1)
    }
}

/// The margin a phase-locked master aims its samples at, unless told: 150 µs before the server's
/// tick reads them (at most a quarter of the period). It must cover the jitter of the uplink,
/// of the master's own wake-ups and of the server's receive thread; what it costs is itself,
/// once, in the round trip.
pub const DEFAULT_MARGIN: std::time::Duration = std::time::Duration::from_micros(150);

/// A master's tick deadlines: one period apart from its start, moved by its phase lock's
/// shifts (without a lock, the plain periodic schedule).
#[derive(Clone, Debug)]
pub struct Pacer {
    start: std::time::Instant,
    period_s: f64,
    /// The sum of the lock's shifts so far (ns).
    offset_ns: i64,
    lock: Option<PhaseLock>,
}

impl Pacer {
    /// Ticks at `rate_hz` from now, phase-locked to `margin` before the server's ticks if given
    /// (clamped to a quarter of the period).
    pub fn new(rate_hz: f64, margin: Option<std::time::Duration>) -> Self {
        let period_ns = (1e9 / rate_hz).round() as u64;
        let lock = margin.map(|m| PhaseLock::new(period_ns, (m.as_nanos() as u64).min(period_ns / 4)));
        Self { start: std::time::Instant::now(), period_s: 1.0 / rate_hz, offset_ns: 0, lock }
    }

    /// The end of tick `k` (when tick k + 1 starts and sends).
    pub fn deadline(&mut self, k: u64) -> std::time::Instant {
        if let Some(l) = &mut self.lock {
            self.offset_ns += l.take_shift();
        }
        let nominal = std::time::Duration::from_secs_f64((k + 1) as f64 * self.period_s);
        let shift = std::time::Duration::from_nanos(self.offset_ns.unsigned_abs());
        if self.offset_ns >= 0 {
            self.start + nominal + shift
        } else {
            self.start + nominal.saturating_sub(shift)
        }
    }

    /// A server sample's `wait_ns`, for a master sample it answers first.
    pub fn observe(&mut self, wait_ns: i32) {
        if let Some(l) = &mut self.lock {
            l.observe(i64::from(wait_ns));
        }
    }

    pub fn lock(&self) -> Option<&PhaseLock> {
        self.lock.as_ref()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A server ticking every `period` from `phase` (ns, its clock), a master sending every
    /// `period · (1 + drift)` from 0 with the lock's shifts, a one-way delay of `up` plus
    /// `jitter(k)`: the waits the master is told, and its lock.
    fn run(
        period: i64,
        phase: i64,
        drift: f64,
        up: i64,
        jitter: impl Fn(u64) -> i64,
        n: u64,
        margin: u64,
    ) -> (Vec<i64>, PhaseLock) {
        let mut lock = PhaseLock::new(period as u64, margin);
        let mut send = 0.0f64;
        let mut waits = Vec::new();
        for k in 0..n {
            let arrive = send as i64 + up + jitter(k);
            // The first tick at or after the arrival reads it.
            let tick = phase + (arrive - phase + period - 1).div_euclid(period) * period;
            let wait = tick - arrive;
            waits.push(wait);
            lock.observe(wait);
            send += period as f64 * (1.0 + drift) + lock.take_shift() as f64;
        }
        (waits, lock)
    }

    fn median(v: &[i64]) -> i64 {
        let mut v = v.to_vec();
        v.sort_unstable();
        v[v.len() / 2]
    }

    #[test]
    fn the_wait_converges_to_the_margin_from_any_phase() {
        for phase in [0, 130_000, 499_000, 501_000, 870_000, 999_000] {
            let (waits, lock) = run(1_000_000, phase, 0.0, 25_000, |_| 0, 400, 100_000);
            let tail = &waits[300..];
            assert!(tail.iter().all(|w| (w - 100_000).abs() <= 5_000), "phase {phase}: tail waits {:?}", &tail[..8]);
            assert_eq!(lock.state(), LockState::Locked, "phase {phase}");
        }
    }

    #[test]
    fn a_sample_that_just_missed_its_tick_makes_the_master_send_earlier() {
        // It arrived 1 µs after the tick: it waits 999 µs, which is 99 µs too late, not 899 µs
        // too early.
        let mut lock = PhaseLock::new(1_000_000, 100_000);
        for _ in 0..STEP_EVERY {
            lock.observe(999_000);
        }
        let shift = lock.take_shift();
        assert_eq!(shift, (-101_000.0 * GAIN) as i64, "a step toward 101 µs earlier");
    }

    #[test]
    fn the_lock_follows_clock_drift() {
        // 50 ppm: the master's period is 50 ns longer; over 20 s it would slip a whole millisecond.
        let (waits, lock) = run(1_000_000, 400_000, 50e-6, 30_000, |_| 0, 20_000, 100_000);
        let tail = &waits[19_000..];
        assert!(tail.iter().all(|w| (w - 100_000).abs() <= 5_000), "tail waits drift: {:?}", &tail[..8]);
        assert_eq!(lock.state(), LockState::Locked);
    }

    #[test]
    fn jitter_under_the_margin_keeps_the_lock_and_misses_few_ticks() {
        // ±30 µs around a 100 µs margin: no sample should miss its tick once locked.
        let jitter = |k: u64| ((k * 7919) % 61) as i64 * 1_000 - 30_000;
        let (waits, lock) = run(1_000_000, 700_000, 0.0, 40_000, jitter, 2_000, 100_000);
        let tail = &waits[1_000..];
        let missed = tail.iter().filter(|&&w| w > 500_000).count();
        assert_eq!(missed, 0, "samples that missed their tick");
        assert!((median(tail) - 100_000).abs() <= 10_000, "median wait {}", median(tail));
        assert_ne!(lock.state(), LockState::Acquiring);
        assert!(!matches!(lock.state(), LockState::Released { .. }));
    }

    #[test]
    fn jitter_over_the_margin_releases_the_lock_to_the_middle_of_the_period() {
        // ±300 µs against a 100 µs margin: aimed at the margin, a third of the samples would
        // miss their tick; aimed mid-period, none.
        let jitter = |k: u64| ((k * 7919) % 601) as i64 * 1_000 - 300_000;
        let (waits, lock) = run(1_000_000, 300_000, 0.0, 40_000, jitter, 4_000, 100_000);
        match lock.state() {
            LockState::Released { spread_ns } => assert!(spread_ns > 100_000, "spread {spread_ns}"),
            other => panic!("still aiming at the margin: {other:?}"),
        }
        let tail = &waits[3_000..];
        assert!((median(tail) - 500_000).abs() <= 60_000, "median wait {}", median(tail));
        let missed = tail.iter().filter(|&&w| w > 950_000).count();
        assert_eq!(missed, 0, "samples that missed their tick once released");
    }

    #[test]
    fn a_released_lock_resumes_when_the_jitter_falls() {
        let mut lock = PhaseLock::new(1_000_000, 100_000);
        for k in 0..WINDOW as u64 * 2 {
            lock.observe(((k * 7919) % 801) as i64 * 1_000);
        }
        assert!(matches!(lock.state(), LockState::Released { .. }));
        // The jitter gone: a steady wait, wherever it is.
        for _ in 0..WINDOW * 2 {
            lock.observe(500_000);
        }
        assert_ne!(lock.state(), LockState::Released { spread_ns: 0 });
        assert!(!matches!(lock.state(), LockState::Released { .. }), "{:?}", lock.state());
    }
}
