//! Spatial arms: serial chains of revolute joints in three dimensions, read from URDF
//! ([`urdf`]), with kinematics and Newton–Euler dynamics ([`chain`]), and the models shipped
//! with the product ([`models`]). The planar arms of the thesis stay as they are; these are the
//! first step of the task-space laws in n = 3.

pub mod chain;
pub mod models;
pub mod urdf;

pub use chain::{Body, RevoluteJoint, SpatialChain};
pub use urdf::{chain_from_urdf, UrdfChain, UrdfError};
