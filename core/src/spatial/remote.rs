//! A 3-D session whose master is remote: each servo tick takes the newest master sample (n = 3:
//! the handle's position, velocity and the operator's force in the task frame), runs the law
//! against the simulated 4-DOF WAM and its 3-D environment, and returns the force to render on
//! the master. The planar served session's rules ([`crate::remote`]) hold here, with the same
//! constants:
//!
//! * **late or lost sample**: the last one held and extrapolated along its own velocity, the
//!   tick counted `held`;
//! * **no sample for the watchdog's timeout** (adaptive on a jittery link, [`GapMemory`]), or
//!   the dead-man switch released: the **safe state** — the law frozen, the law's share of the
//!   master force ramped out, the slave holding where it was under a critically damped
//!   computed-torque PD through its own model (its null-space posture term kept). What the
//!   master is still sent is its own weight, J⁻ᵀ g(q_m) from its model (zero for a device that
//!   carries its own): a planar master moves in a level plane, a spatial device sent nothing
//!   falls — measured, 30 cm in 0.4 s, out of its workspace, where every sample is unreachable
//!   and the session could never resume;
//! * **samples again**: the slave re-synchronised to the master along a setpoint closing at
//!   [`RESYNC_SPEED`](crate::remote::RESYNC_SPEED), then the law restarted from there and the force ramped back up.
//!
//! The master's task-space model (UMIF's M₁, Ṁ₁, N₁) is computed from the sampled x_m, ẋ_m by
//! the device's inverse kinematics (Newton's method from the last pose, so the branch the
//! session started on is kept) and its own dynamics, as the planar session does with its
//! two-link inverse. A sample the device cannot be at, or one within the singularity margin,
//! is counted `unreachable` and treated as missing.
//!
//! Not here yet: a slave behind an arm driver and delay compensation (a 3-D scenario names
//! neither; both are planar today), and the clutch, whose presses are counted in
//! `clutch_ignored`, not honoured. Deterministic and allocation-free per tick.

use super::scenario::{Law3Config, Scenario3};
use super::session::{law_of, models_of, Law3, Tick3, MASTER_JOINTS};
use super::slave::SpatialSlave;
use crate::buttons::Buttons;
use crate::events::Flags;
use crate::laws::{Measured, PassivityIntegral, SpatialField};
use crate::remote::{resync_step, GapMemory, MasterInput, RemoteStats, WatchdogConfig, RESYNC_TOL};
use crate::sim::SimError;
use nalgebra::{SVector, Vector3};
use teleop_plants::spatial::{SpatialChain, SpatialTaskModel};
use teleop_plants::ArmState;

/// A master sample of a 3-D session.
pub type MasterInput3 = MasterInput<3>;

/// What a tick produced: the recorded tick ([`Tick3`], whose `t1` is the force sent) and the
/// session's state around it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RemoteTick3 {
    pub tick: Tick3,
    /// The newest master sequence number used.
    pub echo_seq: u64,
    /// F̂ of (4.61) (2n = 6 components; zero for MIF and while the law is not running).
    pub f_hat: [f64; 6],
    pub held: bool,
    pub watchdog: bool,
    pub safe_state: bool,
    pub deadman_released: bool,
    pub force_not_rendered: bool,
}

impl RemoteTick3 {
    /// The flags session events are told from ([`crate::events::changes`]).
    pub fn flags(&self) -> Flags {
        Flags {
            assist: self.tick.assist,
            watchdog: self.watchdog,
            safe_state: self.safe_state,
            slave_lost: false,
            deadman_released: self.deadman_released,
            clutched: false,
            force_not_rendered: self.force_not_rendered,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Mode {
    Running,
    Safe {
        hold: Vector3<f64>,
    },
    /// Bringing the slave to the master before the law restarts.
    Resync {
        setpoint: Vector3<f64>,
    },
}

/// The master's joints and task model for one sample.
#[derive(Clone, Copy, Debug)]
struct MasterJoints {
    state: ArmState<MASTER_JOINTS>,
    model: SpatialTaskModel<MASTER_JOINTS>,
}

#[derive(Clone, Debug)]
pub struct RemoteSession3 {
    h: f64,
    k: u64,
    master: SpatialChain<MASTER_JOINTS>,
    base_m: Vector3<f64>,
    /// The master's joints at the last sample: where the inverse kinematics starts.
    q_m: SVector<f64, MASTER_JOINTS>,
    slave: SpatialSlave,
    law_config: Law3Config,
    field: SpatialField,
    law: Law3,
    passivity: PassivityIntegral,
    watchdog: WatchdogConfig,
    mode: Mode,
    last: Option<MasterInput3>,
    age: u32,
    gaps: GapMemory,
    /// 0..=1: the share of T₁ sent to the master.
    scale: f64,
    last_force: Vector3<f64>,
    clutch_seen: bool,
    pub stats: RemoteStats,
}

impl RemoteSession3 {
    /// A session for `sc`: its slave, environment, law and servo rate; its `master` section
    /// describes the remote device's model (for UMIF), base and start pose. The operator is
    /// the client's.
    pub fn new(sc: &Scenario3, watchdog: WatchdogConfig) -> Result<Self, SimError> {
        let master = sc.master.chain::<MASTER_JOINTS>();
        let q_m = sc.master.q0::<MASTER_JOINTS>();
        let base_m = Vector3::from(sc.master.base);
        SpatialTaskModel::of(&master, &ArmState::at_rest(q_m)).ok_or(SimError::Singular("master", 0.0))?;
        let x_m0 = base_m + master.tool_position(&q_m);
        Ok(Self {
            h: 1.0 / sc.run.rate_hz,
            k: 0,
            master,
            base_m,
            q_m,
            slave: SpatialSlave::of(sc)?,
            law_config: sc.law,
            field: sc.field,
            law: law_of(&sc.law, sc.field, x_m0),
            passivity: PassivityIntegral::default(),
            watchdog,
            mode: Mode::Running,
            last: None,
            age: 0,
            gaps: GapMemory::new(sc.run.rate_hz),
            scale: 1.0,
            last_force: Vector3::zeros(),
            clutch_seen: false,
            stats: RemoteStats::default(),
        })
    }

    pub fn time(&self) -> f64 {
        self.k as f64 * self.h
    }

    /// The session tick the next `tick` call computes.
    pub fn tick_index(&self) -> u64 {
        self.k
    }

    /// The watchdog's timeout now (ticks).
    pub fn timeout(&self) -> u32 {
        self.gaps.timeout(&self.watchdog)
    }

    /// In the safe state or re-synchronising out of it: the law is not running.
    pub fn in_safe_state(&self) -> bool {
        matches!(self.mode, Mode::Safe { .. } | Mode::Resync { .. })
    }

    /// The master's joints and model for a sample, or None if the device cannot be there.
    fn master_at(&self, s: &MasterInput3) -> Option<MasterJoints> {
        let (q, j) = self.master.inverse_position(&(s.x - self.base_m), &self.q_m)?;
        let qd = j.try_inverse()? * s.xd;
        let state = ArmState { q, qd };
        let mut model = SpatialTaskModel::of(&self.master, &state)?;
        model.x += self.base_m;
        Some(MasterJoints { state, model })
    }

    /// One servo tick with the newest master sample, if a new one arrived since the last tick.
    pub fn tick(&mut self, input: Option<MasterInput3>) -> Result<RemoteTick3, SimError> {
        let t = self.time();
        self.stats.ticks += 1;
        let fresh_joints = input.and_then(|s| self.master_at(&s).map(|j| (s, j)));
        if input.is_some() && fresh_joints.is_none() {
            self.stats.unreachable += 1;
        }
        let fresh = fresh_joints.map(|(s, _)| s);
        let ramp_step = 1.0 / self.watchdog.ramp.max(1) as f64;
        self.gaps.take(fresh, &mut self.last, &mut self.age, &self.watchdog, &mut self.stats);
        let slave_tm = self.slave.model(t)?;
        let master_lost = self.last.is_some() && self.age >= self.timeout();
        let buttons = self.last.map_or(Buttons::PRESENT, |l| l.buttons);
        let deadman_released = self.last.is_some() && !buttons.deadman;
        if buttons.clutch && fresh.is_some() && !self.clutch_seen {
            self.stats.clutch_ignored += 1;
        }
        self.clutch_seen = buttons.clutch;
        if (master_lost || deadman_released) && !matches!(self.mode, Mode::Safe { .. }) {
            self.mode = Mode::Safe { hold: slave_tm.x };
            self.stats.watchdog_trips += u64::from(master_lost);
            self.stats.deadman_releases += u64::from(deadman_released);
        } else if self.age == 0 && !deadman_released {
            if let Mode::Safe { hold } = self.mode {
                self.mode = Mode::Resync { setpoint: hold };
            }
        }
        // The master as it sent itself: the newest sample, extrapolated while held.
        let extrapolated = self.age.min(self.watchdog.timeout) as f64 * self.h;
        let seen = self.last.map(|l| MasterInput3 { x: l.x + l.xd * extrapolated, ..l });
        let joints = match fresh_joints {
            Some((_, j)) => Some(j),
            None => seen.and_then(|m| self.master_at(&m)),
        };
        if let Some(j) = joints {
            self.q_m = j.state.q;
        }
        if let (Mode::Resync { setpoint }, Some(m)) = (self.mode, seen) {
            if (slave_tm.x - m.x).norm() < RESYNC_TOL && (setpoint - m.x).norm() < RESYNC_TOL {
                self.law = law_of(&self.law_config, self.field, m.x);
                self.mode = Mode::Running;
                self.stats.resumes += 1;
            }
        }
        let f_e = self.slave.environment_force(&slave_tm);
        let hold_at = |target: Vector3<f64>| SpatialSlave::hold_force(&slave_tm, &target, &Vector3::zeros());
        let zero = Vector3::zeros();
        // The device's weight as a task force, J⁻ᵀ g(q_m) (zero for a device that carries its
        // own): what the force sent keeps while the law's share of it is ramped out, so that an
        // uncompensated device left alone does not fall (the law, UMIF's N₁, carried it).
        // (Computed only on the ticks that send it: one more Newton–Euler pass.)
        let master = &self.master;
        let weight = || {
            joints
                .map_or(zero, |j| j.model.jacobian_inv.transpose() * master.bias_torque(&j.state.q, &SVector::zeros()))
        };
        let mut law_out = None;
        let (force, t2, e12) = match (self.mode, seen) {
            (Mode::Running, Some(m)) => match joints {
                Some(j) => {
                    let measured =
                        Measured { x_m: m.x, xd_m: m.xd, x_s: slave_tm.x, xd_s: slave_tm.xd, f_h: m.f_h, f_e };
                    let out = self.law.step(&measured, &models_of(&j.model, &slave_tm), self.h, t)?;
                    self.scale = (self.scale + ramp_step).min(1.0);
                    self.last_force = out.t1;
                    law_out = Some(out);
                    let force = match self.scale < 1.0 {
                        true => out.t1 * self.scale + weight() * (1.0 - self.scale),
                        false => out.t1 * self.scale,
                    };
                    (force, out.t2, out.e12)
                }
                // Extrapolated out of reach: hold the slave and send nothing this tick.
                None => (zero, hold_at(slave_tm.x), slave_tm.x - m.x),
            },
            (Mode::Safe { hold }, m) => {
                self.scale = (self.scale - ramp_step).max(0.0);
                let x_m = m.map_or(slave_tm.x, |l| l.x);
                (self.last_force * self.scale + weight() * (1.0 - self.scale), hold_at(hold), slave_tm.x - x_m)
            }
            (Mode::Resync { setpoint }, Some(m)) => {
                let next = resync_step(&setpoint, &m.x, &m.xd, self.h);
                self.mode = Mode::Resync { setpoint: next };
                self.scale = 0.0;
                let v = (next - setpoint) / self.h;
                (weight(), SpatialSlave::hold_force(&slave_tm, &next, &v), slave_tm.x - m.x)
            }
            // No master sample yet: hold the slave where it is.
            (_, None) => (zero, hold_at(slave_tm.x), zero),
        };
        let force = if seen.is_some() { force } else { zero };
        let (x_m, xd_m, f_h) = seen.map_or((slave_tm.x, zero, zero), |m| (m.x, m.xd, m.f_h));
        let passivity = self.passivity.update(&xd_m, &f_h, &slave_tm.xd, &f_e, self.h);
        let tau_s = self.slave.joint_torque(&slave_tm, &t2);
        let (q_m, qd_m, tau_m) = match joints {
            Some(j) => (j.state.q, j.state.qd, j.model.joint_torque(&force)),
            None => (SVector::zeros(), SVector::zeros(), SVector::zeros()),
        };
        let tick = Tick3 {
            k: self.k,
            t,
            q_m: q_m.into(),
            qd_m: qd_m.into(),
            q_s: self.slave.state.q.into(),
            qd_s: self.slave.state.qd.into(),
            x_m: x_m.into(),
            xd_m: xd_m.into(),
            x_s: slave_tm.x.into(),
            xd_s: slave_tm.xd.into(),
            f_h: f_h.into(),
            f_e: f_e.into(),
            t1: force.into(),
            t2: t2.into(),
            tau_m: tau_m.into(),
            tau_s: tau_s.into(),
            e11: law_out.map_or([0.0; 3], |o| o.e11.into()),
            e12: e12.into(),
            xi: law_out.map_or(x_m.into(), |o| o.xi.into()),
            passivity,
            depth: self.slave.depth(&slave_tm.x),
            assist: self.law.assist(),
        };
        self.slave.step(&slave_tm, &f_e, &tau_s, t, self.h)?;
        let out = RemoteTick3 {
            tick,
            echo_seq: self.last.map_or(0, |l| l.seq),
            f_hat: law_out.map_or([0.0; 6], |o| o.f_hat.into()),
            held: fresh.is_none(),
            watchdog: master_lost,
            safe_state: self.in_safe_state(),
            deadman_released,
            force_not_rendered: self.last.is_some_and(|l| !l.renders_force),
        };
        self.k += 1;
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spatial::scenario::BUILTIN;
    use crate::spatial::{Session3, Summary3};
    use teleop_plants::spatial::SimMaster3;

    fn scenario(name: &str, seconds: f64) -> Scenario3 {
        let text = BUILTIN.iter().find(|(n, _)| *n == name).expect("a built-in").1;
        let mut sc = Scenario3::from_toml(text).unwrap();
        sc.run.duration = seconds;
        sc
    }

    /// The scenario's master and operator, as a client simulates them.
    fn device(sc: &Scenario3) -> SimMaster3 {
        let base = Vector3::from(sc.master.base);
        SimMaster3::new(sc.master.chain(), base, sc.master.q0(), sc.operator, sc.run.step_config())
    }

    fn input(seq: u64, (x, xd, f_h): ([f64; 3], [f64; 3], [f64; 3])) -> MasterInput3 {
        MasterInput3 {
            seq,
            x: x.into(),
            xd: xd.into(),
            f_h: f_h.into(),
            report: Default::default(),
            buttons: Buttons::PRESENT,
            renders_force: true,
        }
    }

    /// Serves `sc` to a simulated device whose force arrives `delay` ticks after the sample it
    /// was computed from, with samples missing on the ticks `silent` names; the summary and
    /// every tick.
    fn serve(sc: &Scenario3, delay: usize, silent: impl Fn(u64) -> bool) -> (Summary3, Vec<RemoteTick3>) {
        let h = 1.0 / sc.run.rate_hz;
        let mut dev = device(sc);
        let mut s = RemoteSession3::new(sc, WatchdogConfig::default_for(sc.run.rate_hz)).unwrap();
        let mut sum = Summary3::new(sc);
        let mut in_flight = std::collections::VecDeque::from(vec![[0.0; 3]; delay]);
        let mut ticks = Vec::new();
        for k in 0..(sc.run.duration * sc.run.rate_hz).round() as u64 {
            let sample = (!silent(k)).then(|| input(k + 1, dev.sample()));
            let out = s.tick(sample).unwrap_or_else(|e| panic!("{}: {e} at tick {k}", sc.name));
            sum.add(sc, &out.tick);
            in_flight.push_back(out.tick.t1);
            assert!(dev.step(in_flight.pop_front().unwrap(), h), "the device diverged");
            ticks.push(out);
        }
        (sum, ticks)
    }

    /// With the force back within the tick (no delay), the served session is the headless one:
    /// the same law on the same arms, the master's model found by inverse kinematics from its
    /// sampled position instead of read from its joints.
    #[test]
    fn served_with_no_delay_a_3d_session_is_the_headless_one() {
        for name in ["umif-3d-circle", "mif-3d-surface"] {
            let sc = scenario(name, 4.0);
            let (_, served) = serve(&sc, 0, |_| false);
            let mut headless = Session3::new(&sc).unwrap();
            let mut worst = 0.0f64;
            for r in &served {
                let h = headless.tick().unwrap();
                let d = |a: [f64; 3], b: [f64; 3]| (Vector3::from(a) - Vector3::from(b)).norm();
                worst = worst.max(d(h.x_s, r.tick.x_s)).max(d(h.x_m, r.tick.x_m));
                assert!(!r.held && !r.safe_state, "{name}: tick {} held or safe", r.tick.k);
            }
            assert!(worst < 1e-9, "{name}: served and headless part by {worst} m");
        }
    }

    /// A client renders each force one tick after the sample it came from (the round trip on
    /// loopback): UMIF still coordinates the 3-D master and the WAM within 1 mm in the tail, and
    /// MIF within 5 mm (the bounds).
    #[test]
    fn a_3d_session_coordinates_with_the_force_a_tick_late() {
        let (umif, _) = serve(&scenario("umif-3d-circle", 20.0), 1, |_| false);
        assert!(umif.tail_max_coordination < 1e-3, "UMIF: {umif}");
        let (mif, _) = serve(&scenario("mif-3d-surface", 20.0), 1, |_| false);
        assert!(mif.tail_max_coordination < 5e-3, "MIF: {mif}");
    }

    /// Lost samples are held and extrapolated; a silence past the watchdog's 30 ms is the safe
    /// state (the law's force ramped out, the slave held), and samples again bring the slave
    /// back to the master before the law restarts. Both for a device that carries its own
    /// weight (sent nothing once the ramp is over) and for the scenario's, which does not and
    /// is sent its own weight: either coasts on 15–16 mm through the 0.2 s silence at the speed
    /// it had (measured); sent nothing, the uncompensated one fell 30 cm in 0.4 s and the
    /// session never resumed.
    #[test]
    fn a_silent_3d_master_trips_the_watchdog_and_the_session_resumes() {
        for carries_its_weight in [true, false] {
            let mut sc = scenario("umif-3d-circle", 6.0);
            (sc.master.gravity_compensation, sc.run.tail) = (carries_its_weight, 2.0);
            let (sum, ticks) = serve(&sc, 1, |k| (1000..1010).contains(&k) || (2000..2200).contains(&k));
            let held = ticks.iter().filter(|t| t.held).count();
            assert_eq!(held, 210, "every silent tick held");
            assert!(ticks[1000..1010].iter().all(|t| !t.safe_state), "10 ms is not a loss");
            let trip = ticks.iter().position(|t| t.watchdog).expect("the watchdog trips");
            assert_eq!(trip, 2029, "tripped on the 30th silent tick (30 ms)");
            let hold = Vector3::from(ticks[trip].tick.x_s);
            let drift = ticks[trip..2200].iter().map(|t| (Vector3::from(t.tick.x_s) - hold).norm()).fold(0.0, f64::max);
            assert!(drift < 2e-3, "the slave drifted {drift} m from its hold");
            let sent = |t: &RemoteTick3| Vector3::from(t.tick.t1).norm();
            if carries_its_weight {
                assert!(ticks[trip + 30..2200].iter().all(|t| sent(t) == 0.0), "the force ramped to zero in 30 ms");
            } else {
                assert!(ticks[trip + 30..2200].iter().all(|t| sent(t) > 0.01), "the device's weight not carried");
            }
            let moved = (Vector3::from(ticks[2200].tick.x_m) - Vector3::from(ticks[1999].tick.x_m)).norm();
            assert!(moved < 0.03, "the device moved {moved} m through the silence");
            let back = ticks[2200..].iter().position(|t| !t.safe_state).expect("the law restarts") + 2200;
            assert!(back < 3000, "resumed only at tick {back}");
            assert!(sum.tail_max_coordination < 1e-3, "coordinated again in the last 2 s: {sum}");
        }
    }
}
