//! The live web view (`serve --http ADDR`): a page served from the binary that lists the
//! sessions, draws each (both arms in the task plane, the contour, the target ξ, the rendered
//! force and F_E as arrows: the Foxglove scene of [`crate::scene`]), charts ‖e₁₁‖, ‖e₁₂‖, the
//! passivity integral and the round trip, lists the events as they happen, shows several
//! sessions side by side (the classroom view), and gives trainers the law's controls.
//!
//! Behind the control channel's credentials: the page logs in with a credential's id and
//! secret over its WebSocket ([`page`]), checked against the same verifier, roles and back-off
//! ([`teleop_core::control::ControlPlane::login_verifier`]); over TLS with the control
//! channel's identity when the server has one, in plaintext on loopback only unless told
//! `--insecure-plaintext` ([`super::ServerConfig::validate`]).
//!
//! Threads, none of them the servo thread's business: this one accepts; one per connection
//! (at most [`MAX_PAGES`]) reads its request, answers an asset or talks with its page; the hub
//! ([`hub`]) draws each watched session's frames at [`super::live::HZ`] once and queues them to
//! every page watching it. Plain blocking std threads rather than an async stack: a few dozen
//! pages at 30 Hz need no reactor, and the server already speaks WebSocket through
//! `tungstenite` for Foxglove live (DESIGN.md, "The web view").

pub mod http;
pub mod hub;
pub mod page;

use super::live::{Frames, ViewCounters};
use super::server::State;
use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tungstenite::protocol::{Role, WebSocketConfig};
use tungstenite::WebSocket;

/// Connections at once (pages and asset requests); one more is answered 503 and closed.
pub const MAX_PAGES: usize = 32;
/// Connections at once from one address (an IPv6 /64): one host cannot take every slot.
pub const MAX_PAGES_PER_ADDRESS: usize = 16;
/// How long a connection may take to send its request head (and its TLS handshake).
const HEAD_TIMEOUT: Duration = Duration::from_secs(2);
/// A page's socket read timeout: how often its thread looks at its queue when the page is
/// silent (a display frame is 33 ms).
const POLL: Duration = Duration::from_millis(10);
/// A write that takes longer means the page is gone.
const WRITE_TIMEOUT: Duration = Duration::from_secs(2);

/// The web view's thread: accepts on `listener` until the server stops.
pub(in crate::serve) fn spawn(
    st: Arc<State>,
    listener: TcpListener,
    frames: Frames,
    tls: Option<Arc<rustls::ServerConfig>>,
) -> std::io::Result<(Arc<ViewCounters>, Vec<std::thread::JoinHandle<()>>)> {
    listener.set_nonblocking(true)?;
    let counters = frames.counters.clone();
    let hub = Arc::new(hub::Hub::new(frames.wanted.clone()));
    let (hub_run, hub_st) = (hub.clone(), st.clone());
    let fan_out = std::thread::Builder::new()
        .name("teleop-web-hub".into())
        .spawn(move || hub_run.run(frames, &hub_st.shared.stop))?;
    let c = counters.clone();
    let accept =
        std::thread::Builder::new().name("teleop-web".into()).spawn(move || accept(&st, &listener, &hub, &c, tls))?;
    Ok((counters, vec![fan_out, accept]))
}

fn accept(
    st: &Arc<State>,
    listener: &TcpListener,
    hub: &Arc<hub::Hub>,
    counters: &Arc<ViewCounters>,
    tls: Option<Arc<rustls::ServerConfig>>,
) {
    let per_address = PerAddress::default();
    while !st.shared.stop.load(Ordering::Relaxed) {
        let (mut stream, peer) = match listener.accept() {
            Ok(s) => s,
            Err(_) => {
                std::thread::sleep(Duration::from_millis(20));
                continue;
            }
        };
        let _ = stream.set_nonblocking(false);
        let _ = stream.set_write_timeout(Some(WRITE_TIMEOUT));
        let ip = peer.ip().to_canonical();
        let Some(slot) = Slot::take(&per_address, ip) else {
            counters.refused.fetch_add(1, Ordering::Relaxed);
            if tls.is_none() {
                let _ = stream.write_all(http::response_head("503 Service Unavailable", "text/plain", 0).as_bytes());
            }
            continue;
        };
        let (st, hub, counters, tls) = (st.clone(), hub.clone(), counters.clone(), tls.clone());
        let spawned = std::thread::Builder::new().name("teleop-web-page".into()).spawn(move || {
            let _slot = slot; // given back however the thread ends
            match tls {
                None => serve(&st, &hub, &counters, stream, ip),
                Some(cfg) => match rustls::ServerConnection::new(cfg) {
                    Ok(conn) => serve(&st, &hub, &counters, rustls::StreamOwned::new(conn, stream), ip),
                    Err(_) => {
                        counters.refused.fetch_add(1, Ordering::Relaxed);
                    }
                },
            }
        });
        if spawned.is_err() {
            tracing::warn!("cannot start a thread for a web view connection");
        }
    }
}

/// Connections open per address key ([`teleop_core::control::throttle::addr_key`]).
type PerAddress = Arc<std::sync::Mutex<std::collections::HashMap<std::net::IpAddr, usize>>>;

/// A connection's place under the caps ([`MAX_PAGES`], [`MAX_PAGES_PER_ADDRESS`]), given back
/// when dropped — also by a thread that panicked. The total is the sum of the addresses'.
struct Slot {
    per_address: PerAddress,
    key: std::net::IpAddr,
}

impl Slot {
    fn take(per_address: &PerAddress, ip: std::net::IpAddr) -> Option<Self> {
        let key = teleop_core::control::throttle::addr_key(ip);
        let mut map = per_address.lock().unwrap_or_else(|e| e.into_inner());
        let here = map.get(&key).copied().unwrap_or(0);
        if map.values().sum::<usize>() >= MAX_PAGES || here >= MAX_PAGES_PER_ADDRESS {
            return None;
        }
        map.insert(key, here + 1);
        Some(Self { per_address: per_address.clone(), key })
    }
}

impl Drop for Slot {
    fn drop(&mut self) {
        let mut map = self.per_address.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(n) = map.get_mut(&self.key) {
            *n -= 1;
            if *n == 0 {
                map.remove(&self.key);
            }
        }
    }
}

/// What the view needs of a connection, plain or TLS: its socket's read timeout.
trait Conn: Read + Write {
    fn set_poll(&self, timeout: Duration) -> std::io::Result<()>;
}

impl Conn for TcpStream {
    fn set_poll(&self, timeout: Duration) -> std::io::Result<()> {
        self.set_read_timeout(Some(timeout))
    }
}

impl Conn for rustls::StreamOwned<rustls::ServerConnection, TcpStream> {
    fn set_poll(&self, timeout: Duration) -> std::io::Result<()> {
        self.sock.set_read_timeout(Some(timeout))
    }
}

/// One connection: its request head, then an asset or the page's conversation.
fn serve<S: Conn>(st: &Arc<State>, hub: &hub::Hub, counters: &ViewCounters, mut conn: S, ip: std::net::IpAddr) {
    let give_up = Instant::now() + HEAD_TIMEOUT;
    let mut buf = Vec::with_capacity(2048);
    let mut chunk = [0u8; 2048];
    let end = loop {
        if let Some(end) = http::head_end(&buf) {
            break Some(end);
        }
        let left = give_up.saturating_duration_since(Instant::now());
        if left.is_zero() || buf.len() > http::MAX_HEAD || conn.set_poll(left).is_err() {
            break None;
        }
        match conn.read(&mut chunk) {
            Ok(0) | Err(_) => break None,
            Ok(n) => buf.extend_from_slice(&chunk[..n]),
        }
    };
    let Some(end) = end else {
        counters.refused.fetch_add(1, Ordering::Relaxed);
        return;
    };
    let reply = |conn: &mut S, status: &str, content_type: &str, body: &[u8]| {
        let head = http::response_head(status, content_type, body.len());
        let _ = conn.write_all(head.as_bytes()).and_then(|()| conn.write_all(body)).and_then(|()| conn.flush());
    };
    match http::route(&buf[..end]) {
        http::Route::Asset { content_type, body } => reply(&mut conn, "200 OK", content_type, body),
        http::Route::NotFound => reply(&mut conn, "404 Not Found", "text/plain", b"not here: the page is at /\n"),
        http::Route::Bad { status, why } => {
            counters.bad_input.fetch_add(1, Ordering::Relaxed);
            reply(&mut conn, status, "text/plain", format!("{why}\n").as_bytes());
        }
        http::Route::Socket { key } => {
            if conn.write_all(http::upgrade_head(&key).as_bytes()).and_then(|()| conn.flush()).is_err()
                || conn.set_poll(POLL).is_err()
            {
                return;
            }
            counters.viewers.fetch_add(1, Ordering::Relaxed);
            let config = WebSocketConfig::default()
                .max_message_size(Some(64 << 10))
                .max_frame_size(Some(64 << 10))
                .max_write_buffer_size(page::MAX_UNSENT);
            let ws = WebSocket::from_partially_read(conn, buf[end..].to_vec(), Role::Server, Some(config));
            page::converse(st, hub, counters, ws, ip);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 16 connections from one address, 32 in all; each place is given back when dropped, and
    /// an address refused or gone leaves nothing behind.
    #[test]
    fn connections_are_capped_per_address_and_in_all() {
        let caps = PerAddress::default();
        let ip = |i: u8| std::net::IpAddr::from([10, 0, 0, i]);
        let mut held: Vec<Slot> = (0..MAX_PAGES_PER_ADDRESS).map(|_| Slot::take(&caps, ip(1)).unwrap()).collect();
        assert!(Slot::take(&caps, ip(1)).is_none(), "the 17th from one address");
        held.extend((0..MAX_PAGES - MAX_PAGES_PER_ADDRESS).map(|i| Slot::take(&caps, ip(2 + i as u8)).unwrap()));
        assert!(Slot::take(&caps, ip(200)).is_none(), "the 33rd in all");
        held.pop();
        assert!(Slot::take(&caps, ip(201)).is_some(), "a place given back is taken again (and given back)");
        held.clear();
        assert!(caps.lock().unwrap().is_empty(), "no address left behind");
    }
}
