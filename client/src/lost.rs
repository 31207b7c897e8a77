//! How a client tells that its session is over without its asking: the server died or went
//! silent, closed the control connection, or ended or failed the session on its side.

use crate::control_link::Event;
use std::net::SocketAddr;
use std::time::Duration;
use teleop_core::events::{ENDED, FAILED};

/// How long without a valid server sample before a session counts as lost. The server sends
/// a sample every servo tick, in the safe state too, so this long a silence is no slow network
/// but a dead server or a cut link (the server's own watchdog fires after tens of ms).
pub const LOST_AFTER: Duration = Duration::from_secs(2);

/// Why a running session is over though the client did not end it.
#[derive(Debug, thiserror::Error)]
pub enum SessionLost {
    #[error("no sample from {server} for {:.1} s: the server is gone or the link is cut", .silent.as_secs_f64())]
    Silent { server: SocketAddr, silent: Duration },
    #[error("{server} closed the control connection")]
    Closed { server: SocketAddr },
    #[error("the session ended on the server's side ({server}) at tick {tick}")]
    Ended { server: SocketAddr, tick: u64 },
    #[error("the session failed on {server} at tick {tick}: {detail}")]
    Failed { server: SocketAddr, tick: u64, detail: String },
    /// Sending or receiving stream datagrams failed (on loopback, a server gone shows as a
    /// refused datagram).
    #[error("the stream with the server at {server} failed")]
    Stream {
        server: SocketAddr,
        #[source]
        source: std::io::Error,
    },
    #[error("the control connection to {server} failed")]
    Control {
        server: SocketAddr,
        #[source]
        source: std::io::Error,
    },
}

impl SessionLost {
    /// The first of `events` that ends the session on the server's side (`ended`, `failed`).
    pub fn in_events(server: SocketAddr, events: &[Event]) -> Option<Self> {
        events.iter().find_map(|e| match e.what.as_str() {
            ENDED => Some(SessionLost::Ended { server, tick: e.tick }),
            FAILED => Some(SessionLost::Failed { server, tick: e.tick, detail: e.detail.clone() }),
            _ => None,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn event(what: &str, tick: u64, detail: &str) -> Event {
        Event { what: what.into(), tick, detail: detail.into() }
    }

    #[test]
    fn only_an_end_or_a_failure_loses_the_session_and_the_first_one_is_named() {
        let server: SocketAddr = "127.0.0.1:7700".parse().unwrap();
        let calm = [event("safe_state", 10, ""), event("master_back", 12, ""), event("assist", 20, "off")];
        assert!(SessionLost::in_events(server, &calm).is_none());
        let over = [event("safe_state", 10, ""), event("failed", 42, "the slave diverged"), event("ended", 43, "")];
        let lost = SessionLost::in_events(server, &over).unwrap().to_string();
        assert_eq!(lost, "the session failed on 127.0.0.1:7700 at tick 42: the slave diverged");
        let ended = SessionLost::in_events(server, &[event("ended", 7, "")]).unwrap().to_string();
        assert_eq!(ended, "the session ended on the server's side (127.0.0.1:7700) at tick 7");
    }
}
