//! The local zero-copy path, [`teleop_shm`] (shared with the client, which opens devices on its
//! own host), where the server's code and its users have always named it:
//! `teleop_server::shm::DriverPort`, `teleop_server::shm::sim`, ….

pub use teleop_shm::*;
