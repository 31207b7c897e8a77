//! The spatial models shipped with the product, as URDF in `plants/models/`.
//!
//! * [`wam4`]: the 4-DOF Barrett WAM, the arm of the thesis' experiments (Chapter 4 used its
//!   joints 1 and 4). Kinematics and inertias are Barrett's, as libbarrett's `config/wam4.conf`
//!   gives them ("from inertial specifications Sept 2008"): standard Denavit–Hartenberg
//!   α = (−π/2, π/2, −π/2, π/2), a = (0, 0, 0.045, −0.045) m, d = (0, 0, 0.55, 0) m, the tool
//!   plate 0.36 m along the last z axis; link masses 10.7677, 3.8749, 1.8023 and 1.0651 kg with
//!   their centres of mass and inertia tensors in the DH link frames. Joint ranges are Barrett's
//!   published ones (±2.6, ±2.0, ±2.8, −0.9…3.1 rad). URDF frames sit where each joint's
//!   rotation leaves them, so each DH frame is its URDF link frame times Tz(d)Tx(a)Rx(α); the
//!   inertials carry that offset (the file's comments give the numbers).
//! * [`touch3`]: a 3-DOF desktop haptic device of the Touch / Phantom Omni kind, as a master:
//!   base yaw, shoulder and elbow pitch, two 133.35 mm links to the gimbal's centre. Its
//!   inertias are estimates (the vendor publishes none), stated in the file.

use super::{chain_from_urdf, UrdfChain};

/// The 4-DOF WAM's URDF.
pub const WAM4_URDF: &str = include_str!("../../models/wam4.urdf");

/// The WAM's tool link in [`WAM4_URDF`].
pub const WAM4_TIP: &str = "wam/tool";

/// Gravity in the shipped models' base frames (m/s²).
pub const GRAVITY: [f64; 3] = [0.0, 0.0, -9.81];

/// The 4-DOF WAM, base to tool plate, gravity −9.81 m/s² along the base's z.
pub fn wam4() -> UrdfChain<4> {
    chain_from_urdf(WAM4_URDF, WAM4_TIP, GRAVITY).expect("the shipped WAM model is valid (tested)")
}

/// The 3-DOF desktop device's URDF.
pub const TOUCH3_URDF: &str = include_str!("../../models/touch3.urdf");

/// The device's gimbal-centre link in [`TOUCH3_URDF`].
pub const TOUCH3_TIP: &str = "touch/gimbal";

/// The 3-DOF desktop device, base to the gimbal's centre, gravity −9.81 m/s² along the base's z.
pub fn touch3() -> UrdfChain<3> {
    chain_from_urdf(TOUCH3_URDF, TOUCH3_TIP, GRAVITY).expect("the shipped device model is valid (tested)")
}
