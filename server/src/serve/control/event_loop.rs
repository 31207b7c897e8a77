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
/// How long a closed connection's input is read and dropped after our last byte, so that
/// closing with input unread (a reset, which can discard our last lines at the peer) is rare;
/// and how many sockets may linger so at once (beyond them, one is closed as it is). A
/// lingering socket counts against no cap: the plane has closed it.
const LINGER: Duration = Duration::from_millis(500);
const MAX_LINGERING: usize = 256;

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
    /// Close once what is queued is written: since when.
    closing: Option<Instant>,
    /// The peer sent its last byte; its worker closes the connection once it has handled it.
    eof: bool,
    /// Since when bytes have waited for the peer without any being taken.
    stalled: Option<Instant>,
    /// The connection failed: nothing more is written to it.
    failed: bool,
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
    let mut lp = Loop {
        st,
        workers: &workers,
        conns: HashMap::new(),
        paused: Vec::new(),
        dirty: Vec::new(),
        lingering: HashMap::new(),
    };
    let mut events = Events::with_capacity(1024);
    let (mut last_tick, mut backlog) = (Instant::now(), Backlog::Empty);
    while !st.shared.stop.load(Ordering::Relaxed) {
        let timeout = if backlog == Backlog::More { Duration::ZERO } else { TICK };
        if let Err(e) = el.poll.poll(&mut events, Some(timeout)) {
            if e.kind() != io::ErrorKind::Interrupted {
                tracing::error!("control channel: cannot wait for its sockets: {e}");
                std::thread::sleep(TICK);
            }
        }
        // A backlog left (a bounded turn, or no descriptor to take it) is tried again: the
        // listener is edge-triggered and says nothing more of what already waits.
        let mut accept = backlog != Backlog::Empty;
        for ev in events.iter() {
            match ev.token() {
                LISTENER => accept = true,
                WAKER => {}
                t if lp.lingering.contains_key(&t) => lp.discard(&el, t),
                t => {
                    if ev.is_readable() || ev.is_read_closed() || ev.is_error() {
                        lp.read(t);
                    }
                    lp.dirty.push(t);
                }
            }
        }
        if accept {
            backlog = lp.accept(&el);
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
    // (Dropping the loop closes every socket.)
    let conns: Vec<ConnId> = lp.conns.values().map(|c| c.id).collect();
    for conn in conns {
        workers.send(conn, Job::Closed { conn });
    }
    drop(lp);
    workers.stop();
}

/// What the listener may still hold after a turn of accepts.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Backlog {
    Empty,
    /// The turn's bound was reached: more at once.
    More,
    /// No descriptor (or memory) to accept with: again at the next tick.
    Starved,
}

struct Loop<'a> {
    st: &'a State,
    workers: &'a Workers,
    conns: HashMap<Token, Conn>,
    /// Connections not read until their worker has caught up.
    paused: Vec<Token>,
    /// Connections to flush this turn.
    dirty: Vec<Token>,
    /// Sockets closed for the plane, shut on our side, read until the peer's end.
    lingering: HashMap<Token, (TcpStream, Instant)>,
}

impl Loop<'_> {
    /// Accepts what waits, a bounded number per turn.
    fn accept(&mut self, el: &EventLoop) -> Backlog {
        let cap = self.st.config.limits.total + OVER_CAP;
        for _ in 0..ACCEPTS_PER_TURN {
            let (mut stream, peer) = match el.listener.accept() {
                Ok(s) => s,
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => return Backlog::Empty,
                Err(e) if starved(&e) => {
                    tracing::warn!("control channel: cannot accept a connection now: {e}");
                    return Backlog::Starved;
                }
                // One connection's trouble (aborted before it was taken, a network error): the
                // next may be fine.
                Err(e) => {
                    tracing::debug!("control channel: a connection failed at accept: {e}");
                    continue;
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
            let conn = Conn { id, stream, transport, flow, closing: None, eof: false, stalled: None, failed: false };
            self.conns.insert(t, conn);
            // Bytes may have come with the connection.
            self.read(t);
            self.dirty.push(t);
        }
        Backlog::More
    }

    /// Reads what `t` has for the plane, up to its share in flight. A connection being closed
    /// is read only to finish its TLS handshake (so that a refusal sent at once reaches the
    /// peer inside TLS), and once it lingers, read to drop what comes.
    fn read(&mut self, t: Token) {
        let Some(c) = self.conns.get_mut(&t) else { return };
        if c.failed || c.eof || c.flow.paused.load(Ordering::Acquire) {
            return;
        }
        let handshaking = c.transport.handshaking();
        if c.closing.is_some() && !handshaking {
            return;
        }
        let room = HIGH.saturating_sub(c.flow.inflight.load(Ordering::Acquire));
        let mut bytes = Vec::new();
        let got = c.transport.read(&mut c.stream, &mut bytes, room);
        if !bytes.is_empty() && c.closing.is_none() {
            c.flow.inflight.fetch_add(bytes.len(), Ordering::AcqRel);
            self.workers.send(c.id, Job::Bytes { conn: c.id, bytes, flow: c.flow.clone() });
        }
        match got {
            Ok(Got::Drained) => {}
            Ok(Got::Full) => {
                c.flow.paused.store(true, Ordering::Release);
                self.paused.push(t);
            }
            // The replies to what it sent still go out, and then it is closed: its worker
            // says when, once it has handled every byte before the end.
            Ok(Got::Eof) => {
                c.eof = true;
                self.workers.send(c.id, Job::Eof { conn: c.id });
            }
            Err(e) => {
                tracing::debug!(conn = c.id, "control connection: {e}");
                if e.kind() == io::ErrorKind::InvalidData {
                    self.st.counters.tls_failed.fetch_add(1, Ordering::Relaxed);
                }
                c.failed = true;
            }
        }
    }

    /// Drops what a lingering socket's peer still sends; closes it at its end.
    fn discard(&mut self, el: &EventLoop, t: Token) {
        let Some((sock, _)) = self.lingering.get_mut(&t) else { return };
        let mut buf = [0u8; 4096];
        loop {
            match io::Read::read(sock, &mut buf) {
                Ok(0) => break,
                Ok(_) => {}
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => return,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(_) => break,
            }
        }
        if let Some((mut sock, _)) = self.lingering.remove(&t) {
            let _ = el.poll.registry().deregister(&mut sock);
        }
    }

    /// Everything is written: the plane hears the connection is closed, our side is shut, and
    /// the socket lingers (reading and dropping) until the peer's end.
    fn linger(&mut self, el: &EventLoop, t: Token) {
        let Some(mut c) = self.conns.remove(&t) else { return };
        self.workers.send(c.id, Job::Closed { conn: c.id });
        let _ = c.stream.shutdown(std::net::Shutdown::Write);
        if self.lingering.len() >= MAX_LINGERING {
            let _ = el.poll.registry().deregister(&mut c.stream);
            return;
        }
        self.lingering.insert(t, (c.stream, Instant::now()));
        self.discard(el, t);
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
            if close && c.closing.is_none() {
                c.closing = Some(Instant::now());
            }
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

    /// Writes what waits on `t`; once a closing connection has written everything, shuts its
    /// side and lingers; closes it if it failed or does not read.
    fn flush(&mut self, el: &EventLoop, t: Token) {
        let Some(c) = self.conns.get_mut(&t) else { return };
        if c.failed {
            return self.drop_conn(el, t);
        }
        let wrote = match c.transport.flush(&mut c.stream) {
            Ok(n) => n,
            Err(e) => {
                tracing::debug!(conn = c.id, "control connection: {e}");
                return self.drop_conn(el, t);
            }
        };
        if c.closing.is_some() && !c.transport.handshaking() && c.transport.finish() {
            if let Err(e) = c.transport.flush(&mut c.stream) {
                tracing::debug!(conn = c.id, "control connection: {e}");
                return self.drop_conn(el, t);
            }
        }
        let pending = c.transport.pending();
        if pending == 0 {
            c.stalled = None;
        } else if wrote > 0 || c.stalled.is_none() {
            c.stalled = Some(Instant::now());
        }
        if pending > MAX_PENDING {
            tracing::warn!(conn = c.id, "control connection closed: its peer does not read ({pending} bytes waiting)");
            self.st.counters.not_reading.fetch_add(1, Ordering::Relaxed);
            return self.drop_conn(el, t);
        }
        let finished = c.closing.is_some() && !c.transport.handshaking() && c.transport.finished() && pending == 0;
        if finished {
            self.linger(el, t);
        }
    }

    /// Closes the connections whose peers have not taken their bytes in time, those whose
    /// close has waited too long (a TLS handshake never finished), and those done lingering.
    fn close_stalled(&mut self, el: &EventLoop) {
        let due: Vec<(Token, bool)> = self
            .conns
            .iter()
            .filter_map(|(t, c)| {
                if late_by(c.closing, WRITE_TIMEOUT) {
                    Some((*t, false))
                } else if late_by(c.stalled, WRITE_TIMEOUT) {
                    Some((*t, true))
                } else {
                    None
                }
            })
            .collect();
        let done: Vec<Token> =
            self.lingering.iter().filter(|(_, (_, since))| since.elapsed() >= LINGER).map(|(t, _)| *t).collect();
        for t in done {
            if let Some((mut sock, _)) = self.lingering.remove(&t) {
                let _ = el.poll.registry().deregister(&mut sock);
            }
        }
        for (t, stalled) in due {
            if let Some(c) = self.conns.get(&t).filter(|_| stalled) {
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

    /// A stopping server: what is queued goes out to the peers that take it, for a moment,
    /// with TLS's close_notify after it.
    fn flush_at_stop(&mut self, el: &mut EventLoop) {
        let until = Instant::now() + FLUSH_AT_STOP;
        let mut events = Events::with_capacity(256);
        loop {
            self.take_lines();
            let mut left = 0;
            for c in self.conns.values_mut().filter(|c| !c.failed) {
                let ok = c.transport.flush(&mut c.stream).is_ok()
                    && (c.transport.handshaking() || !c.transport.finish() || c.transport.flush(&mut c.stream).is_ok());
                if !ok {
                    c.failed = true;
                } else if c.transport.pending() > 0 && !late_by(c.stalled, WRITE_TIMEOUT) {
                    left += 1;
                }
            }
            if left == 0 || Instant::now() >= until {
                return;
            }
            let _ = el.poll.poll(&mut events, Some(Duration::from_millis(10)));
        }
    }
}

fn late_by(since: Option<Instant>, limit: Duration) -> bool {
    since.is_some_and(|s| s.elapsed() >= limit)
}

/// An accept error that is the server's (no descriptor, no memory), not the connection's.
fn starved(e: &io::Error) -> bool {
    matches!(e.raw_os_error(), Some(libc::EMFILE | libc::ENFILE | libc::ENOBUFS | libc::ENOMEM))
}
