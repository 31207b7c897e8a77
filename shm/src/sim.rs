//! Driver simulators: the same `teleop-plants` models the server simulates, but in a process of
//! their own, on their own clock, behind the local path — so that everything the server does
//! with hardware is testable without any.
//!
//! * `driver-sim` stands in for an arm and its driver: it integrates the scenario's slave arm
//!   in the scenario's environment under the newest torque command, and publishes the joints
//!   and, like a wrist force sensor, the environment's force on the end effector.
//! * `device-sim` stands in for a haptic device and its operator: the scenario's master arm
//!   pushed by its simulated hand, rendering the newest force the servo side sends, with the
//!   dead-man switch pressed and the clutch released.
//!
//! Both tick against absolute deadlines of their own clock, and protect their hardware the way
//! a real driver must: told to hold (`safe`), or without a new command for the watchdog time,
//! the arm holds where it is on a joint PD of its own; without a new force for that time the
//! device renders none. A real driver plugs in the same way (see
//! docs/DESIGN.md, "Local zero-copy path"): create the two blackboards with [`DriverEnd`] (or
//! [`DeviceEnd`]) under the server's iceoryx2 root and prefix, write a measurement every cycle
//! of the hardware, and read the newest command.

use super::{DeviceEnd, DriverEnd, EndError, ShmConfig};

/// Why a simulator could not run, or stopped.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A flag out of range, or malformed.
    #[error("{0}")]
    Usage(String),
    #[error(transparent)]
    Scenario(#[from] teleop_core::catalog::LoadError),
    #[error(transparent)]
    Shm(#[from] super::ShmError),
    #[error("cannot create the services of {what}: {why} (is another one running?)")]
    Busy { what: String, why: String },
    #[error("the simulated {what} diverged: {why}")]
    Diverged { what: &'static str, why: String },
}

type Result<T, E = SimError> = std::result::Result<T, E>;

fn usage(msg: impl Into<String>) -> SimError {
    SimError::Usage(msg.into())
}
use nalgebra::Vector2;
use std::time::{Duration, Instant};
use teleop_core::sim::scenario::{self, Scenario};
use teleop_plants::{ArmState, SimMaster, TaskModel};
use teleop_protocol::shm::{device_buttons, ArmStateMsg, DeviceStateMsg};

/// What both simulators are told.
#[derive(clap::Args, Clone, Debug)]
pub struct SimArgs {
    /// The driver's or device's name (the scenario's `slave.driver` or `master.device`).
    #[arg(long)]
    pub name: String,
    /// Scenario file or built-in name: its slave (driver-sim) or its master and operator
    /// (device-sim) is what is simulated.
    #[arg(long, default_value = scenario::DEFAULT_SCENARIO)]
    pub scenario: String,
    /// Scenario overrides KEY=VALUE, as for `teleop-server simulate`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// The simulator's own tick rate (Hz).
    #[arg(long, default_value_t = 1000.0)]
    pub rate: f64,
    /// Run this long (s); default: until killed (driver-sim), the scenario's duration
    /// (device-sim).
    #[arg(long)]
    pub seconds: Option<f64>,
    #[command(flatten)]
    pub shm: ShmArgs,
    /// Publish nothing for MS milliseconds from T seconds on (repeatable), while the model runs
    /// on: a burst of late samples for the servo side to hold and count.
    #[arg(long = "stall", value_name = "T:MS")]
    pub stalls: Vec<String>,
    /// Hold the hardware when no command came for this long (ms).
    #[arg(long, default_value_t = 30.0)]
    pub watchdog_ms: f64,
    /// device-sim: publish NaN for the handle's position for MS milliseconds from T seconds
    /// on (repeatable): a faulty device, for the reader to refuse and count.
    #[arg(long = "nan", value_name = "T:MS")]
    pub nans: Vec<String>,
    /// device-sim: take no force for MS milliseconds from T seconds on (repeatable), while
    /// publishing on: a device whose force command is not getting through.
    #[arg(long = "deaf", value_name = "T:MS")]
    pub deaf: Vec<String>,
}

/// The iceoryx2 configuration of the host's local path (every process on it uses the same: a
/// server and its drivers and devices, or a client and its device).
#[derive(clap::Args, Clone, Debug)]
pub struct ShmArgs {
    /// Directory of iceoryx2's management files (with the prefix, at most 62 bytes: iceoryx2
    /// puts Unix sockets there).
    #[arg(long = "shm-root", default_value = "/tmp/iceoryx2")]
    pub root: std::path::PathBuf,
    /// Prefix of every iceoryx2 object of this path (one per server or client).
    #[arg(long = "shm-prefix", default_value = "teleop_")]
    pub prefix: String,
}

impl ShmArgs {
    pub fn config(&self) -> ShmConfig {
        ShmConfig { root: self.root.clone(), prefix: self.prefix.clone() }
    }
}

/// Set by SIGINT or SIGTERM: the simulator stops at its next tick and removes its services (a
/// killed one leaves them for the server or its successor to reap).
static STOP: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, std::sync::atomic::Ordering::Relaxed);
}

fn stop_on_signals() {
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
    }
}

fn stopped() -> bool {
    STOP.load(std::sync::atomic::Ordering::Relaxed)
}

/// `--FLAG T:MS` windows [from, to) in seconds.
fn windows(flag: &str, specs: &[String]) -> Result<Vec<(f64, f64)>> {
    specs
        .iter()
        .map(|s| {
            let bad = || usage(format!("--{flag} {s:?}: expected T:MS with T ≥ 0 s and MS > 0 ms, e.g. 2.0:15"));
            let (t, ms) = s.split_once(':').ok_or_else(bad)?;
            let (t, ms): (f64, f64) = (t.parse().map_err(|_| bad())?, ms.parse().map_err(|_| bad())?);
            if !(t >= 0.0 && ms > 0.0 && t.is_finite() && ms.is_finite()) {
                return Err(bad());
            }
            Ok((t, t + ms * 1e-3))
        })
        .collect()
}

/// A simulator's checked settings.
struct Checked {
    sc: Scenario,
    /// Stall, NaN and deaf windows [from, to) (s).
    stalls: Vec<(f64, f64)>,
    nans: Vec<(f64, f64)>,
    deaf: Vec<(f64, f64)>,
    cfg: ShmConfig,
    /// The tick (s).
    h: f64,
    /// The hardware's watchdog, in ticks.
    watchdog: u64,
}

impl Checked {
    /// Whether samples are withheld at `t`.
    fn stalled(&self, t: f64) -> bool {
        self.stalls.iter().any(|&(a, b)| (a..b).contains(&t))
    }

    fn within(windows: &[(f64, f64)], t: f64) -> bool {
        windows.iter().any(|&(a, b)| (a..b).contains(&t))
    }

    /// The simulator's clock, from now: started once its services exist, which may take a
    /// while if a dead predecessor's are still held.
    fn start_clock(&self) -> Clock {
        Clock { start: Instant::now(), h: self.h }
    }
}

impl SimArgs {
    fn check(&self) -> Result<Checked> {
        super::check_name(&self.name).map_err(|e| usage(format!("--name: {e}")))?;
        if !(self.rate.is_finite() && (10.0..=100_000.0).contains(&self.rate)) {
            return Err(usage("--rate must be in [10, 100000] Hz"));
        }
        if self.seconds.is_some_and(|s| !(s > 0.0 && s.is_finite())) {
            return Err(usage("--seconds must be > 0"));
        }
        if !(self.watchdog_ms > 0.0 && self.watchdog_ms.is_finite()) {
            return Err(usage("--watchdog-ms must be > 0"));
        }
        let sc = teleop_core::catalog::load_teleop(&self.scenario, &self.sets, &|p| std::fs::read_to_string(p))?;
        stop_on_signals();
        Ok(Checked {
            sc,
            stalls: windows("stall", &self.stalls)?,
            nans: windows("nan", &self.nans)?,
            deaf: windows("deaf", &self.deaf)?,
            cfg: self.shm.config(),
            h: 1.0 / self.rate,
            watchdog: (self.watchdog_ms * 1e-3 * self.rate).ceil() as u64,
        })
    }
}

/// Creates a process's services, retrying while a dead predecessor's are still held (the
/// server lets go of them once it has noticed the death).
fn create_retrying<T>(cfg: &ShmConfig, what: &str, create: impl Fn() -> Result<T, EndError>) -> Result<T> {
    let start = Instant::now();
    loop {
        cfg.reap_dead_nodes();
        match create() {
            Ok(end) => return Ok(end),
            Err(EndError::Busy) if start.elapsed() < Duration::from_secs(10) && !stopped() => {
                std::thread::sleep(Duration::from_millis(20))
            }
            Err(e) => return Err(SimError::Busy { what: what.to_string(), why: e.to_string() }),
        }
    }
}

/// The clock of a simulator: absolute deadlines from its start.
struct Clock {
    start: Instant,
    h: f64,
}

impl Clock {
    /// Stamps are the host's CLOCK_MONOTONIC, as the server's: it carries each measurement
    /// forward from its stamp to the tick that uses it.
    fn now_ns(&self) -> u64 {
        super::monotonic_ns()
    }

    fn sleep_until_tick(&self, k: u64) {
        let deadline = self.start + Duration::from_secs_f64(k as f64 * self.h);
        let now = Instant::now();
        if deadline > now {
            std::thread::sleep(deadline - now);
        }
    }
}

/// What a simulator did, printed when it stops.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SimReport {
    pub ticks: u64,
    pub published: u64,
    /// Commands (or forces) received that were new and valid, and refused ones.
    pub commands: u64,
    pub invalid: u64,
    /// Ticks held by the simulator's own watchdog (no command for its timeout).
    pub held: u64,
}

/// Runs the arm-driver simulator until `--seconds` (or forever).
pub fn run_driver(args: &SimArgs) -> Result<SimReport> {
    let run = args.check()?;
    let (sc, cfg, watchdog) = (&run.sc, &run.cfg, run.watchdog);
    let mut end = create_retrying(cfg, &format!("driver {}", args.name), || DriverEnd::create(cfg, &args.name))?;
    let clock = run.start_clock();
    println!(
        "driver {} up: teleop/arm/{}/{{state,command}} at {} Hz (scenario {})",
        args.name, args.name, args.rate, sc.name
    );
    let arm = sc.slave.arm();
    let mut s = ArmState { q: sc.slave.q0(), qd: sc.slave.qd0.into() };
    let step_cfg = sc.run.step_config();
    let ticks = args.seconds.map(|s| (s * args.rate) as u64);
    let (mut tau, mut last_cmd_tick, mut echo, mut hold) = (Vector2::zeros(), None::<u64>, 0, None);
    let mut told_to_hold = false;
    let mut r = SimReport::default();
    for k in 0.. {
        if ticks.is_some_and(|n| k >= n) || stopped() {
            break;
        }
        let t = k as f64 * clock.h;
        if let Some(c) = end.command.read() {
            tau = Vector2::new(c.tau[0], c.tau[1]);
            (last_cmd_tick, echo, told_to_hold) = (Some(k), c.seq, c.safe == 1);
            r.commands += 1;
        }
        let silent = last_cmd_tick.is_none_or(|l| k - l > watchdog);
        // Told to hold (the server is not running its law), or told nothing for the watchdog
        // time: the arm holds where it was, on a joint PD of its own, critically damped enough
        // for the WAM's inertias.
        if silent || told_to_hold {
            let q_hold = *hold.get_or_insert(s.q);
            tau = (q_hold - s.q) * 60.0 - s.qd * 12.0;
            r.held += 1;
        } else {
            hold = None;
        }
        let f_e = TaskModel::of(&arm, &s).map_or(Vector2::zeros(), |tm| sc.environment.force(t, &tm.contact()));
        if !run.stalled(t) {
            let mut m = ArmStateMsg::at(r.published + 1, clock.now_ns(), &[s.q[0], s.q[1]]);
            m.qd[..2].copy_from_slice(&[s.qd[0], s.qd[1]]);
            (m.echo_seq, m.has_f_e) = (echo, 1);
            m.f_e[..2].copy_from_slice(&[f_e[0], f_e[1]]);
            end.state.write(m);
            r.published += 1;
        }
        s = teleop_core::sim::session::step_slave(&arm, &sc.environment, step_cfg, &s, t, clock.h, &tau, None)
            .map_err(|e| SimError::Diverged { what: "arm", why: e.to_string() })?;
        r.ticks += 1;
        clock.sleep_until_tick(k + 1);
    }
    r.invalid = end.command.invalid + end.command.stale;
    println!(
        "driver {}: {} ticks, {} measurements published, {} commands taken ({} refused), {} ticks held by its own watchdog",
        args.name, r.ticks, r.published, r.commands, r.invalid, r.held
    );
    Ok(r)
}

/// Runs the haptic-device simulator for `--seconds` (default: the scenario's duration).
pub fn run_device(args: &SimArgs) -> Result<SimReport> {
    let run = args.check()?;
    let (sc, cfg, watchdog) = (&run.sc, &run.cfg, run.watchdog);
    let mut end = create_retrying(cfg, &format!("device {}", args.name), || DeviceEnd::create(cfg, &args.name))?;
    let clock = run.start_clock();
    println!(
        "device {} up: teleop/device/{}/{{state,force}} at {} Hz (scenario {})",
        args.name, args.name, args.rate, sc.name
    );
    let step_cfg = sc.run.step_config();
    let mut master = SimMaster::new(sc.master.arm(), sc.master.q0(), sc.operator, step_cfg);
    let ticks = (args.seconds.unwrap_or(sc.run.duration) * args.rate) as u64;
    let (mut force, mut last_force_tick, mut echo) = ([0.0; 2], None::<u64>, 0);
    let mut r = SimReport::default();
    for k in 0..ticks {
        if stopped() {
            break;
        }
        let t = k as f64 * clock.h;
        if Checked::within(&run.deaf, t) {
            // Deaf: the force in the blackboard is not taken (nor echoed).
        } else if let Some(f) = end.force.read() {
            force = [f.force[0], f.force[1]];
            (last_force_tick, echo) = (Some(k), f.seq);
            r.commands += 1;
        }
        // A device renders nothing it was not told lately.
        if last_force_tick.is_none_or(|l| k - l > watchdog) {
            force = [0.0; 2];
            r.held += 1;
        }
        let (x, xd, f_h) = master.sample();
        if !run.stalled(t) {
            // The simulated hand holds the handle and presses what the scenario's [buttons]
            // script says (dead-man pressed, clutch released outside its windows).
            let mut m = DeviceStateMsg::planar(r.published + 1, clock.now_ns(), x, xd, f_h);
            m.echo_seq = echo;
            let b = sc.buttons.at(t);
            m.buttons =
                (u32::from(b.clutch) * device_buttons::CLUTCH) | (u32::from(b.deadman) * device_buttons::DEADMAN);
            if Checked::within(&run.nans, t) {
                m.x[0] = f64::NAN;
            }
            end.state.write(m);
            r.published += 1;
        }
        if !master.step(force, clock.h) {
            return Err(SimError::Diverged { what: "master", why: format!("at {t:.3} s") });
        }
        r.ticks += 1;
        clock.sleep_until_tick(k + 1);
    }
    r.invalid = end.force.invalid + end.force.stale;
    println!(
        "device {}: {} ticks, {} samples published, {} forces taken ({} refused), {} ticks rendering nothing (no force for its watchdog)",
        args.name, r.ticks, r.published, r.commands, r.invalid, r.held
    );
    Ok(r)
}
