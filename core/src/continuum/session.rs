//! One controller on the continuum plant, tick by tick: what the headless experiment runs in a
//! loop and the served task steps once per servo tick (allocation-free, deterministic — the
//! same ticks either way).

use super::controller::{Controller, Q};
use super::experiment::{desired, ContinuumTick, Which};
use super::scenario::ContinuumScenario;
use teleop_plants::continuum::{ContinuumState, Octarm};

/// The plant diverged (non-finite state or a singular inertia).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Diverged {
    pub t: f64,
}

impl std::fmt::Display for Diverged {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "the plant diverged at {:.3} s", self.t)
    }
}

impl std::error::Error for Diverged {}

#[derive(Clone, Debug)]
pub struct ContinuumSession {
    sc: ContinuumScenario,
    ctl: Controller,
    state: ContinuumState,
    k: u64,
    ticks: u64,
    h: f64,
}

impl ContinuumSession {
    /// The arm at rest at its minimum lengths, `which` controller at its start.
    pub fn new(sc: &ContinuumScenario, which: Which) -> Self {
        Self {
            sc: sc.clone(),
            ctl: which.controller(sc),
            state: ContinuumState { q: Octarm::rest(), qd: Q::zeros() },
            k: 0,
            ticks: (sc.run.duration * sc.run.rate_hz).round() as u64,
            h: 1.0 / sc.run.rate_hz,
        }
    }

    /// The tick the next [`tick`](Self::tick) computes.
    pub fn tick_index(&self) -> u64 {
        self.k
    }

    /// The run's duration is over.
    pub fn finished(&self) -> bool {
        self.k >= self.ticks
    }

    /// One control tick: the controller on the measured state against the desired trajectory,
    /// the valves' limits, the measures, then the plant over the tick.
    pub fn tick(&mut self) -> Result<ContinuumTick, Diverged> {
        let (sc, h) = (&self.sc, self.h);
        let t = self.k as f64 * h;
        let d = desired(&sc.trajectory, t);
        let c = self.ctl.step(&d, &self.state.q, &self.state.qd, h);
        let u = Octarm::applied(&c.u);
        let (w_norm, v_norm) = self.ctl.network().map_or((0.0, 0.0), |n| (n.w.norm(), n.v.norm()));
        let tick = ContinuumTick {
            k: self.k,
            t,
            q: self.state.q,
            qd: self.state.qd,
            q_d: d.q,
            e1: c.e1,
            u,
            f_hat: c.f_hat,
            w_norm,
            v_norm,
            limited: u != c.u,
        };
        let dt = h / sc.run.plant_substeps as f64;
        for i in 0..sc.run.plant_substeps {
            match sc.arm.step(&self.state, &u, dt) {
                Some(next) => self.state = next,
                None => {
                    return Err(Diverged { t: t + i as f64 * dt });
                }
            }
        }
        self.k += 1;
        Ok(tick)
    }
}
