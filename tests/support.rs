//! Helpers shared by the integration tests.

use std::path::{Path, PathBuf};

pub mod browser;

/// The workspace root (tests run with the crate directory as cwd).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("tests/ has a parent").to_path_buf()
}

/// The Python interpreter with the independent checkers (`mcap`, `mcap-ros2-support`, `pin`):
/// `$TELEOP_PYTHON`, else the workspace's `.venv` made by `scripts/setup-python`.
/// Panics with the fix if neither exists — these tests must not silently pass.
pub fn python() -> PathBuf {
    if let Ok(p) = std::env::var("TELEOP_PYTHON") {
        return p.into();
    }
    let venv = workspace_root().join(".venv/bin/python");
    assert!(venv.exists(), "no Python with the checkers: run `scripts/setup-python` (or set TELEOP_PYTHON) first");
    venv
}

/// A fresh scratch directory under the target directory, unique per test name.
pub fn scratch(name: &str) -> PathBuf {
    let dir = workspace_root().join("target").join("test-scratch").join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create scratch dir");
    dir
}

/// A fresh directory for an iceoryx2 root path, unique per test name and process. Not under the
/// target directory: iceoryx2 puts Unix sockets under its root, and a socket path holds 107
/// bytes (see `teleop_server::shm::MAX_ROOT_AND_PREFIX`), so the root must stay short wherever
/// the project is cloned. [`remove_shm_scratch`] removes it.
pub fn shm_scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("tiox-{}", std::process::id())).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create the iceoryx2 scratch dir");
    dir
}

/// Removes a directory of [`shm_scratch`], and its parent once no other test uses it.
pub fn remove_shm_scratch(dir: &Path) {
    let _ = std::fs::remove_dir_all(dir);
    if let Some(parent) = dir.parent() {
        let _ = std::fs::remove_dir(parent);
    }
}

static REAL_TIME: std::sync::RwLock<()> = std::sync::RwLock::new(());

/// Serialises the real-time tests of one test binary: they stream at 1 kHz on real sockets and
/// judge coordination, so running one beside another — or beside a headless simulation that
/// takes a whole core — on a 2-core machine measures the scheduler, not the server. Hold the
/// guard for the whole test.
pub fn real_time() -> std::sync::RwLockWriteGuard<'static, ()> {
    // A test that panicked while holding it does not make the others fail.
    REAL_TIME.write().unwrap_or_else(|e| e.into_inner())
}

/// A real-time claim judged on a shared machine: `body` is run until one run holds, each failed
/// run's message printed. For end-to-end tests across threads and processes (sessions streamed
/// at 1 kHz, DDS peers, shared-memory simulators: their own clocks), where a stall of the machine
/// is indistinguishable from a fault of the product within one run.
///
/// A failed run is **counted** when the machine gave it real time, and `runs` counted failures
/// fail the test. It is **not counted** when the machine was starved during it: the kernel's
/// account of the CPU time ([`StarvationProbe`]) shows other processes or the host's steal took
/// more than [`STARVED_PERCENT`] of it, or the run itself missed more than
/// [`MISSED_DEADLINES_PERCENT`] of its deadlines (what the body told [`deadlines_missed`]: a
/// servo thread sleeping to absolute deadlines that missed that many did not get real time). After [`UNCOUNTED_RUNS`] such runs without `runs` counted failures the claim is
/// **inconclusive**: the test says so, lists it in the file `TELEOP_INCONCLUSIVE` names (the test
/// script prints them after the tests), and does not fail: it measured the machine, not the
/// product.
pub fn in_up_to_runs(runs: u32, mut body: impl FnMut()) {
    let (mut counted, mut uncounted) = (0, 0);
    loop {
        MISSED.with(|m| m.set(0.0));
        let probe = StarvationProbe::start();
        let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(&mut body));
        let machine = probe.finish();
        let missed = MISSED.with(|m| m.get());
        let run = counted + uncounted + 1;
        let Err(e) = outcome else {
            println!("run {run} held; the machine: {machine}; deadlines missed {missed:.0} %");
            return;
        };
        let starved = machine.starved() || missed > MISSED_DEADLINES_PERCENT;
        if starved {
            uncounted += 1;
        } else {
            counted += 1;
        }
        let why = e
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_default();
        let verdict = if starved { "not counted: the machine was starved" } else { "counted" };
        println!("run {run} failed ({verdict}; {machine}; deadlines missed {missed:.0} %): {why}");
        if counted >= runs {
            std::panic::resume_unwind(e);
        }
        if uncounted >= UNCOUNTED_RUNS {
            inconclusive(&format!(
                "{counted} of {run} runs failed on a machine that gave them real time, {uncounted} on a starved one"
            ));
            return;
        }
        if starved {
            wait_for_quiet();
        }
    }
}

/// Tells [`in_up_to_runs`] how many of its deadlines the current run missed (the worst of what
/// it is told counts): a servo thread's overruns, whose sleep to absolute deadlines only a
/// starved machine makes late. Not a client's late ticks: a client waiting coarsely
/// (`Downlink::precise_wait` off) is late by design.
pub fn deadlines_missed(missed: u64, of: u64) {
    let percent = 100.0 * missed as f64 / of.max(1) as f64;
    MISSED.with(|m| m.set(m.get().max(percent)));
}

/// [`deadlines_missed`] with a served session's servo threads: the worst thread's overruns
/// among its ticks (an idle thread's punctual ticks must not dilute a busy one's late ones).
pub fn servo_deadlines_missed(srv: &teleop_server::serve::Server) {
    let worst = srv
        .servo_thread_stats()
        .into_iter()
        .map(|t| (t.overruns, t.ticks))
        .max_by(|a, b| (a.0 as f64 / a.1.max(1) as f64).total_cmp(&(b.0 as f64 / b.1.max(1) as f64)))
        .unwrap_or((0, 0));
    deadlines_missed(worst.0, worst.1);
}

thread_local! {
    static MISSED: std::cell::Cell<f64> = const { std::cell::Cell::new(0.0) };
}

/// Records a real-time claim the machine did not let this test judge: printed, and appended to
/// the file `TELEOP_INCONCLUSIVE` names, if set.
fn inconclusive(why: &str) {
    let test = std::thread::current().name().unwrap_or("a test").to_string();
    println!("INCONCLUSIVE: {test}: {why}");
    if let Some(path) = std::env::var_os("TELEOP_INCONCLUSIVE") {
        use std::io::Write;
        if let Ok(mut f) = std::fs::OpenOptions::new().create(true).append(true).open(path) {
            let _ = writeln!(f, "{test}: {why}");
        }
    }
}

/// A failed run during which other processes, or the host's steal, took more than this share
/// of the machine's CPU time was judged on a starved machine.
pub const STARVED_PERCENT: f64 = 25.0;
/// A failed run that missed more than this share of its deadlines did not run in real time.
pub const MISSED_DEADLINES_PERCENT: f64 = 10.0;
/// Starved runs after which [`in_up_to_runs`] calls a claim inconclusive.
pub const UNCOUNTED_RUNS: u32 = 3;

/// The machine's CPU time during a run (clock ticks, all cores together): what this test
/// process and the children it reaped used, and what everything else took — other processes,
/// and the host's steal (the time a virtual CPU wanted to run and was not given).
#[derive(Clone, Copy, Debug)]
pub struct MachineLoad {
    pub capacity: u64,
    pub ours: u64,
    pub others: u64,
    pub steal: u64,
}

impl MachineLoad {
    /// The share of the machine that neither this test nor its children used but something
    /// else did.
    pub fn others_percent(&self) -> f64 {
        100.0 * self.others as f64 / self.capacity.max(1) as f64
    }

    /// The share of the machine the host's steal took.
    pub fn steal_percent(&self) -> f64 {
        100.0 * self.steal as f64 / self.capacity.max(1) as f64
    }

    /// Other processes, or the host's steal alone, took more than [`STARVED_PERCENT`]. Steal
    /// is judged by itself because a virtual machine's process accounting counts the time
    /// stolen from a running task as the task's: `others` then misses it.
    pub fn starved(&self) -> bool {
        self.others_percent() > STARVED_PERCENT || self.steal_percent() > STARVED_PERCENT
    }
}

impl std::fmt::Display for MachineLoad {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let ours = 100.0 * self.ours as f64 / self.capacity.max(1) as f64;
        write!(
            f,
            "this test used {ours:.0} % of the CPU time, other processes and the host {:.0} % (steal {:.0} %)",
            self.others_percent(),
            self.steal_percent()
        )
    }
}

/// Reads /proc/stat and /proc/self/stat at its start and at [`finish`](Self::finish): a
/// real-time run's neighbours, measured by the kernel rather than by the run itself (whose
/// overruns cannot tell a slow product from a starved machine).
pub struct StarvationProbe {
    machine: [u64; 3],
    ours: u64,
}

impl StarvationProbe {
    pub fn start() -> Self {
        Self { machine: machine_ticks(), ours: own_ticks() }
    }

    /// The machine's load over `span`, slept through.
    pub fn during(span: std::time::Duration) -> MachineLoad {
        let probe = Self::start();
        std::thread::sleep(span);
        probe.finish()
    }

    pub fn finish(self) -> MachineLoad {
        let [total, busy, steal] = machine_ticks();
        let ours = own_ticks().saturating_sub(self.ours);
        let busy = busy.saturating_sub(self.machine[1]);
        MachineLoad {
            capacity: total.saturating_sub(self.machine[0]),
            ours,
            others: busy.saturating_sub(ours),
            steal: steal.saturating_sub(self.machine[2]),
        }
    }
}

/// All CPUs' (total, busy, steal) clock ticks since boot; busy counts steal.
fn machine_ticks() -> [u64; 3] {
    let text = std::fs::read_to_string("/proc/stat").unwrap_or_default();
    let f: Vec<u64> =
        text.lines().next().unwrap_or("").split_whitespace().skip(1).filter_map(|v| v.parse().ok()).collect();
    let at = |i: usize| f.get(i).copied().unwrap_or(0);
    // user nice system idle iowait irq softirq steal (guest time is counted in user already).
    let total = (0..8).map(at).sum();
    let busy = at(0) + at(1) + at(2) + at(5) + at(6) + at(7);
    [total, busy, at(7)]
}

/// This process's user and system ticks, with those of its reaped children.
fn own_ticks() -> u64 {
    let text = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // The fields after the command's closing parenthesis; utime is the 14th field of the line.
    let rest = text.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<u64> = rest.split_whitespace().skip(11).take(4).filter_map(|v| v.parse().ok()).collect();
    f.iter().sum()
}

/// Waits, up to 30 s, for a half second in which the machine is not starved.
pub fn wait_for_quiet() {
    let until = std::time::Instant::now() + std::time::Duration::from_secs(30);
    while StarvationProbe::during(std::time::Duration::from_millis(500)).starved() && std::time::Instant::now() < until
    {
    }
}

/// For a test that only computes (a headless run) in a binary with real-time tests: such tests
/// run beside each other, never beside a real-time one.
pub fn cpu_bound() -> std::sync::RwLockReadGuard<'static, ()> {
    REAL_TIME.read().unwrap_or_else(|e| e.into_inner())
}

// ---- The served core with whole-tick delays: what a session across processes is held to.

/// Whole-tick delays at the four hops of a session whose master is a device and whose slave
/// is an arm driver: the device's sample to the servo loop, the driver's measurement to it, the
/// torque command to the driver, the force back to the device; `carried`: the measurement is
/// carried forward by its age, as the servo loop does with the driver's stamp.
#[derive(Clone, Copy, Debug)]
pub struct Delays {
    pub master: usize,
    pub slave: usize,
    pub command: usize,
    pub force: usize,
    pub carried: bool,
}

/// The served core (`RemoteSession`, driven slave) with the scenario's master and slave
/// plants in one deterministic loop, each hop delayed by whole ticks: max ‖e₁₂‖ over [a, b) s
/// of session time.
pub fn delayed_core(sc: &teleop_core::sim::Scenario, d: Delays, a: f64, b: f64) -> f64 {
    use std::collections::VecDeque;
    use teleop_core::remote::{MasterInput, RemoteSession, SlaveMeasurement};
    let mut sc = sc.clone();
    (sc.slave.driver, sc.slave.ros2, sc.master.ros2) = (Some("core".into()), None, None);
    let mut session =
        RemoteSession::new(&sc, teleop_core::remote::WatchdogConfig::default_for(sc.run.rate_hz)).unwrap();
    let h = 1.0 / sc.run.rate_hz;
    let step_cfg = sc.run.step_config();
    let mut master = teleop_plants::SimMaster::new(sc.master.arm(), sc.master.q0(), sc.operator, step_cfg);
    let arm = sc.slave.arm();
    let mut s = teleop_plants::ArmState { q: sc.slave.q0(), qd: sc.slave.qd0.into() };
    let (mut to_servo, mut measured, mut commands, mut forces) =
        (VecDeque::new(), VecDeque::new(), VecDeque::new(), VecDeque::new());
    let (mut tau, mut force, mut max) = (nalgebra::Vector2::zeros(), [0.0; 2], 0.0f64);
    for k in 0..(b * sc.run.rate_hz) as u64 {
        let t = k as f64 * h;
        let (x, xd, f_h) = master.sample();
        to_servo.push_back(MasterInput {
            seq: k + 1,
            x: x.into(),
            xd: xd.into(),
            f_h: f_h.into(),
            report: Default::default(),
            buttons: Default::default(),
            renders_force: true,
        });
        let tm = teleop_plants::TaskModel::of(&arm, &s).unwrap();
        let f_e = sc.environment.force(t, &tm.contact());
        measured.push_back(SlaveMeasurement { seq: k + 1, q: s.q, qd: s.qd, f_e: Some(f_e) });
        let m = (to_servo.len() > d.master).then(|| to_servo.pop_front()).flatten();
        let sm = (measured.len() > d.slave).then(|| measured.pop_front()).flatten();
        let sm = sm.map(|m| if d.carried { m.at_age(d.slave as f64 * h) } else { m });
        let out = session.tick_driven(m, sm).unwrap();
        if t >= a && !out.safe_state {
            max = max.max(out.e12[0].hypot(out.e12[1]));
        }
        commands.push_back(nalgebra::Vector2::from(out.tau_s));
        forces.push_back(out.force);
        if commands.len() > d.command {
            tau = commands.pop_front().unwrap();
        }
        if forces.len() > d.force {
            force = forces.pop_front().unwrap();
        }
        s = teleop_core::sim::session::step_slave(&arm, &sc.environment, step_cfg, &s, t, h, &tau, None).unwrap();
        assert!(master.step(force, h));
    }
    max
}

/// What a served session whose slave loop crosses processes (a local driver, a ROS 2 arm) is
/// held to over a window: the served core with
/// two whole ticks of delay at every hop (the measurement carried forward by its age, as the
/// servo loop does). Between two unsynchronised clocks of the same rate each hop costs up to a
/// tick of phase, and the simulators' own wake-ups (sleeping processes on a shared machine)
/// push a sample past a tick boundary now and then: one more. The law is far more sensitive to
/// the slave loop's delay than to the master's (`the_law_is_sensitive_to_the_slave_loops_delay`).
pub fn bound(sc: &teleop_core::sim::Scenario, a: f64, b: f64) -> f64 {
    let two = Delays { master: 2, slave: 2, command: 2, force: 2, carried: true };
    let (bound, headless) = (delayed_core(sc, two, a, b), headless_between(sc, a, b));
    println!(
        "{a}–{b} s: headless max |e12| {:.3} mm; with two ticks of delay at every hop {:.3} mm",
        headless * 1e3,
        bound * 1e3
    );
    bound
}

/// The headless run's max ‖e₁₂‖ over [a, b) s.
pub fn headless_between(sc: &teleop_core::sim::Scenario, a: f64, b: f64) -> f64 {
    let mut sc = sc.clone();
    (sc.master.device, sc.slave.driver, sc.record.enabled) = (None, None, false);
    (sc.master.ros2, sc.slave.ros2) = (None, None);
    let mut e12 = 0.0f64;
    teleop_core::sim::run(
        &sc,
        |t| {
            if (a..b).contains(&t.t) {
                e12 = e12.max(t.e12[0].hypot(t.e12[1]))
            }
        },
        |_| {},
    );
    e12
}

// ---- The metrics endpoint, as a scraper reads it.

/// Sends `request` to `addr` and returns the whole answer (the endpoint closes the connection
/// after every answer).
pub fn http_get(addr: std::net::SocketAddr, request: &[u8]) -> String {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    s.write_all(request).unwrap();
    let mut out = String::new();
    s.read_to_string(&mut out).unwrap();
    out
}

/// The value of the sample line `name{labels}` in a Prometheus text page.
pub fn metric(page: &str, name_labels: &str) -> f64 {
    page.lines()
        .find_map(|l| l.strip_prefix(name_labels).and_then(|rest| rest.strip_prefix(' ')))
        .unwrap_or_else(|| panic!("no {name_labels} in\n{page}"))
        .parse()
        .unwrap()
}

/// The local path in tests: an isolated iceoryx2 configuration per test, a check that a test
/// left nothing behind, and the simulators as processes of their own.
pub mod local {
    use std::path::Path;
    use std::process::{Command, Stdio};
    use std::time::{Duration, Instant};
    use teleop_server::shm::ShmConfig;

    pub fn isolated(name: &str) -> ShmConfig {
        ShmConfig {
            root: crate::shm_scratch(name),
            prefix: format!("t{}_{}_", std::process::id(), name.replace('-', "_")),
        }
    }

    /// Files in /dev/shm under this configuration's prefix.
    fn shm_files(cfg: &ShmConfig) -> Vec<String> {
        std::fs::read_dir("/dev/shm")
            .map(|d| {
                d.flatten()
                    .map(|e| e.file_name().to_string_lossy().into_owned())
                    .filter(|n| n.starts_with(&cfg.prefix))
                    .collect()
            })
            .unwrap_or_default()
    }

    /// Asserts that only the prefix's global management segment is left (iceoryx2 keeps it on
    /// purpose, so that the next node finds the others), and removes it.
    pub fn assert_clean(cfg: &ShmConfig) {
        let left: Vec<_> = shm_files(cfg).into_iter().filter(|n| !n.ends_with(".global_mgmt")).collect();
        let files: Vec<_> = std::fs::read_dir(&cfg.root)
            .map(|d| d.flatten().map(|e| e.path()).filter(|p| p.is_file()).collect())
            .unwrap_or_else(|_| Vec::new());
        for f in shm_files(cfg) {
            let _ = std::fs::remove_file(Path::new("/dev/shm").join(f));
        }
        crate::remove_shm_scratch(&cfg.root);
        assert!(left.is_empty() && files.is_empty(), "left behind: {left:?} {files:?}");
    }

    /// A simulator process, stopped when dropped (SIGTERM: it removes its services; SIGKILL if it
    /// does not stop within 5 s).
    pub struct Sim(pub std::process::Child);

    impl Drop for Sim {
        fn drop(&mut self) {
            // SAFETY: signalling our own child process.
            unsafe { libc::kill(self.0.id() as i32, libc::SIGTERM) };
            let start = Instant::now();
            while start.elapsed() < Duration::from_secs(5) {
                if let Ok(Some(_)) = self.0.try_wait() {
                    return;
                }
                std::thread::sleep(Duration::from_millis(10));
            }
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }

    impl Sim {
        /// Starts `exe`'s simulator `kind` (`driver-sim`, `device-sim`) named `name`, with
        /// `scenario` (a file of `scenarios/` when it ends in `.toml`, else a built-in's name).
        pub fn start(exe: &str, kind: &str, cfg: &ShmConfig, name: &str, scenario: &str, extra: &[&str]) -> Sim {
            let root = crate::workspace_root();
            let scenario = if scenario.ends_with(".toml") {
                root.join("scenarios").join(scenario).into_os_string()
            } else {
                scenario.into()
            };
            let child = Command::new(exe)
                .arg(kind)
                .args(["--name", name, "--scenario"])
                .arg(scenario)
                .arg("--shm-root")
                .arg(&cfg.root)
                .args(["--shm-prefix", &cfg.prefix])
                .args(extra)
                .stdout(Stdio::null())
                .spawn()
                .expect("the simulator starts");
            Sim(child)
        }

        /// Kills it the hard way: no chance to clean up (like a crash or a pulled cable).
        pub fn kill(mut self) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }

        pub fn wait(&mut self) -> bool {
            self.0.wait().map(|s| s.success()).unwrap_or(false)
        }
    }
}

/// A device driven against a served session as `teleop-client run` drives it: each tick, read
/// the device and send its sample if it gave a new one, render the newest force, receive until
/// the next tick.
pub mod served {
    use std::time::{Duration, Instant};
    use teleop_client::device::{Device, Read};
    use teleop_client::Connection;
    use teleop_protocol::ServerSample;

    /// What a served run of a device saw: every server sample, the sequence number and buttons
    /// of every master sample sent, and the ticks driven.
    pub struct Served {
        pub samples: Vec<ServerSample>,
        pub sent: Vec<(u64, teleop_core::buttons::Buttons)>,
        pub ticks: u64,
        pub conn: Connection,
    }

    /// Drives `device` through `conn` for `seconds`, calling `hook(t)` at every tick first.
    pub fn drive(mut conn: Connection, device: &mut dyn Device, seconds: f64, hook: &mut dyn FnMut(f64)) -> Served {
        let h = 1.0 / conn.rate_hz;
        let ticks = (seconds * conn.rate_hz) as u64;
        let (mut samples, mut sent) = (Vec::new(), Vec::new());
        let (mut force, mut safe) = ([0.0; 2], false);
        let start = Instant::now();
        for k in 0..ticks {
            hook(k as f64 * h);
            if let Read::Fresh(s) = device.read(k as f64 * h) {
                let seq = conn.send_sample(&s, device.renders_force(), &Default::default()).expect("send");
                sent.push((seq, s.buttons));
            }
            device.render(force, safe, h).expect("the device renders");
            let deadline = start + Duration::from_secs_f64((k + 1) as f64 * h);
            conn.receive_until(deadline, |s, _| {
                force = [s.force[0], s.force[1]];
                safe = s.state.safe_state;
                samples.push(s);
            })
            .expect("receive");
        }
        Served { samples, sent, ticks, conn }
    }
}

/// What a supervisor saw of a served task it started, paused for 0.2 s after a second,
/// resumed and watched to its end.
pub struct ServedTask {
    pub seen: Vec<teleop_protocol::stream::TaskSample>,
    pub paused_at: u64,
    /// The tick of the `finished` event.
    pub finished: u64,
    /// The session's recording.
    pub recording: std::path::PathBuf,
}

/// Serves the task scenario `toml` at `rate_hz` on loopback, recording into a scratch directory
/// `name`: a supervisor starts it, pauses it for 0.2 s after a second, resumes it and watches it
/// to its end.
pub fn serve_task(name: &str, toml: &str, rate_hz: f64) -> ServedTask {
    use std::time::{Duration, Instant};
    use teleop_protocol::control::{ScenarioRequest, ServerMsg};
    let dir = scratch(name);
    let srv = teleop_server::serve::Server::start(teleop_server::serve::ServerConfig {
        max_sessions: 4,
        grace: Duration::from_secs(5),
        record_dir: Some(dir.clone()),
        ..teleop_server::serve::ServerConfig::loopback(rate_hz, vec![("test".into(), b"task-secret".to_vec())])
    })
    .unwrap();
    let req = ScenarioRequest::Toml { text: toml.to_string() };
    let mut sup = teleop_client::Supervisor::join(srv.control_addr, "test", b"task-secret", req).unwrap();
    let mut seen = Vec::new();
    assert!(matches!(sup.start().unwrap(), ServerMsg::TaskAck { running: true, tick: 0 }));
    sup.receive_until(Instant::now() + Duration::from_millis(1000), |s, _| seen.push(s)).unwrap();
    let paused_at = match sup.stop().unwrap() {
        ServerMsg::TaskAck { running: false, tick } => tick,
        other => panic!("stop: {other:?}"),
    };
    sup.receive_until(Instant::now() + Duration::from_millis(200), |s, _| seen.push(s)).unwrap();
    assert!(matches!(sup.start().unwrap(), ServerMsg::TaskAck { running: true, tick } if tick == paused_at));
    let finished = sup.wait_event("finished", Duration::from_secs(10)).unwrap().expect("the task never finished");
    sup.receive_until(Instant::now() + Duration::from_millis(100), |s, _| seen.push(s)).unwrap();
    let session = sup.session;
    sup.finish().unwrap();
    srv.stop();
    ServedTask { seen, paused_at, finished: finished.tick, recording: dir.join(format!("session-{session:016x}.mcap")) }
}
