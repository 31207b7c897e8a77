//! Chapter 3: the neural-network joint controller for a continuum robot, on the OCTARM-like
//! plant of `teleop_plants::continuum`. [`controller`] is pure (the laws); [`experiment`] runs
//! the joint-tracking experiment and its measures (Table 3.1); [`scenario`] reads its files.
//! (Recording and plotting are the server's.)

pub mod controller;
pub mod experiment;
pub mod grasp;
pub mod planner;
pub mod scenario;
pub mod session;
pub mod task;

pub use experiment::{run, table, ContinuumTick, RunSummary, Which};
pub use scenario::ContinuumScenario;
