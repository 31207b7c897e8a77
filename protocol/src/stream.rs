//! The streaming (UDP) messages: fixed length, little-endian, versioned, authenticated.
//! Byte offsets are in PROTOCOL.md; `tests::layout_matches_protocol_md` pins them.

use crate::auth::{SessionKey, TAG_LEN};
use crate::error::DecodeError;
use crate::wire::{Reader, Writer};
use crate::{MAGIC, MAX_TASK_DIM, PROTOCOL_VERSION};

/// Length of the common header.
pub const HEADER_LEN: usize = 32;
/// Length of a [`MasterSample`] datagram, tag included.
pub const MASTER_LEN: usize = 272;
/// Length of a [`ServerSample`] datagram, tag included.
pub const SERVER_LEN: usize = 480;
/// Length of a [`TaskSample`].
pub const TASK_LEN: usize = 416;
/// Joints a task sample carries (the continuum robot of Chapter 3 has nine actuators).
pub const MAX_JOINTS: usize = 9;
/// Task-specific scalars a task sample carries.
pub const TASK_METRICS: usize = 8;
/// Bound on joint coordinates and desired coordinates (rad or m).
pub const MAX_JOINT: f64 = 1.0e4;

/// Largest |position| component accepted (m, or rad for orientation coordinates).
pub const MAX_POSITION: f64 = 100.0;
/// Largest |velocity| component accepted (m/s or rad/s).
pub const MAX_VELOCITY: f64 = 1000.0;
/// Largest |force| or |torque| component accepted (N or N·m).
pub const MAX_FORCE: f64 = 1.0e4;
/// Largest |observer| component accepted (N).
pub const MAX_OBSERVER: f64 = 1.0e6;
/// Largest |passivity integral| accepted (J).
pub const MAX_ENERGY: f64 = 1.0e9;
/// Largest |wave variable| component accepted (√W: (N + N·s/m · m/s)/√(N·s/m)).
pub const MAX_WAVE: f64 = 1.0e5;

/// Message kinds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Kind {
    Master = 1,
    Server = 2,
    Task = 3,
}

impl Kind {
    fn from_u8(v: u8) -> Result<Self, DecodeError> {
        match v {
            1 => Ok(Kind::Master),
            2 => Ok(Kind::Server),
            3 => Ok(Kind::Task),
            other => Err(DecodeError::UnknownKind(other)),
        }
    }

    fn len(self) -> usize {
        match self {
            Kind::Master => MASTER_LEN,
            Kind::Server => SERVER_LEN,
            Kind::Task => TASK_LEN,
        }
    }
}

/// The header every datagram starts with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Header {
    pub version: u16,
    pub kind: Kind,
    pub flags: u8,
    pub session: u64,
    pub seq: u64,
    /// The sender's clock when it sent the datagram (ns, monotonic, sender's epoch).
    pub send_time_ns: u64,
}

/// Reads and checks the header without authenticating: enough to find the session (and so the
/// key) a datagram claims to belong to. Checks magic, version, kind and the exact length.
pub fn peek(buf: &[u8]) -> Result<Header, DecodeError> {
    if buf.len() < HEADER_LEN {
        return Err(DecodeError::BadLength { got: buf.len(), want: HEADER_LEN });
    }
    let mut r = Reader::new(buf);
    if r.bytes::<4>() != MAGIC {
        return Err(DecodeError::BadMagic);
    }
    let version = r.u16();
    if version != PROTOCOL_VERSION {
        return Err(DecodeError::UnsupportedVersion(version));
    }
    let kind = Kind::from_u8(r.u8())?;
    if buf.len() != kind.len() {
        return Err(DecodeError::BadLength { got: buf.len(), want: kind.len() });
    }
    Ok(Header { version, kind, flags: r.u8(), session: r.u64(), seq: r.u64(), send_time_ns: r.u64() })
}

fn write_header(w: &mut Writer, kind: Kind, flags: u8, session: u64, seq: u64, send_time_ns: u64) {
    w.bytes(&MAGIC);
    w.u16(PROTOCOL_VERSION);
    w.u8(kind as u8);
    w.u8(flags);
    w.u64(session);
    w.u64(seq);
    w.u64(send_time_ns);
}

/// The longest datagram: room to decrypt any of them on the stack.
const MAX_LEN: usize = SERVER_LEN;

/// Peeks, checks the kind, authenticates and decrypts into `plain`: the common front half of
/// every decode.
fn open<'a>(
    buf: &[u8],
    want: Kind,
    key: &SessionKey,
    plain: &'a mut [u8; MAX_LEN],
) -> Result<(Header, Reader<'a>), DecodeError> {
    let h = peek(buf)?;
    if h.kind != want {
        return Err(DecodeError::WrongKind { got: h.kind as u8, want: want as u8 });
    }
    let n = buf.len() - TAG_LEN;
    let plain = &mut plain[..n];
    plain.copy_from_slice(&buf[..n]);
    let (header, body) = plain.split_at_mut(HEADER_LEN);
    if !key.open(h.kind as u8, h.seq, header, body, &buf[n..]) {
        return Err(DecodeError::BadTag);
    }
    let mut r = Reader::new(plain);
    r.bytes::<HEADER_LEN>();
    Ok((h, r))
}

/// Encrypts a datagram written in the clear (header, payload, room for the tag) in place: what
/// every `encode` ends with, public for fuzzers that must reach the checks behind the tag.
/// `buf` holds at least a header and a tag.
pub fn seal(buf: &mut [u8], key: &SessionKey) {
    let n = buf.len() - TAG_LEN;
    let (kind, seq) = (buf[6], u64::from_le_bytes(buf[16..24].try_into().expect("8 bytes")));
    let (header, rest) = buf.split_at_mut(HEADER_LEN);
    let (body, tag) = rest.split_at_mut(n - HEADER_LEN);
    tag.copy_from_slice(&key.seal(kind, seq, header, body));
}

fn check_dim(dim: u8) -> Result<usize, DecodeError> {
    if (1..=MAX_TASK_DIM as u8).contains(&dim) {
        Ok(dim as usize)
    } else {
        Err(DecodeError::BadDimension(dim))
    }
}

/// Every component finite and within `limit`; components past `used` exactly zero.
pub(crate) fn check_vec(field: &'static str, v: &[f64], used: usize, limit: f64) -> Result<(), DecodeError> {
    for (index, &x) in v.iter().enumerate() {
        if !x.is_finite() {
            return Err(DecodeError::NonFinite { field, index });
        }
        if x.abs() > limit {
            return Err(DecodeError::OutOfRange { field, index, limit });
        }
        if index >= used && x != 0.0 {
            return Err(DecodeError::UnusedNotZero { field, index });
        }
    }
    Ok(())
}

fn check_reserved(r: &mut Reader, n: usize) -> Result<(), DecodeError> {
    for _ in 0..n {
        if r.u8() != 0 {
            return Err(DecodeError::ReservedNotZero);
        }
    }
    Ok(())
}

/// Master → server, once per master servo tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MasterSample {
    pub session: u64,
    pub seq: u64,
    pub send_time_ns: u64,
    /// Task dimension n (2 for the planar WAM; up to 6 for a full pose).
    pub dim: u8,
    /// x_m: position (and orientation angles) of the master handle.
    pub position: [f64; MAX_TASK_DIM],
    /// ẋ_m.
    pub velocity: [f64; MAX_TASK_DIM],
    /// F_H: the operator's wrench on the handle.
    pub wrench: [f64; MAX_TASK_DIM],
    /// F_H comes from a force sensor (MIF can use it); otherwise it is an estimate or absent.
    pub wrench_measured: bool,
    /// The master renders no force (a position-only device: a gamepad, a pointer): the
    /// session is marked so in its state and recording.
    pub force_not_rendered: bool,
    pub clutch: bool,
    pub deadman: bool,
    /// The `send_time_ns` of the newest server sample the master had when sending (the
    /// server's clock; 0 before the first). With `hold_ns` it gives the server the round trip
    /// of every client, on its own clock: RTT = arrival − echo − hold.
    pub echo_server_send_ns: u64,
    /// How long the master held that server sample before sending this one (its own clock,
    /// ns, at most [`MAX_HOLD_NS`]; 0 when there is no echo).
    pub hold_ns: u64,
    /// The master's half of the delay compensation: the energy that has entered the channel
    /// at the master's port (J, cumulative, ≥ 0; the time-domain passivity approach), and the
    /// wave u_m (wave variables). Zero when the session has no compensation.
    pub link: LinkReport,
}

/// What one half of a session's delay compensation tells the other with every sample.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LinkReport {
    /// Energy that entered the channel at the sender's port (J, cumulative, in [0, 10⁹]).
    pub energy: f64,
    /// The sender's wave variable (n used, the rest zero).
    pub wave: [f64; MAX_TASK_DIM],
}

impl LinkReport {
    /// A planar report as a sender puts it on the wire: clamped to what a receiver accepts
    /// (a session that far out of range has long diverged).
    pub fn planar(energy: f64, wave: [f64; 2]) -> Self {
        let w = |v: f64| v.clamp(-MAX_WAVE, MAX_WAVE);
        Self { energy: energy.clamp(0.0, MAX_ENERGY), wave: [w(wave[0]), w(wave[1]), 0.0, 0.0, 0.0, 0.0] }
    }

    fn write(&self, w: &mut Writer) {
        w.f64(self.energy);
        w.f64s(&self.wave);
    }

    fn read(r: &mut Reader) -> Self {
        let energy = r.f64();
        Self { energy, wave: r.f64s::<MAX_TASK_DIM>() }
    }

    fn check(&self, dim: usize) -> Result<(), DecodeError> {
        check_vec("link_energy", &[self.energy], 1, MAX_ENERGY)?;
        if self.energy < 0.0 {
            return Err(DecodeError::OutOfRange { field: "link_energy", index: 0, limit: 0.0 });
        }
        check_vec("link_wave", &self.wave, dim, MAX_WAVE)
    }
}

/// Longest hold a master sample may report (10 s).
pub const MAX_HOLD_NS: u64 = 10_000_000_000;

const MASTER_FLAG_MEASURED: u8 = 1;
const MASTER_FLAG_NO_FORCE: u8 = 2;
// The local path's device payload carries the same bits (`shm::device_buttons`).
pub(crate) const BUTTON_CLUTCH: u8 = 1;
pub(crate) const BUTTON_DEADMAN: u8 = 2;

impl MasterSample {
    pub fn encode(&self, key: &SessionKey, out: &mut [u8; MASTER_LEN]) {
        let flags = (u8::from(self.wrench_measured) * MASTER_FLAG_MEASURED)
            | (u8::from(self.force_not_rendered) * MASTER_FLAG_NO_FORCE);
        let mut w = Writer::new(out);
        write_header(&mut w, Kind::Master, flags, self.session, self.seq, self.send_time_ns);
        w.u8(self.dim);
        w.u8((u8::from(self.clutch) * BUTTON_CLUTCH) | (u8::from(self.deadman) * BUTTON_DEADMAN));
        w.zeros(6);
        w.f64s(&self.position);
        w.f64s(&self.velocity);
        w.f64s(&self.wrench);
        w.u64(self.echo_server_send_ns);
        w.u64(self.hold_ns);
        self.link.write(&mut w);
        debug_assert_eq!(w.pos(), MASTER_LEN - TAG_LEN);
        seal(out, key);
    }

    /// Decodes and validates a datagram: length, magic, version, kind, tag, flags, reserved
    /// bytes, dimension, and every number (finite, in range, zero beyond the dimension).
    /// Replay is the session's to check, with [`crate::ReplayWindow`], after this succeeds.
    pub fn decode(buf: &[u8], key: &SessionKey) -> Result<Self, DecodeError> {
        let mut plain = [0u8; MAX_LEN];
        let (h, mut r) = open(buf, Kind::Master, key, &mut plain)?;
        if h.flags & !(MASTER_FLAG_MEASURED | MASTER_FLAG_NO_FORCE) != 0 {
            return Err(DecodeError::UnknownFlags(h.flags));
        }
        let dim_byte = r.u8();
        let buttons = r.u8();
        if buttons & !(BUTTON_CLUTCH | BUTTON_DEADMAN) != 0 {
            return Err(DecodeError::ReservedNotZero);
        }
        check_reserved(&mut r, 6)?;
        let dim = check_dim(dim_byte)?;
        let position = r.f64s::<MAX_TASK_DIM>();
        let velocity = r.f64s::<MAX_TASK_DIM>();
        let wrench = r.f64s::<MAX_TASK_DIM>();
        let echo_server_send_ns = r.u64();
        let hold_ns = r.u64();
        let link = LinkReport::read(&mut r);
        debug_assert_eq!(r.pos(), MASTER_LEN - TAG_LEN);
        if hold_ns > MAX_HOLD_NS || (echo_server_send_ns == 0 && hold_ns != 0) {
            return Err(DecodeError::OutOfRange { field: "hold_ns", index: 0, limit: MAX_HOLD_NS as f64 });
        }
        check_vec("position", &position, dim, MAX_POSITION)?;
        check_vec("velocity", &velocity, dim, MAX_VELOCITY)?;
        check_vec("wrench", &wrench, dim, MAX_FORCE)?;
        link.check(dim)?;
        Ok(Self {
            session: h.session,
            seq: h.seq,
            send_time_ns: h.send_time_ns,
            dim: dim_byte,
            position,
            velocity,
            wrench,
            wrench_measured: h.flags & MASTER_FLAG_MEASURED != 0,
            force_not_rendered: h.flags & MASTER_FLAG_NO_FORCE != 0,
            clutch: buttons & BUTTON_CLUTCH != 0,
            deadman: buttons & BUTTON_DEADMAN != 0,
            echo_server_send_ns,
            hold_ns,
            link,
        })
    }
}

/// Session state flags carried by every [`ServerSample`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SessionState {
    pub running: bool,
    pub assist: bool,
    /// The watchdog has fired: no master input within its timeout.
    pub watchdog: bool,
    /// Master force ramped to zero, slave holding.
    pub safe_state: bool,
    /// The clutch is engaged: the master moves without the slave.
    pub clutched: bool,
    /// The operator's dead-man switch is released (the safe state is for it).
    pub deadman_released: bool,
    /// The session's master renders no force (a position-only device).
    pub force_not_rendered: bool,
}

impl SessionState {
    const BITS: u8 = 0b111_1111;

    fn to_bits(self) -> u8 {
        u8::from(self.running)
            | (u8::from(self.assist) << 1)
            | (u8::from(self.watchdog) << 2)
            | (u8::from(self.safe_state) << 3)
            | (u8::from(self.clutched) << 4)
            | (u8::from(self.deadman_released) << 5)
            | (u8::from(self.force_not_rendered) << 6)
    }

    fn from_bits(b: u8) -> Self {
        Self {
            running: b & 1 != 0,
            assist: b & 2 != 0,
            watchdog: b & 4 != 0,
            safe_state: b & 8 != 0,
            clutched: b & 16 != 0,
            deadman_released: b & 32 != 0,
            force_not_rendered: b & 64 != 0,
        }
    }
}

/// Server → master, once per servo tick of the session.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ServerSample {
    pub session: u64,
    pub seq: u64,
    /// The server's clock when it sent this (ns).
    pub send_time_ns: u64,
    /// The newest master sequence number the server had when it computed this tick.
    pub echo_seq: u64,
    /// That master sample's send time, echoed (for the client's RTT).
    pub echo_send_time_ns: u64,
    /// The server's clock when that master sample arrived (ns): the kernel's arrival stamp.
    pub recv_time_ns: u64,
    /// How long that master sample waited in the server before its session's tick took it
    /// (ns, ≥ 0): where the sample stands against the servo tick, for a client that sends each
    /// sample to arrive just before it (phase lock). From an old echo (no new sample reached
    /// this tick) it is longer than a period; clamped to `i32::MAX`.
    pub wait_ns: i32,
    pub dim: u8,
    pub state: SessionState,
    /// T₁: the force to render on the master device.
    pub force: [f64; MAX_TASK_DIM],
    pub slave_position: [f64; MAX_TASK_DIM],
    pub slave_velocity: [f64; MAX_TASK_DIM],
    pub e11: [f64; MAX_TASK_DIM],
    pub e12: [f64; MAX_TASK_DIM],
    /// F̂ of (4.61) (2n components; zero for MIF).
    pub f_hat: [f64; 2 * MAX_TASK_DIM],
    /// The passivity integral (4.6), J.
    pub passivity: f64,
    /// The server's half of the delay compensation: the energy that has entered the channel at
    /// the server's port (J, cumulative) and the wave v_l. Zero without compensation.
    pub link: LinkReport,
}

impl ServerSample {
    pub fn encode(&self, key: &SessionKey, out: &mut [u8; SERVER_LEN]) {
        let mut w = Writer::new(out);
        write_header(&mut w, Kind::Server, 0, self.session, self.seq, self.send_time_ns);
        w.u64(self.echo_seq);
        w.u64(self.echo_send_time_ns);
        w.u64(self.recv_time_ns);
        w.u8(self.dim);
        w.u8(self.state.to_bits());
        w.i32(self.wait_ns);
        w.zeros(2);
        w.f64s(&self.force);
        w.f64s(&self.slave_position);
        w.f64s(&self.slave_velocity);
        w.f64s(&self.e11);
        w.f64s(&self.e12);
        w.f64s(&self.f_hat);
        w.f64(self.passivity);
        self.link.write(&mut w);
        debug_assert_eq!(w.pos(), SERVER_LEN - TAG_LEN);
        seal(out, key);
    }

    /// Decodes and validates as [`MasterSample::decode`] does.
    pub fn decode(buf: &[u8], key: &SessionKey) -> Result<Self, DecodeError> {
        let mut plain = [0u8; MAX_LEN];
        let (h, mut r) = open(buf, Kind::Server, key, &mut plain)?;
        if h.flags != 0 {
            return Err(DecodeError::UnknownFlags(h.flags));
        }
        let echo_seq = r.u64();
        let echo_send_time_ns = r.u64();
        let recv_time_ns = r.u64();
        let dim_byte = r.u8();
        let state = r.u8();
        if state & !SessionState::BITS != 0 {
            return Err(DecodeError::ReservedNotZero);
        }
        let wait_ns = r.i32();
        if wait_ns < 0 {
            return Err(DecodeError::OutOfRange { field: "wait_ns", index: 0, limit: 0.0 });
        }
        check_reserved(&mut r, 2)?;
        let dim = check_dim(dim_byte)?;
        let force = r.f64s::<MAX_TASK_DIM>();
        let slave_position = r.f64s::<MAX_TASK_DIM>();
        let slave_velocity = r.f64s::<MAX_TASK_DIM>();
        let e11 = r.f64s::<MAX_TASK_DIM>();
        let e12 = r.f64s::<MAX_TASK_DIM>();
        let f_hat = r.f64s::<{ 2 * MAX_TASK_DIM }>();
        let passivity = r.f64();
        let link = LinkReport::read(&mut r);
        debug_assert_eq!(r.pos(), SERVER_LEN - TAG_LEN);
        check_vec("force", &force, dim, MAX_FORCE)?;
        check_vec("slave_position", &slave_position, dim, MAX_POSITION)?;
        check_vec("slave_velocity", &slave_velocity, dim, MAX_VELOCITY)?;
        check_vec("e11", &e11, dim, MAX_POSITION)?;
        check_vec("e12", &e12, dim, MAX_POSITION)?;
        check_vec("f_hat", &f_hat, 2 * dim, MAX_OBSERVER)?;
        check_vec("passivity", &[passivity], 1, MAX_ENERGY)?;
        link.check(dim)?;
        Ok(Self {
            session: h.session,
            seq: h.seq,
            send_time_ns: h.send_time_ns,
            echo_seq,
            echo_send_time_ns,
            recv_time_ns,
            wait_ns,
            dim: dim_byte,
            state: SessionState::from_bits(state),
            force,
            slave_position,
            slave_velocity,
            e11,
            e12,
            f_hat,
            passivity,
            link,
        })
    }
}

/// The state of a slave-side task (the grasp, the continuum experiments).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TaskState {
    /// Started and not stopped by the supervisor.
    pub running: bool,
    /// The task reached its goal (the grasp's stop rule fired).
    pub completed: bool,
    /// The run is over (goal held for its settle time, or the time limit).
    pub finished: bool,
}

impl TaskState {
    const BITS: u8 = 0b111;

    fn to_bits(self) -> u8 {
        u8::from(self.running) | (u8::from(self.completed) << 1) | (u8::from(self.finished) << 2)
    }

    fn from_bits(b: u8) -> Self {
        Self { running: b & 1 != 0, completed: b & 2 != 0, finished: b & 4 != 0 }
    }
}

/// Server → supervisor of a slave-side task, once per servo tick: the joints and a task's own
/// figures (for the grasp: ‖β‖, y_a, the end effector, the deepest contact; see PROTOCOL.md).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TaskSample {
    pub session: u64,
    pub seq: u64,
    pub send_time_ns: u64,
    /// The task's tick index.
    pub tick: u64,
    /// Joints used, 1..=9.
    pub joints: u8,
    pub state: TaskState,
    pub q: [f64; MAX_JOINTS],
    pub qd: [f64; MAX_JOINTS],
    pub q_d: [f64; MAX_JOINTS],
    pub tau: [f64; MAX_JOINTS],
    pub metrics: [f64; TASK_METRICS],
}

impl TaskSample {
    pub fn encode(&self, key: &SessionKey, out: &mut [u8; TASK_LEN]) {
        let mut w = Writer::new(out);
        write_header(&mut w, Kind::Task, 0, self.session, self.seq, self.send_time_ns);
        w.u64(self.tick);
        w.u8(self.joints);
        w.u8(self.state.to_bits());
        w.zeros(6);
        for v in [&self.q, &self.qd, &self.q_d, &self.tau] {
            w.f64s(v);
        }
        w.f64s(&self.metrics);
        debug_assert_eq!(w.pos(), TASK_LEN - TAG_LEN);
        seal(out, key);
    }

    /// Decodes and validates as [`MasterSample::decode`] does.
    pub fn decode(buf: &[u8], key: &SessionKey) -> Result<Self, DecodeError> {
        let mut plain = [0u8; MAX_LEN];
        let (h, mut r) = open(buf, Kind::Task, key, &mut plain)?;
        if h.flags != 0 {
            return Err(DecodeError::UnknownFlags(h.flags));
        }
        let tick = r.u64();
        let joints = r.u8();
        let state = r.u8();
        if state & !TaskState::BITS != 0 {
            return Err(DecodeError::ReservedNotZero);
        }
        check_reserved(&mut r, 6)?;
        let n = joints as usize;
        if !(1..=MAX_JOINTS).contains(&n) {
            return Err(DecodeError::BadDimension(joints));
        }
        let q = r.f64s::<MAX_JOINTS>();
        let qd = r.f64s::<MAX_JOINTS>();
        let q_d = r.f64s::<MAX_JOINTS>();
        let tau = r.f64s::<MAX_JOINTS>();
        let metrics = r.f64s::<TASK_METRICS>();
        debug_assert_eq!(r.pos(), TASK_LEN - TAG_LEN);
        check_vec("q", &q, n, MAX_JOINT)?;
        check_vec("qd", &qd, n, MAX_VELOCITY)?;
        check_vec("q_d", &q_d, n, MAX_JOINT)?;
        check_vec("tau", &tau, n, MAX_FORCE)?;
        check_vec("metrics", &metrics, TASK_METRICS, MAX_ENERGY)?;
        Ok(Self {
            session: h.session,
            seq: h.seq,
            send_time_ns: h.send_time_ns,
            tick,
            joints,
            state: TaskState::from_bits(state),
            q,
            qd,
            q_d,
            tau,
            metrics,
        })
    }
}

#[cfg(test)]
mod tests;
