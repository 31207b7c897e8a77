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
    /// How [`receive_until`](Self::receive_until) waits. On (the default): to the microsecond
    /// (`ppoll`), so a tick ends at its deadline, at the price of a second wake-up a tick (at
    /// the deadline, beside the sample's arrival). Off: a blocking read under the socket's read
    /// timeout, which the kernel rounds up to its tick (8 ms measured for 0.5 ms at 250 Hz), so
    /// a tick ends at the first sample after its deadline, waking once. Measured: a served
    /// model-mediated session across 150 ms, 1.2–2.0 mm of tail ‖e₁₂‖ on, 2.5–9.0 mm off (its
    /// bound 2.05 mm); 32 clients at 1 kHz in one process on two cores, 1–23 % of their samples
    /// lost on, none off (the server starved of the cores). Off for many clients in one process.
    pub precise_wait: bool,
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
            precise_wait: true,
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
        if !self.precise_wait {
            return self.receive_coarsely_until(deadline, &mut on_sample);
        }
        let mut buf = [0u8; BUF];
        loop {
            // The socket stays non-blocking: drain what is there, then wait for more with a
            // timeout kept to the microsecond (`ppoll`).
            loop {
                match self.udp.recv(&mut buf) {
                    Ok(n) => {
                        let at = self.now_ns();
                        if let Some(s) = self.accept(&buf[..n], at) {
                            on_sample(s, at);
                        }
                    }
                    Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                    Err(e) => return Err(e),
                }
            }
            match deadline.checked_duration_since(std::time::Instant::now()).filter(|w| !w.is_zero()) {
                Some(wait) => wait_readable(&self.udp, wait),
                None => return Ok(()),
            }
        }
    }

    /// The wait with [`precise_wait`](Self::precise_wait) off: a blocking read under the
    /// socket's read timeout.
    fn receive_coarsely_until(
        &mut self,
        deadline: std::time::Instant,
        on_sample: &mut impl FnMut(S, u64),
    ) -> std::io::Result<()> {
        self.udp.set_nonblocking(false)?;
        let result = self.receive_blocking_until(deadline, on_sample);
        // Non-blocking again whatever happened: `receive` and `receive_one` rely on it.
        let restored = self.udp.set_nonblocking(true);
        result.and(restored)
    }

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

/// Waits up to `timeout` for the socket to be readable. `ppoll` because its timeout is kept to
/// the microsecond, where a socket's read timeout (and `poll`'s milliseconds) is rounded up to
/// the kernel's tick: up to 4 ms at 250 Hz, 8 ms measured.
pub(crate) fn wait_readable(sock: &UdpSocket, timeout: std::time::Duration) {
    use std::os::fd::AsRawFd;
    let mut fd = libc::pollfd { fd: sock.as_raw_fd(), events: libc::POLLIN, revents: 0 };
    let ts = libc::timespec { tv_sec: timeout.as_secs() as libc::time_t, tv_nsec: timeout.subsec_nanos() as _ };
    // SAFETY: one valid pollfd, a valid timespec, no signal mask. An error (EINTR) only means
    // the caller's loop comes round sooner.
    unsafe { libc::ppoll(&mut fd, 1, &ts, std::ptr::null()) };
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

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, Instant};

    /// A tick with nothing to receive ends at its deadline, not at the kernel's next tick: 200
    /// ticks of 1 ms on a silent socket, counted by how late each wait ended. A wait rounded up
    /// to the kernel's tick (a socket read timeout: 4 ms at 250 Hz, 8 ms measured) ends more than
    /// 3 ms late every time; a loaded machine wakes that late now and then, not for a quarter of
    /// the ticks.
    #[test]
    fn a_silent_tick_ends_at_its_deadline_not_at_the_kernels_next_tick() {
        let udp = UdpSocket::bind("127.0.0.1:0").unwrap();
        udp.set_nonblocking(true).unwrap();
        let mut down = Downlink::<ServerSample>::new(udp, SessionKey::new(&[7; 32]));
        let start = Instant::now();
        let ticks = 200;
        let mut very_late = 0;
        for k in 1..=ticks {
            let deadline = start + Duration::from_millis(k);
            down.receive_until(deadline, |_, _| panic!("nothing was sent")).unwrap();
            if Instant::now() > deadline + Duration::from_millis(3) {
                very_late += 1;
            }
        }
        assert!(very_late * 4 < ticks, "{very_late} of {ticks} silent ticks ended more than 3 ms late");
    }
}
