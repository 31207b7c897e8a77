//! Spatial arms: serial chains of revolute joints in three dimensions, read from URDF
//! ([`urdf`]), with kinematics and Newton–Euler dynamics ([`chain`]), their task-space model in
//! n = 3 with redundancy resolved ([`task`]), and the models shipped with the product
//! ([`models`]). The planar arms of the thesis stay as they are; these are the
//! first step of the task-space laws in n = 3.

pub mod chain;
pub mod environment;
pub mod master;
pub mod models;
pub mod operator;
pub mod task;
pub mod urdf;

pub use chain::{Body, RevoluteJoint, SpatialChain};
pub use environment::{Environment3, Object3};
pub use master::SimMaster3;
pub use operator::{plane_basis, ForceProfile3, Hand3, HandTarget3, Operator3};
pub use task::SpatialTaskModel;
pub use urdf::{chain_from_urdf, UrdfChain, UrdfError};
