//! One control connection's bytes between its non-blocking socket and the control plane:
//! plaintext (loopback, or where the operator insists) or TLS 1.3 (rustls, sans-IO: the event
//! loop moves the bytes, rustls only transforms them).

use std::io::{self, Read, Write};
use std::sync::Arc;

/// How far a read got.
#[derive(Debug, PartialEq, Eq)]
pub enum Got {
    /// The socket has nothing more now.
    Drained,
    /// `max` bytes were read; the socket may hold more (come back when the plane has caught up).
    Full,
    /// The peer closed its side.
    Eof,
}

enum Kind {
    Plain,
    Tls(Box<rustls::ServerConnection>),
}

/// A connection's transport, and the plaintext waiting to go out on it.
pub struct Transport {
    kind: Kind,
    out: Vec<u8>,
    /// How much of `out` is written (to the socket, or into the TLS session).
    sent: usize,
    /// TLS's close_notify is queued.
    notified: bool,
}

impl Transport {
    pub fn plain() -> Self {
        Self { kind: Kind::Plain, out: Vec::new(), sent: 0, notified: false }
    }

    pub fn tls(config: &Arc<rustls::ServerConfig>) -> Result<Self, rustls::Error> {
        let conn = rustls::ServerConnection::new(config.clone())?;
        Ok(Self { kind: Kind::Tls(Box::new(conn)), out: Vec::new(), sent: 0, notified: false })
    }

    /// Reads what `sock` has (at most about `max` bytes of plaintext) and appends its
    /// plaintext to `into`.
    pub fn read(&mut self, sock: &mut (impl Read + Write), into: &mut Vec<u8>, max: usize) -> io::Result<Got> {
        let mut buf = [0u8; 16 * 1024];
        let start = into.len();
        match &mut self.kind {
            Kind::Plain => loop {
                if into.len() - start >= max {
                    return Ok(Got::Full);
                }
                match sock.read(&mut buf) {
                    Ok(0) => return Ok(Got::Eof),
                    Ok(n) => into.extend_from_slice(&buf[..n]),
                    Err(e) if e.kind() == io::ErrorKind::WouldBlock => return Ok(Got::Drained),
                    Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                    Err(e) => return Err(e),
                }
            },
            Kind::Tls(tls) => loop {
                // What rustls has decrypted already comes first.
                loop {
                    if into.len() - start >= max {
                        return Ok(Got::Full);
                    }
                    match tls.reader().read(&mut buf) {
                        Ok(0) => return Ok(Got::Eof),
                        Ok(n) => into.extend_from_slice(&buf[..n]),
                        Err(e) if e.kind() == io::ErrorKind::WouldBlock => break,
                        // The peer closed the TCP connection without TLS's close_notify.
                        Err(e) if e.kind() == io::ErrorKind::UnexpectedEof => return Ok(Got::Eof),
                        Err(e) => return Err(e),
                    }
                }
                match tls.read_tls(sock) {
                    Ok(0) => return Ok(Got::Eof),
                    Ok(_) => {
                        if let Err(e) = tls.process_new_packets() {
                            // The alert that says why goes out if the peer takes it.
                            let _ = tls.write_tls(sock);
                            return Err(io::Error::new(io::ErrorKind::InvalidData, e));
                        }
                    }
                    Err(e) if e.kind() == io::ErrorKind::WouldBlock => return Ok(Got::Drained),
                    Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                    Err(e) => return Err(e),
                }
            },
        }
    }

    /// Queues plaintext to go out.
    pub fn queue(&mut self, bytes: &[u8]) {
        self.out.extend_from_slice(bytes);
    }

    /// Tells the peer (over TLS) that nothing more comes, once every line queued is in the
    /// session; false while some are not (flush, then call again).
    pub fn finish(&mut self) -> bool {
        self.flush_into_tls();
        if self.sent < self.out.len() {
            return false;
        }
        if let Kind::Tls(tls) = &mut self.kind {
            if !self.notified {
                tls.send_close_notify();
                self.notified = true;
            }
        }
        true
    }

    /// Whether [`finish`](Self::finish) has said its last (always, in plaintext, once every
    /// line is written).
    pub fn finished(&self) -> bool {
        matches!(self.kind, Kind::Plain) || self.notified
    }

    /// A TLS handshake not yet complete: lines wait for it in our queue, not in the session.
    pub fn handshaking(&self) -> bool {
        matches!(&self.kind, Kind::Tls(tls) if tls.is_handshaking())
    }

    /// Moves queued plaintext into the TLS session, as much as its buffer takes, once its
    /// handshake is done (before, rustls would hold it where `pending` cannot see it).
    fn flush_into_tls(&mut self) {
        if let Kind::Tls(tls) = &mut self.kind {
            while !tls.is_handshaking() && self.sent < self.out.len() {
                match tls.writer().write(&self.out[self.sent..]) {
                    Ok(0) | Err(_) => break,
                    Ok(n) => self.sent += n,
                }
            }
        }
    }

    /// Writes what waits, until the socket takes no more; how many bytes the socket took.
    pub fn flush(&mut self, sock: &mut (impl Read + Write)) -> io::Result<usize> {
        let mut wrote = 0;
        loop {
            let progressed = match &mut self.kind {
                Kind::Plain => {
                    if self.sent == self.out.len() {
                        break;
                    }
                    match sock.write(&self.out[self.sent..]) {
                        Ok(0) => return Err(io::ErrorKind::WriteZero.into()),
                        Ok(n) => {
                            self.sent += n;
                            wrote += n;
                            true
                        }
                        Err(e) if e.kind() == io::ErrorKind::WouldBlock => false,
                        Err(e) if e.kind() == io::ErrorKind::Interrupted => true,
                        Err(e) => return Err(e),
                    }
                }
                Kind::Tls(_) => {
                    self.flush_into_tls();
                    let Kind::Tls(tls) = &mut self.kind else { unreachable!() };
                    if !tls.wants_write() {
                        break;
                    }
                    match tls.write_tls(sock) {
                        Ok(0) => return Err(io::ErrorKind::WriteZero.into()),
                        Ok(n) => {
                            wrote += n;
                            true
                        }
                        Err(e) if e.kind() == io::ErrorKind::WouldBlock => false,
                        Err(e) if e.kind() == io::ErrorKind::Interrupted => true,
                        Err(e) => return Err(e),
                    }
                }
            };
            if !progressed {
                break;
            }
        }
        if self.sent == self.out.len() {
            self.out.clear();
            self.sent = 0;
            // A connection that once held a backlog does not keep its memory.
            if self.out.capacity() > 64 * 1024 {
                self.out.shrink_to(16 * 1024);
            }
        } else if self.sent > 64 * 1024 {
            self.out.drain(..self.sent);
            self.sent = 0;
        }
        Ok(wrote)
    }

    /// Bytes still to go out (plaintext not yet taken, or TLS records not yet written).
    pub fn pending(&self) -> usize {
        let tls = match &self.kind {
            Kind::Plain => 0,
            Kind::Tls(tls) => usize::from(tls.wants_write()),
        };
        self.out.len() - self.sent + tls
    }
}
