//! One session seen from the client.

use std::io::{BufRead, BufReader, Write};
use std::net::{SocketAddr, TcpStream, UdpSocket};
use std::time::Duration;
use teleop_protocol::control::{self, ClientMsg, ScenarioRequest, ServerMsg};
use teleop_protocol::{MasterSample, ReplayWindow, ServerSample, SessionKey, MASTER_LEN, SERVER_LEN};

/// Why a join failed.
#[derive(Debug)]
pub enum JoinError {
    Io(std::io::Error),
    /// The server refused, with its reason and the offending field.
    Refused {
        reason: String,
        field: Option<String>,
    },
    Protocol(String),
}

impl std::fmt::Display for JoinError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            JoinError::Io(e) => write!(f, "cannot reach the server: {e}"),
            JoinError::Refused { reason, field: Some(field) } => write!(f, "refused ({field}): {reason}"),
            JoinError::Refused { reason, field: None } => write!(f, "refused: {reason}"),
            JoinError::Protocol(e) => write!(f, "unexpected answer from the server: {e}"),
        }
    }
}

impl std::error::Error for JoinError {}

impl From<std::io::Error> for JoinError {
    fn from(e: std::io::Error) -> Self {
        JoinError::Io(e)
    }
}

/// A joined session: the control connection (closing it ends the session), the UDP socket, the
/// key and the sequence state of both directions.
pub struct Connection {
    control: TcpStream,
    control_reader: BufReader<TcpStream>,
    udp: UdpSocket,
    pub session: u64,
    pub rate_hz: f64,
    key: SessionKey,
    seq: u64,
    window: ReplayWindow,
    epoch: std::time::Instant,
    /// Server samples refused, by reason.
    pub refused: u64,
    pub late: u64,
    /// Server sequence numbers never received (lost, or so late they were refused as stale).
    pub skipped: u64,
    last_sent: [u8; MASTER_LEN],
}

impl Connection {
    /// Joins `server` (its control address) with a credential and a scenario.
    pub fn join(
        server: SocketAddr,
        credential_id: &str,
        secret: &[u8],
        scenario: ScenarioRequest,
    ) -> Result<Self, JoinError> {
        Self::join_via(server, credential_id, secret, scenario, None)
    }

    /// Re-attaches to `session` after its connection was lost (within the server's grace
    /// period); the session continues with a fresh key.
    pub fn resume(server: SocketAddr, credential_id: &str, secret: &[u8], session: u64) -> Result<Self, JoinError> {
        Self::connect(
            server,
            credential_id,
            secret,
            ScenarioRequest::Builtin { name: String::new() },
            None,
            Some(session),
        )
    }

    /// As [`Connection::join`], streaming through `via` (e.g. an impairment proxy) instead of
    /// straight to the server's UDP port.
    pub fn join_via(
        server: SocketAddr,
        credential_id: &str,
        secret: &[u8],
        scenario: ScenarioRequest,
        via: Option<SocketAddr>,
    ) -> Result<Self, JoinError> {
        Self::connect(server, credential_id, secret, scenario, via, None)
    }

    fn connect(
        server: SocketAddr,
        credential_id: &str,
        secret: &[u8],
        scenario: ScenarioRequest,
        via: Option<SocketAddr>,
        resume: Option<u64>,
    ) -> Result<Self, JoinError> {
        let control = TcpStream::connect(server)?;
        control.set_nodelay(true)?;
        let mut nonce = [0u8; control::NONCE_LEN];
        getrandom::fill(&mut nonce).map_err(|e| JoinError::Protocol(e.to_string()))?;
        let join = ClientMsg::Join {
            version: teleop_protocol::PROTOCOL_VERSION,
            client: "teleop-client".into(),
            credential_id: credential_id.into(),
            nonce: control::hex(&nonce),
            proof: control::hex(&control::join_proof(secret, &nonce)),
            scenario,
            resume,
        };
        let mut writer = control.try_clone()?;
        writer.write_all(control::to_line(&join).as_bytes())?;
        let mut reader = BufReader::new(control.try_clone()?);
        let mut line = String::new();
        reader.read_line(&mut line)?;
        match control::parse_server(line.trim_end()).map_err(|e| JoinError::Protocol(e.to_string()))? {
            ServerMsg::Joined { session, nonce: server_nonce, udp_port, rate_hz, .. } => {
                let server_nonce = control::parse_nonce("server nonce", &server_nonce)
                    .map_err(|e| JoinError::Protocol(e.to_string()))?;
                let key = SessionKey::new(&control::session_key(secret, session, &nonce, &server_nonce));
                let bind: SocketAddr = if server.is_ipv4() { "0.0.0.0:0" } else { "[::]:0" }.parse().expect("literal");
                let udp = UdpSocket::bind(bind)?;
                udp.connect(via.unwrap_or(SocketAddr::new(server.ip(), udp_port)))?;
                udp.set_nonblocking(true)?;
                grow_receive_buffer(&udp, 1 << 20);
                Ok(Self {
                    control: writer,
                    control_reader: reader,
                    udp,
                    session,
                    rate_hz,
                    key,
                    seq: 0,
                    window: ReplayWindow::new(),
                    epoch: std::time::Instant::now(),
                    refused: 0,
                    late: 0,
                    skipped: 0,
                    last_sent: [0; MASTER_LEN],
                })
            }
            ServerMsg::Refused { reason, field } => Err(JoinError::Refused { reason, field }),
            other => Err(JoinError::Protocol(format!("{other:?}"))),
        }
    }

    /// The client's clock (ns since the join).
    pub fn now_ns(&self) -> u64 {
        self.epoch.elapsed().as_nanos() as u64
    }

    /// Sends one master sample (planar: the first two components).
    pub fn send(&mut self, x: [f64; 2], xd: [f64; 2], f_h: [f64; 2]) -> std::io::Result<u64> {
        self.seq += 1;
        let pad = |v: [f64; 2]| [v[0], v[1], 0.0, 0.0, 0.0, 0.0];
        let m = MasterSample {
            session: self.session,
            seq: self.seq,
            send_time_ns: self.now_ns(),
            dim: 2,
            position: pad(x),
            velocity: pad(xd),
            wrench: pad(f_h),
            wrench_measured: true,
            clutch: false,
            deadman: true,
        };
        m.encode(&self.key, &mut self.last_sent);
        self.udp.send(&self.last_sent)?;
        Ok(self.seq)
    }

    /// Sends the last datagram again, byte for byte (a network duplicate, or a replay attack:
    /// the server must refuse it).
    pub fn resend_last(&self) -> std::io::Result<()> {
        self.udp.send(&self.last_sent).map(|_| ())
    }

    /// The next valid server sample waiting, with its arrival time on the client clock, if any.
    /// Invalid, replayed and late ones are counted and skipped.
    pub fn receive_one(&mut self) -> Option<(ServerSample, u64)> {
        let mut buf = [0u8; SERVER_LEN + 1];
        while let Ok(n) = self.udp.recv(&mut buf) {
            let at = self.now_ns();
            match ServerSample::decode(&buf[..n], &self.key).and_then(|s| self.window.accept(s.seq).map(|v| (s, v))) {
                Ok((s, teleop_protocol::SeqVerdict::Newest { skipped })) => {
                    self.skipped += skipped;
                    return Some((s, at));
                }
                Ok((_, teleop_protocol::SeqVerdict::Late { .. })) => {
                    self.late += 1;
                    self.skipped = self.skipped.saturating_sub(1);
                }
                Err(_) => self.refused += 1,
            }
        }
        None
    }

    /// Waits until `deadline`, handing every valid server sample to `on_sample` the moment it
    /// arrives (so its arrival time is exact, not rounded up to the next loop iteration).
    pub fn receive_until(
        &mut self,
        deadline: std::time::Instant,
        mut on_sample: impl FnMut(ServerSample, u64),
    ) -> std::io::Result<()> {
        self.udp.set_nonblocking(false)?;
        while let Some(wait) = deadline.checked_duration_since(std::time::Instant::now()).filter(|w| !w.is_zero()) {
            self.udp.set_read_timeout(Some(wait))?;
            let mut buf = [0u8; SERVER_LEN + 1];
            match self.udp.recv(&mut buf) {
                Ok(n) => {
                    let at = self.now_ns();
                    match ServerSample::decode(&buf[..n], &self.key)
                        .and_then(|s| self.window.accept(s.seq).map(|v| (s, v)))
                    {
                        Ok((s, teleop_protocol::SeqVerdict::Newest { skipped })) => {
                            self.skipped += skipped;
                            on_sample(s, at);
                        }
                        Ok((_, teleop_protocol::SeqVerdict::Late { .. })) => {
                            self.late += 1;
                            self.skipped = self.skipped.saturating_sub(1);
                        }
                        Err(_) => self.refused += 1,
                    }
                }
                Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => break,
                Err(e) => return Err(e),
            }
        }
        self.udp.set_nonblocking(true)
    }

    /// The newest valid server sample that arrived since the last call, if any. Invalid,
    /// replayed and late ones are counted and skipped.
    pub fn receive(&mut self) -> Option<(ServerSample, u64)> {
        let mut buf = [0u8; SERVER_LEN + 1];
        let mut newest = None;
        while let Ok(n) = self.udp.recv(&mut buf) {
            let at = self.now_ns();
            match ServerSample::decode(&buf[..n], &self.key).and_then(|s| self.window.accept(s.seq).map(|v| (s, v))) {
                Ok((s, teleop_protocol::SeqVerdict::Newest { .. })) => newest = Some((s, at)),
                Ok((_, teleop_protocol::SeqVerdict::Late { .. })) => self.late += 1,
                Err(_) => self.refused += 1,
            }
        }
        newest
    }

    /// Asks for live changes (e.g. `law.assist=false`); returns the server's answer.
    pub fn reconfigure(&mut self, set: &[&str]) -> std::io::Result<ServerMsg> {
        let msg = ClientMsg::Reconfigure { set: set.iter().map(|s| s.to_string()).collect() };
        self.control.write_all(control::to_line(&msg).as_bytes())?;
        self.control.set_read_timeout(Some(Duration::from_secs(2)))?;
        let mut line = String::new();
        self.control_reader.read_line(&mut line)?;
        control::parse_server(line.trim_end())
            .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e.to_string()))
    }

    /// Drops the control connection without leaving (as a crash or a cut cable would): the
    /// server keeps the session for its grace period.
    pub fn lose_control_connection(&self) -> std::io::Result<()> {
        self.control.shutdown(std::net::Shutdown::Both)
    }

    /// Leaves the session, waits until the server has closed it (so that it sends nothing
    /// more), and returns how many valid server samples were still waiting; `refused` and
    /// `late` then hold the final counts.
    pub fn finish(&mut self) -> std::io::Result<u64> {
        self.control.write_all(control::to_line(&ClientMsg::Leave {}).as_bytes())?;
        self.control_reader.get_ref().set_read_timeout(Some(Duration::from_secs(5)))?;
        let mut rest = Vec::new();
        let _ = std::io::Read::read_to_end(&mut self.control_reader, &mut rest);
        let mut n = 0;
        while self.receive_one().is_some() {
            n += 1;
        }
        Ok(n)
    }

    /// Leaves the session (also done by dropping the connection).
    pub fn leave(mut self) -> std::io::Result<()> {
        self.control.write_all(control::to_line(&ClientMsg::Leave {}).as_bytes())
    }
}

/// A larger receive buffer, so that a client thread descheduled for a few milliseconds does not
/// lose server samples (forced past `rmem_max` when privileged).
fn grow_receive_buffer(sock: &UdpSocket, bytes: i32) {
    use std::os::fd::AsRawFd;
    let fd = sock.as_raw_fd();
    let set = |opt: libc::c_int| {
        // SAFETY: setsockopt on a socket we own with a valid int option value.
        unsafe {
            libc::setsockopt(
                fd,
                libc::SOL_SOCKET,
                opt,
                (&bytes as *const i32).cast(),
                std::mem::size_of::<i32>() as libc::socklen_t,
            )
        }
    };
    if set(libc::SO_RCVBUFFORCE) != 0 {
        set(libc::SO_RCVBUF);
    }
}
