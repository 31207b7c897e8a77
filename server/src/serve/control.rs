//! The control channel's sockets: the accept thread (which also reaps sessions past their
//! grace, through the control plane), and one thread per connection that hands the plane
//! whatever bytes arrive and writes the lines the plane sends it, in order. The plane decides
//! everything else (`teleop_core::control`).

use super::server::State;
use std::collections::{HashMap, VecDeque};
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use teleop_core::control::ConnId;
use teleop_protocol::control::{self, ServerMsg};

/// Lines a connection may have waiting for its thread; a peer that lets more pile up does not
/// read, and is closed.
const QUEUE: usize = 1024;
/// A control connection whose peer does not take our bytes for this long is closed.
const WRITE_TIMEOUT: Duration = Duration::from_secs(2);
/// How long a connection's thread waits for bytes before it writes what was queued for it.
const POLL: Duration = Duration::from_millis(10);

/// What waits to be written on one connection: replies to its own requests go out before the
/// events that are waiting (as they were written at once when the server answered on the
/// connection's own thread), each lane in order.
#[derive(Default)]
struct Outbox {
    replies: VecDeque<ServerMsg>,
    events: VecDeque<ServerMsg>,
    /// Close once what is queued is written.
    close: bool,
    peer: Option<SocketAddr>,
}

/// Every open control connection's queue. Queuing never blocks and never drops a line: a
/// connection whose peer does not read is closed instead.
#[derive(Default)]
pub struct Outboxes {
    boxes: Mutex<HashMap<ConnId, Outbox>>,
    next: AtomicU64,
}

impl Outboxes {
    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<ConnId, Outbox>> {
        self.boxes.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn open(&self, peer: SocketAddr) -> ConnId {
        let id = self.next.fetch_add(1, Ordering::Relaxed);
        self.lock().insert(id, Outbox { peer: Some(peer), ..Outbox::default() });
        id
    }

    /// The peer of an open connection.
    pub fn peer(&self, conn: ConnId) -> Option<SocketAddr> {
        self.lock().get(&conn).and_then(|o| o.peer)
    }

    fn remove(&self, conn: ConnId) {
        self.lock().remove(&conn);
    }

    fn push(&self, conn: ConnId, msg: ServerMsg, reply: bool) {
        let mut boxes = self.lock();
        let Some(o) = boxes.get_mut(&conn).filter(|o| !o.close) else { return };
        if o.replies.len() + o.events.len() >= QUEUE {
            tracing::warn!(conn, "control connection closed: its peer does not read ({QUEUE} lines waiting)");
            o.close = true;
            return;
        }
        if reply {
            o.replies.push_back(msg);
        } else {
            o.events.push_back(msg);
        }
    }

    /// Queues a reply to one of `conn`'s requests.
    pub fn reply(&self, conn: ConnId, msg: ServerMsg) {
        self.push(conn, msg, true)
    }

    /// Queues an event for `conn`.
    pub fn event(&self, conn: ConnId, msg: ServerMsg) {
        self.push(conn, msg, false)
    }

    /// Closes `conn` once what is queued is written.
    pub fn close(&self, conn: ConnId) {
        if let Some(o) = self.lock().get_mut(&conn) {
            o.close = true;
        }
    }

    /// What `conn`'s thread is to write now, and whether to close after.
    fn take(&self, conn: ConnId) -> (Vec<ServerMsg>, bool) {
        let mut boxes = self.lock();
        let Some(o) = boxes.get_mut(&conn) else { return (Vec::new(), true) };
        let lines = o.replies.drain(..).chain(o.events.drain(..)).collect();
        (lines, o.close)
    }
}

/// Accepts control connections until the server stops, each on a thread of its own; between
/// connections, ends the sessions past their grace (and those the servo thread stopped) and
/// frees what the servo thread handed back.
pub fn accept(st: &Arc<State>, listener: &TcpListener) {
    while !st.shared.stop.load(Ordering::Relaxed) {
        while st.shared.graveyard.pop().is_some() {}
        match listener.accept() {
            Ok((stream, _)) => {
                let state = st.clone();
                let spawned = std::thread::Builder::new().name("teleop-conn".into()).spawn(move || {
                    if let Err(e) = serve(&state, stream) {
                        tracing::debug!("control connection: {e}");
                    }
                });
                if let Err(e) = spawned {
                    tracing::warn!("cannot start a thread for a control connection: {e}");
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                std::thread::sleep(Duration::from_millis(5));
                let now = st.clock_ns();
                st.with_plane(|p| p.poll(now));
            }
            Err(_) => std::thread::sleep(Duration::from_millis(5)),
        }
    }
}

/// One control connection: its bytes to the control plane, its queued lines to the peer.
fn serve(st: &State, mut stream: TcpStream) -> std::io::Result<()> {
    stream.set_read_timeout(Some(POLL))?;
    stream.set_write_timeout(Some(WRITE_TIMEOUT))?;
    let peer = stream.peer_addr()?;
    let conn = st.outboxes.open(peer);
    st.with_plane(|p| p.open(conn, peer.ip()));
    tracing::debug!(conn, %peer, "control connection opened");
    let mut buf = [0u8; 8192];
    let result = 'conn: loop {
        if st.shared.stop.load(Ordering::Relaxed) {
            break Ok(());
        }
        let (lines, close) = st.outboxes.take(conn);
        for msg in lines {
            if let Err(e) = stream.write_all(control::to_line(&msg).as_bytes()) {
                break 'conn Err(e);
            }
        }
        if close {
            break Ok(());
        }
        match stream.read(&mut buf) {
            Ok(0) => break Ok(()),
            Ok(n) => {
                let now = st.clock_ns();
                st.with_plane(|p| p.receive(conn, &buf[..n], now));
            }
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {}
            Err(e) => break Err(e),
        }
    };
    // What is still queued (`ended`, a last refusal) goes out if the peer takes it.
    for msg in st.outboxes.take(conn).0 {
        if stream.write_all(control::to_line(&msg).as_bytes()).is_err() {
            break;
        }
    }
    st.outboxes.remove(conn);
    let now = st.clock_ns();
    st.with_plane(|p| p.closed(conn, now));
    tracing::debug!(conn, %peer, "control connection closed");
    result
}
