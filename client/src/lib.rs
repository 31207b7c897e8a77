//! Remote master client: joins a session over the control channel, streams master samples over
//! UDP and receives the force to render. [`SimMaster`] is the simulated master device
//! (the WAM model pushed by the simulated operator), so everything runs without hardware.

pub mod address;
pub mod connection;
pub mod control_link;
pub mod device;
pub mod downlink;
pub mod drive;
pub mod endpoint;
pub mod impair;
pub mod lost;
pub mod phase;

pub use address::ServerAddr;
pub use connection::{list_sessions, Connection, JoinError, Observer, Supervisor, Watch};
pub use control_link::Event;
pub use device::{Device, DeviceError, HandleSample, SimDevice};
pub use downlink::Downlink;
pub use drive::{drive, drive3, DriveError, DriveReport, Exchange};
pub use endpoint::{ClientTls, Endpoint};
pub use lost::{SessionLost, LOST_AFTER};
pub use phase::{LockState, Pacer, PhaseLock};
pub use teleop_plants::spatial::SimMaster3;
pub use teleop_plants::SimMaster;
pub use teleop_protocol::PROTOCOL_VERSION;
