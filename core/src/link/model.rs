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

use crate::laws::{Measured, VelocityField};
use crate::sim::scenario::{LawConfig, Scenario};
use crate::sim::session::{models_of, Law};
use nalgebra::Vector2;
use teleop_plants::{ArmState, TaskModel, Wam2};

/// How long the client's force takes to ramp down in the server's safe state and back up after
/// (s): the server's watchdog ramp by default.
pub const SAFE_RAMP_S: f64 = 0.030;

/// Ticks of the master's own past the client keeps (2 s at 1 kHz): the longest round trip over
/// which it can replay its law from the sample the server restarted its own from.
pub const HISTORY: usize = 2048;

/// One tick of the client's past: what its law was given.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Past {
    x: Vector2<f64>,
    xd: Vector2<f64>,
    f_h: Vector2<f64>,
    f_e: Vector2<f64>,
}

/// The master's half: the session's law on the client.
#[derive(Clone, Debug)]
pub struct ModelMaster {
    law: Law,
    config: LawConfig,
    field: VelocityField,
    /// 0..=1: the share of the law's force rendered (ramps with the server's safe state).
    scale: f64,
    /// The server was in the safe state: its law restarts from a master sample, and so does
    /// this copy when it hears of it.
    server_was_safe: bool,
    master: Wam2,
    slave: Wam2,
    master_elbow: f64,
    slave_elbow: f64,
    /// Ticks rendered so far; the k-th renders the master sample of sequence number k + 1.
    k: u64,
    f_e: Vector2<f64>,
    history: Box<[Past]>,
    /// Ticks the law could not run (the master out of the model's reach, or the law's models
    /// singular): the force is held at zero then.
    pub refused: u64,
    /// Restarts replayed from the server's restart sample, and those too old to replay
    /// (restarted from where the master is instead).
    pub replays: u64,
    pub unreplayable: u64,
}

impl ModelMaster {
    /// The client's copy of `sc`'s law, anchored where the server anchors its own: at the
    /// master's start pose.
    pub fn new(sc: &Scenario) -> Self {
        let master = sc.master.arm();
        let x_m0 = master.chain.end_effector(&sc.master.q0());
        Self {
            law: Law::from_config(&sc.law, sc.field, x_m0),
            config: sc.law,
            field: sc.field,
            scale: 1.0,
            server_was_safe: false,
            master,
            slave: sc.slave.arm(),
            master_elbow: sc.master.q0()[1],
            slave_elbow: sc.slave.q0()[1],
            k: 0,
            f_e: Vector2::zeros(),
            history: vec![Past::default(); HISTORY].into_boxed_slice(),
            refused: 0,
            replays: 0,
            unreplayable: 0,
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

    /// One step of this end's law on `p`, the slave modelled where the master is.
    fn step(&mut self, p: &Past, h: f64) -> Option<Vector2<f64>> {
        let tm = Self::model(&self.master, self.master_elbow, &p.x, &p.xd)?;
        let ts = Self::model(&self.slave, self.slave_elbow, &p.x, &p.xd)?;
        let measured = Measured { x_m: p.x, xd_m: p.xd, x_s: p.x, xd_s: p.xd, f_h: p.f_h, f_e: p.f_e };
        self.law.step(&measured, &models_of(&tm, &ts), h, self.k as f64 * h).ok().map(|o| o.t1)
    }

    /// The server restarted its law from the master sample `seq` (its anchor and first input):
    /// this copy restarts from the same sample and replays the ticks since, so that both
    /// targets are again the same one, a one-way delay apart. A sample older than the history
    /// restarts it from `now` instead (counted).
    fn restart(&mut self, seq: u64, now: Vector2<f64>, h: f64) {
        let replayable = seq >= 1 && seq <= self.k && self.k - (seq - 1) <= HISTORY as u64;
        if !replayable {
            self.law = Law::from_config(&self.config, self.field, now);
            self.unreplayable += 1;
            return;
        }
        let first = seq - 1;
        self.law = Law::from_config(&self.config, self.field, self.history[first as usize % HISTORY].x);
        for i in first..self.k {
            let p = self.history[i as usize % HISTORY];
            let _ = self.step(&p, h);
        }
        self.replays += 1;
    }

    /// The force to render: the law's T₁ for the master at `x`, `xd` with the operator's `f_h`,
    /// the slave modelled there, and `f_e` as the server last reported it.
    ///
    /// The server's safe state holds here too: while the server reports it (`server_safe`) the
    /// force ramps to zero over [`SAFE_RAMP_S`], as the server ramps its own; when the server's
    /// law restarts — from the master sample `echo_seq`, after re-synchronising the slave —
    /// this copy restarts from the same sample (see `restart`), and the force ramps back up.
    #[allow(clippy::too_many_arguments)]
    pub fn render(
        &mut self,
        x: Vector2<f64>,
        xd: Vector2<f64>,
        f_h: Vector2<f64>,
        f_e: Vector2<f64>,
        server_safe: bool,
        echo_seq: u64,
        h: f64,
    ) -> Vector2<f64> {
        let step = h / SAFE_RAMP_S;
        if server_safe {
            self.server_was_safe = true;
            self.scale = (self.scale - step).max(0.0);
        } else {
            if self.server_was_safe {
                self.restart(echo_seq, x, h);
                self.server_was_safe = false;
            }
            self.scale = (self.scale + step).min(1.0);
        }
        self.f_e = f_e;
        let now = Past { x, xd, f_h, f_e };
        let force = self.step(&now, h);
        self.history[self.k as usize % HISTORY] = now;
        self.k += 1;
        match force {
            Some(t1) => t1 * self.scale,
            None => {
                self.refused += 1;
                Vector2::zeros()
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::scenario;

    /// In the server's safe state the client's own force ramps to exactly zero within the ramp,
    /// and comes back — from a law replayed from the sample the server restarted from — once
    /// the server's does.
    #[test]
    fn the_servers_safe_state_silences_the_clients_law_and_its_end_restarts_it() {
        let sc = Scenario::from_toml(scenario::builtin("umif-assist").unwrap()).unwrap();
        let mut m = ModelMaster::new(&sc);
        let h = 1e-3;
        let x = sc.master.arm().chain.end_effector(&sc.master.q0());
        let (xd, zero) = (Vector2::new(0.0, 0.05), Vector2::zeros());
        let running: Vec<_> = (0..200).map(|_| m.render(x, xd, zero, zero, false, 0, h)).collect();
        assert!(running[199].norm() > 0.1, "the assist pushes a master at rest: {:?}", running[199]);
        let safe: Vec<_> = (0..40).map(|_| m.render(x, xd, zero, zero, true, 150, h)).collect();
        let ramp = (SAFE_RAMP_S / h).round() as usize;
        assert!(safe[ramp - 2].norm() > 0.0 && safe[ramp..].iter().all(|f| f.norm() == 0.0), "{safe:?}");
        let back: Vec<_> = (0..60).map(|_| m.render(x, xd, zero, zero, false, 230, h)).collect();
        assert!(back[0].norm() < back[ramp].norm() && back[ramp + 10].norm() > 0.1, "{back:?}");
        assert_eq!((m.refused, m.replays, m.unreplayable), (0, 1, 0));
    }
}
