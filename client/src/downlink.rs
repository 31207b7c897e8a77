//! The server → client stream of one subscription (a master's session, an observer's, a task
//! supervisor's): the UDP socket, the key, the replay window and the counts of what was refused.

use std::net::UdpSocket;
use teleop_protocol::{DecodeError, ReplayWindow, SeqVerdict, ServerSample, SessionKey, TaskSample};

/// A datagram the server streams: a teleoperation [`ServerSample`] or a [`TaskSample`].
pub trait Sample: Sized {
    fn decode(buf: &[u8], key: &SessionKey) -> Result<Self, DecodeError>;
    fn seq(&self) -> u64;
    fn send_time_ns(&self) -> u64;
}

impl Sample for ServerSample {
    fn decode(buf: &[u8], key: &SessionKey) -> Result<Self, DecodeError> {
        ServerSample::decode(buf, key)
    }
    fn seq(&self) -> u64 {
        self.seq
    }
    fn send_time_ns(&self) -> u64 {
        self.send_time_ns
    }
}

impl Sample for TaskSample {
    fn decode(buf: &[u8], key: &SessionKey) -> Result<Self, DecodeError> {
        TaskSample::decode(buf, key)
    }
    fn seq(&self) -> u64 {
        self.seq
    }
    fn send_time_ns(&self) -> u64 {
        self.send_time_ns
    }
}

/// Larger than any sample, so that an oversized datagram is seen as such.
const BUF: usize = 512;

pub struct Downlink<S: Sample = ServerSample> {
    pub(crate) udp: UdpSocket,
    key: SessionKey,
    window: ReplayWindow,
    epoch: std::time::Instant,
    /// Server samples refused (bad tag, bad length, bad values…).
    pub refused: u64,
    /// Older than the newest already received: counted, not used.
    pub late: u64,
    /// Server sequence numbers never received (lost, or so late they were refused as stale).
    pub skipped: u64,
    /// The newest server sample's send time (server clock) and its arrival (client clock),
    /// echoed in master samples so that the server measures every client's round trip.
    pub(crate) newest: Option<(u64, u64)>,
    kind: std::marker::PhantomData<S>,
}

impl<S: Sample> Downlink<S> {
    pub(crate) fn new(udp: UdpSocket, key: SessionKey) -> Self {
        Self {
            udp,
            key,
            window: ReplayWindow::new(),
            epoch: std::time::Instant::now(),
            refused: 0,
            late: 0,
            skipped: 0,
            newest: None,
            kind: std::marker::PhantomData,
        }
    }

    /// The client's clock (ns since the subscription started).
    pub fn now_ns(&self) -> u64 {
        self.epoch.elapsed().as_nanos() as u64
    }

    /// Decodes and sequences one datagram; `Some` for a new valid sample.
    fn accept(&mut self, data: &[u8], at: u64) -> Option<S> {
        match S::decode(data, &self.key).and_then(|s| self.window.accept(s.seq()).map(|v| (s, v))) {
            Ok((s, SeqVerdict::Newest { skipped })) => {
                self.skipped += skipped;
                self.newest = Some((s.send_time_ns(), at));
                Some(s)
            }
            Ok((_, SeqVerdict::Late { .. })) => {
                self.late += 1;
                self.skipped = self.skipped.saturating_sub(1);
                None
            }
            Err(_) => {
                self.refused += 1;
                None
            }
        }
    }

    /// The next valid server sample waiting, with its arrival time, if any.
    pub fn receive_one(&mut self) -> Option<(S, u64)> {
        let mut buf = [0u8; BUF];
        while let Ok(n) = self.udp.recv(&mut buf) {
            let at = self.now_ns();
            if let Some(s) = self.accept(&buf[..n], at) {
                return Some((s, at));
            }
        }
        None
    }

    /// The newest valid server sample that arrived since the last call, if any.
    pub fn receive(&mut self) -> Option<(S, u64)> {
        let mut newest = None;
        while let Some(s) = self.receive_one() {
            newest = Some(s);
        }
        newest
    }

    /// Waits until `deadline`, handing every valid server sample to `on_sample` the moment it
    /// arrives (so its arrival time is exact, not rounded up to the next loop iteration).
    pub fn receive_until(
        &mut self,
        deadline: std::time::Instant,
        mut on_sample: impl FnMut(S, u64),
    ) -> std::io::Result<()> {
        self.udp.set_nonblocking(false)?;
        let result = self.receive_blocking_until(deadline, &mut on_sample);
        // Non-blocking again whatever happened: `receive` and `receive_one` rely on it.
        let restored = self.udp.set_nonblocking(true);
        result.and(restored)
    }

    // The wait is a blocking read under the socket's read timeout, which the kernel rounds up
    // to its tick (8 ms measured for 0.5 ms at 250 Hz): a tick ends at the first server sample
    // after its deadline, or that late when none comes. A wait kept to the microsecond (ppoll)
    // was measured too: it costs a second wake-up per tick, and 32 clients at 1 kHz on two
    // cores then lost a tenth of their samples to the starved server where this wait loses none.
    // Phase-locked masters (a sample's reply arriving just before the client's deadline) would
    // make the precise wait free.
    fn receive_blocking_until(
        &mut self,
        deadline: std::time::Instant,
        on_sample: &mut impl FnMut(S, u64),
    ) -> std::io::Result<()> {
        while let Some(wait) = deadline.checked_duration_since(std::time::Instant::now()).filter(|w| !w.is_zero()) {
            self.udp.set_read_timeout(Some(wait))?;
            let mut buf = [0u8; BUF];
            match self.udp.recv(&mut buf) {
                Ok(n) => {
                    let at = self.now_ns();
                    if let Some(s) = self.accept(&buf[..n], at) {
                        on_sample(s, at);
                    }
                }
                Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => break,
                Err(e) => return Err(e),
            }
        }
        Ok(())
    }
}

/// A larger receive buffer, so that a client thread descheduled for a few milliseconds does not
/// lose server samples (forced past `rmem_max` when privileged).
pub(crate) fn grow_receive_buffer(sock: &UdpSocket, bytes: i32) {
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
