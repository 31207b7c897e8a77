//! Driving a session from a device (a planar one, or the simulated 3-D desk device) at the
//! server's rate, with per-sample timing.

use crate::device::{Device, DeviceError, DeviceStats, Read};
use crate::{Connection, SessionLost};
use std::time::{Duration, Instant};
use teleop_core::buttons::Buttons;
use teleop_core::link::PortReport;
use teleop_plants::spatial::SimMaster3;

/// Why [`drive`] stopped before its time.
#[derive(Debug, thiserror::Error)]
pub enum DriveError {
    #[error(transparent)]
    Lost(#[from] SessionLost),
    #[error(transparent)]
    Device(#[from] DeviceError),
    /// The session's task dimension is not the device's: every sample would be refused.
    #[error("the session has task dimension {session}; this device streams {device}")]
    Dimension { session: u8, device: u8 },
}

/// The four timestamps of one exchange (NTP-style): client send t₁, server receive t₂, server
/// send t₃ (server clock), client receive t₄ (client clock), all ns.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Exchange {
    pub t1: u64,
    pub t2: u64,
    pub t3: u64,
    pub t4: u64,
    /// How long the sample waited in the server for its tick (ns), as the server said.
    pub wait_ns: i64,
}

impl Exchange {
    /// Round trip as the master sees it: from sending a sample to receiving the first server
    /// sample that used it (includes the wait for the server's next servo tick).
    pub fn total_rtt(&self) -> i64 {
        self.t4 as i64 - self.t1 as i64
    }

    /// The network's share of it: the total minus the time the sample spent in the server.
    pub fn network_rtt(&self) -> i64 {
        self.total_rtt() - (self.t3 as i64 - self.t2 as i64)
    }

    /// Client → server one-way delay estimate, assuming a symmetric path (NTP's offset
    /// estimate θ = ((t₂ − t₁) + (t₃ − t₄)) / 2 removed).
    pub fn uplink(&self) -> i64 {
        self.network_rtt() / 2
    }
}

/// What one client saw.
#[derive(Clone, Debug, Default)]
pub struct DriveReport {
    pub sent: u64,
    pub received: u64,
    /// Server samples that repeated an echo already seen (the server ticked without a new
    /// master sample in between): received, but no new exchange.
    pub repeated_echo: u64,
    pub exchanges: Vec<Exchange>,
    /// max ‖e₁₂‖ over the last quarter of the run, safe-state samples left out (m).
    pub e12_max_tail: f64,
    /// The sum of ‖e₁₂‖² over the same samples (m²) and how many there were: their RMS is less
    /// at the mercy of one stall of either host than the max.
    pub e12_sq_tail: f64,
    pub e12_n_tail: u64,
    pub safe_state_seen: bool,
    /// Server samples of the last quarter that came in the safe state (a stall of the client
    /// longer than the watchdog's timeout puts it there).
    pub safe_tail: u64,
    pub refused: u64,
    pub late: u64,
    /// Ticks whose work finished after the client's own deadline.
    pub client_overruns: u64,
    /// What the device sent and what of it was not used (ticks without a master sample).
    pub device: DeviceStats,
    /// The phase lock at the end (None: the master ran without one).
    pub lock: Option<crate::PhaseLock>,
}

/// What the newest server sample asks the master to render, as a tick's step gets it.
#[derive(Clone, Copy, Debug, Default)]
struct Downward {
    /// T₁ (the session's dimension's components; zero beyond).
    force: [f64; 6],
    /// What it tells the master half of the compensation.
    report: PortReport,
    /// The session is in its safe state.
    safe: bool,
}

/// Streams `device` for `seconds` at the connection's rate against absolute deadlines: each tick
/// reads it, sends its sample if it gave a new, plausible one (else nothing: the server holds,
/// then goes to its safe state), and has it render the force. A server silent for the
/// connection's [`lost_after`](Connection::lost_after) loses the session.
pub fn drive<D: Device + ?Sized>(
    conn: &mut Connection,
    device: &mut D,
    seconds: f64,
) -> Result<DriveReport, DriveError> {
    if conn.dim != 2 {
        return Err(DriveError::Dimension { session: conn.dim, device: 2 });
    }
    let h = 1.0 / conn.rate_hz;
    // The master half of the session's delay compensation (passes the force through without
    // one): it renders from the newest server sample and reports with every master sample.
    let mut port = conn.master_port();
    let mut last = None;
    let mut r = stream(conn, seconds, |conn, k, got| {
        let mut sent = false;
        if let Read::Fresh(s) = device.read(k as f64 * h) {
            last = Some(s);
            conn.send_sample(&s, device.renders_force(), &port.report()).map_err(|source| lost(conn, source))?;
            sent = true;
        }
        // The compensation's half renders from the newest sample the device gave.
        let rendered = last.map_or([0.0; 2], |s| {
            let now = teleop_core::link::MasterNow { x: s.x.into(), xd: s.xd.into(), f_h: s.f_h.into() };
            port.render([got.force[0], got.force[1]].into(), &got.report, &now, h).into()
        });
        device.render(rendered, got.safe, h)?;
        Ok(sent)
    })?;
    r.device = device.stats();
    Ok(r)
}

/// [`drive`] for a 3-D session (n = 3): `master` is the simulated desk device the scenario
/// names, pushed by its operator, sampled and sent every tick, rendering T₁ through Jᵀ.
pub fn drive3(conn: &mut Connection, master: &mut SimMaster3, seconds: f64) -> Result<DriveReport, DriveError> {
    if conn.dim != 3 {
        return Err(DriveError::Dimension { session: conn.dim, device: 3 });
    }
    let h = 1.0 / conn.rate_hz;
    let mut r = stream(conn, seconds, |conn, _, got| {
        let (x, xd, f_h) = master.sample();
        conn.send3(x, xd, f_h, Buttons::PRESENT).map_err(|source| lost(conn, source))?;
        match master.step([got.force[0], got.force[1], got.force[2]], h) {
            true => Ok(true),
            false => Err(DeviceError::Diverged.into()),
        }
    })?;
    r.device.fresh = r.sent;
    Ok(r)
}

fn lost(conn: &Connection, source: std::io::Error) -> DriveError {
    SessionLost::Stream { server: conn.server, source }.into()
}

/// The loop both drive: `step` sends the tick's sample (true if it sent one) and renders what
/// the newest server sample said; this paces the ticks, receives, and keeps the figures.
fn stream(
    conn: &mut Connection,
    seconds: f64,
    mut step: impl FnMut(&mut Connection, u64, &Downward) -> Result<bool, DriveError>,
) -> Result<DriveReport, DriveError> {
    let h = 1.0 / conn.rate_hz;
    let ticks = (seconds * conn.rate_hz) as u64;
    // Counted in ticks, which the deadlines pace: no clock read for it.
    let silent_ticks = (conn.lost_after.as_secs_f64() * conn.rate_hz).ceil() as u64;
    let server = conn.server;
    let stream_failed = |source| SessionLost::Stream { server, source };
    let mut r = DriveReport { exchanges: Vec::with_capacity(ticks as usize), ..Default::default() };
    let mut got = Downward::default();
    let (mut last_echo, mut heard_at) = (0, 0u64);
    let mut pacer = crate::Pacer::new(conn.rate_hz, conn.phase_margin);
    for k in 0..ticks {
        if step(conn, k, &got)? {
            r.sent += 1;
        }
        let deadline = pacer.deadline(k);
        if Instant::now() > deadline {
            r.client_overruns += 1;
        }
        // Wait for the next tick while receiving: every server sample is timestamped on arrival
        // and its force is held from the next tick on.
        let received = r.received;
        conn.receive_until(deadline, |s, t4| {
            r.received += 1;
            got.force = s.force;
            got.report = crate::Connection::server_report(&s);
            if s.echo_seq != last_echo {
                last_echo = s.echo_seq;
                pacer.observe(s.wait_ns);
                r.exchanges.push(Exchange {
                    t1: s.echo_send_time_ns,
                    t2: s.recv_time_ns,
                    t3: s.send_time_ns,
                    t4,
                    wait_ns: s.wait_ns.into(),
                });
            } else {
                r.repeated_echo += 1;
            }
            // Coordination is the law's: ticks in the safe state (law off, slave holding or
            // re-synchronising) are counted, not measured.
            if k >= ticks * 3 / 4 {
                if s.state.safe_state {
                    r.safe_tail += 1;
                } else {
                    let sq: f64 = s.e12.iter().map(|e| e * e).sum();
                    r.e12_max_tail = r.e12_max_tail.max(sq.sqrt());
                    (r.e12_sq_tail, r.e12_n_tail) = (r.e12_sq_tail + sq, r.e12_n_tail + 1);
                }
            }
            r.safe_state_seen |= s.state.safe_state;
            got.safe = s.state.safe_state;
        })
        .map_err(stream_failed)?;
        if r.received > received {
            heard_at = k;
        } else if k - heard_at >= silent_ticks {
            return Err(
                SessionLost::Silent { server, silent: Duration::from_secs_f64((k - heard_at) as f64 * h) }.into()
            );
        }
    }
    // Collect what is still in flight.
    std::thread::sleep(Duration::from_millis(20));
    while conn.receive_one().is_some() {
        r.received += 1;
    }
    r.refused = conn.down.refused;
    r.late = conn.down.late;
    r.lock = pacer.lock().cloned();
    Ok(r)
}

/// Percentiles (nearest rank) of a set of values.
pub fn percentiles(values: &mut [i64], qs: &[f64]) -> Vec<i64> {
    values.sort_unstable();
    qs.iter()
        .map(|q| {
            if values.is_empty() {
                0
            } else {
                values[((q * values.len() as f64).ceil() as usize).clamp(1, values.len()) - 1]
            }
        })
        .collect()
}
