//! Latency of a session's state from the servo loop to its readers on this host, in one run:
//! the project's UDP path (the server sample a remote master receives) beside the ROS 2 path
//! (the session's `coordination` topic, published through the bridge at every tick, received by
//! a DDS subscriber). Both start at the same servo tick: `teleop_msgs/Coordination` carries the
//! tick's CLOCK_MONOTONIC stamp (`servo_stamp_ns`), and a UDP sample is matched to its tick by
//! its passivity integral, bit for bit (a running integral: no two ticks share it).
//!
//!     cargo run --release -p teleop-benches --bin ros2-latency -- [SECONDS] [DOMAIN]
//!
//! Readers: the remote master's client (blocking UDP receive, in this process), a RustDDS
//! subscriber (ros2-client, blocking on its async take, in this process), and, when the test
//! venv is set up, Python `cyclonedds` in a process of its own (`tests/py/ros2_latency.py`,
//! blocking in a WaitSet). Prints a Markdown table for BENCHMARKS.md.

use futures::StreamExt;
use std::collections::HashMap;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use teleop_client::{Connection, SimMaster};
use teleop_core::metrics::Histogram;
use teleop_protocol::control::ScenarioRequest;
use teleop_server::ros2::msgs::{Coordination, RosMessage};
use teleop_server::ros2::Ros2Config;
use teleop_server::serve::clock::now_ns;
use teleop_server::serve::{Server, ServerConfig};

const SECRET: &[u8] = b"bench-secret";

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let seconds: f64 = args.get(1).map_or(Ok(20.0), |s| s.parse())?;
    let domain: u16 = args.get(2).map_or(Ok(77), |s| s.parse())?;
    let rate = 1000.0;
    let ros2 = Ros2Config { domain_id: domain, rate_hz: rate, namespace: "/teleop_bench".into(), ..Default::default() };
    let srv = Server::start(ServerConfig {
        ros2: Some(ros2.clone()),
        ..ServerConfig::loopback(rate, vec![("bench".into(), SECRET.to_vec())])
    })?;
    let sc = teleop_server::scenarios::load("umif-assist", &[])?;
    let mut conn =
        Connection::join(srv.control_addr, "bench", SECRET, ScenarioRequest::Builtin { name: "umif-assist".into() })
            .map_err(|e| anyhow::anyhow!("join: {e}"))?;
    let ns = ros2.session_namespace(conn.session);

    // The DDS readers first: they are listening before the master drives.
    let rust_dds: Arc<Mutex<Vec<(u64, u64, u64)>>> = Arc::default();
    {
        let (out, ns) = (rust_dds.clone(), ns.clone());
        std::thread::spawn(move || {
            if let Err(e) = rustdds_reader(domain, &ns, &out) {
                eprintln!("the RustDDS reader failed: {e:#}");
            }
        });
    }
    let python = std::process::Command::new(python())
        .arg(root().join("tests/py/ros2_latency.py"))
        .args([domain.to_string(), ns.clone(), format!("{}", seconds + 2.0)])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::inherit())
        .spawn()
        .ok();

    // The remote master: a sample per tick, every server sample stamped on arrival.
    let q0 = nalgebra::Vector2::new(sc.master.q0_deg[0].to_radians(), sc.master.q0_deg[1].to_radians());
    let mut master = SimMaster::new(sc.master.arm(), q0, sc.operator, sc.run.step_config());
    let mut udp: Vec<(u64, u64)> = Vec::with_capacity((seconds * rate) as usize + 100);
    let h = 1.0 / rate;
    let start = Instant::now();
    let mut force = [0.0; 2];
    for k in 0..((seconds + 2.0) * rate) as u64 {
        let (x, xd, f) = master.sample();
        conn.send(x, xd, f)?;
        anyhow::ensure!(master.step(force, h), "the simulated master diverged");
        let deadline = start + Duration::from_secs_f64((k + 1) as f64 * h);
        conn.receive_until(deadline, |s, _| {
            udp.push((s.passivity.to_bits(), now_ns()));
            force = [s.force[0], s.force[1]];
        })?;
    }
    conn.finish().map_err(|e| anyhow::anyhow!("leave: {e}"))?;
    std::thread::sleep(Duration::from_millis(200));
    let stats = srv.ros2_stats().expect("the bridge");
    srv.stop();
    let py: Vec<(u64, u64, u64)> = python
        .and_then(|p| p.wait_with_output().ok())
        .filter(|o| o.status.success())
        .and_then(|o| serde_json::from_slice::<Vec<(u64, u64, u64)>>(&o.stdout).ok())
        .unwrap_or_default();

    // The servo stamp of each tick, from every DDS sample heard; the last `seconds` of the run.
    let rd = rust_dds.lock().unwrap();
    // A passivity value seen with two servo stamps cannot match a UDP sample: left out, counted.
    let mut stamp: HashMap<u64, Option<u64>> = HashMap::new();
    for &(p, s, _) in rd.iter().chain(py.iter()) {
        let e = stamp.entry(p).or_insert(Some(s));
        if *e != Some(s) {
            *e = None;
        }
    }
    let ambiguous = stamp.values().filter(|s| s.is_none()).count();
    let stamp: HashMap<u64, u64> = stamp.into_iter().filter_map(|(p, s)| s.map(|s| (p, s))).collect();
    let last = rd.iter().map(|r| r.1).max().unwrap_or(0);
    let window_start = last.saturating_sub((seconds * 1e9) as u64);
    // A reading before its tick would be a clock error: counted, not recorded as 0.
    let mut before_tick = 0u64;
    let mut lat = |samples: &mut dyn Iterator<Item = (u64, u64)>| {
        let mut hist = Histogram::new();
        let mut n = 0u64;
        for (servo, recv) in samples {
            if servo < window_start {
                continue;
            }
            match recv.checked_sub(servo) {
                Some(d) => {
                    hist.record(d);
                    n += 1;
                }
                None => before_tick += 1,
            }
        }
        (hist, n)
    };
    let (udp_h, udp_n) = lat(&mut udp.iter().filter_map(|&(p, recv)| stamp.get(&p).map(|&s| (s, recv))));
    let (rd_h, rd_n) = lat(&mut rd.iter().map(|&(_, s, r)| (s, r)));
    let (py_h, py_n) = lat(&mut py.iter().map(|&(_, s, r)| (s, r)));
    println!(
        "{} s at {rate} Hz, one umif-assist session, every tick published (bridge: {} published, {} dropped, {} failed)",
        seconds,
        stats.published.load(Ordering::Relaxed),
        stats.dropped.load(Ordering::Relaxed),
        stats.failed.load(Ordering::Relaxed)
    );
    println!(
        "ticks with an ambiguous passivity value (left out): {ambiguous}; readings before their tick: {before_tick}"
    );
    println!();
    println!("| servo tick → reader | samples | p50 | p90 | p99 | p99.9 | max (µs) | p50 ÷ UDP p50 |");
    println!("|---|---:|---:|---:|---:|---:|---:|---:|");
    let us = |h: &Histogram, q: f64| h.quantile(q) as f64 / 1e3;
    let base = us(&udp_h, 0.5);
    for (name, h, n) in [
        ("UDP: the remote master's server sample (baseline: the project's path)", &udp_h, udp_n),
        ("DDS: `coordination`, RustDDS subscriber (ros2-client, this process)", &rd_h, rd_n),
        ("DDS: `coordination`, Cyclone DDS subscriber (Python cyclonedds, own process)", &py_h, py_n),
    ] {
        if n == 0 {
            println!("| {name} | 0 | — | — | — | — | — | — |");
            continue;
        }
        println!(
            "| {name} | {n} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.2} |",
            us(h, 0.5),
            us(h, 0.9),
            us(h, 0.99),
            us(h, 0.999),
            h.max() as f64 / 1e3,
            us(h, 0.5) / base
        );
    }
    Ok(())
}

/// Every `coordination` sample of the session, as (passivity bits, servo stamp, arrival).
fn rustdds_reader(domain: u16, ns: &str, out: &Mutex<Vec<(u64, u64, u64)>>) -> anyhow::Result<()> {
    use ros2_client::{Context, ContextOptions, MessageTypeName, Name, NodeName, NodeOptions, QosProfile};
    let ctx = Context::with_options(ContextOptions::new().domain_id(domain))
        .map_err(|e| anyhow::anyhow!("DDS domain {domain}: {e:?}"))?;
    let mut node = ctx
        .new_node(NodeName::new("/teleop_bench", "latency_reader").expect("a node name"), NodeOptions::new())
        .map_err(|e| anyhow::anyhow!("node: {e:?}"))?;
    let qos = QosProfile::subscription_default().history(ros2_client::qos::History::KeepLast { depth: 64 });
    let name = Name::new(ns, "coordination").map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let topic = node
        .create_topic(&name, MessageTypeName::new(Coordination::PACKAGE, Coordination::NAME), &qos)
        .map_err(|e| anyhow::anyhow!("topic: {e:?}"))?;
    let sub = node.create_subscription::<Coordination>(&topic, Some(qos)).map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let mut stream = Box::pin(sub.async_stream());
    // Blocks in the async take between samples; the process ends with it waiting.
    futures::executor::block_on(async {
        while let Some(r) = stream.next().await {
            if let Ok((c, _)) = r {
                let at = now_ns();
                out.lock().unwrap().push((c.passivity.to_bits(), c.servo_stamp_ns, at));
            }
        }
    });
    Ok(())
}

fn root() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("the workspace").to_path_buf()
}

fn python() -> std::path::PathBuf {
    let venv = root().join(".venv/bin/python");
    if venv.exists() {
        venv
    } else {
        "python3".into()
    }
}
