//! Serving sessions: the IO shells (sockets, the servo thread, the local path's supervisor)
//! around `teleop_core::remote`, the pure core of one served session.

pub mod bench;
pub mod clock;
pub mod config;
pub mod local;
pub mod net;
pub mod prometheus;
pub mod servo;

pub use config::{ConfigError, LocalConfig, Ros2Config, ServerConfig, ShmConfig};
pub use net::Server;
