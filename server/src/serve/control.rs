//! The control channel's sockets: the accept thread (which also reaps sessions past their
//! grace, through the control plane), and one thread per connection that hands the plane
//! whatever bytes arrive and writes the lines the plane sends it, in order. The plane decides
//! everything else (`teleop_core::control`).

use super::server::State;
use std::collections::HashMap;
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use teleop_core::control::ConnId;
use teleop_protocol::control::{self, ServerMsg};

/// Lines waiting for a connection's thread; beyond this, lines for a connection that does not
/// read them are dropped (its thread is stuck in a write and will time out).
const QUEUE: usize = 256;
/// A control connection whose peer does not take our bytes for this long is closed.
const WRITE_TIMEOUT: Duration = Duration::from_secs(2);
/// How long a connection's thread waits for bytes before it writes what was queued for it.
const POLL: Duration = Duration::from_millis(10);

/// What a connection's thread is handed.
pub enum ToConn {
    Line(ServerMsg),
    /// Close once everything queued before is written.
    Close,
}

/// Every open control connection's queue.
#[derive(Default)]
pub struct Outboxes {
    queues: Mutex<HashMap<ConnId, (SyncSender<ToConn>, SocketAddr)>>,
    next: AtomicU64,
}

impl Outboxes {
    fn open(&self, peer: SocketAddr) -> (ConnId, Receiver<ToConn>) {
        let id = self.next.fetch_add(1, Ordering::Relaxed);
        let (tx, rx) = std::sync::mpsc::sync_channel(QUEUE);
        self.queues.lock().expect("outboxes lock").insert(id, (tx, peer));
        (id, rx)
    }

    /// The peer of an open connection.
    pub fn peer(&self, conn: ConnId) -> Option<SocketAddr> {
        self.queues.lock().expect("outboxes lock").get(&conn).map(|(_, p)| *p)
    }

    fn close(&self, conn: ConnId) {
        self.queues.lock().expect("outboxes lock").remove(&conn);
    }

    /// Queues for `conn`: a line is dropped when its queue is full; a close never is (the
    /// connection closes when its queue drains, or its write times out).
    pub fn send(&self, conn: ConnId, what: ToConn) {
        let queues = self.queues.lock().expect("outboxes lock");
        let Some((q, _)) = queues.get(&conn) else { return };
        if let Err(TrySendError::Full(ToConn::Close)) = q.try_send(what) {
            let q = q.clone();
            drop(queues);
            let _ = q.send(ToConn::Close);
        }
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
    let (conn, queue) = st.outboxes.open(peer);
    st.with_plane(|p| p.open(conn, peer.ip()));
    tracing::debug!(conn, %peer, "control connection opened");
    let mut buf = [0u8; 8192];
    let result = 'conn: loop {
        if st.shared.stop.load(Ordering::Relaxed) {
            break Ok(());
        }
        for what in queue.try_iter() {
            match what {
                ToConn::Line(msg) => {
                    if let Err(e) = stream.write_all(control::to_line(&msg).as_bytes()) {
                        break 'conn Err(e);
                    }
                }
                ToConn::Close => break 'conn Ok(()),
            }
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
    for what in queue.try_iter() {
        if let ToConn::Line(msg) = what {
            if stream.write_all(control::to_line(&msg).as_bytes()).is_err() {
                break;
            }
        }
    }
    st.outboxes.close(conn);
    let now = st.clock_ns();
    st.with_plane(|p| p.closed(conn, now));
    tracing::debug!(conn, %peer, "control connection closed");
    result
}
