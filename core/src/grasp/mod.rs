//! Whole-arm grasping with a redundant arm (the thesis' Chapter 2) as a slave-side task: the
//! pure controller, and the simulated three-link WAM wrapping a circular object it touches
//! with its whole body.

pub mod controller;

pub use controller::{GraspController, GraspGains, GraspOutput};
pub mod scenario;
pub mod session;
pub mod task;

pub use scenario::GraspScenario;
pub use session::{run, GraspSession, GraspSummary, GraspTick};
