//! Shared set-up for the benchmarks: sessions and law inputs at the seed's start pose, and the
//! datagrams of a session's stream.

use teleop_core::laws::{Measured, Models};
use teleop_core::sim::{scenario, Scenario, Session};
use teleop_protocol::stream::SessionState;
use teleop_protocol::{LinkReport, MasterSample, ServerSample};

/// A built-in scenario by name.
pub fn scenario(name: &str) -> Scenario {
    Scenario::from_toml(scenario::builtin(name).expect("built-in scenario")).expect("valid scenario")
}

/// A session of the scenario advanced `warmup` ticks (so that the law is mid-run, with its
/// integrals and target moving), and the inputs it samples next.
pub fn session_at(name: &str, warmup: usize) -> (Session, Measured<2>, Models<2>) {
    let mut s = Session::new(&scenario(name)).expect("session starts");
    for _ in 0..warmup {
        s.tick().expect("tick");
    }
    let sampled = s.read().expect("read");
    (s, sampled.measured, sampled.models)
}

/// A master sample of a mid-run 2-DOF session (272 bytes on the wire).
pub fn master_sample() -> MasterSample {
    MasterSample {
        session: 7,
        seq: 9,
        send_time_ns: 1,
        dim: 2,
        position: [0.5, -0.1, 0.0, 0.0, 0.0, 0.0],
        velocity: [0.1, -0.2, 0.0, 0.0, 0.0, 0.0],
        wrench: [1.5, -2.5, 0.0, 0.0, 0.0, 0.0],
        wrench_measured: false,
        force_not_rendered: false,
        clutch: false,
        deadman: true,
        echo_server_send_ns: 5,
        hold_ns: 3,
        link: LinkReport::default(),
    }
}

/// A server sample of a mid-run 2-DOF session (480 bytes on the wire).
pub fn server_sample() -> ServerSample {
    ServerSample {
        session: 7,
        seq: 1000,
        send_time_ns: 55,
        echo_seq: 9,
        echo_send_time_ns: 1,
        recv_time_ns: 44,
        wait_ns: 120_000,
        dim: 2,
        state: SessionState { running: true, ..Default::default() },
        force: [3.0, -1.0, 0.0, 0.0, 0.0, 0.0],
        slave_position: [0.5, -0.2, 0.0, 0.0, 0.0, 0.0],
        slave_velocity: [0.0, 0.1, 0.0, 0.0, 0.0, 0.0],
        e11: [1e-4, -2e-4, 0.0, 0.0, 0.0, 0.0],
        e12: [3e-4, 0.0, 0.0, 0.0, 0.0, 0.0],
        f_hat: [0.0; 12],
        passivity: -0.016,
        link: LinkReport::default(),
    }
}
