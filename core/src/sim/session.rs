//! One master+slave session stepped tick by tick: read → update → write.
//!
//! * **read**: sample both arms (task-space state and model) and the forces F_H (operator on
//!   the master) and F_E (environment on the slave);
//! * **update**: run the law on those samples — the only part timed as "law compute";
//! * **write**: turn T₁, T₂ into joint torques τ = Jᵀ T, hold them, and integrate both plants
//!   to the next tick, with the operator's and the environment's forces acting continuously.
//!
//! Deterministic: the same scenario gives the same ticks bit for bit.

use super::scenario::{LawConfig, Scenario};
use crate::laws::{
    AssistField, LawOutput, Measured, Mif, MifGains, Models, PassivityIntegral, TargetParams, Umif, UmifGains,
    VelocityField,
};
use nalgebra::{Matrix2, SVector, Vector2};
use teleop_plants::environment::Environment;
use teleop_plants::integrate::{step_with, StepInput};
use teleop_plants::operator::Hand;
use teleop_plants::{ArmState, ContactModel, PlanarChain, StepConfig, TaskModel, Wam2};

/// A session's coordination law, MIF or UMIF, in task dimension `N` (`N2` = 2N) with the assist
/// field `F`.
#[derive(Clone, Copy, Debug)]
pub enum CoordinationLaw<const N: usize, const N2: usize, F = VelocityField> {
    Mif(Mif<N, N2, F>),
    Umif(Umif<N, N2, F>),
}

/// The law of a planar session (n = 2, 2n = 4), the thesis' case.
pub type Law = CoordinationLaw<2, 4>;

impl<const N: usize, const N2: usize, F: AssistField<N> + AssistField<N2>> CoordinationLaw<N, N2, F> {
    /// MIF (4.26), (4.34) with its target impedance (diagonals) and γ.
    pub fn mif(
        gains: MifGains,
        [m_t, b_t, k_t]: [SVector<f64, N>; 3],
        assist: bool,
        field: F,
        x_m0: SVector<f64, N>,
    ) -> Self {
        Self::Mif(Mif::new(gains, TargetParams { m_t, b_t, k_t, assist, field }, x_m0))
    }

    /// UMIF (4.54), (4.57), (4.61) with its target impedance (2N diagonals) and γ.
    pub fn umif(
        gains: UmifGains,
        [m_t, b_t, k_t]: [SVector<f64, N2>; 3],
        assist: bool,
        field: F,
        x_m0: SVector<f64, N>,
    ) -> Self {
        Self::Umif(Umif::new(gains, TargetParams { m_t, b_t, k_t, assist, field }, x_m0))
    }

    pub fn set_assist(&mut self, on: bool) {
        match self {
            Self::Mif(l) => l.set_assist(on),
            Self::Umif(l) => l.set_assist(on),
        }
    }

    pub fn assist(&self) -> bool {
        match self {
            Self::Mif(l) => l.target.params.assist,
            Self::Umif(l) => l.target.params.assist,
        }
    }

    /// One tick of the law at time `t` (for error reports): MIF uses the measured forces, UMIF
    /// the models.
    pub fn step(&mut self, m: &Measured<N>, models: &Models<N>, h: f64, t: f64) -> Result<LawOutput<N, N2>, SimError> {
        let out = match self {
            Self::Mif(l) => l.step(m, h),
            Self::Umif(l) => l
                .step(m, models, h)
                .map_err(|_| SimError::Singular("master or slave (task inertia not positive definite)", t))?,
        };
        if out.is_finite() {
            Ok(out)
        } else {
            Err(SimError::Diverged(t))
        }
    }
}

impl Law {
    pub fn from_config(cfg: &LawConfig, field: VelocityField, x_m0: Vector2<f64>) -> Self {
        match *cfg {
            LawConfig::Mif { assist, ks, beta, alpha1, alpha2, m_t, b_t, k_t } => Self::mif(
                MifGains { ks, beta, alpha1, alpha2 },
                [m_t.into(), b_t.into(), k_t.into()],
                assist,
                field,
                x_m0,
            ),
            LawConfig::Umif { assist, ks, beta, alpha, m_t, b_t, k_t } => {
                Self::umif(UmifGains { ks, beta, alpha }, [m_t.into(), b_t.into(), k_t.into()], assist, field, x_m0)
            }
        }
    }

    /// Live reconfiguration at a tick boundary: new gains and target impedance (and γ) for the
    /// same law, keeping every state — ξ_d, η_d, the RISE integrals, the observer. The outputs
    /// step with the gains (u = (k_s+1)(e₂ − e₂(t₀) + α∫e₂) + β∫sgn e₂ is not re-based), as any
    /// gain change does; γ switches without a jump in λ_d (`Target::set_assist`). Returns
    /// false, changing nothing, when `cfg` is the other law.
    pub fn retune(&mut self, cfg: &LawConfig) -> bool {
        match (self, *cfg) {
            (Law::Mif(l), LawConfig::Mif { assist, ks, beta, alpha1, alpha2, m_t, b_t, k_t }) => {
                l.gains = MifGains { ks, beta, alpha1, alpha2 };
                let p = &mut l.target.params;
                (p.m_t, p.b_t, p.k_t) = (m_t.into(), b_t.into(), k_t.into());
                l.set_assist(assist);
                true
            }
            (Law::Umif(l), LawConfig::Umif { assist, ks, beta, alpha, m_t, b_t, k_t }) => {
                l.gains = UmifGains { ks, beta, alpha };
                let p = &mut l.target.params;
                (p.m_t, p.b_t, p.k_t) = (m_t.into(), b_t.into(), k_t.into());
                l.set_assist(assist);
                true
            }
            _ => false,
        }
    }
}

/// The models the UMIF needs, from both arms' task models.
pub fn models_of(master: &TaskModel, slave: &TaskModel) -> Models<2> {
    Models {
        m1: master.m_x,
        m1_dot: master.m_x_dot,
        n1: master.n_x,
        m2: slave.m_x,
        m2_dot: slave.m_x_dot,
        n2: slave.n_x,
    }
}

/// Integrates the slave one (sub)step under the held torque `tau` and the environment's force,
/// evaluated at every integrator stage from the stage's [`ContactModel`] (not a whole task
/// model: its derivatives and bias were a third of a session's tick, unused here), built with
/// the stage's M. A slave at its singularity has none; its F_E is zero for that stage and the
/// next read stops the session as singular. `first_ext`: Jᵀ F_E at (`t`, `ss`) when the read
/// computed it (see [`step_with`]).
#[allow(clippy::too_many_arguments)]
pub fn step_slave(
    slave: &Wam2,
    env: &Environment,
    cfg: StepConfig,
    ss: &ArmState<2>,
    t: f64,
    dt: f64,
    tau: &SVector<f64, 2>,
    first_ext: Option<SVector<f64, 2>>,
) -> Result<ArmState<2>, SimError> {
    let ext = |tt: f64, st: &ArmState<2>, m: &Matrix2<f64>| -> SVector<f64, 2> {
        match ContactModel::with_inertia(slave, st, *m) {
            Some(c) => c.jacobian.transpose() * env.force(tt, &c),
            None => SVector::zeros(),
        }
    };
    step_with(slave, cfg, ss, t, dt, &StepInput { tau: *tau }, ext, first_ext).ok_or(SimError::Diverged(t))
}

/// Everything sampled at the start of a tick.
#[derive(Clone, Copy, Debug)]
pub struct Sampled {
    pub master: TaskModel,
    pub slave: TaskModel,
    pub measured: Measured<2>,
    pub models: Models<2>,
}

/// One tick as recorded: the samples of t_k, what the law made of them, and the torques held
/// over [t_k, t_{k+1}).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Tick {
    pub k: u64,
    pub t: f64,
    pub q_m: [f64; 2],
    pub qd_m: [f64; 2],
    pub q_s: [f64; 2],
    pub qd_s: [f64; 2],
    pub x_m: [f64; 2],
    pub xd_m: [f64; 2],
    pub x_s: [f64; 2],
    pub xd_s: [f64; 2],
    pub f_h: [f64; 2],
    pub f_e: [f64; 2],
    /// Task-space control forces.
    pub t1: [f64; 2],
    pub t2: [f64; 2],
    /// Joint torques applied (Jᵀ T).
    pub tau_m: [f64; 2],
    pub tau_s: [f64; 2],
    pub e11: [f64; 2],
    pub e12: [f64; 2],
    /// The master's desired trajectory ξ (ξ_d for MIF, ξ₁ for UMIF).
    pub xi: [f64; 2],
    /// ξ_d in full: [ξ, 0, 0] for MIF, [ξ₁; ξ₂] for UMIF.
    pub xi_full: [f64; 4],
    pub f_hat: [f64; 4],
    /// P(t_k) of (4.6).
    pub passivity: f64,
    pub assist: bool,
    /// A served session's master sample was held (late or lost) this tick, not new.
    pub held: bool,
    /// A served session had no master input for its watchdog timeout.
    pub watchdog: bool,
    /// A served session was in the safe state (law frozen, slave holding) or re-synchronising.
    pub safe_state: bool,
}

/// Why a session stopped early.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum SimError {
    #[error("the {0} arm reached a kinematic singularity at t = {1:.4} s")]
    Singular(&'static str, f64),
    #[error("the simulation diverged at t = {0:.4} s (non-finite or runaway state)")]
    Diverged(f64),
}

/// Joint speed beyond which a run is called diverged (rad/s): no WAM joint gets near it.
pub const RUNAWAY_JOINT_SPEED: f64 = 200.0;

#[derive(Clone)]
pub struct Session {
    pub h: f64,
    step_cfg: StepConfig,
    substeps: u32,
    pub master: Wam2,
    pub slave: Wam2,
    pub ms: ArmState<2>,
    pub ss: ArmState<2>,
    hand: Hand,
    env: Environment,
    pub law: Law,
    passivity: PassivityIntegral,
    k: u64,
}

impl Session {
    pub fn new(sc: &Scenario) -> Result<Self, SimError> {
        let master = sc.master.arm();
        let slave = sc.slave.arm();
        let ms = ArmState { q: sc.master.q0(), qd: sc.master.qd0.into() };
        let ss = ArmState { q: sc.slave.q0(), qd: sc.slave.qd0.into() };
        let tm = TaskModel::of(&master, &ms).ok_or(SimError::Singular("master", 0.0))?;
        TaskModel::of(&slave, &ss).ok_or(SimError::Singular("slave", 0.0))?;
        Ok(Self {
            h: 1.0 / sc.run.rate_hz,
            step_cfg: sc.run.step_config(),
            substeps: sc.run.plant_substeps,
            master,
            slave,
            ms,
            ss,
            hand: Hand::new(sc.operator, tm.x),
            env: sc.environment.clone(),
            law: Law::from_config(&sc.law, sc.field, tm.x),
            passivity: PassivityIntegral::default(),
            k: 0,
        })
    }

    pub fn time(&self) -> f64 {
        self.k as f64 * self.h
    }

    pub fn tick_index(&self) -> u64 {
        self.k
    }

    /// Read: sample both sides at t_k.
    pub fn read(&self) -> Result<Sampled, SimError> {
        let t = self.time();
        let master = TaskModel::of(&self.master, &self.ms).ok_or(SimError::Singular("master", t))?;
        let slave = TaskModel::of(&self.slave, &self.ss).ok_or(SimError::Singular("slave", t))?;
        let f_h = self.hand.force(t, &master.x, &master.xd);
        let f_e = self.env.force(t, &slave.contact());
        Ok(Sampled {
            master,
            slave,
            measured: Measured { x_m: master.x, xd_m: master.xd, x_s: slave.x, xd_s: slave.xd, f_h, f_e },
            models: models_of(&master, &slave),
        })
    }

    /// Update: the law alone (pure, allocation-free).
    pub fn update(&mut self, s: &Sampled) -> Result<LawOutput<2, 4>, SimError> {
        self.law.step(&s.measured, &s.models, self.h, self.time())
    }

    /// Write: hold τ = Jᵀ T on both arms and integrate them to t_{k+1}.
    pub fn write(&mut self, s: &Sampled, out: &LawOutput<2, 4>) -> Result<Tick, SimError> {
        let t = self.time();
        let tau_m = s.master.joint_torque(&out.t1);
        let tau_s = s.slave.joint_torque(&out.t2);
        let passivity =
            self.passivity.update(&s.measured.xd_m, &s.measured.f_h, &s.measured.xd_s, &s.measured.f_e, self.h);
        let tick = Tick {
            k: self.k,
            t,
            q_m: self.ms.q.into(),
            qd_m: self.ms.qd.into(),
            q_s: self.ss.q.into(),
            qd_s: self.ss.qd.into(),
            x_m: s.master.x.into(),
            xd_m: s.master.xd.into(),
            x_s: s.slave.x.into(),
            xd_s: s.slave.xd.into(),
            f_h: s.measured.f_h.into(),
            f_e: s.measured.f_e.into(),
            t1: out.t1.into(),
            t2: out.t2.into(),
            tau_m: tau_m.into(),
            tau_s: tau_s.into(),
            e11: out.e11.into(),
            e12: out.e12.into(),
            xi: out.xi.into(),
            xi_full: out.xi_d.into(),
            f_hat: out.f_hat.into(),
            passivity,
            assist: self.assist(),
            held: false,
            watchdog: false,
            safe_state: false,
        };

        let dt = self.h / self.substeps as f64;
        let (hand, env, master, slave) = (&self.hand, &self.env, &self.master, &self.slave);
        // The first stage of the first substep is the read's state at the read's time: its
        // external torques are the read's Jᵀ F_H and Jᵀ F_E.
        let mut first_m = Some(s.master.jacobian.transpose() * s.measured.f_h);
        let mut first_s = Some(s.slave.jacobian.transpose() * s.measured.f_e);
        for i in 0..self.substeps {
            let ti = t + i as f64 * dt;
            let ext_m = |tt: f64, st: &ArmState<2>, _: &Matrix2<f64>| -> SVector<f64, 2> {
                let angles = PlanarChain::angles(&st.q);
                let j = master.chain.jacobian_at(&angles);
                let x = master.chain.end_effector_at(&angles);
                j.transpose() * hand.force(tt, &x, &(j * st.qd))
            };
            self.ms =
                step_with(master, self.step_cfg, &self.ms, ti, dt, &StepInput { tau: tau_m }, ext_m, first_m.take())
                    .ok_or(SimError::Diverged(ti))?;
            self.ss = step_slave(slave, env, self.step_cfg, &self.ss, ti, dt, &tau_s, first_s.take())?;
        }
        if self.ms.qd.amax() > RUNAWAY_JOINT_SPEED || self.ss.qd.amax() > RUNAWAY_JOINT_SPEED {
            return Err(SimError::Diverged(t));
        }
        self.k += 1;
        Ok(tick)
    }

    pub fn assist(&self) -> bool {
        self.law.assist()
    }

    /// A whole tick: read → update → write.
    pub fn tick(&mut self) -> Result<Tick, SimError> {
        let s = self.read()?;
        let out = self.update(&s)?;
        self.write(&s, &out)
    }

    pub fn passivity_min(&self) -> f64 {
        self.passivity.min()
    }
}
