//! Serving sessions to remote masters. [`remote`] is the pure core: one session whose master
//! arrives as samples (from the network or shared memory) and whose slave is simulated here,
//! stepped once per servo tick. The IO shells (sockets, the servo thread) build on it.

pub mod bench;
pub mod clock;
pub mod events;
pub mod net;
pub mod prometheus;
pub mod remote;
pub mod servo;

pub use net::{Server, ServerConfig};
pub use remote::{MasterInput, RemoteSession, RemoteStats, RemoteTick, WatchdogConfig};
