//! An impairment proxy: a UDP relay that delays, jitters, drops, duplicates and reorders
//! datagrams, each direction with its own settings and its own random stream, reproducibly
//! (seeded). Tests start one in-process; `teleop-client proxy` runs one in front of a server.
//!
//! The decisions are a pure core — [`Link::fate`] draws what happens to one datagram, and
//! [`Relay`] queues and releases datagrams against a clock it is given — and [`Proxy`] is the
//! shell: one socket and one thread.

use std::cmp::Ordering as CmpOrdering;
use std::collections::BinaryHeap;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The largest datagram relayed; larger ones are discarded and counted. The protocol's largest
/// is a server sample (424 bytes).
pub const MAX_DATAGRAM: usize = 2048;

/// Datagrams held at once unless configured otherwise, both directions together.
pub const MAX_IN_FLIGHT: usize = 65_536;

/// The longest delay, jitter or reordering hold the proxy accepts (ms).
pub const MAX_MS: f64 = 10_000.0;

/// A duplicate leaves a little after its original (each still draws its own jitter), as one a
/// retransmitting hop makes would.
const DUPLICATE_LAG_MS: f64 = 0.3;

/// What the link does to each datagram in one direction (probabilities in [0, 1], times in ms).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Impairment {
    pub delay_ms: f64,
    /// Uniform jitter ±jitter_ms around the delay. It may exceed the delay: a delay drawn below
    /// zero is taken as zero.
    pub jitter_ms: f64,
    pub loss: f64,
    pub duplicate: f64,
    /// Probability that a datagram is held back an extra `reorder_ms`, arriving after later ones.
    pub reorder: f64,
    pub reorder_ms: f64,
}

impl Impairment {
    /// Why these settings cannot be applied, naming the field; `None` when they can.
    pub fn invalid(&self) -> Option<String> {
        let times = [("delay_ms", self.delay_ms), ("jitter_ms", self.jitter_ms), ("reorder_ms", self.reorder_ms)];
        let chances = [("loss", self.loss), ("duplicate", self.duplicate), ("reorder", self.reorder)];
        times
            .into_iter()
            .find(|(_, ms)| !(0.0..=MAX_MS).contains(ms))
            .map(|(name, ms)| format!("{name} {ms} is not in [0, {MAX_MS}] ms"))
            .or_else(|| {
                chances
                    .into_iter()
                    .find(|(_, p)| !(0.0..=1.0).contains(p))
                    .map(|(name, p)| format!("{name} {p} is not a probability in [0, 1]"))
            })
    }
}

/// The two directions of the relay.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    /// Client → server.
    Up,
    /// Server → client.
    Down,
}

/// When one copy of a datagram leaves, counted from its arrival.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Release {
    pub after_ms: f64,
    /// Held back the extra `reorder_ms`.
    pub reordered: bool,
}

/// What happens to one datagram: lost, or released once or twice.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fate {
    copies: usize,
    releases: [Release; 2],
}

impl Fate {
    /// The copies that leave (none for a lost datagram, two for a duplicated one).
    pub fn releases(&self) -> &[Release] {
        &self.releases[..self.copies]
    }

    pub fn lost(&self) -> bool {
        self.copies == 0
    }

    pub fn duplicated(&self) -> bool {
        self.copies == 2
    }
}

/// SplitMix64: reproducible, cheap, good enough for link simulation.
#[derive(Clone, Debug)]
struct Rng(u64);

fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Rng {
    /// Each direction's stream starts from the seed hashed with the direction, so the two are
    /// unrelated sequences yet both follow from the one seed.
    fn stream(seed: u64, direction: Direction) -> Self {
        let salt = match direction {
            Direction::Up => 0x7570,
            Direction::Down => 0x646f_776e,
        };
        Self(mix(seed ^ mix(salt)))
    }

    /// Uniform in [0, 1): the top 53 bits, so that `< 1.0` always holds and `< 0.0` never does.
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        (mix(self.0) >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
}

/// One direction's impairment and its random stream.
#[derive(Clone, Debug)]
pub struct Link {
    pub imp: Impairment,
    rng: Rng,
}

impl Link {
    pub fn new(imp: Impairment, seed: u64, direction: Direction) -> Self {
        Self { imp, rng: Rng::stream(seed, direction) }
    }

    /// Draws the next datagram's fate: lost with probability `loss`; otherwise duplicated with
    /// probability `duplicate`, and each copy delayed by `delay ± jitter` (at least zero) plus,
    /// with probability `reorder`, `reorder_ms`.
    pub fn fate(&mut self) -> Fate {
        let imp = self.imp;
        let mut fate = Fate { copies: 0, releases: [Release::default(); 2] };
        if self.rng.next() < imp.loss {
            return fate;
        }
        fate.copies = if self.rng.next() < imp.duplicate { 2 } else { 1 };
        for (c, release) in fate.releases[..fate.copies].iter_mut().enumerate() {
            let jittered = imp.delay_ms + imp.jitter_ms * (2.0 * self.rng.next() - 1.0);
            let mut after_ms = jittered.max(0.0) + DUPLICATE_LAG_MS * c as f64;
            let reordered = self.rng.next() < imp.reorder;
            if reordered {
                after_ms += imp.reorder_ms;
            }
            *release = Release { after_ms, reordered };
        }
        fate
    }
}

/// Counts of what the proxy did in one direction.
#[derive(Default, Debug)]
pub struct DirectionStats {
    /// Copies sent on.
    pub forwarded: AtomicU64,
    /// Datagrams lost by the link's draw.
    pub dropped: AtomicU64,
    /// Datagrams sent on twice.
    pub duplicated: AtomicU64,
    /// Copies held back to arrive after later ones.
    pub reordered: AtomicU64,
    /// Copies the proxy itself could not relay: the queue was full, the datagram was larger
    /// than [`MAX_DATAGRAM`], or sending it failed.
    pub discarded: AtomicU64,
    /// Copies waiting for their release now.
    pub in_flight: AtomicU64,
}

/// A moment's copy of [`DirectionStats`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counts {
    pub forwarded: u64,
    pub dropped: u64,
    pub duplicated: u64,
    pub reordered: u64,
    pub discarded: u64,
    pub in_flight: u64,
}

impl DirectionStats {
    pub fn counts(&self) -> Counts {
        let get = |a: &AtomicU64| a.load(Ordering::Relaxed);
        Counts {
            forwarded: get(&self.forwarded),
            dropped: get(&self.dropped),
            duplicated: get(&self.duplicated),
            reordered: get(&self.reordered),
            discarded: get(&self.discarded),
            in_flight: get(&self.in_flight),
        }
    }
}

impl std::ops::Add for Counts {
    type Output = Counts;
    fn add(self, o: Counts) -> Counts {
        Counts {
            forwarded: self.forwarded + o.forwarded,
            dropped: self.dropped + o.dropped,
            duplicated: self.duplicated + o.duplicated,
            reordered: self.reordered + o.reordered,
            discarded: self.discarded + o.discarded,
            in_flight: self.in_flight + o.in_flight,
        }
    }
}

/// Counts of what the proxy did, per direction.
#[derive(Default, Debug)]
pub struct ProxyStats {
    pub up: DirectionStats,
    pub down: DirectionStats,
}

impl ProxyStats {
    pub fn of(&self, direction: Direction) -> &DirectionStats {
        match direction {
            Direction::Up => &self.up,
            Direction::Down => &self.down,
        }
    }

    /// Both directions added up.
    pub fn total(&self) -> Counts {
        self.up.counts() + self.down.counts()
    }
}

/// Fixed-size buffers for the datagrams in flight, reused: buffers are allocated only while
/// the pool grows to its high-water mark (at most `capacity`), never per datagram after that.
struct Pool {
    bufs: Vec<Box<[u8]>>,
    free: Vec<usize>,
    capacity: usize,
}

impl Pool {
    fn new(capacity: usize) -> Self {
        Self { bufs: Vec::new(), free: Vec::new(), capacity }
    }

    fn take(&mut self) -> Option<usize> {
        if let Some(i) = self.free.pop() {
            return Some(i);
        }
        if self.bufs.len() == self.capacity {
            return None;
        }
        self.bufs.push(vec![0; MAX_DATAGRAM].into_boxed_slice());
        Some(self.bufs.len() - 1)
    }
}

/// A copy waiting for its release.
struct Held {
    at: Instant,
    /// Arrival order: copies due at the same instant leave in it.
    n: u64,
    to: SocketAddr,
    direction: Direction,
    slot: usize,
    len: usize,
}

impl PartialEq for Held {
    fn eq(&self, o: &Self) -> bool {
        (self.at, self.n) == (o.at, o.n)
    }
}

impl Eq for Held {}

impl PartialOrd for Held {
    fn partial_cmp(&self, o: &Self) -> Option<CmpOrdering> {
        Some(self.cmp(o))
    }
}

impl Ord for Held {
    // Reversed, so that the max-heap's top is the earliest release.
    fn cmp(&self, o: &Self) -> CmpOrdering {
        (o.at, o.n).cmp(&(self.at, self.n))
    }
}

/// The relay's state without its socket: what arrives is given a fate and queued, and what is
/// due is handed to a sender. The client is whoever last sent from anywhere but upstream.
pub struct Relay {
    upstream: SocketAddr,
    client: Option<SocketAddr>,
    up: Link,
    down: Link,
    pool: Pool,
    queue: BinaryHeap<Held>,
    n: u64,
    stats: Arc<ProxyStats>,
}

impl Relay {
    pub fn new(upstream: SocketAddr, up: Link, down: Link, max_in_flight: usize, stats: Arc<ProxyStats>) -> Self {
        Self { upstream, client: None, up, down, pool: Pool::new(max_in_flight), queue: BinaryHeap::new(), n: 0, stats }
    }

    /// A datagram from `from` arrived at `now`. One from upstream before any client has sent
    /// has nowhere to go and is ignored.
    pub fn arrive(&mut self, data: &[u8], from: SocketAddr, now: Instant) {
        let (direction, to) = if from == self.upstream {
            match self.client {
                Some(client) => (Direction::Down, client),
                None => return,
            }
        } else {
            self.client = Some(from);
            (Direction::Up, self.upstream)
        };
        let link = match direction {
            Direction::Up => &mut self.up,
            Direction::Down => &mut self.down,
        };
        let fate = link.fate();
        let stats = self.stats.of(direction);
        let count = |a: &AtomicU64| a.fetch_add(1, Ordering::Relaxed);
        if fate.lost() {
            count(&stats.dropped);
            return;
        }
        if fate.duplicated() {
            count(&stats.duplicated);
        }
        for release in fate.releases() {
            if release.reordered {
                count(&stats.reordered);
            }
            let slot = if data.len() <= MAX_DATAGRAM { self.pool.take() } else { None };
            let Some(slot) = slot else {
                count(&stats.discarded);
                continue;
            };
            self.pool.bufs[slot][..data.len()].copy_from_slice(data);
            self.n += 1;
            let at = now + Duration::from_secs_f64(release.after_ms * 1e-3);
            self.queue.push(Held { at, n: self.n, to, direction, slot, len: data.len() });
            count(&stats.in_flight);
        }
    }

    /// When the next copy is due, if any is waiting.
    pub fn next_release(&self) -> Option<Instant> {
        self.queue.peek().map(|h| h.at)
    }

    /// Hands every copy due by `now` to `send`, earliest first.
    pub fn release(&mut self, now: Instant, mut send: impl FnMut(&[u8], SocketAddr) -> std::io::Result<()>) {
        while self.queue.peek().is_some_and(|h| h.at <= now) {
            let h = self.queue.pop().expect("peeked");
            let stats = self.stats.of(h.direction);
            stats.in_flight.fetch_sub(1, Ordering::Relaxed);
            let sent = send(&self.pool.bufs[h.slot][..h.len], h.to);
            self.pool.free.push(h.slot);
            let counter = if sent.is_ok() { &stats.forwarded } else { &stats.discarded };
            counter.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// Where a proxy listens and relays to, what it does each way, and how much it may hold.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProxyConfig {
    /// Where clients send their datagrams (port 0: any free port).
    pub listen: SocketAddr,
    /// The server's streaming address.
    pub upstream: SocketAddr,
    /// Client → server.
    pub up: Impairment,
    /// Server → client.
    pub down: Impairment,
    /// Both directions' random streams follow from it.
    pub seed: u64,
    /// Copies held at once, both directions together; more are discarded and counted.
    pub max_in_flight: usize,
}

pub struct Proxy {
    /// Where the client should send its datagrams.
    pub addr: SocketAddr,
    pub stats: Arc<ProxyStats>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

/// How long the relay thread waits with nothing due, so that it notices it should stop.
const IDLE_WAIT: Duration = Duration::from_millis(20);

/// Datagrams read in one go before the due ones are released: a flood cannot hold releases up.
const BATCH: usize = 64;

fn loopback_like(addr: SocketAddr) -> SocketAddr {
    if addr.is_ipv4() { "127.0.0.1:0" } else { "[::1]:0" }.parse().expect("literal")
}

impl Proxy {
    /// Relays between clients and `upstream` (the server's streaming address) on loopback, `up`
    /// applied to what the client sends and `down` to what the server sends back.
    pub fn start(upstream: SocketAddr, up: Impairment, down: Impairment, seed: u64) -> std::io::Result<Self> {
        let listen = loopback_like(upstream);
        Self::with_config(ProxyConfig { listen, upstream, up, down, seed, max_in_flight: MAX_IN_FLIGHT })
    }

    /// As [`start`](Self::start), the same impairment both ways (each with its own draws).
    pub fn symmetric(upstream: SocketAddr, imp: Impairment, seed: u64) -> std::io::Result<Self> {
        Self::start(upstream, imp, imp, seed)
    }

    pub fn with_config(cfg: ProxyConfig) -> std::io::Result<Self> {
        let refuse = |why: String| std::io::Error::new(std::io::ErrorKind::InvalidInput, why);
        for (name, imp) in [("up", cfg.up), ("down", cfg.down)] {
            if let Some(why) = imp.invalid() {
                return Err(refuse(format!("{name}: {why}")));
            }
        }
        if cfg.max_in_flight == 0 {
            return Err(refuse("max_in_flight must be at least 1".into()));
        }
        if cfg.listen.is_ipv4() != cfg.upstream.is_ipv4() {
            return Err(refuse(format!("{} and {} are not of one address family", cfg.listen, cfg.upstream)));
        }
        let sock = UdpSocket::bind(cfg.listen)?;
        sock.set_nonblocking(true)?;
        // Both directions' datagrams queue in this one buffer while the thread is descheduled.
        crate::downlink::grow_receive_buffer(&sock, 1 << 22);
        let addr = sock.local_addr()?;
        let stop = Arc::new(AtomicBool::new(false));
        let stats = Arc::new(ProxyStats::default());
        let mut relay = Relay::new(
            cfg.upstream,
            Link::new(cfg.up, cfg.seed, Direction::Up),
            Link::new(cfg.down, cfg.seed, Direction::Down),
            cfg.max_in_flight,
            stats.clone(),
        );
        let stop2 = stop.clone();
        let thread = std::thread::Builder::new().name("impair-proxy".into()).spawn(move || {
            // One byte more than relayed, so that a datagram too large is seen as such.
            let mut buf = vec![0u8; MAX_DATAGRAM + 1];
            while !stop2.load(Ordering::Relaxed) {
                let wait = relay.next_release().map_or(IDLE_WAIT, |at| at.saturating_duration_since(Instant::now()));
                if !wait.is_zero() {
                    crate::downlink::wait_readable(&sock, wait.min(IDLE_WAIT));
                }
                for _ in 0..BATCH {
                    match sock.recv_from(&mut buf) {
                        Ok((len, from)) => relay.arrive(&buf[..len], from, Instant::now()),
                        Err(_) => break,
                    }
                }
                relay.release(Instant::now(), |data, to| sock.send_to(data, to).map(|_| ()));
            }
        })?;
        Ok(Self { addr, stats, stop, thread: Some(thread) })
    }
}

impl Drop for Proxy {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DRAWS: usize = 10_000;

    fn fates(imp: Impairment, seed: u64, direction: Direction) -> Vec<Fate> {
        let mut link = Link::new(imp, seed, direction);
        (0..DRAWS).map(|_| link.fate()).collect()
    }

    fn delays(fates: &[Fate]) -> Vec<f64> {
        fates.iter().flat_map(|f| f.releases().iter().map(|r| r.after_ms)).collect()
    }

    #[test]
    fn delays_stay_within_delay_plus_or_minus_jitter_and_cover_it() {
        let d =
            delays(&fates(Impairment { delay_ms: 50.0, jitter_ms: 10.0, ..Impairment::default() }, 3, Direction::Up));
        assert_eq!(d.len(), DRAWS);
        let (lo, hi) = d.iter().fold((f64::MAX, f64::MIN), |(lo, hi), &x| (lo.min(x), hi.max(x)));
        assert!((40.0..40.1).contains(&lo) && (59.9..=60.0).contains(&hi), "delays in [{lo}, {hi}] ms");
        let mean = d.iter().sum::<f64>() / d.len() as f64;
        // The mean of 10 000 uniform draws on [40, 60]: 50 ± 0.06 (one standard error), ± 0.3 here.
        assert!((mean - 50.0).abs() < 0.3, "mean delay {mean} ms");
    }

    #[test]
    fn jitter_larger_than_the_delay_is_clamped_at_zero() {
        let d = delays(&fates(Impairment { delay_ms: 2.0, jitter_ms: 6.0, ..Impairment::default() }, 3, Direction::Up));
        assert!(d.iter().all(|&x| (0.0..=8.0).contains(&x)), "a delay outside [0, 8] ms");
        // Draws below −2 ms (a third of [−4, 8]) all become zero.
        let zeros = d.iter().filter(|&&x| x == 0.0).count();
        assert!((3033..=3633).contains(&zeros), "{zeros} of {DRAWS} delays are zero");
    }

    #[test]
    fn loss_over_ten_thousand_draws_is_within_one_and_a_half_percent_of_the_setting() {
        for loss in [0.01, 0.05, 0.2, 0.5] {
            let lost = fates(Impairment { loss, ..Impairment::default() }, 11, Direction::Down)
                .iter()
                .filter(|f| f.lost())
                .count();
            let rate = lost as f64 / DRAWS as f64;
            assert!((rate - loss).abs() <= 0.015, "loss {loss}: {lost} of {DRAWS} lost");
        }
        let none = fates(Impairment { loss: 0.0, ..Impairment::default() }, 11, Direction::Up);
        assert!(none.iter().all(|f| !f.lost()));
        let all = fates(Impairment { loss: 1.0, ..Impairment::default() }, 11, Direction::Up);
        assert!(all.iter().all(Fate::lost));
    }

    #[test]
    fn duplicates_and_reordering_happen_at_their_rates_and_a_reordered_copy_is_held_longer() {
        let imp = Impairment { delay_ms: 5.0, duplicate: 0.1, reorder: 0.2, reorder_ms: 30.0, ..Impairment::default() };
        let f = fates(imp, 5, Direction::Up);
        let duplicated = f.iter().filter(|f| f.duplicated()).count();
        assert!((850..=1150).contains(&duplicated), "{duplicated} of {DRAWS} duplicated");
        let copies: Vec<Release> = f.iter().flat_map(|f| f.releases().iter().copied()).collect();
        assert_eq!(copies.len(), DRAWS + duplicated);
        let reordered = copies.iter().filter(|r| r.reordered).count();
        let share = reordered as f64 / copies.len() as f64;
        assert!((share - 0.2).abs() <= 0.015, "{reordered} of {} copies reordered", copies.len());
        for r in &copies {
            let base = if r.reordered { 35.0 } else { 5.0 };
            assert!((base..=base + DUPLICATE_LAG_MS).contains(&r.after_ms), "{r:?}");
        }
    }

    #[test]
    fn the_same_seed_reproduces_the_draws_and_the_two_directions_differ() {
        let imp = Impairment { delay_ms: 20.0, jitter_ms: 5.0, loss: 0.1, ..Impairment::default() };
        assert_eq!(fates(imp, 42, Direction::Up), fates(imp, 42, Direction::Up));
        assert_eq!(fates(imp, 42, Direction::Down), fates(imp, 42, Direction::Down));
        let (up, down, other) =
            (fates(imp, 42, Direction::Up), fates(imp, 42, Direction::Down), fates(imp, 43, Direction::Up));
        let same = |a: &[Fate], b: &[Fate]| a.iter().zip(b).filter(|(x, y)| x == y).count();
        // Independent continuous draws never coincide; a pair of losses does, 1 % of the time.
        assert!(same(&up, &down) < 200, "{} of {DRAWS} fates alike up and down", same(&up, &down));
        assert!(same(&up, &other) < 200, "{} of {DRAWS} fates alike for seeds 42 and 43", same(&up, &other));
        // Losses themselves are independent: both directions lose the same datagram ~1 % of the time.
        let both = up.iter().zip(&down).filter(|(u, d)| u.lost() && d.lost()).count();
        assert!((50..=150).contains(&both), "{both} of {DRAWS} lost both ways");
    }

    #[test]
    fn settings_out_of_range_are_named() {
        let ok = Impairment { delay_ms: 10_000.0, jitter_ms: 20.0, loss: 1.0, ..Impairment::default() };
        assert_eq!(ok.invalid(), None);
        let cases = [
            (Impairment { delay_ms: 10_000.5, ..ok }, "delay_ms 10000.5"),
            (Impairment { jitter_ms: -1.0, ..ok }, "jitter_ms -1"),
            (Impairment { reorder_ms: f64::NAN, ..ok }, "reorder_ms NaN"),
            (Impairment { loss: 1.5, ..ok }, "loss 1.5"),
            (Impairment { duplicate: f64::INFINITY, ..ok }, "duplicate inf"),
        ];
        for (imp, named) in cases {
            let why = imp.invalid().unwrap_or_else(|| panic!("{imp:?} accepted"));
            assert!(why.starts_with(named), "{why}");
        }
    }

    fn addr(port: u16) -> SocketAddr {
        SocketAddr::from(([127, 0, 0, 1], port))
    }

    fn relay(up: Impairment, down: Impairment, max_in_flight: usize) -> (Relay, Arc<ProxyStats>) {
        let stats = Arc::new(ProxyStats::default());
        let r = Relay::new(
            addr(7701),
            Link::new(up, 1, Direction::Up),
            Link::new(down, 1, Direction::Down),
            max_in_flight,
            stats.clone(),
        );
        (r, stats)
    }

    /// Everything released by `at`, as (destination, first byte).
    fn released(r: &mut Relay, at: Instant) -> Vec<(SocketAddr, u8)> {
        let mut out = Vec::new();
        r.release(at, |data, to| {
            out.push((to, data[0]));
            Ok(())
        });
        out
    }

    #[test]
    fn each_direction_is_delayed_by_its_own_setting_and_goes_to_its_own_end() {
        let (up, down) = (Impairment { delay_ms: 10.0, ..Impairment::default() }, Impairment::default());
        let (mut r, stats) = relay(up, down, 16);
        let t0 = Instant::now();
        // The server's datagram before any client: nowhere to go.
        r.arrive(&[9], addr(7701), t0);
        assert_eq!(r.next_release(), None);
        r.arrive(&[1], addr(5000), t0);
        r.arrive(&[2], addr(7701), t0);
        assert_eq!(released(&mut r, t0), [(addr(5000), 2)], "down is not delayed");
        assert_eq!(stats.up.counts().in_flight, 1);
        assert_eq!(released(&mut r, t0 + Duration::from_millis(9)), []);
        assert_eq!(released(&mut r, t0 + Duration::from_millis(10)), [(addr(7701), 1)]);
        assert_eq!(stats.up.counts(), Counts { forwarded: 1, ..Counts::default() });
        assert_eq!(stats.down.counts(), Counts { forwarded: 1, ..Counts::default() });
        // A new client (a new port after a rejoin) takes the server's datagrams from now on.
        r.arrive(&[3], addr(5001), t0);
        r.arrive(&[4], addr(7701), t0);
        assert_eq!(released(&mut r, t0), [(addr(5001), 4)]);
    }

    #[test]
    fn a_full_queue_and_an_oversized_datagram_are_discarded_and_counted_and_buffers_are_reused() {
        let (mut r, stats) = relay(Impairment { delay_ms: 5.0, ..Impairment::default() }, Impairment::default(), 4);
        let t0 = Instant::now();
        for b in 0..6 {
            r.arrive(&[b; 100], addr(5000), t0);
        }
        r.arrive(&[0; MAX_DATAGRAM + 1], addr(5000), t0);
        assert_eq!(stats.up.counts(), Counts { discarded: 3, in_flight: 4, ..Counts::default() });
        let out = released(&mut r, t0 + Duration::from_millis(5));
        assert_eq!(out.iter().map(|o| o.1).collect::<Vec<_>>(), [0, 1, 2, 3], "in arrival order");
        for b in 10..14 {
            r.arrive(&[b; 100], addr(5000), t0);
        }
        assert_eq!(r.pool.bufs.len(), 4, "the buffers were not reused");
        assert_eq!(released(&mut r, t0 + Duration::from_millis(5)).len(), 4);
        assert_eq!(stats.up.counts(), Counts { forwarded: 8, discarded: 3, ..Counts::default() });
    }

    #[test]
    fn a_failed_send_is_counted_as_discarded() {
        let (mut r, stats) = relay(Impairment::default(), Impairment::default(), 4);
        let t0 = Instant::now();
        r.arrive(&[1], addr(5000), t0);
        r.release(t0, |_, _| Err(std::io::ErrorKind::ConnectionRefused.into()));
        assert_eq!(stats.up.counts(), Counts { discarded: 1, ..Counts::default() });
    }

    #[test]
    fn a_proxy_refuses_settings_it_cannot_apply() {
        let bad = Impairment { loss: 2.0, ..Impairment::default() };
        let e = Proxy::start(addr(7701), Impairment::default(), bad, 1).err().expect("refused");
        assert_eq!(e.kind(), std::io::ErrorKind::InvalidInput);
        assert_eq!(e.to_string(), "down: loss 2 is not a probability in [0, 1]");
    }
}
