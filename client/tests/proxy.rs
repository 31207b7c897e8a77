//! The impairment proxy on real sockets: in front of a plain UDP echo on loopback, it loses
//! what its up direction's draws say, delivers the rest byte for byte, and its counts agree
//! with what the echo and the client saw. Every wait is bounded.

use std::net::UdpSocket;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering::Relaxed};
use std::sync::Arc;
use std::time::{Duration, Instant};
use teleop_client::impair::{Counts, Impairment, Proxy};

const SENT: u64 = 500;
const LEN: usize = 64;

/// A datagram whose every byte follows from its sequence number.
fn datagram(seq: u64) -> [u8; LEN] {
    let mut d = [0u8; LEN];
    d[..8].copy_from_slice(&seq.to_le_bytes());
    for (i, b) in d[8..].iter_mut().enumerate() {
        *b = (seq as usize * 31 + i * 7) as u8;
    }
    d
}

/// Echoes every datagram back to its sender until stopped; counts them.
fn echo(stop: Arc<AtomicBool>, echoed: Arc<AtomicU64>) -> (std::net::SocketAddr, std::thread::JoinHandle<()>) {
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(10))).unwrap();
    let addr = sock.local_addr().unwrap();
    let thread = std::thread::spawn(move || {
        let mut buf = [0u8; 2048];
        while !stop.load(Relaxed) {
            if let Ok((n, from)) = sock.recv_from(&mut buf) {
                sock.send_to(&buf[..n], from).unwrap();
                echoed.fetch_add(1, Relaxed);
            }
        }
    });
    (addr, thread)
}

/// What came back: which sequence numbers, how many.
struct Back {
    seen: Vec<bool>,
    got: u64,
}

impl Back {
    /// Reads every echo waiting (and a few ms more), checking each byte for byte.
    fn read(&mut self, client: &UdpSocket) {
        let mut buf = [0u8; 2048];
        while let Ok(n) = client.recv(&mut buf) {
            assert_eq!(n, LEN, "an echoed datagram of {n} bytes");
            let seq = u64::from_le_bytes(buf[..8].try_into().unwrap());
            assert!(seq < SENT, "sequence number {seq} was never sent");
            assert_eq!(buf[..n], datagram(seq), "datagram {seq} came back altered");
            assert!(!std::mem::replace(&mut self.seen[seq as usize], true), "datagram {seq} came back twice");
            self.got += 1;
        }
    }
}

#[test]
fn an_echo_through_the_proxy_loses_a_fifth_going_up_and_the_counts_agree() {
    let (stop, echoed) = (Arc::new(AtomicBool::new(false)), Arc::new(AtomicU64::new(0)));
    let (echo_addr, echo_thread) = echo(stop.clone(), echoed.clone());
    let up = Impairment { delay_ms: 5.0, loss: 0.2, ..Impairment::default() };
    let proxy = Proxy::start(echo_addr, up, Impairment::default(), 2024).unwrap();
    let client = UdpSocket::bind("127.0.0.1:0").unwrap();
    client.connect(proxy.addr).unwrap();
    client.set_read_timeout(Some(Duration::from_millis(5))).unwrap();
    let mut back = Back { seen: vec![false; SENT as usize], got: 0 };
    for seq in 0..SENT {
        client.send(&datagram(seq)).unwrap();
        // Paced (and read between), so that no socket buffer on the way overflows.
        if seq % 10 == 9 {
            back.read(&client);
        }
    }
    // Until every datagram is accounted for by the proxy and every echo it sent is read.
    let give_up = Instant::now() + Duration::from_secs(10);
    let (up, down) = loop {
        back.read(&client);
        let (up, down) = (proxy.stats.up.counts(), proxy.stats.down.counts());
        let settled = up.forwarded + up.dropped == SENT
            && up.in_flight == 0
            && down.forwarded == echoed.load(Relaxed)
            && down.in_flight == 0
            && back.got == down.forwarded;
        if settled {
            break (up, down);
        }
        assert!(Instant::now() < give_up, "not settled: up {up:?}, down {down:?}, echoed {echoed:?}, got {}", back.got);
    };
    stop.store(true, Relaxed);
    echo_thread.join().unwrap();
    let got = back.got;
    // 80 % ± 5 % of 500 come back; exactly the ones the proxy forwarded.
    assert!((375..=425).contains(&got), "{got} of {SENT} echoed");
    assert_eq!(up, Counts { forwarded: got, dropped: SENT - got, ..Counts::default() });
    assert_eq!(echoed.load(Relaxed), got, "the echo saw other than what the proxy forwarded up");
    assert_eq!(down, Counts { forwarded: got, ..Counts::default() }, "the down direction is unimpaired");
    assert_eq!(back.seen.iter().filter(|&&s| s).count() as u64, got);
}
