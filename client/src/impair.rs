//! An impairment proxy for tests and demos: a UDP relay on loopback that delays, jitters,
//! drops, duplicates and reorders datagrams in both directions, reproducibly (seeded).

use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// What the link does to each datagram (probabilities in [0, 1], times in ms).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Impairment {
    pub delay_ms: f64,
    /// Uniform jitter ±jitter_ms around the delay (never below zero).
    pub jitter_ms: f64,
    pub loss: f64,
    pub duplicate: f64,
    /// Probability that a datagram is held back an extra `reorder_ms`, arriving after later ones.
    pub reorder: f64,
    pub reorder_ms: f64,
    pub seed: u64,
}

/// Counts of what the proxy did.
#[derive(Default, Debug)]
pub struct ProxyStats {
    pub forwarded: AtomicU64,
    pub dropped: AtomicU64,
    pub duplicated: AtomicU64,
    pub reordered: AtomicU64,
}

pub struct Proxy {
    /// Where the client should send its datagrams.
    pub addr: SocketAddr,
    pub stats: Arc<ProxyStats>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

/// A datagram waiting in the proxy: release time, arrival order, destination, bytes.
type Held = Reverse<(Instant, u64, SocketAddr, Vec<u8>)>;

struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        // SplitMix64: reproducible, good enough for link simulation.
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        (z ^ (z >> 31)) as f64 / u64::MAX as f64
    }
}

impl Proxy {
    /// Relays between clients and `upstream` (the server's streaming address).
    pub fn start(upstream: SocketAddr, imp: Impairment) -> std::io::Result<Self> {
        let sock = UdpSocket::bind("127.0.0.1:0")?;
        sock.set_read_timeout(Some(Duration::from_micros(200)))?;
        let addr = sock.local_addr()?;
        let stop = Arc::new(AtomicBool::new(false));
        let stats = Arc::new(ProxyStats::default());
        let (stop2, stats2) = (stop.clone(), stats.clone());
        let thread = std::thread::Builder::new().name("impair-proxy".into()).spawn(move || {
            let mut rng = Rng(imp.seed);
            let mut client: Option<SocketAddr> = None;
            let mut queue: BinaryHeap<Held> = BinaryHeap::new();
            let mut n = 0u64;
            let mut buf = [0u8; 2048];
            while !stop2.load(Ordering::Relaxed) {
                if let Ok((len, from)) = sock.recv_from(&mut buf) {
                    let to = if from == upstream {
                        client
                    } else {
                        client = Some(from);
                        Some(upstream)
                    };
                    if let Some(to) = to {
                        if rng.next() < imp.loss {
                            stats2.dropped.fetch_add(1, Ordering::Relaxed);
                        } else {
                            let copies = if rng.next() < imp.duplicate { 2 } else { 1 };
                            if copies == 2 {
                                stats2.duplicated.fetch_add(1, Ordering::Relaxed);
                            }
                            for c in 0..copies {
                                let mut ms =
                                    (imp.delay_ms + imp.jitter_ms * (2.0 * rng.next() - 1.0)).max(0.0) + 0.3 * c as f64;
                                if rng.next() < imp.reorder {
                                    ms += imp.reorder_ms;
                                    stats2.reordered.fetch_add(1, Ordering::Relaxed);
                                }
                                n += 1;
                                queue.push(Reverse((
                                    Instant::now() + Duration::from_secs_f64(ms * 1e-3),
                                    n,
                                    to,
                                    buf[..len].to_vec(),
                                )));
                            }
                        }
                    }
                }
                let now = Instant::now();
                while queue.peek().is_some_and(|Reverse((at, ..))| *at <= now) {
                    let Reverse((_, _, to, data)) = queue.pop().expect("peeked");
                    if sock.send_to(&data, to).is_ok() {
                        stats2.forwarded.fetch_add(1, Ordering::Relaxed);
                    }
                }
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
