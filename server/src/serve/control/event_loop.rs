//! The control channel's event loop: one thread, every socket non-blocking (mio). It accepts,
//! reads each connection's bytes (through TLS if on) and hands them to the connection's worker,
//! and writes the lines the plane queued. A peer that sends faster than the plane handles is
//! not read until it has caught up; one that does not read what it is sent is closed.

use super::super::server::State;
use super::outboxes::Outboxes;
use super::transport::{Got, Transport};
use super::workers::{Flow, Job, Workers, HIGH, LOW};
use mio1::net::{TcpListener, TcpStream};
use mio1::{Events, Interest, Poll, Token, Waker};
use std::collections::HashMap;
use std::io;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};
use teleop_core::control::ConnId;
use teleop_protocol::control::to_line;

/// Workers of the control plane, however many connections are open.
const WORKERS: usize = 4;
/// A connection whose peer has not taken our bytes for this long is closed.
const WRITE_TIMEOUT: Duration = Duration::from_secs(2);
/// Bytes waiting for a peer above which it is closed: it does not read.
const MAX_PENDING: usize = 1 << 20;
/// How often the plane is polled (grace periods, handshake timeouts) and stalls are looked for.
const TICK: Duration = Duration::from_millis(5);
/// Connections accepted per turn of the loop, so that a burst does not starve the others.
const ACCEPTS_PER_TURN: usize = 256;
/// Sockets held beyond the plane's cap before it has refused them; more are closed at accept.
const OVER_CAP: usize = 64;
/// How long a stopping server tries to deliver what is queued (`ended`, last refusals).
const FLUSH_AT_STOP: Duration = Duration::from_millis(500);

const LISTENER: Token = Token(0);
const WAKER: Token = Token(1);

fn token(conn: ConnId) -> Token {
    Token(conn as usize + 2)
}

/// The loop's sockets, made before the server's state (whose outboxes wake it).
pub struct EventLoop {
    poll: Poll,
    waker: Arc<Waker>,
    listener: TcpListener,
}

impl EventLoop {
    pub fn new(listener: std::net::TcpListener) -> io::Result<Self> {
        listener.set_nonblocking(true)?;
        let poll = Poll::new()?;
        let waker = Arc::new(Waker::new(poll.registry(), WAKER)?);
        let mut listener = TcpListener::from_std(listener);
        poll.registry().register(&mut listener, LISTENER, Interest::READABLE)?;
        Ok(Self { poll, waker, listener })
    }

    /// Outboxes that wake this loop.
    pub fn outboxes(&self) -> Outboxes {
        let waker = self.waker.clone();
        Outboxes::new(Box::new(move || {
            let _ = waker.wake();
        }))
    }
}

struct Conn {
    id: ConnId,
    stream: TcpStream,
    transport: Transport,
    flow: Arc<Flow>,
    /// Close once what is queued is written.
    closing: bool,
    /// Since when bytes have waited for the peer.
    stalled: Option<Instant>,
}

/// Runs the control channel until the server stops.
pub fn run(st: &Arc<State>, mut el: EventLoop) {
    let waker = el.waker.clone();
    let workers = match Workers::start(st, WORKERS, Arc::new(move || drop(waker.wake()))) {
        Ok(w) => w,
        Err(e) => {
            tracing::error!("cannot start the control plane's workers: {e}; no control connection will be served");
            return;
        }
    };
    let mut lp = Loop { st, workers: &workers, conns: HashMap::new(), paused: Vec::new(), dirty: Vec::new() };
    let mut events = Events::with_capacity(1024);
    let (mut last_tick, mut accept_again) = (Instant::now(), false);
    while !st.shared.stop.load(Ordering::Relaxed) {
        let timeout = if accept_again { Duration::ZERO } else { TICK };
        if let Err(e) = el.poll.poll(&mut events, Some(timeout)) {
            if e.kind() != io::ErrorKind::Interrupted {
                tracing::error!("control channel: cannot wait for its sockets: {e}");
                std::thread::sleep(TICK);
            }
        }
        let mut accept = std::mem::take(&mut accept_again);
        for ev in events.iter() {
            match ev.token() {
                LISTENER => accept = true,
                WAKER => {}
                t => {
                    if ev.is_readable() || ev.is_read_closed() || ev.is_error() {
                        lp.read(t);
                    }
                    lp.dirty.push(t);
                }
            }
        }
        if accept {
            accept_again = lp.accept(&el);
        }
        lp.take_lines();
        lp.resume();
        lp.flush_dirty(&el);
        if last_tick.elapsed() >= TICK {
            last_tick = Instant::now();
            workers.poll();
            lp.close_stalled(&el);
        }
    }
    lp.flush_at_stop(&mut el);
    let conns: Vec<ConnId> = lp.conns.values().map(|c| c.id).collect();
    for conn in conns {
        workers.send(conn, Job::Closed { conn });
    }
    drop(lp);
    workers.stop();
}

struct Loop<'a> {
    st: &'a State,
    workers: &'a Workers,
    conns: HashMap<Token, Conn>,
    /// Connections not read until their worker has caught up.
    paused: Vec<Token>,
    /// Connections to flush this turn.
    dirty: Vec<Token>,
}

impl Loop<'_> {
    /// Accepts what waits (a bounded number per turn); true if more may wait.
    fn accept(&mut self, el: &EventLoop) -> bool {
        let cap = self.st.config.limits.total + OVER_CAP;
        for _ in 0..ACCEPTS_PER_TURN {
            let (mut stream, peer) = match el.listener.accept() {
                Ok(s) => s,
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => return false,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) => {
                    // Out of descriptors, most likely: the connection waits in the backlog.
                    tracing::warn!("control channel: cannot accept a connection: {e}");
                    return false;
                }
            };
            if self.conns.len() >= cap {
                self.st.with_plane(|p| p.refused_at_accept());
                continue;
            }
            let _ = stream.set_nodelay(true);
            let transport = match &self.st.tls {
                None => Transport::plain(),
                Some(config) => match Transport::tls(config) {
                    Ok(t) => t,
                    Err(e) => {
                        tracing::warn!("control channel: cannot start TLS for {peer}: {e}");
                        continue;
                    }
                },
            };
            let id = self.st.outboxes.open(peer);
            let t = token(id);
            if let Err(e) = el.poll.registry().register(&mut stream, t, Interest::READABLE | Interest::WRITABLE) {
                tracing::warn!("control channel: cannot watch a connection: {e}");
                self.st.outboxes.remove(id);
                continue;
            }
            tracing::debug!(conn = id, %peer, "control connection opened");
            self.workers.send(id, Job::Open { conn: id, ip: peer.ip() });
            let flow = Arc::new(Flow::default());
            self.conns.insert(t, Conn { id, stream, transport, flow, closing: false, stalled: None });
            // Bytes may have come with the connection.
            self.read(t);
            self.dirty.push(t);
        }
        true
    }

    /// Reads what `t` has for the plane, up to its share in flight.
    fn read(&mut self, t: Token) {
        let Some(c) = self.conns.get_mut(&t) else { return };
        if c.closing || c.flow.paused.load(Ordering::Acquire) {
            return;
        }
        let room = HIGH.saturating_sub(c.flow.inflight.load(Ordering::Acquire));
        let mut bytes = Vec::new();
        let got = c.transport.read(&mut c.stream, &mut bytes, room);
        if !bytes.is_empty() {
            c.flow.inflight.fetch_add(bytes.len(), Ordering::AcqRel);
            self.workers.send(c.id, Job::Bytes { conn: c.id, bytes, flow: c.flow.clone() });
        }
        match got {
            Ok(Got::Drained) => {}
            Ok(Got::Full) => {
                c.flow.paused.store(true, Ordering::Release);
                self.paused.push(t);
            }
            // What is queued still goes out, as the peer may read after it stopped writing.
            Ok(Got::Eof) => c.closing = true,
            Err(e) => {
                tracing::debug!(conn = c.id, "control connection: {e}");
                if e.kind() == io::ErrorKind::InvalidData {
                    self.st.counters.tls_failed.fetch_add(1, Ordering::Relaxed);
                }
                c.closing = true;
                // Nothing more is written to a connection that failed.
                c.stalled = Some(Instant::now() - WRITE_TIMEOUT);
            }
        }
    }

    /// Queues every line the plane has for each connection.
    fn take_lines(&mut self) {
        let (conns, dirty) = (&mut self.conns, &mut self.dirty);
        self.st.outboxes.take_ready(|conn, lines, close| {
            let t = token(conn);
            let Some(c) = conns.get_mut(&t) else { return };
            for msg in &lines {
                c.transport.queue(to_line(msg).as_bytes());
            }
            c.closing |= close;
            dirty.push(t);
        });
    }

    /// Reads again the connections whose workers have caught up.
    fn resume(&mut self) {
        let mut again = Vec::new();
        self.paused.retain(|t| match self.conns.get(t) {
            None => false,
            Some(c) if c.flow.inflight.load(Ordering::Acquire) < LOW => {
                c.flow.paused.store(false, Ordering::Release);
                again.push(*t);
                false
            }
            Some(_) => true,
        });
        for t in again {
            self.read(t);
            self.dirty.push(t);
        }
    }

    fn flush_dirty(&mut self, el: &EventLoop) {
        let mut dirty = std::mem::take(&mut self.dirty);
        dirty.sort_unstable();
        dirty.dedup();
        for t in dirty {
            self.flush(el, t);
        }
    }

    /// Writes what waits on `t`; closes it if it is done, or does not read.
    fn flush(&mut self, el: &EventLoop, t: Token) {
        let Some(c) = self.conns.get_mut(&t) else { return };
        let failed = c.stalled.is_some_and(|s| s.elapsed() >= WRITE_TIMEOUT);
        let written = !failed && c.transport.flush(&mut c.stream).is_ok();
        let done = written && c.closing && c.transport.finish() && {
            let _ = c.transport.flush(&mut c.stream);
            c.transport.pending() == 0
        };
        let pending = c.transport.pending();
        if pending == 0 {
            c.stalled = None;
        } else if c.stalled.is_none() {
            c.stalled = Some(Instant::now());
        }
        if !written || done {
            self.drop_conn(el, t);
        } else if pending > MAX_PENDING {
            tracing::warn!(conn = c.id, "control connection closed: its peer does not read ({pending} bytes waiting)");
            self.st.counters.not_reading.fetch_add(1, Ordering::Relaxed);
            self.drop_conn(el, t);
        }
    }

    /// Closes the connections whose peers have not taken their bytes in time.
    fn close_stalled(&mut self, el: &EventLoop) {
        let stalled: Vec<Token> = self
            .conns
            .iter()
            .filter(|(_, c)| c.stalled.is_some_and(|s| s.elapsed() >= WRITE_TIMEOUT))
            .map(|(t, _)| *t)
            .collect();
        for t in stalled {
            if let Some(c) = self.conns.get(&t) {
                tracing::debug!(conn = c.id, "control connection closed: its peer took nothing for {WRITE_TIMEOUT:?}");
                self.st.counters.not_reading.fetch_add(1, Ordering::Relaxed);
            }
            self.drop_conn(el, t);
        }
    }

    fn drop_conn(&mut self, el: &EventLoop, t: Token) {
        let Some(mut c) = self.conns.remove(&t) else { return };
        let _ = el.poll.registry().deregister(&mut c.stream);
        self.workers.send(c.id, Job::Closed { conn: c.id });
    }

    /// A stopping server: what is queued goes out to the peers that take it, for a moment.
    fn flush_at_stop(&mut self, el: &mut EventLoop) {
        let until = Instant::now() + FLUSH_AT_STOP;
        let mut events = Events::with_capacity(256);
        loop {
            self.take_lines();
            for c in self.conns.values_mut() {
                if c.stalled.is_none_or(|s| s.elapsed() < WRITE_TIMEOUT) {
                    let _ = c.transport.flush(&mut c.stream);
                }
            }
            let left = self.conns.values().filter(|c| c.transport.pending() > 0).count();
            if left == 0 || Instant::now() >= until {
                return;
            }
            let _ = el.poll.poll(&mut events, Some(Duration::from_millis(10)));
        }
    }
}
