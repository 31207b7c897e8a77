//! A session whose master is remote: each servo tick takes the newest master sample (or none),
//! runs the law against the simulated slave, and returns the force to render on the master.
//!
//! What the law sees when samples are missing, explicitly:
//!
//! * **late or lost sample**: the last sample is held and extrapolated along its own velocity
//!   (x = x_last + ẋ_last · age · h; velocity and force held) and the tick is counted as
//!   `held`; the law keeps running on it. A plain zero-order hold of the position would show the
//!   law a step back of ẋ h per lost sample, which UMIF's observer reads as a force spike;
//! * **no sample for `timeout` ticks** (the watchdog, 30 ms by default as in dVRK): the session
//!   enters the **safe state** — the law is frozen, the force sent to the master ramps linearly
//!   to zero over `ramp` ticks, and the slave holds the position it had, under a critically
//!   damped computed-torque PD through its own (known, simulated) model;
//! * **samples again**: the session first re-synchronises — the slave is brought to the
//!   master's position along a setpoint that moves with the master and closes on it at
//!   [`RESYNC_SPEED`], the master force
//!   still zero — and once they are within [`RESYNC_TOL`] the law restarts from there (target
//!   anchored at the master, integrals reset) and the force ramps back up over `ramp` ticks.
//!   Restarting the law on a large coordination error instead would command a violent
//!   correction (UMIF's α = 22 s⁻¹ on a 0.2 m error).
//!
//! The master's task-space model (needed by UMIF) is computed from the sampled x_m, ẋ_m by the
//! two-link inverse kinematics on the elbow branch the session started on. Deterministic and
//! allocation-free, like the rest of the servo path.
//!
//! **A driven slave.** When the scenario names an arm driver (`slave.driver`), the slave is not
//! simulated here: each tick takes the driver's newest measurement ([`SlaveMeasurement`]), and
//! the tick's `tau_s` is the torque command for it. The same rules hold for the driver's side:
//!
//! * a tick without a new measurement runs on the last one extrapolated along its own velocity
//!   (q = q_last + q̇_last · age · h) and is counted (`slave_held`); so does a measurement of
//!   the arm at its singularity, where the task-space law has no model (`slave_singular`);
//! * no measurement for `timeout` ticks (and before the first): the safe state, exactly as for
//!   a silent master — the law frozen, the master force ramped to zero, the slave's state
//!   frozen at rest where the extrapolation left it, and the command marked `holding` (the
//!   driver holds the arm by its own means) — reported as `slave_lost`;
//! * measurements again: the hold moves to where the arm now is; with the master present the
//!   slave is re-synchronised to it (the driver follows the commands again), then the law
//!   restarts.
//!
//! F_E is the driver's force-sensor reading when it has one (its wrench's x and y), else zero:
//! MIF needs a sensor at the slave, UMIF estimates F_E itself.

use crate::buttons::Buttons;
use crate::laws::VelocityField;
use crate::laws::{Measured, PassivityIntegral};
use crate::link::{PortEnergy, PortReport, ServerPort};
use crate::sim::scenario::{LawConfig, Scenario};
use crate::sim::session::{models_of, step_slave, Law, SimError, RUNAWAY_JOINT_SPEED};
use nalgebra::{Matrix2, SVector, Vector2};
use teleop_plants::environment::Environment;
use teleop_plants::{ArmState, LinkAngles, PlanarChain, StepConfig, TaskModel, Wam2};

/// One master sample as the servo loop uses it (already decoded and validated), in n task
/// coordinates: 2 for the planar sessions here, 3 for a 3-D one (`crate::spatial::remote`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MasterInput<const N: usize = 2> {
    pub seq: u64,
    pub x: SVector<f64, N>,
    pub xd: SVector<f64, N>,
    pub f_h: SVector<f64, N>,
    /// What the master's half of the delay compensation reported with it (zero without one).
    pub report: PortReport,
    /// The operator's clutch and dead-man with it.
    pub buttons: Buttons,
    /// The master renders the force it is sent (false: a position-only device, whose
    /// operator feels nothing; the session is marked so).
    pub renders_force: bool,
}

impl<const N: usize> MasterInput<N> {
    /// The same sample in `M` coordinates: its first M, or padded with zeros. What a session
    /// of dimension M takes from a sample the network thread decoded into N (the wire has
    /// checked that the coordinates past the sample's own dimension are zero).
    pub fn resized<const M: usize>(&self) -> MasterInput<M> {
        let cut = |v: &SVector<f64, N>| SVector::<f64, M>::from_fn(|i, _| if i < N { v[i] } else { 0.0 });
        MasterInput {
            seq: self.seq,
            x: cut(&self.x),
            xd: cut(&self.xd),
            f_h: cut(&self.f_h),
            report: self.report,
            buttons: self.buttons,
            renders_force: self.renders_force,
        }
    }
}

/// One arm-driver measurement as the servo loop uses it (already validated).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SlaveMeasurement {
    pub seq: u64,
    pub q: Vector2<f64>,
    pub qd: Vector2<f64>,
    /// The environment's force on the end effector, when the driver has a sensor.
    pub f_e: Option<Vector2<f64>>,
}

impl SlaveMeasurement {
    /// The measurement carried forward to the tick it is used at, `age` seconds after it was
    /// taken, along its own joint rates: what removes the measurement's share of the slave
    /// loop's delay (see docs/DESIGN.md, "Local zero-copy path").
    pub fn at_age(self, age: f64) -> Self {
        Self { q: self.q + self.qd * age, ..self }
    }
}

/// What one tick took from a driver.
#[derive(Clone, Copy, Debug, Default)]
struct Taken {
    fresh: Option<SlaveMeasurement>,
    /// The driver was lost (or never measured) before this tick.
    was_lost: bool,
}

/// What the slave is: simulated here, or an arm behind a driver.
#[derive(Clone, Copy, Debug, PartialEq)]
enum SlaveSide {
    Virtual,
    Driver {
        last: Option<SlaveMeasurement>,
        /// Ticks since the last new measurement.
        age: u32,
    },
}

/// Watchdog timing, in ticks.
///
/// **With delay.** A long but steady delay is not silence: the watchdog starts with the first
/// master sample (before it the slave holds and the master is sent no force, as in the safe
/// state, but nothing has been lost), and a link whose samples come in bunches (jitter) earns a
/// longer timeout: twice the longest gap between new samples of the last seconds (the memory
/// halves every [`GAP_MEMORY_S`]), between `timeout` and `max_timeout`. Past the base timeout a
/// held sample is no longer extrapolated but held where its extrapolation left it. Every gap of
/// at least the base timeout is told apart when samples come back (counted in [`RemoteStats`]):
/// a **delay spike** when the first new sample is not much newer than the last one (the
/// samples were late, not lost: it advances by at most half the gap), a **loss burst** when it
/// is as new as the gap (the samples in between never came); a master that never comes back is
/// the watchdog's trip and the safe state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WatchdogConfig {
    /// Ticks without a new master sample before the safe state.
    pub timeout: u32,
    /// Ticks over which the master force ramps to zero (and back after resuming).
    pub ramp: u32,
    /// The longest the timeout grows to cover the gaps a jittery link shows (≥ `timeout`).
    pub max_timeout: u32,
}

/// Half-life (s) of the watchdog's memory of the gaps between new master samples.
pub const GAP_MEMORY_S: f64 = 5.0;

/// The watchdog's memory of the gaps between new master samples: what lengthens its timeout on
/// a jittery link and tells delay spikes from loss bursts (see [`WatchdogConfig`]). Shared by
/// the planar and the 3-D served sessions.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GapMemory {
    /// The longest recent gap (ticks, decaying by `decay` a tick).
    longest: f64,
    decay: f64,
}

impl GapMemory {
    pub fn new(rate_hz: f64) -> Self {
        Self { longest: 0.0, decay: 0.5f64.powf(1.0 / (GAP_MEMORY_S * rate_hz)) }
    }

    /// One tick older.
    pub fn tick(&mut self) {
        self.longest *= self.decay;
    }

    /// The watchdog's timeout now (ticks): the base one, or longer on a link whose samples come
    /// in bunches.
    pub fn timeout(&self, w: &WatchdogConfig) -> u32 {
        let allowance = (2.0 * self.longest).ceil() as u32;
        allowance.clamp(w.timeout, w.max_timeout.max(w.timeout))
    }

    /// One tick's sample taken: `fresh` becomes the newest (`last`, `age` 0) with its gap
    /// noted, or, with none, the last one ages a tick and the tick is counted `held`.
    pub fn take<const N: usize>(
        &mut self,
        fresh: Option<MasterInput<N>>,
        last: &mut Option<MasterInput<N>>,
        age: &mut u32,
        w: &WatchdogConfig,
        stats: &mut RemoteStats,
    ) {
        self.tick();
        match fresh {
            Some(s) => {
                if let Some(prev) = *last {
                    self.note(*age, s.seq.saturating_sub(prev.seq), w, stats);
                }
                (*last, *age) = (Some(s), 0);
            }
            None => {
                *age = age.saturating_add(1);
                stats.held += 1;
            }
        }
    }

    /// A new master sample after `gap` ticks without one, `advance` sequence numbers past the
    /// last: remembered for the timeout, and told apart when it is one the base timeout covers
    /// no more.
    pub fn note(&mut self, gap: u32, advance: u64, w: &WatchdogConfig, stats: &mut RemoteStats) {
        let gap_ticks = u64::from(gap) + 1;
        stats.longest_gap = stats.longest_gap.max(gap_ticks);
        self.longest = self.longest.max(gap_ticks as f64);
        if gap >= w.timeout {
            if advance.saturating_mul(2) <= gap_ticks {
                stats.delay_spikes += 1;
            } else {
                stats.loss_bursts += 1;
            }
        }
    }
}

impl WatchdogConfig {
    /// 30 ms timeout and a 30 ms ramp at `rate_hz`, growing to at most 250 ms on a jittery link.
    pub fn default_for(rate_hz: f64) -> Self {
        Self::with_timeout(((0.030 * rate_hz).round() as u32).max(1), rate_hz)
    }

    /// A timeout and ramp of `ticks`, growing to at most 250 ms (and never below `ticks`).
    pub fn with_timeout(ticks: u32, rate_hz: f64) -> Self {
        Self { timeout: ticks, ramp: ticks, max_timeout: ((0.250 * rate_hz).round() as u32).max(ticks) }
    }
}

/// Counters a session keeps for its metrics.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RemoteStats {
    pub ticks: u64,
    /// Ticks that ran on a held (not new) master sample.
    pub held: u64,
    /// Samples whose position the master arm cannot reach (treated as missing).
    pub unreachable: u64,
    pub watchdog_trips: u64,
    pub resumes: u64,
    /// Ticks that ran on a held (not new) arm-driver measurement.
    pub slave_held: u64,
    /// Times the driver fell silent for the watchdog timeout.
    pub slave_lost: u64,
    /// Measurements of the arm at its singularity (no task model; held instead).
    pub slave_singular: u64,
    /// Gaps of at least the base watchdog timeout between new master samples, told apart when
    /// samples came back (see [`WatchdogConfig`]).
    pub delay_spikes: u64,
    pub loss_bursts: u64,
    /// The longest gap between two new master samples (ticks).
    pub longest_gap: u64,
    /// Times the operator released the dead-man switch, and pressed the clutch.
    pub deadman_releases: u64,
    pub clutches: u64,
    /// Clutch presses not honoured: the model-mediated mode's client runs its own copy of the
    /// law on the master as it sends it, which a server-side re-index would leave behind.
    pub clutch_ignored: u64,
}

/// What a tick produced.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RemoteTick {
    pub k: u64,
    pub t: f64,
    /// The newest master sequence number used.
    pub echo_seq: u64,
    pub x_m: [f64; 2],
    pub xd_m: [f64; 2],
    pub f_h: [f64; 2],
    pub x_s: [f64; 2],
    pub xd_s: [f64; 2],
    pub f_e: [f64; 2],
    /// The force to render on the master (T₁, scaled by the safe-state ramp).
    pub force: [f64; 2],
    pub t2: [f64; 2],
    pub e11: [f64; 2],
    pub e12: [f64; 2],
    pub f_hat: [f64; 4],
    pub passivity: f64,
    pub assist: bool,
    pub held: bool,
    pub watchdog: bool,
    pub safe_state: bool,
    /// Master joints from the inverse kinematics of x_m (zero before the first sample).
    pub q_m: [f64; 2],
    pub qd_m: [f64; 2],
    pub q_s: [f64; 2],
    pub qd_s: [f64; 2],
    /// Joint torques: what `force` means at the master's joints, and what the slave got.
    pub tau_m: [f64; 2],
    pub tau_s: [f64; 2],
    /// The master's desired trajectory (x_m while the law is not running).
    pub xi: [f64; 2],
    pub xi_full: [f64; 4],
    /// A driven slave's newest measurement sequence number used (0 otherwise), whether this
    /// tick held the last one, and whether the driver is silent past the watchdog timeout.
    pub slave_seq: u64,
    pub slave_held: bool,
    pub slave_lost: bool,
    /// In the safe state proper (not re-synchronising): an arm driver is told to hold by its
    /// own means.
    pub holding: bool,
    /// What this tick's server sample carries down for the master's half of the compensation.
    pub link: PortReport,
    /// The energy through the server's port of the channel so far.
    pub port_energy: PortEnergy,
    /// The dead-man switch is released (the session is in the safe state for it).
    pub deadman_released: bool,
    /// The clutch is engaged: the law frozen, the slave holding, the master free.
    pub clutched: bool,
    /// The newest master sample came from a device that renders no force.
    pub force_not_rendered: bool,
}

impl RemoteTick {
    /// The same tick in the recorder's (and the headless simulation's) terms.
    pub fn to_tick(&self) -> crate::sim::Tick {
        crate::sim::Tick {
            k: self.k,
            t: self.t,
            q_m: self.q_m,
            qd_m: self.qd_m,
            q_s: self.q_s,
            qd_s: self.qd_s,
            x_m: self.x_m,
            xd_m: self.xd_m,
            x_s: self.x_s,
            xd_s: self.xd_s,
            f_h: self.f_h,
            f_e: self.f_e,
            t1: self.force,
            t2: self.t2,
            tau_m: self.tau_m,
            tau_s: self.tau_s,
            e11: self.e11,
            e12: self.e12,
            xi: self.xi,
            xi_full: self.xi_full,
            f_hat: self.f_hat,
            passivity: self.passivity,
            assist: self.assist,
            held: self.held,
            watchdog: self.watchdog,
            safe_state: self.safe_state,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Mode {
    Running,
    Safe {
        hold: Vector2<f64>,
    },
    /// Bringing the slave back to the master before the law restarts; `setpoint` moves toward
    /// the master at RESYNC_SPEED.
    Resync {
        setpoint: Vector2<f64>,
    },
    /// The clutch is pressed: the slave holds at `hold`, the master moves freely.
    Clutched {
        hold: Vector2<f64>,
    },
}

/// Speed (m/s) at which the slave's re-synchronisation setpoint closes on the master, on top of
/// moving with the master's own velocity.
pub const RESYNC_SPEED: f64 = 0.2;
/// Distance between slave and master at which the law restarts (m).
pub const RESYNC_TOL: f64 = 2e-3;

/// The re-synchronisation setpoint one tick of `h` on: carried with the master's velocity `xd`
/// and closing on its position `x` by at most [`RESYNC_SPEED`] · h.
pub fn resync_step<const N: usize>(
    setpoint: &SVector<f64, N>,
    x: &SVector<f64, N>,
    xd: &SVector<f64, N>,
    h: f64,
) -> SVector<f64, N> {
    let carried = setpoint + xd * h;
    let to_go = x - carried;
    let max_step = RESYNC_SPEED * h;
    if to_go.norm() <= max_step {
        *x
    } else {
        carried + to_go * (max_step / to_go.norm())
    }
}

/// Bandwidth (rad/s) of the slave's hold in the safe state: a computed-torque task-space PD
/// through the slave's own model, critically damped, T₂ = M₂(ω²(x_hold − x_s) − 2ω ẋ_s) + N₂.
const HOLD_BANDWIDTH: f64 = 20.0;

/// The served master's joints for one sample: its state from the inverse kinematics, the link
/// angles' sines and cosines and J there, each computed once a tick and shared by q̇, the
/// task model and τ_m = Jᵀ F.
#[derive(Clone, Copy, Debug)]
struct MasterJoints {
    state: ArmState<2>,
    angles: LinkAngles<f64, 2>,
    j: Matrix2<f64>,
}

#[derive(Clone)]
pub struct RemoteSession {
    h: f64,
    k: u64,
    step_cfg: StepConfig,
    substeps: u32,
    master_model: Wam2,
    elbow: f64,
    slave: Wam2,
    ss: ArmState<2>,
    env: Environment,
    law_config: LawConfig,
    field: VelocityField,
    law: Law,
    passivity: PassivityIntegral,
    watchdog: WatchdogConfig,
    mode: Mode,
    last: Option<MasterInput>,
    age: u32,
    gaps: GapMemory,
    /// 0..=1: the share of T₁ sent to the master (ramps in the safe state and after resuming).
    scale: f64,
    last_force: Vector2<f64>,
    slave_side: SlaveSide,
    local_master: bool,
    port: ServerPort,
    /// Added to every master position: the clutch's re-indexing (zero until the first).
    offset: Vector2<f64>,
    /// The newest sample's clutch (to count presses the session does not honour once each).
    clutch_seen: bool,
    /// A bumpless switch of the slave's torque between the law and the hold: the torque it
    /// switched from, and the ticks of the blend left.
    t2_blend: (Vector2<f64>, u32),
    last_t2: Vector2<f64>,
    pub stats: RemoteStats,
}

impl RemoteSession {
    /// A session for `sc`: its slave, environment, law and servo rate; its `master` section
    /// describes the remote device's model (for UMIF) and start pose.
    pub fn new(sc: &Scenario, watchdog: WatchdogConfig) -> Result<Self, SimError> {
        let master_model = sc.master.arm();
        let q_m0 = sc.master.q0();
        let slave = sc.slave.arm();
        let ss = ArmState { q: sc.slave.q0(), qd: sc.slave.qd0.into() };
        TaskModel::of(&slave, &ss).ok_or(SimError::Singular("slave", 0.0))?;
        let x_m0 = master_model.chain.end_effector(&q_m0);
        Ok(Self {
            h: 1.0 / sc.run.rate_hz,
            k: 0,
            step_cfg: sc.run.step_config(),
            substeps: sc.run.plant_substeps,
            master_model,
            elbow: q_m0[1],
            slave,
            ss,
            env: sc.environment.clone(),
            law_config: sc.law,
            field: sc.field,
            law: Law::from_config(&sc.law, sc.field, x_m0),
            passivity: PassivityIntegral::default(),
            watchdog,
            mode: Mode::Running,
            last: None,
            age: 0,
            gaps: GapMemory::new(sc.run.rate_hz),
            scale: 1.0,
            last_force: Vector2::zeros(),
            slave_side: if sc.is_driven() { SlaveSide::Driver { last: None, age: 0 } } else { SlaveSide::Virtual },
            local_master: sc.has_local_master(),
            // A local device has no network between it and the servo loop: nothing to compensate.
            port: if sc.has_local_master() { ServerPort::of(None) } else { ServerPort::of(sc.link.as_ref()) },
            offset: Vector2::zeros(),
            clutch_seen: false,
            t2_blend: (Vector2::zeros(), 0),
            last_t2: Vector2::zeros(),
            stats: RemoteStats::default(),
        })
    }

    /// The watchdog's timeout now (ticks): the base one, or longer on a link whose samples come
    /// in bunches (see [`WatchdogConfig`]).
    pub fn timeout(&self) -> u32 {
        self.gaps.timeout(&self.watchdog)
    }

    /// Whether the master is a local device (its samples come from shared memory, not the
    /// network).
    pub fn has_local_master(&self) -> bool {
        self.local_master
    }

    /// Whether the slave is an arm driver (its measurements come through
    /// [`tick_driven`](Self::tick_driven)).
    pub fn is_driven(&self) -> bool {
        matches!(self.slave_side, SlaveSide::Driver { .. })
    }

    pub fn time(&self) -> f64 {
        self.k as f64 * self.h
    }

    /// In the safe state or re-synchronising out of it: the law is not running (nor is it
    /// while the clutch is engaged, which is not a safe state: see [`clutched`](Self::clutched)).
    pub fn in_safe_state(&self) -> bool {
        matches!(self.mode, Mode::Safe { .. } | Mode::Resync { .. })
    }

    /// The clutch is engaged.
    pub fn clutched(&self) -> bool {
        matches!(self.mode, Mode::Clutched { .. })
    }

    /// What the clutch's re-indexing adds to every master position now (m).
    pub fn clutch_offset(&self) -> Vector2<f64> {
        self.offset
    }

    /// Live reconfiguration (see [`Law::retune`]); the new settings also hold for a law
    /// restarted after a safe state. Returns the first tick computed with them, or None,
    /// changing nothing, for the other law.
    pub fn retune(&mut self, cfg: &LawConfig) -> Option<u64> {
        if !self.law.retune(cfg) {
            return None;
        }
        self.law_config = *cfg;
        Some(self.k)
    }

    /// The energy through the server's port of the channel so far.
    pub fn port_energy(&self) -> PortEnergy {
        self.port.energy()
    }

    /// The session tick the next `tick` call computes.
    pub fn tick_index(&self) -> u64 {
        self.k
    }

    /// A driven slave's newest measurement taken into `ss` (a virtual slave's `ss` is its own):
    /// held ones extrapolated along their rate for up to the watchdog's timeout, then frozen
    /// at rest; a measurement whose pose has no task model (the arm at its singularity) is
    /// held like a missing one. Returns what was taken, whether the driver is lost, whether
    /// this tick held, and the measured F_E.
    fn take_measurement(&mut self, slave: Option<SlaveMeasurement>) -> (Taken, bool, bool, Option<Vector2<f64>>) {
        let timeout = self.watchdog.timeout;
        let SlaveSide::Driver { last, age } = &mut self.slave_side else {
            return (Taken::default(), false, false, None);
        };
        let was_lost = last.is_none() || *age >= timeout;
        let usable = slave.filter(|m| TaskModel::of(&self.slave, &ArmState { q: m.q, qd: m.qd }).is_some());
        if slave.is_some() && usable.is_none() {
            self.stats.slave_singular += 1;
        }
        match usable {
            Some(m) => (*last, *age) = (Some(m), 0),
            None => {
                *age = age.saturating_add(1);
                self.stats.slave_held += 1;
            }
        }
        let lost = last.is_none() || *age >= timeout;
        if let Some(m) = last {
            let extrapolated = ArmState { q: m.q + m.qd * ((*age).min(timeout) as f64 * self.h), qd: m.qd };
            let candidate = if lost { ArmState { qd: Vector2::zeros(), ..extrapolated } } else { extrapolated };
            // Extrapolated into the singularity: stay where the last tick was.
            if TaskModel::of(&self.slave, &candidate).is_some() {
                self.ss = candidate;
            }
        }
        let f_e = last.and_then(|m| m.f_e).unwrap_or_else(Vector2::zeros);
        (Taken { fresh: usable, was_lost }, lost, *age > 0, Some(f_e))
    }

    /// The master's joint state for a sample (inverse kinematics on the session's elbow
    /// branch) and its J there, or None if the arm cannot be there.
    fn master_state_at(&self, s: &MasterInput) -> Option<MasterJoints> {
        let q = self.master_model.chain.inverse(&s.x, self.elbow)?;
        let angles = PlanarChain::angles(&q);
        let j = self.master_model.chain.jacobian_at(&angles);
        let qd = j.try_inverse()? * s.xd;
        Some(MasterJoints { state: ArmState { q, qd }, angles, j })
    }

    /// One servo tick with the newest master sample, if a new one arrived since the last tick.
    pub fn tick(&mut self, input: Option<MasterInput>) -> Result<RemoteTick, SimError> {
        self.tick_driven(input, None)
    }

    /// One servo tick with the newest master sample and, for a driven slave, the driver's newest
    /// measurement (each None when nothing new arrived since the last tick). For a simulated
    /// slave `slave` is ignored.
    pub fn tick_driven(
        &mut self,
        input: Option<MasterInput>,
        slave: Option<SlaveMeasurement>,
    ) -> Result<RemoteTick, SimError> {
        let t = self.time();
        self.stats.ticks += 1;
        let (slave, slave_lost, slave_held, slave_f_e) = self.take_measurement(slave);
        // The inverse kinematics runs once per tick: on the fresh sample, or on the held one's
        // extrapolation below.
        let fresh_state = input.and_then(|s| self.master_state_at(&s).map(|st| (s, st)));
        if input.is_some() && fresh_state.is_none() {
            self.stats.unreachable += 1;
        }
        let fresh = fresh_state.map(|(s, _)| s);
        let ramp_step = 1.0 / self.watchdog.ramp.max(1) as f64;
        self.gaps.take(fresh, &mut self.last, &mut self.age, &self.watchdog, &mut self.stats);
        let slave_tm = TaskModel::of(&self.slave, &self.ss).ok_or(SimError::Singular("slave", t))?;
        let master_lost = self.last.is_some() && self.age >= self.timeout();
        // The arm is back after a loss (or measured for the first time): it holds where it is
        // now, not where it was (or where the scenario said it would start).
        if slave.was_lost && slave.fresh.is_some() && matches!(self.mode, Mode::Safe { .. }) {
            self.mode = Mode::Safe { hold: slave_tm.x };
        }
        // The buttons of the newest sample hold until the next one says otherwise.
        let buttons = self.last.map_or(Buttons::PRESENT, |l| l.buttons);
        let deadman_released = self.last.is_some() && !buttons.deadman;
        let clutch = buttons.clutch && !self.port.is_model();
        if buttons.clutch && !clutch && fresh.is_some() && !self.clutch_seen {
            self.stats.clutch_ignored += 1;
        }
        self.clutch_seen = buttons.clutch;
        if (master_lost || slave_lost || deadman_released) && !matches!(self.mode, Mode::Safe { .. }) {
            // A slave already held by the clutch stays where it is held.
            let hold = if let Mode::Clutched { hold } = self.mode { hold } else { slave_tm.x };
            self.mode = Mode::Safe { hold };
            if master_lost {
                self.stats.watchdog_trips += 1;
            }
            if slave_lost {
                self.stats.slave_lost += 1;
            }
            if deadman_released {
                self.stats.deadman_releases += 1;
            }
        } else if self.age == 0 && !slave_lost && !deadman_released {
            if let Mode::Safe { hold } = self.mode {
                // Back with the clutch still pressed: the master is free, the slave keeps holding.
                self.mode = if clutch { Mode::Clutched { hold } } else { Mode::Resync { setpoint: hold } };
            }
        }
        match self.mode {
            Mode::Running if clutch => {
                // Held where a critically damped stop from its velocity ends (x + 2ẋ/ω): the
                // hold's torque then starts at zero, so the press does not kick the slave.
                self.mode = Mode::Clutched { hold: slave_tm.x + slave_tm.xd * (2.0 / HOLD_BANDWIDTH) };
                self.stats.clutches += 1;
                self.t2_blend = (self.last_t2, self.watchdog.ramp);
            }
            Mode::Clutched { .. } if !clutch && self.age == 0 => {
                // Re-indexing: the master's position now maps onto the slave, so the law
                // restarts (through the re-synchronisation, at once) with nothing to correct.
                let last = self.last.expect("a clutch comes with a sample");
                self.offset = slave_tm.x - last.x;
                self.mode = Mode::Resync { setpoint: slave_tm.x };
                self.scale = 0.0;
                self.t2_blend = (self.last_t2, self.watchdog.ramp);
            }
            _ => {}
        }
        // The master as it sent itself (re-indexed by the clutch): the newest sample,
        // extrapolated while held.
        let extrapolated = self.age.min(self.watchdog.timeout) as f64 * self.h;
        let offset = self.offset;
        let sent = self.last.map(|l| MasterInput { x: l.x + offset + l.xd * extrapolated, ..l });
        // What the law sees of it: the same, unless a delay compensation stands between.
        let seen = sent.map(|m| {
            let (x, xd) = self.port.seen(m.x, m.xd, &m.report, self.h);
            MasterInput { x, xd, ..m }
        });
        // The master arm's own joints: where it physically is, before the re-indexing.
        let seen_state = match fresh_state {
            Some((_, st)) if !self.port.compensates() => Some(st),
            _ => seen.and_then(|m| self.master_state_at(&MasterInput { x: m.x - offset, ..m })),
        };
        if let (Mode::Resync { setpoint }, Some(m)) = (self.mode, seen) {
            if (slave_tm.x - m.x).norm() < RESYNC_TOL && (setpoint - m.x).norm() < RESYNC_TOL {
                self.law = Law::from_config(&self.law_config, self.field, m.x);
                self.mode = Mode::Running;
                self.stats.resumes += 1;
            }
        }
        let f_e = slave_f_e.unwrap_or_else(|| self.env.force(t, &slave_tm.contact()));
        self.port.environment(f_e);

        let w = HOLD_BANDWIDTH;
        let track = |target: Vector2<f64>, target_v: Vector2<f64>| {
            slave_tm.m_x * ((target - slave_tm.x) * (w * w) + (target_v - slave_tm.xd) * (2.0 * w)) + slave_tm.n_x
        };
        let hold_at = |target: Vector2<f64>| track(target, Vector2::zeros());
        let mut xi_d: Option<([f64; 2], [f64; 4])> = None;
        let (force, t2, e11, e12, f_hat, master) = match (self.mode, seen) {
            (Mode::Running, Some(m)) => match seen_state
                .and_then(|mj| TaskModel::with_jacobian_at(&self.master_model, &mj.state, &mj.angles, mj.j))
            {
                Some(master) => {
                    let f_e = self.port.law_environment(f_e, &m.report);
                    let measured =
                        Measured { x_m: m.x, xd_m: m.xd, x_s: slave_tm.x, xd_s: slave_tm.xd, f_h: m.f_h, f_e };
                    let out = self.law.step(&measured, &models_of(&master, &slave_tm), self.h, t)?;
                    self.scale = (self.scale + ramp_step).min(1.0);
                    self.last_force = out.t1;
                    xi_d = Some((out.xi.into(), out.xi_d.into()));
                    (out.t1 * self.scale, out.t2, out.e11, out.e12, out.f_hat.into(), Some(m))
                }
                // Extrapolated out of reach: hold the slave and send nothing this tick.
                None => (Vector2::zeros(), hold_at(slave_tm.x), Vector2::zeros(), slave_tm.x - m.x, [0.0; 4], Some(m)),
            },
            (Mode::Safe { hold } | Mode::Clutched { hold }, m) => {
                self.scale = (self.scale - ramp_step).max(0.0);
                let x_m = m.map_or(slave_tm.x, |l| l.x);
                (self.last_force * self.scale, hold_at(hold), Vector2::zeros(), slave_tm.x - x_m, [0.0; 4], m)
            }
            (Mode::Resync { setpoint }, Some(m)) => {
                let next = resync_step(&setpoint, &m.x, &m.xd, self.h);
                self.mode = Mode::Resync { setpoint: next };
                self.scale = 0.0;
                let v = (next - setpoint) / self.h;
                (Vector2::zeros(), track(next, v), Vector2::zeros(), slave_tm.x - m.x, [0.0; 4], Some(m))
            }
            (_, None) => {
                // No master sample yet: hold the slave where it is.
                (Vector2::zeros(), hold_at(slave_tm.x), Vector2::zeros(), Vector2::zeros(), [0.0; 4], None)
            }
        };
        // A switch between the law and the hold (the clutch) blends the slave's torque over the
        // ramp, so that neither the press nor the re-indexed restart kicks the slave.
        let t2 = match &mut self.t2_blend {
            (from, left) if *left > 0 => {
                let w = *left as f64 / (self.watchdog.ramp as f64 + 1.0);
                *left -= 1;
                *from * w + t2 * (1.0 - w)
            }
            _ => t2,
        };
        self.last_t2 = t2;
        let force = self.port.sent(if master.is_some() { force } else { Vector2::zeros() }, self.h);
        let master = if self.port.compensates() { sent } else { master };
        let (x_m, xd_m, f_h) = master.map_or((slave_tm.x, Vector2::zeros(), Vector2::zeros()), |m| (m.x, m.xd, m.f_h));
        let passivity = self.passivity.update(&xd_m, &f_h, &slave_tm.xd, &f_e, self.h);

        let tau_s = slave_tm.joint_torque(&t2);
        let pre_step = self.ss;
        let (q_m, qd_m) = seen_state.map_or((Vector2::zeros(), Vector2::zeros()), |mj| (mj.state.q, mj.state.qd));
        // τ_m = Jᵀ(q_m) F, with the J the inverse kinematics already computed at q_m (the
        // same bits as J afresh). Without a master state q_m reads zero and τ_m is Jᵀ(0) F,
        // as it always was (F is zero there but while the safe state or the clutch ramps it down).
        let tau_m = match seen_state {
            Some(mj) => mj.j.transpose() * force,
            None => self.master_model.chain.jacobian(&q_m).transpose() * force,
        };
        let (xi, xi_full) = xi_d.unwrap_or(([x_m[0], x_m[1]], [x_m[0], x_m[1], 0.0, 0.0]));
        // A driven slave moves by itself; `tau_s` is its command.
        if !self.is_driven() {
            let dt = self.h / self.substeps as f64;
            // The first stage is the read's state at the read's time: its Jᵀ F_E is known.
            let mut first = Some(slave_tm.jacobian.transpose() * f_e);
            for i in 0..self.substeps {
                let ti = t + i as f64 * dt;
                self.ss = step_slave(&self.slave, &self.env, self.step_cfg, &self.ss, ti, dt, &tau_s, first.take())?;
            }
        }
        if self.ss.qd.amax() > RUNAWAY_JOINT_SPEED {
            return Err(SimError::Diverged(t));
        }
        let tick = RemoteTick {
            k: self.k,
            t,
            echo_seq: self.last.map_or(0, |l| l.seq),
            x_m: x_m.into(),
            xd_m: xd_m.into(),
            f_h: f_h.into(),
            x_s: slave_tm.x.into(),
            xd_s: slave_tm.xd.into(),
            f_e: f_e.into(),
            force: force.into(),
            t2: t2.into(),
            e11: e11.into(),
            e12: e12.into(),
            f_hat,
            passivity,
            assist: self.law.assist(),
            held: fresh.is_none(),
            watchdog: master_lost,
            safe_state: self.in_safe_state(),
            q_m: q_m.into(),
            qd_m: qd_m.into(),
            q_s: pre_step.q.into(),
            qd_s: pre_step.qd.into(),
            tau_m: tau_m.into(),
            tau_s: tau_s.into(),
            xi,
            xi_full,
            slave_seq: match self.slave_side {
                SlaveSide::Driver { last: Some(m), .. } => m.seq,
                _ => 0,
            },
            slave_held,
            slave_lost,
            holding: matches!(self.mode, Mode::Safe { .. }),
            link: PortReport {
                safe: self.in_safe_state(),
                echo_seq: self.last.map_or(0, |l| l.seq),
                ..self.port.report()
            },
            port_energy: self.port.energy(),
            deadman_released,
            clutched: self.clutched(),
            force_not_rendered: self.last.is_some_and(|l| !l.renders_force),
        };
        self.k += 1;
        Ok(tick)
    }
}

#[cfg(test)]
mod tests;
