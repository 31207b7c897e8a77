//! Model-mediated teleoperation (Mitra and Niemeyer) through the thesis' own structure: the laws
//! coordinate master and slave through a target ξ driven by the operator's force and the
//! assist field, so **both ends run the target**.
//!
//! * **The client** runs the session's law on its own master, measured now, with the slave
//!   modelled where the master is (x_s := x_m: the slave the law would make, coordinated) and
//!   F_E as the server last reported it; it renders that law's T₁. Every loop through the
//!   operator's hand is local: no force crosses the network.
//! * **The server** runs the law as always, on the master as it arrives (delayed), and applies
//!   its T₂ to the slave. Its target is driven by the same operator forces T_up later and starts
//!   from the same anchor, so its ξ is the client's, delayed: the master it sees tracks the ξ it
//!   computes, as if its own T₁ were acting, and the slave follows the master as last known.
//!   The server's T₁ goes down for the record only; its report carries the F_E its law used.
//!
//! What crosses the network is the master's motion up and F_E down; the only loop through the
//! delay is the environment's force acting on the client's target, as small as F_E is. The
//! price: the client's target is driven by F_E one round trip late, and the two targets agree
//! only as far as the two ends' inputs do (UMIF's observer estimates F_H on each end from what
//! that end sees). No energy crosses the channel as power: its columns in the table are zero.

use super::energy::PortEnergy;
use crate::laws::Measured;
use crate::sim::scenario::Scenario;
use crate::sim::session::{models_of, Law};
use nalgebra::Vector2;
use teleop_plants::{ArmState, TaskModel, Wam2};

/// The master's half: the session's law on the client.
#[derive(Clone, Copy, Debug)]
pub struct ModelMaster {
    law: Law,
    master: Wam2,
    slave: Wam2,
    master_elbow: f64,
    slave_elbow: f64,
    t: f64,
    f_e: Vector2<f64>,
    /// Ticks the law could not run (the master out of the model's reach, or the law's models
    /// singular): the force is held at zero then.
    pub refused: u64,
    pub energy: PortEnergy,
}

impl ModelMaster {
    /// The client's copy of `sc`'s law, anchored where the server anchors its own: at the
    /// master's start pose.
    pub fn new(sc: &Scenario) -> Self {
        let master = sc.master.arm();
        let x_m0 = master.chain.end_effector(&sc.master.q0());
        Self {
            law: Law::from_config(&sc.law, sc.field, x_m0),
            master,
            slave: sc.slave.arm(),
            master_elbow: sc.master.q0()[1],
            slave_elbow: sc.slave.q0()[1],
            t: 0.0,
            f_e: Vector2::zeros(),
            refused: 0,
            energy: PortEnergy::default(),
        }
    }

    /// The F_E this end's law used on the last tick: reported up with the sample, so that the
    /// server's law is driven by the same.
    pub fn f_e_used(&self) -> Vector2<f64> {
        self.f_e
    }

    fn model(arm: &Wam2, elbow: f64, x: &Vector2<f64>, xd: &Vector2<f64>) -> Option<TaskModel> {
        let q = arm.chain.inverse(x, elbow)?;
        let qd = arm.chain.jacobian(&q).try_inverse()? * xd;
        TaskModel::of(arm, &ArmState { q, qd })
    }

    /// The force to render: the law's T₁ for the master at `x`, `xd` with the operator's `f_h`,
    /// the slave modelled there, and `f_e` as the server last reported it.
    pub fn render(
        &mut self,
        x: Vector2<f64>,
        xd: Vector2<f64>,
        f_h: Vector2<f64>,
        f_e: Vector2<f64>,
        h: f64,
    ) -> Vector2<f64> {
        let t = self.t;
        self.t += h;
        self.f_e = f_e;
        let (Some(tm), Some(ts)) = (
            Self::model(&self.master, self.master_elbow, &x, &xd),
            Self::model(&self.slave, self.slave_elbow, &x, &xd),
        ) else {
            self.refused += 1;
            return Vector2::zeros();
        };
        let measured = Measured { x_m: x, xd_m: xd, x_s: x, xd_s: xd, f_h, f_e };
        match self.law.step(&measured, &models_of(&tm, &ts), h, t) {
            Ok(out) => out.t1,
            Err(_) => {
                self.refused += 1;
                Vector2::zeros()
            }
        }
    }
}
