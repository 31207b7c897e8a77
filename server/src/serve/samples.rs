//! What a tick becomes on the wire: the server sample a master (and its observers) receives
//! for a teleoperation tick, the task sample a supervisor receives for a task tick, and the
//! shared-memory tick message local observers read. Pure.

use super::servo::Outbound;
use teleop_core::remote::RemoteTick;
use teleop_core::spatial::RemoteTick3;
use teleop_core::task::TaskFrame;
use teleop_protocol::stream::SessionState;
use teleop_protocol::{LinkReport, ServerSample, TaskSample, TaskState};

/// A teleoperation tick as a server sample of session `session`, `seq`-th sent, at
/// `send_time_ns`, echoing the master sample `out` was computed from.
pub fn server_sample(
    session: u64,
    seq: u64,
    send_time_ns: u64,
    dim: u8,
    t: &RemoteTick,
    out: &Outbound,
) -> ServerSample {
    let pad = |v: [f64; 2]| [v[0], v[1], 0.0, 0.0, 0.0, 0.0];
    let mut f_hat = [0.0; 12];
    f_hat[..4].copy_from_slice(&t.f_hat);
    ServerSample {
        dim,
        state: SessionState {
            running: true,
            assist: t.assist,
            watchdog: t.watchdog,
            safe_state: t.safe_state,
            clutched: t.clutched,
            deadman_released: t.deadman_released,
            force_not_rendered: t.force_not_rendered,
        },
        force: pad(t.force),
        slave_position: pad(t.x_s),
        slave_velocity: pad(t.xd_s),
        e11: pad(t.e11),
        e12: pad(t.e12),
        f_hat,
        passivity: t.passivity,
        link: link_report(&t.link),
        ..exchange(session, seq, send_time_ns, t.echo_seq, out)
    }
}

/// A 3-D teleoperation tick as a server sample (dim 3; no delay compensation, no clutch).
pub fn server_sample3(session: u64, seq: u64, send_time_ns: u64, t: &RemoteTick3, out: &Outbound) -> ServerSample {
    let pad = |v: [f64; 3]| [v[0], v[1], v[2], 0.0, 0.0, 0.0];
    let mut f_hat = [0.0; 12];
    f_hat[..6].copy_from_slice(&t.f_hat);
    let k = &t.tick;
    ServerSample {
        dim: 3,
        state: SessionState {
            running: true,
            assist: k.assist,
            watchdog: t.watchdog,
            safe_state: t.safe_state,
            clutched: false,
            deadman_released: t.deadman_released,
            force_not_rendered: t.force_not_rendered,
        },
        force: pad(k.t1),
        slave_position: pad(k.x_s),
        slave_velocity: pad(k.xd_s),
        e11: pad(k.e11),
        e12: pad(k.e12),
        f_hat,
        passivity: k.passivity,
        ..exchange(session, seq, send_time_ns, t.echo_seq, out)
    }
}

/// A server sample's numbering and times (what every kind of teleoperation tick shares), the
/// rest zero.
fn exchange(session: u64, seq: u64, send_time_ns: u64, echo_seq: u64, out: &Outbound) -> ServerSample {
    ServerSample {
        session,
        seq,
        send_time_ns,
        echo_seq,
        echo_send_time_ns: out.echo_send_ns,
        recv_time_ns: out.echo_recv_ns,
        wait_ns: out.wait_ns,
        dim: 0,
        state: SessionState::default(),
        force: [0.0; 6],
        slave_position: [0.0; 6],
        slave_velocity: [0.0; 6],
        e11: [0.0; 6],
        e12: [0.0; 6],
        f_hat: [0.0; 12],
        passivity: 0.0,
        link: LinkReport::default(),
    }
}

/// The server half's report as the wire carries it.
fn link_report(r: &teleop_core::link::PortReport) -> LinkReport {
    LinkReport::planar(r.energy, r.wave.into())
}

/// A task tick (as its kind frames it) as a task sample.
pub fn task_sample(session: u64, seq: u64, send_time_ns: u64, f: &TaskFrame, state: TaskState) -> TaskSample {
    TaskSample {
        session,
        seq,
        send_time_ns,
        tick: f.k,
        joints: f.joints,
        state,
        q: f.q,
        qd: f.qd,
        q_d: f.q_d,
        tau: f.tau,
        metrics: f.metrics,
    }
}

/// A teleoperation tick for local observers of a session that uses the local `claims`.
#[cfg(feature = "shm")]
pub fn tick_msg(
    session: u64,
    t: &RemoteTick,
    claims: &[teleop_core::names::Claim],
) -> teleop_protocol::shm::SessionTickMsg {
    use teleop_core::names::Role;
    use teleop_protocol::shm::tick_flags as f;
    let uses = |role| claims.iter().any(|c| c.role == role);
    let flags = [
        (t.assist, f::ASSIST),
        (t.held, f::HELD),
        (t.watchdog, f::WATCHDOG),
        (t.safe_state, f::SAFE_STATE),
        (t.slave_held, f::SLAVE_HELD),
        (uses(Role::Driver), f::DRIVER),
        (uses(Role::Device), f::DEVICE),
    ]
    .iter()
    .filter(|(on, _)| *on)
    .fold(0, |acc, (_, bit)| acc | bit);
    teleop_protocol::shm::SessionTickMsg {
        session,
        k: t.k,
        t: t.t,
        master_seq: t.echo_seq,
        slave_seq: t.slave_seq,
        flags,
        reserved: 0,
        x_m: t.x_m,
        xd_m: t.xd_m,
        f_h: t.f_h,
        x_s: t.x_s,
        xd_s: t.xd_s,
        f_e: t.f_e,
        force: t.force,
        tau_s: t.tau_s,
        e11: t.e11,
        e12: t.e12,
        passivity: t.passivity,
    }
}
