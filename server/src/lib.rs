//! The teleop server's shells around the pure core (`teleop-core`): the servo thread and the
//! network ([`serve`]), the local zero-copy path ([`shm`]), the ROS 2 bridge ([`ros2`]), MCAP
//! recording ([`record`]) and figures ([`plot`]).

pub mod plot;
pub mod record;
pub mod ros2;
pub mod scenarios;
pub mod serve;
pub mod shm;
