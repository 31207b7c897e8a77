//! The servo thread's end of the stream socket, and the receive thread's arrival stamps.
//!
//! **Sending.** Each session's sample to its master (or a task's supervisor) is sealed by the
//! servo thread right after the session's tick and sent from there, a few sessions' samples at a
//! time in one non-blocking `sendmmsg`: no thread wakes between the law's output and the wire.
//! Before, the send thread was unparked after the tick and sent; its wake-up (tens of µs on a
//! virtual machine) was in every round trip. Observers' samples, the recording, the events, the
//! live views and the ROS 2 bridge stay on the send thread.
//!
//! **Receiving** stays on the receive thread (authentication off the servo thread: a flood of
//! forged datagrams costs that thread, not the servo loop), but every datagram is stamped with
//! the kernel's arrival time (`SO_TIMESTAMPNS`), so the receive thread's wake-up counts as the
//! sample's wait in the server, where it belongs, and not as the network's share. The wake-up is
//! measured on its own ([`Arrival::woke_after_ns`]).
//!
//! Everything here is preallocated: [`Outgoing::new`] sizes the batch for every slot, and
//! queuing and flushing allocate nothing.

use super::registry::NetCounters;
use super::servo::{OutTick, Outbound, Slot};
use std::net::{SocketAddr, SocketAddrV4, SocketAddrV6, UdpSocket};
use std::os::fd::{AsRawFd, RawFd};
use std::sync::atomic::Ordering;
use std::sync::Arc;
use teleop_protocol::{SessionKey, SERVER_LEN, TASK_LEN};

/// What the servo thread needs to send a session's samples itself: handed over with the
/// session, freed off the servo thread with it.
pub struct Wire {
    pub session: u64,
    pub key: SessionKey,
    pub dim: u8,
    /// Where the samples go: a master's address comes with its first datagram (and follows it
    /// when it moves); a supervisor's is known at admission.
    pub peer: Option<SocketAddr>,
    /// Server samples numbered so far: the servo thread numbers every output, whichever thread
    /// sends it and to whom, so that a master sees one sequence and an observer the same one.
    pub seq: u64,
}

/// Who sends the masters' samples: the servo thread while it has time to spare, else the send
/// thread. Sending costs the servo thread microseconds per datagram (on the development
/// machine's loopback 4–6 µs, more than a session's law: BENCHMARKS.md), which would halve the
/// sessions a servo thread steps; the send thread costs the round trip its wake-up instead
/// (tens of µs). So the servo thread sends while its tick, sends included, would take under
/// [`ENTER`] of the period, and hands over above [`LEAVE`].
#[derive(Clone, Copy, Debug)]
pub struct SendPolicy {
    here: bool,
    /// Sends here whatever they cost (the servo bench, measuring that cost).
    always: bool,
    /// Smoothed cost of one datagram on the servo thread, and of a tick's work without sends (ns).
    per_datagram_ns: f64,
    work_ns: f64,
}

/// Share of the period under which the servo thread takes the sends back.
pub const ENTER: f64 = 0.4;
/// Share of the period over which it hands them to the send thread.
pub const LEAVE: f64 = 0.6;

impl Default for SendPolicy {
    fn default() -> Self {
        // Until measured, a datagram is taken to cost what it does on a virtual machine.
        Self { here: true, always: false, per_datagram_ns: 5_000.0, work_ns: 0.0 }
    }
}

impl SendPolicy {
    /// The servo thread sends every sample itself, whatever it costs.
    pub fn always() -> Self {
        Self { always: true, ..Self::default() }
    }

    /// Whether the servo thread sends this tick's samples itself.
    pub fn here(&self) -> bool {
        self.here || self.always
    }

    /// After a tick of `tick_ns` of work, `send_ns` of it sending `sent` datagrams, for
    /// `receivers` sessions with somewhere to send to: who sends the next tick's.
    pub fn after_tick(&mut self, tick_ns: u64, send_ns: u64, sent: u64, receivers: u64, period_ns: u64) {
        const SMOOTH: f64 = 0.1;
        if sent > 0 {
            self.per_datagram_ns += SMOOTH * (send_ns as f64 / sent as f64 - self.per_datagram_ns);
        }
        self.work_ns += SMOOTH * (tick_ns.saturating_sub(send_ns) as f64 - self.work_ns);
        let with_sends = self.work_ns + receivers as f64 * self.per_datagram_ns;
        let period = period_ns as f64;
        if self.here && with_sends > LEAVE * period {
            self.here = false;
        } else if !self.here && with_sends < ENTER * period {
            self.here = true;
        }
    }
}

/// Most datagrams queued before a batch is sent.
const BATCH: usize = 16;
/// Oldest a queued datagram may be before its batch is sent (ns), as the server sends: at once.
/// Batching saves system calls, but the sample waits for the next sessions' ticks with its
/// stamp already sealed, which the round trip counts as the network's (BENCHMARKS.md, "The
/// servo thread's sends").
pub const MAX_QUEUED_NS: u64 = 0;

/// The servo thread's preallocated batch of outgoing datagrams.
pub struct Outgoing {
    socket: UdpSocket,
    epoch_ns: u64,
    counters: Arc<NetCounters>,
    max_queued_ns: u64,
    /// Who sends: this batch, or the send thread.
    pub policy: SendPolicy,
    bufs: Box<[[u8; SERVER_LEN]]>,
    lens: Box<[usize]>,
    addrs: Box<[libc::sockaddr_storage]>,
    addr_lens: Box<[libc::socklen_t]>,
    slots: Box<[usize]>,
    iov: Box<[libc::iovec]>,
    msgs: Box<[libc::mmsghdr]>,
    queued: usize,
    oldest_ns: u64,
}

// SAFETY: the raw pointers in `iov` and `msgs` point into this struct's own boxed buffers and
// are rewritten before every use; nothing else holds them.
unsafe impl Send for Outgoing {}

impl Outgoing {
    /// A batch sending on `socket`, whose stamps count from `epoch_ns` (CLOCK_MONOTONIC), counting
    /// into `counters` (`sent`, `send_failed`, `send_batches`), and sending a batch once its
    /// oldest datagram is `max_queued_ns` old ([`MAX_QUEUED_NS`] in the server; `u64::MAX`: at
    /// the end of the tick).
    pub fn new(
        socket: UdpSocket,
        epoch_ns: u64,
        counters: Arc<NetCounters>,
        max_queued_ns: u64,
        policy: SendPolicy,
    ) -> Self {
        // SAFETY: all-zero is a valid value of these plain C structs.
        let zeroed = || unsafe { std::mem::zeroed::<libc::sockaddr_storage>() };
        Self {
            socket,
            epoch_ns,
            counters,
            max_queued_ns,
            policy,
            bufs: vec![[0u8; SERVER_LEN]; BATCH].into_boxed_slice(),
            lens: vec![0; BATCH].into_boxed_slice(),
            addrs: (0..BATCH).map(|_| zeroed()).collect(),
            addr_lens: vec![0; BATCH].into_boxed_slice(),
            slots: vec![0; BATCH].into_boxed_slice(),
            iov: (0..BATCH).map(|_| libc::iovec { iov_base: std::ptr::null_mut(), iov_len: 0 }).collect(),
            // SAFETY: as above.
            msgs: (0..BATCH).map(|_| unsafe { std::mem::zeroed::<libc::mmsghdr>() }).collect(),
            queued: 0,
            oldest_ns: 0,
        }
    }

    /// The server clock (ns since the server started) at `mono_ns` (CLOCK_MONOTONIC).
    pub fn server_ns(&self, mono_ns: u64) -> u64 {
        mono_ns.saturating_sub(self.epoch_ns)
    }

    /// Seals slot `slot`'s output (numbered `out.seq`) for its peer at `now_ns` (CLOCK_MONOTONIC)
    /// and queues it; sends the batch when it is full. False (nothing queued) without a peer.
    pub fn queue(&mut self, wire: &Wire, slot: usize, out: &Outbound, now_ns: u64, slots: &[Slot]) -> bool {
        let Some(peer) = wire.peer else { return false };
        if self.queued == BATCH {
            self.flush(slots);
        }
        let i = self.queued;
        let send_time_ns = self.server_ns(now_ns);
        self.lens[i] = seal(wire, out, send_time_ns, &mut self.bufs[i]);
        self.addr_lens[i] = write_addr(&peer, &mut self.addrs[i]);
        self.slots[i] = slot;
        if i == 0 {
            self.oldest_ns = now_ns;
        }
        self.queued += 1;
        true
    }

    /// Sends the batch if its oldest datagram has waited long enough by `now_ns`.
    pub fn flush_if_due(&mut self, now_ns: u64, slots: &[Slot]) {
        if self.queued > 0 && now_ns.saturating_sub(self.oldest_ns) >= self.max_queued_ns {
            self.flush(slots);
        }
    }

    /// Sends every queued datagram, without blocking: what the kernel refuses is counted.
    pub fn flush(&mut self, slots: &[Slot]) {
        let n = self.queued;
        if n == 0 {
            return;
        }
        for i in 0..n {
            self.iov[i] = libc::iovec { iov_base: self.bufs[i].as_mut_ptr().cast(), iov_len: self.lens[i] };
            let h = &mut self.msgs[i].msg_hdr;
            h.msg_name = (&mut self.addrs[i] as *mut libc::sockaddr_storage).cast();
            h.msg_namelen = self.addr_lens[i];
            h.msg_iov = &mut self.iov[i];
            h.msg_iovlen = 1;
            h.msg_control = std::ptr::null_mut();
            h.msg_controllen = 0;
            h.msg_flags = 0;
        }
        let fd = self.socket.as_raw_fd();
        let mut from = 0;
        // Each call sends what it can; a datagram the kernel refuses is skipped and counted.
        while from < n {
            // SAFETY: `msgs[from..n]` are initialised above and point into our own buffers,
            // which outlive the call; MSG_DONTWAIT makes it non-blocking whatever the socket.
            let r = unsafe {
                libc::sendmmsg(fd, self.msgs[from..].as_mut_ptr(), (n - from) as libc::c_uint, libc::MSG_DONTWAIT)
            };
            let st = &self.counters;
            st.send_batches.fetch_add(1, Ordering::Relaxed);
            let sent = if r < 0 { 0 } else { r as usize };
            for &slot in &self.slots[from..from + sent] {
                slots[slot].sent.fetch_add(1, Ordering::Relaxed);
            }
            st.sent.fetch_add(sent as u64, Ordering::Relaxed);
            from += sent;
            if sent == 0 {
                st.send_failed.fetch_add(1, Ordering::Relaxed);
                from += 1;
            }
        }
        self.queued = 0;
    }
}

/// Seals `out` as the datagram its receiver gets; its length.
fn seal(wire: &Wire, out: &Outbound, send_time_ns: u64, buf: &mut [u8; SERVER_LEN]) -> usize {
    match &out.tick {
        OutTick::Teleop(t) => {
            super::samples::server_sample(wire.session, out.seq, send_time_ns, wire.dim, t, out).encode(&wire.key, buf);
            SERVER_LEN
        }
        OutTick::Teleop3(t) => {
            super::samples::server_sample3(wire.session, out.seq, send_time_ns, t, out).encode(&wire.key, buf);
            SERVER_LEN
        }
        OutTick::Task { tick, state, .. } => {
            let task: &mut [u8; TASK_LEN] = (&mut buf[..TASK_LEN]).try_into().expect("a task sample fits");
            super::samples::task_sample(wire.session, out.seq, send_time_ns, &tick.frame(), *state)
                .encode(&wire.key, task);
            TASK_LEN
        }
    }
}

/// Writes `a` as a C socket address; its length.
fn write_addr(a: &SocketAddr, out: &mut libc::sockaddr_storage) -> libc::socklen_t {
    match a {
        SocketAddr::V4(v4) => {
            // SAFETY: sockaddr_storage is large and aligned enough for any socket address.
            let sin = unsafe { &mut *(out as *mut libc::sockaddr_storage).cast::<libc::sockaddr_in>() };
            sin.sin_family = libc::AF_INET as libc::sa_family_t;
            sin.sin_port = v4.port().to_be();
            sin.sin_addr = libc::in_addr { s_addr: u32::from_ne_bytes(v4.ip().octets()) };
            std::mem::size_of::<libc::sockaddr_in>() as libc::socklen_t
        }
        SocketAddr::V6(v6) => {
            // SAFETY: as above.
            let sin6 = unsafe { &mut *(out as *mut libc::sockaddr_storage).cast::<libc::sockaddr_in6>() };
            sin6.sin6_family = libc::AF_INET6 as libc::sa_family_t;
            sin6.sin6_port = v6.port().to_be();
            sin6.sin6_flowinfo = v6.flowinfo();
            sin6.sin6_addr = libc::in6_addr { s6_addr: v6.ip().octets() };
            sin6.sin6_scope_id = v6.scope_id();
            std::mem::size_of::<libc::sockaddr_in6>() as libc::socklen_t
        }
    }
}

/// Reads a C socket address the kernel wrote (`None`: not IPv4 or IPv6).
fn read_addr(a: &libc::sockaddr_storage, len: libc::socklen_t) -> Option<SocketAddr> {
    match a.ss_family as libc::c_int {
        libc::AF_INET if len as usize >= std::mem::size_of::<libc::sockaddr_in>() => {
            // SAFETY: the family says the storage holds a sockaddr_in, and it is long enough.
            let sin = unsafe { &*(a as *const libc::sockaddr_storage).cast::<libc::sockaddr_in>() };
            let ip = std::net::Ipv4Addr::from(sin.sin_addr.s_addr.to_ne_bytes());
            Some(SocketAddr::V4(SocketAddrV4::new(ip, u16::from_be(sin.sin_port))))
        }
        libc::AF_INET6 if len as usize >= std::mem::size_of::<libc::sockaddr_in6>() => {
            // SAFETY: as above, for sockaddr_in6.
            let sin6 = unsafe { &*(a as *const libc::sockaddr_storage).cast::<libc::sockaddr_in6>() };
            let ip = std::net::Ipv6Addr::from(sin6.sin6_addr.s6_addr);
            Some(SocketAddr::V6(SocketAddrV6::new(
                ip,
                u16::from_be(sin6.sin6_port),
                sin6.sin6_flowinfo,
                sin6.sin6_scope_id,
            )))
        }
        _ => None,
    }
}

/// Asks the kernel to stamp every datagram's arrival on `fd` (`SO_TIMESTAMPNS`); false if it
/// refuses (arrivals are then stamped when read).
pub fn stamp_arrivals(fd: RawFd) -> bool {
    let on: libc::c_int = 1;
    // SAFETY: setsockopt on a socket we own with a valid int option value.
    unsafe {
        libc::setsockopt(
            fd,
            libc::SOL_SOCKET,
            libc::SO_TIMESTAMPNS,
            (&on as *const libc::c_int).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        ) == 0
    }
}

/// A datagram read by the receive thread.
#[derive(Clone, Copy, Debug)]
pub struct Arrival {
    pub len: usize,
    pub from: SocketAddr,
    /// When it arrived (CLOCK_MONOTONIC, ns): the kernel's stamp, or the read's without one.
    pub at_ns: u64,
    /// How long after its arrival the receive thread read it (ns; 0 without a kernel stamp).
    pub woke_after_ns: u64,
}

/// Longest gap between a kernel stamp and its read that is believed (a larger one is a clock
/// step of CLOCK_REALTIME, not a wait): 1 s.
const MAX_BELIEVED_WAIT_NS: u64 = 1_000_000_000;

/// Widest CLOCK_MONOTONIC window around a CLOCK_REALTIME read that carries a stamp over: the
/// carried arrival is off by at most half of it. Reads are tens of ns; a wider window is a
/// preemption between them.
const CLOCKS_TOGETHER_NS: u64 = 4_000;

/// CLOCK_MONOTONIC (the middle of a window at most [`CLOCKS_TOGETHER_NS`] wide) and
/// CLOCK_REALTIME read together, or None if four tries were all preempted.
fn clocks_together(now_ns: &impl Fn() -> u64) -> Option<(u64, i128)> {
    for _ in 0..4 {
        let before = now_ns();
        let mut real = libc::timespec { tv_sec: 0, tv_nsec: 0 };
        // SAFETY: `real` is a live timespec for the call to fill.
        unsafe { libc::clock_gettime(libc::CLOCK_REALTIME, &mut real) };
        let after = now_ns();
        if after.saturating_sub(before) <= CLOCKS_TOGETHER_NS {
            return Some((before + (after - before) / 2, real.tv_sec as i128 * 1_000_000_000 + real.tv_nsec as i128));
        }
    }
    None
}

/// Reads one datagram into `buf` (blocking under the socket's read timeout), with its sender
/// and its arrival time: the kernel's `SO_TIMESTAMPNS` stamp (CLOCK_REALTIME) carried over to
/// CLOCK_MONOTONIC by the age it had when read, both clocks read together
/// ([`clocks_together`]: a preemption between two separate reads would have moved the arrival
/// back by its length, before the server's own send of the sample it answers — a CI run saw
/// it). Without a stamp, or without the two clocks read together, the read's time stands: a
/// wait then reads shorter, never a round trip impossibly short. `now_ns` reads
/// CLOCK_MONOTONIC.
pub fn receive(fd: RawFd, buf: &mut [u8], now_ns: impl Fn() -> u64) -> std::io::Result<Arrival> {
    // SAFETY: all-zero is a valid value of these plain C structs.
    let mut addr: libc::sockaddr_storage = unsafe { std::mem::zeroed() };
    let mut iov = libc::iovec { iov_base: buf.as_mut_ptr().cast(), iov_len: buf.len() };
    // Room for one timespec control message, aligned as cmsghdr wants.
    let mut control = [0u64; 8];
    // SAFETY: as above.
    let mut msg: libc::msghdr = unsafe { std::mem::zeroed() };
    msg.msg_name = (&mut addr as *mut libc::sockaddr_storage).cast();
    msg.msg_namelen = std::mem::size_of::<libc::sockaddr_storage>() as libc::socklen_t;
    msg.msg_iov = &mut iov;
    msg.msg_iovlen = 1;
    msg.msg_control = control.as_mut_ptr().cast();
    msg.msg_controllen = std::mem::size_of_val(&control) as _;
    // SAFETY: every pointer in `msg` points at our own live buffers of the lengths given.
    let n = unsafe { libc::recvmsg(fd, &mut msg, 0) };
    if n < 0 {
        return Err(std::io::Error::last_os_error());
    }
    let mono = now_ns();
    let from = read_addr(&addr, msg.msg_namelen)
        .ok_or_else(|| std::io::Error::new(std::io::ErrorKind::InvalidData, "not an IP sender"))?;
    let mut stamp = None;
    // SAFETY: the CMSG walk stays within `msg.msg_control[..msg_controllen]`, which the kernel
    // filled; a timestamp message's data is one timespec.
    unsafe {
        let mut c = libc::CMSG_FIRSTHDR(&msg);
        while !c.is_null() {
            if (*c).cmsg_level == libc::SOL_SOCKET && (*c).cmsg_type == libc::SCM_TIMESTAMPNS {
                let ts = std::ptr::read_unaligned(libc::CMSG_DATA(c).cast::<libc::timespec>());
                stamp = Some(ts.tv_sec as i128 * 1_000_000_000 + ts.tv_nsec as i128);
            }
            c = libc::CMSG_NXTHDR(&msg, c);
        }
    }
    let carried = stamp.zip(clocks_together(&now_ns)).and_then(|(stamp, (mono_then, real))| {
        let age = real - stamp;
        (0..=MAX_BELIEVED_WAIT_NS as i128).contains(&age).then(|| mono_then.saturating_sub(age as u64))
    });
    // Never later than the read itself (the window's middle can be a little after it).
    let at_ns = carried.map_or(mono, |at| at.min(mono));
    Ok(Arrival { len: n as usize, from, at_ns, woke_after_ns: mono - at_ns })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_servo_thread_sends_while_it_has_time_and_hands_over_when_it_has_not() {
        let period = 1_000_000;
        let mut p = SendPolicy::default();
        // 16 sessions of 4 µs with 5 µs a datagram: 144 µs of 1 ms. It keeps sending.
        for _ in 0..200 {
            p.after_tick(144_000, 80_000, 16, 16, period);
        }
        assert!(p.here());
        // 120 sessions: 480 µs of laws and 600 µs of sends would overrun: it hands over...
        for _ in 0..200 {
            let here = p.here();
            p.after_tick(
                if here { 1_080_000 } else { 480_000 },
                if here { 600_000 } else { 0 },
                if here { 120 } else { 0 },
                120,
                period,
            );
        }
        assert!(!p.here(), "with sends the tick would take 108 % of the period");
        // ...and does not flap back while the sends would not fit: no datagram measured, the
        // estimate of their cost is kept.
        for _ in 0..200 {
            p.after_tick(480_000, 0, 0, 120, period);
        }
        assert!(!p.here());
        // Sessions leave: 30 of them, 120 µs of laws, 150 µs of sends predicted: it sends again.
        for _ in 0..200 {
            p.after_tick(120_000, 0, 0, 30, period);
        }
        assert!(p.here());
    }

    #[test]
    fn socket_addresses_survive_the_c_layout() {
        for a in ["127.0.0.1:4000", "[::1]:65535", "10.1.2.3:1", "[fe80::1%3]:9"] {
            let a: SocketAddr = a.parse().unwrap();
            // SAFETY: all-zero is a valid sockaddr_storage.
            let mut c: libc::sockaddr_storage = unsafe { std::mem::zeroed() };
            let len = write_addr(&a, &mut c);
            assert_eq!(read_addr(&c, len), Some(a));
        }
        // SAFETY: as above.
        let unix: libc::sockaddr_storage = unsafe { std::mem::zeroed() };
        assert_eq!(read_addr(&unix, 16), None, "family 0 is no IP address");
    }

    /// A receiving socket whose arrivals the kernel stamps, and a socket to send to it from.
    fn stamped_pair() -> (UdpSocket, UdpSocket) {
        let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
        let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
        assert!(stamp_arrivals(rx.as_raw_fd()));
        // The kernel turns its arrival stamps on a moment after the first socket asks (a
        // deferred switch); until then a datagram is stamped when read.
        std::thread::sleep(std::time::Duration::from_millis(50));
        (rx, tx)
    }

    #[test]
    fn an_arrival_is_stamped_by_the_kernel_before_it_is_read() {
        let (rx, tx) = stamped_pair();
        tx.send_to(b"hello", rx.local_addr().unwrap()).unwrap();
        // The datagram sits in the socket while this thread does something else.
        std::thread::sleep(std::time::Duration::from_millis(30));
        let mut buf = [0u8; 64];
        let a = receive(rx.as_raw_fd(), &mut buf, super::super::clock::now_ns).unwrap();
        assert_eq!((&buf[..a.len], a.from), (&b"hello"[..], tx.local_addr().unwrap()));
        assert!(
            a.woke_after_ns >= 25_000_000,
            "the kernel stamped the arrival, not the read: {} ns between them",
            a.woke_after_ns
        );
    }

    /// The carried-over arrival lies between the send and the read, as the server's round trips
    /// and waits need (a stamp carried across a preemption fell before the send: a negative
    /// round trip); within the clocks' read-together window at the send's side.
    #[test]
    fn an_arrival_falls_between_its_send_and_its_read() {
        let (rx, tx) = stamped_pair();
        let now = super::super::clock::now_ns;
        let mut buf = [0u8; 64];
        for i in 0..2000u32 {
            let sent = now();
            tx.send_to(&i.to_le_bytes(), rx.local_addr().unwrap()).unwrap();
            if i % 100 == 0 {
                std::thread::sleep(std::time::Duration::from_micros(300));
            }
            let a = receive(rx.as_raw_fd(), &mut buf, now).unwrap();
            let read = now();
            assert_eq!(&buf[..a.len], &i.to_le_bytes());
            assert!(a.at_ns + CLOCKS_TOGETHER_NS / 2 >= sent, "arrival {} ns before its send", sent - a.at_ns);
            assert!(a.at_ns <= read, "arrival {} ns after its read", a.at_ns - read);
        }
    }
}
