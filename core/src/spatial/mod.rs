//! Teleoperation in three dimensions: the Chapter 4 laws in n = 3 with a spatial master (the
//! 3-DOF desktop device) and a spatial, redundant slave (the 4-DOF WAM), a spatial assist field
//! and a 3-D virtual environment — scenarios ([`scenario`]), the session ([`session`]), its
//! summary ([`summary`]) and its place among the tasks a server hosts ([`task`]).

pub mod remote;
pub mod scenario;
pub mod session;
pub mod slave;
pub mod summary;
pub mod task;

pub use remote::{MasterInput3, RemoteSession3, RemoteTick3};
pub use scenario::Scenario3;
pub use session::{Session3, Tick3};
pub use summary::Summary3;
