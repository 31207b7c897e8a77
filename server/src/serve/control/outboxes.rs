//! What waits to be written on each control connection. Any thread queues lines (the workers'
//! replies, the send thread's events); the event loop takes them when woken.

use std::collections::{HashMap, VecDeque};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, MutexGuard};
use teleop_core::control::ConnId;
use teleop_protocol::control::ServerMsg;

/// Lines a connection may have waiting for the event loop; a peer that lets more pile up
/// does not read, and is closed.
const QUEUE: usize = 1024;

/// What waits to be written on one connection: replies to its own requests go out before the
/// events that are waiting, each lane in order.
#[derive(Default)]
struct Outbox {
    replies: VecDeque<ServerMsg>,
    events: VecDeque<ServerMsg>,
    /// Close once what is queued is written.
    close: bool,
    peer: Option<SocketAddr>,
    /// Already named in `Boxes::ready`.
    ready: bool,
}

#[derive(Default)]
struct Boxes {
    by_conn: HashMap<ConnId, Outbox>,
    /// Connections with something to write (or to close), in the order they got it.
    ready: Vec<ConnId>,
}

/// Every open control connection's queue. Queuing never blocks and never drops a line: a
/// connection whose peer does not read is closed instead.
pub struct Outboxes {
    boxes: Mutex<Boxes>,
    next: AtomicU64,
    /// Wakes the event loop when a connection gets something to write.
    wake: Box<dyn Fn() + Send + Sync>,
}

impl Outboxes {
    pub fn new(wake: Box<dyn Fn() + Send + Sync>) -> Self {
        Self { boxes: Mutex::default(), next: AtomicU64::new(0), wake }
    }

    fn lock(&self) -> MutexGuard<'_, Boxes> {
        self.boxes.lock().unwrap_or_else(|e| e.into_inner())
    }

    pub(super) fn open(&self, peer: SocketAddr) -> ConnId {
        let id = self.next.fetch_add(1, Ordering::Relaxed);
        self.lock().by_conn.insert(id, Outbox { peer: Some(peer), ..Outbox::default() });
        id
    }

    /// The peer of an open connection.
    pub fn peer(&self, conn: ConnId) -> Option<SocketAddr> {
        self.lock().by_conn.get(&conn).and_then(|o| o.peer)
    }

    pub(super) fn remove(&self, conn: ConnId) {
        self.lock().by_conn.remove(&conn);
    }

    /// Marks `conn` as having something for the event loop, and wakes the loop if it was the
    /// first to (one wake-up per batch, however many lines).
    fn mark(&self, b: &mut Boxes, conn: ConnId) {
        let Some(o) = b.by_conn.get_mut(&conn) else { return };
        if !o.ready {
            o.ready = true;
            b.ready.push(conn);
            if b.ready.len() == 1 {
                (self.wake)();
            }
        }
    }

    fn push(&self, conn: ConnId, msg: ServerMsg, reply: bool) {
        let mut b = self.lock();
        let Some(o) = b.by_conn.get_mut(&conn).filter(|o| !o.close) else { return };
        if o.replies.len() + o.events.len() >= QUEUE {
            tracing::warn!(conn, "control connection closed: its peer does not read ({QUEUE} lines waiting)");
            o.close = true;
        } else if reply {
            o.replies.push_back(msg);
        } else {
            o.events.push_back(msg);
        }
        self.mark(&mut b, conn);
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
        let mut b = self.lock();
        if let Some(o) = b.by_conn.get_mut(&conn) {
            o.close = true;
            self.mark(&mut b, conn);
        }
    }

    /// Every connection with something to write (or to close) since the last call, with what
    /// it is to write now and whether to close after.
    pub(super) fn take_ready(&self, mut each: impl FnMut(ConnId, Vec<ServerMsg>, bool)) {
        let mut taken = Vec::new();
        {
            let mut b = self.lock();
            let ready = std::mem::take(&mut b.ready);
            for conn in ready {
                let Some(o) = b.by_conn.get_mut(&conn) else { continue };
                o.ready = false;
                let lines: Vec<ServerMsg> = o.replies.drain(..).chain(o.events.drain(..)).collect();
                taken.push((conn, lines, o.close));
            }
        }
        // (Outside the lock: the caller encodes and writes.)
        for (conn, lines, close) in taken {
            each(conn, lines, close);
        }
    }
}
