//! One 3-D master+slave session stepped tick by tick, read → update → write, as the planar
//! [`crate::sim::Session`] is: a 3-joint master (the desktop device), the 4-joint WAM as slave,
//! the laws in n = 3 (2n = 6) with a spatial assist field.
//!
//! * **read**: both arms' task models ([`SpatialTaskModel`], the slave's with its redundancy
//!   resolved by the dynamically consistent inverse), F_H from the simulated operator, F_E from
//!   the 3-D environment at the tool (what a wrist force sensor reads);
//! * **update**: the law;
//! * **write**: τ_m = J_mᵀ T₁ and τ_s = J_sᵀ T₂ + (I − J_sᵀ J̄_sᵀ) τ₀ with the posture term τ₀,
//!   held over the tick while both plants are integrated under the operator's and the
//!   environment's forces and their joints' end stops.
//!
//! Deterministic, and allocation-free per tick.

use super::scenario::{Law3Config, Scenario3};
use super::slave::SpatialSlave;
use crate::laws::{LawOutput, Measured, MifGains, Models, PassivityIntegral, SpatialField, UmifGains};
use crate::sim::session::CoordinationLaw;
use crate::sim::SimError;
use nalgebra::{SMatrix, Vector3};
use teleop_plants::integrate::{step_with, StepInput};
use teleop_plants::spatial::operator::Hand3;
use teleop_plants::spatial::{SpatialChain, SpatialTaskModel};
use teleop_plants::{ArmState, StepConfig};

/// Joints of the master and of the slave.
pub const MASTER_JOINTS: usize = 3;
pub use super::slave::SLAVE_JOINTS;

/// The law of a 3-D session (n = 3, 2n = 6) with a spatial assist field.
pub type Law3 = CoordinationLaw<3, 6, SpatialField>;

/// The law a scenario configures.
pub fn law_of(cfg: &Law3Config, field: SpatialField, x_m0: Vector3<f64>) -> Law3 {
    match *cfg {
        Law3Config::Mif { assist, ks, beta, alpha1, alpha2, m_t, b_t, k_t } => {
            Law3::mif(MifGains { ks, beta, alpha1, alpha2 }, [m_t.into(), b_t.into(), k_t.into()], assist, field, x_m0)
        }
        Law3Config::Umif { assist, ks, beta, alpha, m_t, b_t, k_t } => {
            Law3::umif(UmifGains { ks, beta, alpha }, [m_t.into(), b_t.into(), k_t.into()], assist, field, x_m0)
        }
    }
}

/// One tick as recorded: the samples of t_k, the law's outputs and the torques held over
/// [t_k, t_{k+1}).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Tick3 {
    pub k: u64,
    pub t: f64,
    pub q_m: [f64; MASTER_JOINTS],
    pub qd_m: [f64; MASTER_JOINTS],
    pub q_s: [f64; SLAVE_JOINTS],
    pub qd_s: [f64; SLAVE_JOINTS],
    pub x_m: [f64; 3],
    pub xd_m: [f64; 3],
    pub x_s: [f64; 3],
    pub xd_s: [f64; 3],
    pub f_h: [f64; 3],
    pub f_e: [f64; 3],
    /// T₁ (served: what the master was sent, the safe state's ramp applied).
    pub t1: [f64; 3],
    pub t2: [f64; 3],
    pub tau_m: [f64; MASTER_JOINTS],
    /// The slave's joint torques, posture term included.
    pub tau_s: [f64; SLAVE_JOINTS],
    /// e₁₁ = ξ − x_m.
    pub e11: [f64; 3],
    /// e₁₂ = x_s − x_m.
    pub e12: [f64; 3],
    /// The master's desired trajectory (ξ_d for MIF, ξ₁ for UMIF).
    pub xi: [f64; 3],
    /// P(t_k) of (4.6).
    pub passivity: f64,
    /// The tool's deepest penetration into the environment (m).
    pub depth: f64,
    pub assist: bool,
}

/// The task-space models the UMIF needs.
pub(super) fn models_of(m: &SpatialTaskModel<3>, s: &SpatialTaskModel<4>) -> Models<3> {
    Models { m1: m.m_x, m1_dot: m.m_x_dot, n1: m.n_x, m2: s.m_x, m2_dot: s.m_x_dot, n2: s.n_x }
}

/// Everything sampled at the start of a tick.
#[derive(Clone, Copy, Debug)]
pub struct Sampled3 {
    pub master: SpatialTaskModel<3>,
    pub slave: SpatialTaskModel<4>,
    pub measured: Measured<3>,
}

#[derive(Clone, Debug)]
pub struct Session3 {
    pub h: f64,
    step_cfg: StepConfig,
    substeps: u32,
    pub master: SpatialChain<3>,
    pub ms: ArmState<3>,
    base_m: Vector3<f64>,
    pub slave: SpatialSlave,
    hand: Hand3,
    pub law: Law3,
    passivity: PassivityIntegral,
    ticks: u64,
    k: u64,
}

impl Session3 {
    pub fn new(sc: &Scenario3) -> Result<Self, SimError> {
        let master = sc.master.chain::<3>();
        let ms = ArmState::at_rest(sc.master.q0::<3>());
        let base_m = Vector3::from(sc.master.base);
        let mut tm = SpatialTaskModel::of(&master, &ms).ok_or(SimError::Singular("master", 0.0))?;
        tm.x += base_m;
        let slave = SpatialSlave::of(sc)?;
        Ok(Self {
            h: 1.0 / sc.run.rate_hz,
            step_cfg: sc.run.step_config(),
            substeps: sc.run.plant_substeps,
            master,
            ms,
            base_m,
            slave,
            hand: Hand3::new(sc.operator, tm.x),
            law: law_of(&sc.law, sc.field, tm.x),
            passivity: PassivityIntegral::default(),
            ticks: (sc.run.duration * sc.run.rate_hz).round() as u64,
            k: 0,
        })
    }

    pub fn time(&self) -> f64 {
        self.k as f64 * self.h
    }

    pub fn tick_index(&self) -> u64 {
        self.k
    }

    /// The run is over (its duration ticked).
    pub fn finished(&self) -> bool {
        self.k >= self.ticks
    }

    pub fn passivity_min(&self) -> f64 {
        self.passivity.min()
    }

    /// Read: sample both sides at t_k.
    pub fn read(&self) -> Result<Sampled3, SimError> {
        let t = self.time();
        let mut master = SpatialTaskModel::of(&self.master, &self.ms).ok_or(SimError::Singular("master", t))?;
        let slave = self.slave.model(t)?;
        master.x += self.base_m;
        let f_h = self.hand.force(t, &master.x, &master.xd);
        let f_e = self.slave.environment_force(&slave);
        Ok(Sampled3 {
            master,
            slave,
            measured: Measured { x_m: master.x, xd_m: master.xd, x_s: slave.x, xd_s: slave.xd, f_h, f_e },
        })
    }

    /// Update: the law alone.
    pub fn update(&mut self, s: &Sampled3) -> Result<LawOutput<3, 6>, SimError> {
        self.law.step(&s.measured, &models_of(&s.master, &s.slave), self.h, self.time())
    }

    /// Write: hold the torques and integrate both arms to t_{k+1}.
    pub fn write(&mut self, s: &Sampled3, out: &LawOutput<3, 6>) -> Result<Tick3, SimError> {
        let t = self.time();
        let tau_m = s.master.joint_torque(&out.t1);
        let tau_s = self.slave.joint_torque(&s.slave, &out.t2);
        let m = &s.measured;
        let passivity = self.passivity.update(&m.xd_m, &m.f_h, &m.xd_s, &m.f_e, self.h);
        let tick = Tick3 {
            k: self.k,
            t,
            q_m: self.ms.q.into(),
            qd_m: self.ms.qd.into(),
            q_s: self.slave.state.q.into(),
            qd_s: self.slave.state.qd.into(),
            x_m: m.x_m.into(),
            xd_m: m.xd_m.into(),
            x_s: m.x_s.into(),
            xd_s: m.xd_s.into(),
            f_h: m.f_h.into(),
            f_e: m.f_e.into(),
            t1: out.t1.into(),
            t2: out.t2.into(),
            tau_m: tau_m.into(),
            tau_s: tau_s.into(),
            e11: out.e11.into(),
            e12: out.e12.into(),
            xi: out.xi.into(),
            passivity,
            depth: self.slave.depth(&m.x_s),
            assist: self.law.assist(),
        };

        // The arms are independent over the tick: the master is integrated first, then the slave.
        let dt = self.h / self.substeps as f64;
        let (hand, master, base_m) = (&self.hand, &self.master, self.base_m);
        let mut first_m = (!master.past_a_limit(&self.ms.q)).then(|| s.master.jacobian.transpose() * m.f_h);
        for i in 0..self.substeps {
            let ti = t + i as f64 * dt;
            let ext_m = |tt: f64, st: &ArmState<3>, mass: &SMatrix<f64, 3, 3>| {
                let (x, j) = master.tool_position_and_jacobian(&st.q);
                let hand = j.transpose() * hand.force(tt, &(base_m + x), &(j * st.qd));
                if master.past_a_limit(&st.q) {
                    hand + master.limit_torque(&st.q, &st.qd, mass)
                } else {
                    hand
                }
            };
            self.ms =
                step_with(master, self.step_cfg, &self.ms, ti, dt, &StepInput { tau: tau_m }, ext_m, first_m.take())
                    .ok_or(SimError::Diverged(ti))?;
        }
        self.slave.step(&s.slave, &m.f_e, &tau_s, t, self.h)?;
        if self.ms.qd.amax() > crate::sim::session::RUNAWAY_JOINT_SPEED {
            return Err(SimError::Diverged(t));
        }
        self.k += 1;
        Ok(tick)
    }

    /// A whole tick: read → update → write.
    pub fn tick(&mut self) -> Result<Tick3, SimError> {
        let s = self.read()?;
        let out = self.update(&s)?;
        self.write(&s, &out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spatial::scenario::{Posture, BUILTIN};

    fn run(sc: &Scenario3) -> (crate::spatial::Summary3, Vec<Tick3>) {
        let mut s = Session3::new(sc).unwrap();
        let mut sum = crate::spatial::Summary3::new(sc);
        let mut ticks = vec![];
        while !s.finished() {
            match s.tick() {
                Ok(t) => {
                    sum.add(sc, &t);
                    ticks.push(t);
                }
                Err(e) => {
                    sum.error = Some(e.to_string());
                    break;
                }
            }
        }
        (sum, ticks)
    }

    /// The WAM has one joint more than a position task needs. Unheld, its self-motion drifts
    /// under gravity's share in the null space into the third joint's end stop (±2.8 rad), and
    /// the stop, which the law does not know of, throws the tool off (tail ‖e₁₂‖ 12.8 mm,
    /// measured; before the plants had end stops the joint turned 3.6 rad in a minute and the
    /// tool still coordinated). The posture term holds the joint within 0.05 rad and the tool
    /// within 1 mm (tail 0.30 mm).
    #[test]
    fn the_posture_term_holds_the_redundant_wams_self_motion() {
        let spread = |posture: Option<Posture>| {
            let mut sc = Scenario3::from_toml(BUILTIN[0].1).unwrap();
            (sc.slave.posture, sc.run.duration) = (posture, 60.0);
            let (s, t) = run(&sc);
            assert!(s.error.is_none(), "{s}");
            (t.iter().map(|t| t.q_s[2].abs()).fold(0.0, f64::max), s.tail_max_coordination)
        };
        let (free, thrown) = spread(None);
        let (held, coordinated) = spread(Some(Posture { stiffness: 10.0, damping: 2.0 }));
        assert!(free > 2.75, "the unheld self-motion stayed within {free} rad");
        assert!(thrown > 5e-3, "the end stop did not disturb the tool: tail {thrown} m");
        assert!(held < 0.1 && coordinated < 1e-3, "held: joint {held} rad, tail {coordinated} m");
    }

    /// Deterministic: the same scenario gives the same ticks bit for bit.
    #[test]
    fn a_3d_session_is_deterministic() {
        let mut sc = Scenario3::from_toml(BUILTIN[1].1).unwrap();
        sc.run.duration = 2.0;
        assert_eq!(run(&sc).1, run(&sc).1);
    }
}
