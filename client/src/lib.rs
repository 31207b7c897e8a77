//! Remote master client. The networked-server issue gives it its transport; the master-device
//! backends it will drive are the simulated operator and arm models of `teleop-plants`.

pub use teleop_protocol::PROTOCOL_VERSION;
