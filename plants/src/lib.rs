//! Pure models of the plants `teleop` simulates.
//!
//! Everything here is deterministic code without IO, threads or clocks: a plant is a function
//! from state, input and step size to the next state. The shells (the server's servo loop,
//! the `simulate` command, driver simulators) own time and IO.
//!
//! * [`arm`] — the rigid-arm abstraction: M(q), Coriolis (derived from M by Christoffel
//!   symbols unless a model says otherwise), gravity, friction, kinematics of every joint and
//!   link midpoint, Jacobians and their time derivatives, and the task-space model
//!   M_x = J⁻ᵀ M J⁻¹ with its N_x and exact Ṁ_x.
//! * [`wam2`] — the two-link planar Barrett WAM of the thesis, (4.69)–(4.71).
//! * [`wam3`] — the three-link planar WAM of the whole-arm grasping experiment (Chapter 2),
//!   with contact of its whole body with a circular object.
//! * [`planar`] — a generic n-link planar revolute chain built from link lengths, masses and
//!   inertias.
//! * [`integrate`] — fixed-step integrators (RK4 and semi-implicit Euler) with Coulomb friction
//!   integrated as a velocity-level impulse, so it sticks instead of chattering.
//! * [`operator`] and [`environment`] — the simulated hand on the master handle and the forces
//!   of the (virtual) environment on the slave, among them (4.75).

pub mod arm;
pub mod continuum;
pub mod environment;
pub mod integrate;
pub mod kinematics;
pub mod linalg;
pub mod master;
pub mod operator;
pub mod planar;
pub mod spatial;
pub mod wam2;
pub mod wam3;

pub use arm::{Arm, ArmState, ContactModel, Friction, TaskModel};
pub use integrate::{CoulombModel, Integrator, StepConfig, StepInput};
pub use kinematics::{LinkAngles, PlanarChain};
pub use master::SimMaster;
pub use planar::{LinkParams, PlanarArm};
pub use wam2::{CoriolisForm, Wam2};

/// Scalar types the dynamics are written in: `f64`, and forward-mode dual numbers so that
/// time derivatives such as Ṁ(q, q̇) are exact (SPEC trap 4) rather than finite differences.
pub trait Real: num_dual::DualNum<Primitive = f64> + Copy + nalgebra::Scalar {}
impl<T: num_dual::DualNum<Primitive = f64> + Copy + nalgebra::Scalar> Real for T {}
