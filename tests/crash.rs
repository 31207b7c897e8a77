//! Recordings survive `kill -9` up to their last 100 ms, and `recover` makes them whole.
//!
//! A recording server runs as a process of its own (`teleop-record-server`: the server
//! `teleop-server serve --record` runs); a simulated master streams a session to it over
//! loopback and the test kills the server with SIGKILL mid-session. The official Python reader,
//! called as a user calls it (`tests/py/check_crash.py`), must then read the file as it is, up to
//! within 100 ms of the last tick the server sent; and `record::recover` (what `teleop-server
//! recover` runs) must write a file with a summary whose counts agree with its messages.
//!
//! "Within 100 ms" is counted in ticks: the last tick the client received from the server
//! (including what was still in its socket when the server died: the server had sent it) less
//! the last tick in the file, at 1 kHz. Ticks are matched across by the slave's position, which
//! both carry bit for bit (the stream's sequence numbers start at the client's first datagram,
//! the recording's tick indices at the session's start).

use nalgebra::Vector2;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Seek, Write};
use std::net::SocketAddr;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};
use teleop_client::{Connection, SimMaster};
use teleop_core::sim::{scenario, Scenario, Tick};
use teleop_plants::StepConfig;
use teleop_protocol::control::ScenarioRequest;
use teleop_server::crtk::CrtkMessages;
use teleop_server::record::recover::recover_file;
use teleop_server::record::{self, checkpoint, msg, Recorded, Recorder};
use teleop_tests as support;

const ID: &str = "crash";
const SECRET: &str = "crash-test-secret";
/// The servers' rate: a tick is a millisecond.
const RATE_HZ: f64 = 1000.0;
/// What a kill may cost a recording (ticks at `RATE_HZ`).
const BUDGET_TICKS: i64 = 100;

/// Counts the allocations of the thread that asks (see `counted`).
struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.try_with(Cell::get).unwrap_or(false) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.try_with(Cell::get).unwrap_or(false) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// `f`'s seconds and the allocations (and reallocations) it made on this thread, through the
/// Rust allocator (liblz4's own `malloc`s are not seen).
fn counted(f: &mut dyn FnMut()) -> (f64, u64) {
    ALLOCATIONS.store(0, Ordering::SeqCst);
    COUNTING.with(|c| c.set(true));
    let start = Instant::now();
    f();
    let s = start.elapsed().as_secs_f64();
    COUNTING.with(|c| c.set(false));
    (s, ALLOCATIONS.load(Ordering::SeqCst))
}

/// The recording server process, killed when dropped.
struct ServerProcess {
    child: Child,
    control: SocketAddr,
}

impl ServerProcess {
    fn start(dir: &Path) -> Self {
        let mut child = Command::new(env!("CARGO_BIN_EXE_teleop-record-server"))
            .arg(dir)
            .arg(format!("{ID}:{SECRET}"))
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .expect("the recording server starts");
        let mut line = String::new();
        BufReader::new(child.stdout.take().unwrap()).read_line(&mut line).unwrap();
        let control = line.trim().strip_prefix("control ").unwrap_or_else(|| panic!("server said {line:?}"));
        Self { control: control.parse().unwrap(), child }
    }

    /// SIGKILL: nothing of the server runs again.
    fn kill(&mut self) {
        self.child.kill().expect("SIGKILL");
        let status = self.child.wait().unwrap();
        assert!(!status.success(), "the server exited on its own: {status}");
    }
}

impl Drop for ServerProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The Python reader's report on `path` (`--summary`: it must have one).
fn python_check(path: &Path, summary: bool) -> serde_json::Value {
    let script = support::workspace_root().join("tests/py/check_crash.py");
    let mut cmd = Command::new(support::python());
    cmd.arg(&script).arg(path);
    if summary {
        cmd.arg("--summary");
    }
    let out = cmd.output().expect("run the Python checker");
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "check_crash.py failed ({}):\n{stderr}{stdout}", out.status);
    serde_json::from_str(stdout.trim()).unwrap_or_else(|e| panic!("the checker's report is not JSON ({e}): {stdout}"))
}

/// Streams the simulated master of `umif-assist` to the server for `seconds`, then kills the
/// server and takes what was still in the socket. Returns the session and every sample's
/// (slave position bits → sequence number), and the highest sequence number received.
fn stream_and_kill(server: &mut ServerProcess, seconds: f64) -> (u64, HashMap<(u64, u64), u64>, u64) {
    let sc = Scenario::from_toml(scenario::builtin("umif-assist").unwrap()).unwrap();
    let request = ScenarioRequest::Builtin { name: "umif-assist".into() };
    let mut conn = Connection::join(server.control, ID, SECRET.as_bytes(), request).expect("join");
    let q0 = Vector2::new(sc.master.q0_deg[0].to_radians(), sc.master.q0_deg[1].to_radians());
    let step = StepConfig { integrator: sc.run.integrator, coulomb: sc.run.coulomb };
    let mut master = SimMaster::new(sc.master.arm(), q0, sc.operator, step);
    let h = 1.0 / RATE_HZ;
    let (mut force, mut seen) = ([0.0; 2], HashMap::new());
    let mut last = 0;
    let mut take = |s: teleop_protocol::ServerSample| {
        seen.insert((s.slave_position[0].to_bits(), s.slave_position[1].to_bits()), s.seq);
        last = last.max(s.seq);
        [s.force[0], s.force[1]]
    };
    let start = Instant::now();
    for k in 0..(seconds * RATE_HZ) as u64 {
        let (x, xd, f) = master.sample();
        conn.send(x, xd, f).expect("send");
        let deadline = start + Duration::from_secs_f64((k + 1) as f64 * h);
        conn.receive_until(deadline, |s, _| force = take(s)).expect("receive");
        assert!(master.step(force, h), "the master plant diverged");
    }
    server.kill();
    // What the server sent before it died. A datagram that met the closed port may come back
    // as an error on the socket, after what was queued.
    let deadline = Instant::now() + Duration::from_millis(200);
    while Instant::now() < deadline {
        let _ = conn.receive_until(deadline, |s, _| {
            take(s);
        });
    }
    (conn.session, seen, last)
}

/// One run of the claim (see the module's documentation).
fn killed_mid_session(run: &mut u32) {
    *run += 1;
    let dir = support::scratch(&format!("crash-kill-{}-{run}", std::process::id()));
    let mut server = ServerProcess::start(&dir);
    let (session, seen, last_seq) = stream_and_kill(&mut server, 3.0);
    let file = dir.join(format!("session-{session:016x}.mcap"));
    let size = std::fs::metadata(&file).expect("the recording is there").len();

    // (a) The ordinary Python reader, on the file as the kill left it.
    let report = python_check(&file, false);
    assert!(report["summary"].is_null(), "a killed recording with a summary? {report}");
    let (first, last) = (report["first_tick"].as_i64().unwrap(), report["last_tick"].as_i64().unwrap());
    let ticks = report["ticks"].as_i64().unwrap();
    assert_eq!((first, ticks), (0, last + 1), "ticks are missing from the start");
    // The recording's tick index of a stream sequence number: k − seq, the same for every tick
    // both saw.
    let mut offsets: Vec<i64> = report["tail"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|t| {
            let seq = seen.get(&(t[1].as_u64().unwrap(), t[2].as_u64().unwrap()))?;
            Some(t[0].as_i64().unwrap() - *seq as i64)
        })
        .collect();
    let matched = offsets.len();
    offsets.dedup();
    assert!(matched > 0, "none of the file's last 300 ticks was received by the client");
    assert_eq!(offsets.len(), 1, "ticks and sequence numbers do not correspond one to one: {offsets:?}");
    let sent_last = last_seq as i64 + offsets[0];
    let lag = sent_last - last;
    println!(
        "killed after tick {sent_last}: the Python reader reads {} messages, ticks 0–{last} ({lag} ticks = {} ms \
         short of the last the server sent; {matched} of the file's last 300 ticks matched the client's), {} on the \
         CRTK view; {size} bytes",
        report["messages"],
        lag as f64 * 1e3 / RATE_HZ,
        report["topics"]["/teleop/master/measured_cp"],
    );
    assert!(lag <= BUDGET_TICKS, "the recording lost {lag} ticks to the kill (at most {BUDGET_TICKS})");

    // (b) Recovered, with a summary whose counts are the messages'.
    let out = dir.join("recovered.mcap");
    let rec = recover_file(&file, &out).expect("the recording recovers");
    println!("recovered: {rec}");
    assert_eq!(rec.dropped_bytes, 0, "{rec}");
    assert_eq!(rec.messages, report["messages"].as_u64().unwrap());
    let recovered = python_check(&out, true);
    let summary = &recovered["summary"];
    println!("the recovered file: {} messages in {} chunks", summary["messages"], summary["chunks"]);
    assert_eq!(recovered["topics"], report["topics"]);
    assert_eq!(summary["topics"], report["topics"]);
    assert_eq!(summary["messages"], report["messages"]);
    assert_eq!(recovered["last_tick"], report["last_tick"]);
    assert!(summary["chunks"].as_u64().unwrap() > 0);
    assert_eq!(recovered["metadata"], serde_json::json!(["clock", "scenario"]));
    let _ = std::fs::remove_dir_all(&dir);
}

/// A stall of a shared machine (the recorder thread or the client descheduled for tens of
/// milliseconds) cannot be told from a fault in one run: the claim must hold in one of three.
#[test]
fn a_killed_servers_recording_reads_to_its_last_100_ms_and_recovers_whole() {
    let _rt = support::real_time();
    let mut run = 0;
    support::in_up_to_runs(3, || killed_mid_session(&mut run));
}

/// The Python reader's report on `path`, or why it could not read it.
fn python_try(path: &Path) -> Result<serde_json::Value, String> {
    let script = support::workspace_root().join("tests/py/check_crash.py");
    let out = Command::new(support::python()).arg(&script).arg(path).output().expect("run the Python checker");
    match out.status.success() {
        true => Ok(serde_json::from_slice(&out.stdout).expect("a JSON report")),
        false => Err(String::from_utf8_lossy(&out.stderr).trim().to_string()),
    }
}

/// The ticks of a headless `umif-assist` run of `seconds` at 1 kHz.
fn headless_ticks(seconds: f64) -> (Scenario, Vec<Tick>) {
    let mut sc = Scenario::from_toml(scenario::builtin("umif-assist").unwrap()).unwrap();
    (sc.run.duration, sc.run.rate_hz) = (seconds, RATE_HZ);
    let mut ticks = Vec::new();
    let summary = teleop_core::sim::run(&sc, |t| ticks.push(*t), |_| {});
    assert!(summary.completed(), "{summary}");
    (sc, ticks)
}

/// The recording as `Recorder` wrote it before checkpoints (the mcap writer's defaults: 1 MiB
/// LZ4 chunks written into the file as they fill), or unchunked (`chunks: false`), with the
/// same channels and payloads: the baselines of the cost.
fn write_plain<W: Write + Seek>(out: W, chunks: bool, sc: &Scenario, ticks: &[Tick]) -> mcap::Writer<W> {
    let opts = mcap::WriteOptions::new().profile("ros2");
    let opts = if chunks { opts.compression(Some(mcap::Compression::Lz4)) } else { opts.use_chunks(false) };
    let mut w = opts.create(out).unwrap();
    let schema = w.add_schema(msg::SCHEMA_NAME, msg::SCHEMA_ENCODING, msg::SCHEMA_TEXT.as_bytes()).unwrap();
    let channel = w.add_channel(schema, record::TICK_TOPIC, msg::MESSAGE_ENCODING, &BTreeMap::new()).unwrap();
    let views: Vec<u16> = Tick::VIEWS
        .iter()
        .map(|t| {
            let name = format!("{}/msg/{}", t.package, t.type_name);
            let schema = w.add_schema(&name, msg::SCHEMA_ENCODING, t.definition.as_bytes()).unwrap();
            w.add_channel(schema, &record::view_topic(t), msg::MESSAGE_ENCODING, &BTreeMap::new()).unwrap()
        })
        .collect();
    let toml = sc.to_toml();
    let meta = |name: &str, key: &str, value: String| mcap::records::Metadata {
        name: name.into(),
        metadata: BTreeMap::from([(key.to_string(), value)]),
    };
    w.write_metadata(&meta(record::SCENARIO_METADATA, record::SCENARIO_KEY, toml)).unwrap();
    let every = sc.record.view_every(sc.run.rate_hz);
    let (mut buf, mut view_buf) = (Vec::new(), Vec::new());
    for (i, t) in ticks.iter().enumerate() {
        t.encode(&mut buf);
        let ns = t.stamp_ns();
        let header = |channel_id, sequence| mcap::records::MessageHeader {
            channel_id,
            sequence,
            log_time: ns,
            publish_time: ns,
        };
        w.write_to_known_channel(&header(channel, t.k as u32), &buf).unwrap();
        if t.k % every == 0 {
            // As the recorder built them before checkpoints: new messages every view tick.
            CrtkMessages::of(t, 0).encode_each(&mut view_buf, |v, payload| {
                w.write_to_known_channel(&header(views[v], i as u32), payload).unwrap();
            });
        }
    }
    w
}

/// A recording written through `Recorder` as a served session's recorder thread writes it at
/// 1 kHz (a checkpoint every 50 ticks: 50 ms) and then left as `kill -9` leaves it reads, in
/// Python, to its last checkpoint; what that costs beside the layout before checkpoints and
/// beside an unchunked one (the other crash-safe layout: every message a record of the file,
/// uncompressed), in file size and in write throughput, is printed; the size is claimed within
/// 10 % of the old layout's.
#[test]
fn a_recording_left_as_a_kill_leaves_it_reads_to_its_last_checkpoint_at_little_cost() {
    let _cpu = support::cpu_bound();
    let dir = support::scratch(&format!("crash-checkpoint-{}", std::process::id()));
    let (mut sc, ticks) = headless_ticks(5.0);
    // The layouts compared carry the same messages: the old writer below has no scene.
    sc.record.scene_hz = 0.0;
    let n = ticks.len();
    assert_eq!(n, 5000);
    let every = (checkpoint::CHECKPOINT_EVERY.as_secs_f64() * RATE_HZ) as usize;

    // Killed: the ticks after the last checkpoint are lost, none before it.
    let killed = dir.join("killed.mcap");
    let mut rec = Recorder::create(&killed, &sc).unwrap();
    let kept = n - n % every - every;
    for t in &ticks[..kept + every / 2] {
        rec.write(t).unwrap();
        if (t.k as usize + 1) % every == 0 {
            rec.checkpoint().unwrap();
        }
    }
    let checkpoints = rec.checkpoints();
    std::mem::forget(rec);
    let report = python_try(&killed).unwrap_or_else(|e| panic!("the killed recording does not read: {e}"));
    println!(
        "killed after {} ticks, {} checkpoints: the Python reader reads {} ticks ({} messages), the last {}",
        kept + every / 2,
        checkpoints,
        report["ticks"],
        report["messages"],
        report["last_tick"]
    );
    assert_eq!(report["ticks"], kept);
    assert_eq!(report["last_tick"], kept - 1);
    assert_eq!(report["topics"]["/teleop/coordination"], kept.div_ceil(sc.record.view_every(RATE_HZ) as usize));
    assert!(report["summary"].is_null());
    assert_eq!(report["metadata"], serde_json::json!(["clock", "scenario"]));
    // And this project's readers (plot's), as they read any recording.
    let ours = record::read(&killed).unwrap();
    assert_eq!((ours.ticks.len(), ours.ticks[kept - 1].k), (kept, kept as u64 - 1));
    assert!(record::has_topic(&killed, record::TICK_TOPIC) && !record::has_topic(&killed, record::grasp::TOPIC));

    // The same, the old way: what the reader makes of it.
    let old_killed = dir.join("old-killed.mcap");
    let w = write_plain(BufWriter::new(File::create(&old_killed).unwrap()), true, &sc, &ticks[..kept + every / 2]);
    std::mem::forget(w);
    let old = python_try(&old_killed);
    println!("the same ticks written the old way and killed: the Python reader: {old:?}");
    if let Ok(r) = &old {
        assert!(r["ticks"].as_u64().unwrap_or(0) < kept as u64, "{r}");
    }

    // Whole files, for their size, the write throughput and the allocations.
    let safe = dir.join("checkpointed.mcap");
    let mut safe_checkpoints = 0;
    let (safe_s, safe_allocs) = counted(&mut || {
        let mut rec = Recorder::create(&safe, &sc).unwrap();
        for t in &ticks {
            rec.write(t).unwrap();
            if (t.k as usize + 1) % every == 0 {
                rec.checkpoint().unwrap();
            }
        }
        safe_checkpoints = rec.checkpoints();
        rec.finish(&serde_json::json!({"ticks": n})).unwrap();
    });
    let (mut sizes, mut plain_s, mut plain_allocs) = (Vec::new(), Vec::new(), Vec::new());
    for chunks in [true, false] {
        let path = dir.join(if chunks { "old.mcap" } else { "unchunked.mcap" });
        let (s, a) = counted(&mut || {
            let mut w = write_plain(BufWriter::new(File::create(&path).unwrap()), chunks, &sc, &ticks);
            w.finish().unwrap();
        });
        plain_s.push(s);
        plain_allocs.push(a);
        sizes.push(std::fs::metadata(&path).unwrap().len());
    }
    let safe_size = std::fs::metadata(&safe).unwrap().len();
    let per_tick = |b: u64| b as f64 / n as f64;
    let rate = |s: f64| n as f64 / s / 1e3;
    println!(
        "{n} ticks at 1 kHz: checkpointed every {every} ticks {safe_size} B ({:.0} B/tick, {:.3}× the old layout), \
         old layout (1 MiB chunks) {} B ({:.0} B/tick), unchunked {} B ({:.0} B/tick, {:.3}×); write throughput \
         {:.0} / {:.0} / {:.0} k ticks/s",
        per_tick(safe_size),
        safe_size as f64 / sizes[0] as f64,
        sizes[0],
        per_tick(sizes[0]),
        sizes[1],
        per_tick(sizes[1]),
        sizes[1] as f64 / sizes[0] as f64,
        rate(safe_s),
        rate(plain_s[0]),
        rate(plain_s[1]),
    );
    let per = |a: u64| a as f64 / n as f64;
    println!(
        "allocations on the writing thread: checkpointed {safe_allocs} ({:.2}/tick, {safe_checkpoints} checkpoints), \
         old layout {} ({:.2}/tick), unchunked {} ({:.2}/tick)",
        per(safe_allocs),
        plain_allocs[0],
        per(plain_allocs[0]),
        plain_allocs[1],
        per(plain_allocs[1]),
    );
    assert!(safe_size as f64 <= 1.10 * sizes[0] as f64, "checkpoints cost {safe_size} B against {} B", sizes[0]);
    // What a checkpoint allocates (a chunk's lz4 encoder, message indexes and chunk index) is
    // paid for by the view's messages, now rewritten in place: no more per tick than before.
    assert!(safe_allocs <= plain_allocs[0], "{safe_allocs} allocations against {} before", plain_allocs[0]);
    let whole = python_try(&safe).unwrap();
    assert_eq!(whole["ticks"], n);
    assert!(!whole["summary"].is_null());
    let _ = std::fs::remove_dir_all(&dir);
}
