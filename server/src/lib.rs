//! The teleop server's shells around the pure core (`teleop-core`): the servo thread and the
//! network ([`serve`]), the local zero-copy path (`shm`, re-exported from `teleop-shm`), the
//! ROS 2 bridge (`ros2`), MCAP recording ([`record`], with the CRTK view of a tick, [`crtk`])
//! and figures (`plot`).
//!
//! Features (all on by default): `shm` (the local path), `ros2` (the bridge; implies `shm`),
//! `plot` (figures). `cargo build -p teleop-server --no-default-features` builds the UDP server,
//! headless simulation and recording alone.

pub mod crtk;
pub mod error;
#[cfg(feature = "plot")]
pub mod plot;
pub mod record;
#[cfg(feature = "ros2")]
pub mod ros2;
pub mod scenarios;
pub mod scene;
pub mod serve;
#[cfg(feature = "shm")]
pub mod shm;
