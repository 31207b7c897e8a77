//! Serving sessions: the IO shells around the pure core — `teleop_core::control` decides who
//! may do what, `teleop_core::remote` and `teleop_core::task` compute each session's tick —
//! with one room per concern:
//!
//! | room | what it does |
//! |---|---|
//! | [`config`] | the server's settings, checked before anything starts |
//! | `server` | the threads, what they share, start and stop |
//! | `control` | control connections: bytes to the control plane, its lines back |
//! | `effects` | carrying out the control plane's decisions |
//! | `admission` | a session's start (recording, stream, servo) and end |
//! | `registry` | the data plane: every session's keys, peers, counters, recording |
//! | `rx` / `tx` | the datagrams in; the ticks out, recorded, and their events |
//! | `samples` | what a tick becomes on the wire |
//! | [`servo`] / [`servo_io`] | the servo thread, and its shared-memory ports |
//! | `metrics_http` / [`prometheus`] | `GET /metrics` |
//! | `local_path` / [`local`] | the local zero-copy path's tick publishers and port supervisor |
//! | `bridge` | the ROS 2 bridge as the shell uses it |
//! | [`clock`], [`bench`] | CLOCK_MONOTONIC and absolute sleeps; the servo loop's benchmark |

mod admission;
pub mod bench;
mod bridge;
mod budget;
pub mod clock;
pub mod config;
mod control;
mod effects;
pub mod foxglove;
pub mod live;
#[cfg(feature = "shm")]
pub mod local;
mod local_path;
mod metrics_http;
pub mod prometheus;
mod registry;
mod rx;
mod samples;
mod server;
pub mod servo;
pub mod servo_io;
pub mod servo_net;
pub mod tls;
mod tx;
pub mod web;

pub use bridge::ControlFn;
pub use config::{
    default_servo_threads, ConfigError, LocalConfig, Ros2Config, ServerConfig, ShmConfig, TlsIdentity,
    MAX_SERVO_THREADS,
};
pub use registry::{NetCounters, SessionCounters};
pub use server::Server;
