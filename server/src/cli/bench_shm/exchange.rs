//! Measuring the local path: round trips between two processes on shared memory — bare
//! iceoryx2 publish–subscribe and blackboard ping-pongs as the baselines, the servo side's own
//! driver ports (validated arm-state and command messages), and the same exchange over
//! loopback UDP — every one busy-polled on both sides, so that the transports are compared and
//! not the schedulers' wake-ups. `teleop-server bench-shm` runs them; the peer is the same
//! binary (`bench-shm-peer`).

use anyhow::{anyhow, bail, Context, Result};
use iceoryx2::prelude::*;
use std::time::{Duration, Instant};
use teleop_core::metrics::Histogram;
use teleop_protocol::shm::{ArmStateMsg, JointCommandMsg};
use teleop_server::shm::{DriverEnd, DriverPort, Ipc, ShmConfig};

/// Which exchange.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Exchange {
    /// iceoryx2 publish–subscribe, a u64 each way.
    PubSub,
    /// iceoryx2 blackboards, a u64 each way.
    Blackboard,
    /// The servo side's driver ports: a joint command out, an arm state echoing it back.
    Driver,
    /// The same two messages over loopback UDP.
    Udp,
}

/// The sequence number that tells the peer to stop.
const STOP: u64 = u64::MAX;
/// No exchange waits longer than this for its echo.
const PATIENCE: Duration = Duration::from_secs(5);

fn name(s: &str) -> Result<ServiceName> {
    ServiceName::new(s).map_err(|e| anyhow!("{s}: {e:?}"))
}

fn pubsub(
    node: &Node<Ipc>,
    s: &str,
) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, u64, ()>> {
    node.service_builder(&name(s)?)
        .publish_subscribe::<u64>()
        .open_or_create()
        .map_err(|e| anyhow!("cannot open {s}: {e:?}"))
}

type Board = iceoryx2::service::port_factory::blackboard::PortFactory<Ipc, u64>;

fn board_create(node: &Node<Ipc>, s: &str) -> Result<Board> {
    node.service_builder(&name(s)?)
        .blackboard_creator::<u64>()
        .add::<u64>(0, 0)
        .create()
        .map_err(|e| anyhow!("cannot create {s}: {e:?}"))
}

fn board_open(node: &Node<Ipc>, s: &str) -> Result<Board> {
    let start = Instant::now();
    loop {
        match node.service_builder(&name(s)?).blackboard_opener::<u64>().open() {
            Ok(b) => return Ok(b),
            Err(_) if start.elapsed() < PATIENCE => std::thread::sleep(Duration::from_millis(5)),
            Err(e) => bail!("cannot open {s}: {e:?}"),
        }
    }
}

fn spin_until<T>(mut f: impl FnMut() -> Result<Option<T>>) -> Result<T> {
    let start = Instant::now();
    loop {
        if let Some(v) = f()? {
            return Ok(v);
        }
        if start.elapsed() > PATIENCE {
            bail!("no echo within {PATIENCE:?}");
        }
        std::hint::spin_loop();
    }
}

/// The echoing side, until it is told to stop (or nothing comes for `PATIENCE`).
pub fn peer(kind: Exchange, cfg: &ShmConfig, udp_port: Option<u16>) -> Result<()> {
    let node = cfg.node("teleop-bench-peer")?;
    match kind {
        Exchange::PubSub => {
            let tx = pubsub(&node, "teleop/bench/pong")?.publisher_builder().create().map_err(|e| anyhow!("{e:?}"))?;
            let rx = pubsub(&node, "teleop/bench/ping")?.subscriber_builder().create().map_err(|e| anyhow!("{e:?}"))?;
            println!("ready");
            loop {
                let v = spin_until(|| Ok(rx.receive().map_err(|e| anyhow!("{e:?}"))?.map(|s| *s.payload())))?;
                tx.send_copy(v).map_err(|e| anyhow!("{e:?}"))?;
                if v == STOP {
                    return Ok(());
                }
            }
        }
        Exchange::Blackboard => {
            let pong = board_create(&node, "teleop/bench/bb-pong")?;
            println!("ready");
            let ping = board_open(&node, "teleop/bench/bb-ping")?;
            let w = pong.writer_builder().create().map_err(|e| anyhow!("{e:?}"))?;
            let out = w.entry::<u64>(&0).map_err(|e| anyhow!("{e:?}"))?;
            let r = ping.reader_builder().create().map_err(|e| anyhow!("{e:?}"))?;
            let inp = r.entry::<u64>(&0).map_err(|e| anyhow!("{e:?}"))?;
            let mut last = 0;
            loop {
                let v = spin_until(|| Ok(Some(*inp.get()).filter(|v| *v != last)))?;
                last = v;
                out.update_with_copy(v);
                if v == STOP {
                    return Ok(());
                }
            }
        }
        Exchange::Driver => {
            let mut end = DriverEnd::create(cfg, "bench").map_err(|e| anyhow!("{e}"))?;
            println!("ready");
            let mut seq = 0;
            loop {
                let c = spin_until(|| Ok(end.command.read()))?;
                seq += 1;
                let mut m = ArmStateMsg::at(seq, 0, &[0.1, 0.2]);
                m.echo_seq = c.seq;
                end.state.write(m);
                if c.seq == STOP {
                    // Let the other side read the last echo before the services go.
                    std::thread::sleep(Duration::from_millis(100));
                    return Ok(());
                }
            }
        }
        Exchange::Udp => {
            let port = udp_port.context("the UDP peer needs --udp-port")?;
            let sock = std::net::UdpSocket::bind("127.0.0.1:0")?;
            sock.connect(("127.0.0.1", port))?;
            sock.set_nonblocking(true)?;
            sock.send(&[0u8; 8])?; // hello: tells the other side our address
            println!("ready");
            let (mut buf, reply) = ([0u8; 256], [0u8; std::mem::size_of::<ArmStateMsg>()]);
            let mut reply = reply;
            loop {
                let n = spin_until(|| match sock.recv(&mut buf) {
                    Ok(n) => Ok(Some(n)),
                    Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => Ok(None),
                    Err(e) => Err(e.into()),
                })?;
                if n < 8 {
                    continue;
                }
                reply[..8].copy_from_slice(&buf[..8]);
                sock.send(&reply)?;
                if buf[..8] == STOP.to_le_bytes() {
                    return Ok(());
                }
            }
        }
    }
}

/// The pinging side: `n` round trips after `warmup`, each timed (ns).
pub fn ping(
    kind: Exchange,
    cfg: &ShmConfig,
    n: u64,
    warmup: u64,
    udp: Option<&std::net::UdpSocket>,
) -> Result<Histogram> {
    let node = cfg.node("teleop-bench-ping")?;
    let mut h = Histogram::new();
    let mut time = |k: u64, rt: &mut dyn FnMut(u64) -> Result<()>| -> Result<()> {
        let t0 = Instant::now();
        rt(k)?;
        if k > warmup && k != STOP {
            h.record(t0.elapsed().as_nanos() as u64);
        }
        Ok(())
    };
    let ks = (1..=n + warmup).chain(std::iter::once(STOP));
    match kind {
        Exchange::PubSub => {
            let tx = pubsub(&node, "teleop/bench/ping")?.publisher_builder().create().map_err(|e| anyhow!("{e:?}"))?;
            let rx = pubsub(&node, "teleop/bench/pong")?.subscriber_builder().create().map_err(|e| anyhow!("{e:?}"))?;
            // The first messages may go before the peer's subscriber is connected: resend.
            spin_until(|| {
                tx.send_copy(0).map_err(|e| anyhow!("{e:?}"))?;
                std::thread::sleep(Duration::from_millis(1));
                Ok(rx.receive().map_err(|e| anyhow!("{e:?}"))?.map(|_| ()))
            })?;
            while rx.receive().map_err(|e| anyhow!("{e:?}"))?.is_some() {}
            for k in ks {
                time(k, &mut |k| {
                    tx.send_copy(k).map_err(|e| anyhow!("{e:?}"))?;
                    spin_until(|| {
                        Ok(rx.receive().map_err(|e| anyhow!("{e:?}"))?.filter(|s| *s.payload() == k).map(|_| ()))
                    })
                })?;
            }
        }
        Exchange::Blackboard => {
            let ping = board_create(&node, "teleop/bench/bb-ping")?;
            let pong = board_open(&node, "teleop/bench/bb-pong")?;
            let w = ping.writer_builder().create().map_err(|e| anyhow!("{e:?}"))?;
            let out = w.entry::<u64>(&0).map_err(|e| anyhow!("{e:?}"))?;
            let r = pong.reader_builder().create().map_err(|e| anyhow!("{e:?}"))?;
            let inp = r.entry::<u64>(&0).map_err(|e| anyhow!("{e:?}"))?;
            for k in ks {
                time(k, &mut |k| {
                    out.update_with_copy(k);
                    spin_until(|| Ok((*inp.get() == k).then_some(())))
                })?;
            }
        }
        Exchange::Driver => {
            let start = Instant::now();
            let mut port = loop {
                if let Some(p) = DriverPort::open(&node, "bench")? {
                    break p;
                }
                if start.elapsed() > PATIENCE {
                    bail!("the bench driver never came up");
                }
                std::thread::sleep(Duration::from_millis(5));
            };
            for k in ks {
                time(k, &mut |k| {
                    let mut c = JointCommandMsg { seq: k, stamp_ns: 0, echo_seq: 0, joints: 2, safe: 0, tau: [0.0; 7] };
                    c.tau[0] = 1.0;
                    port.command.write(c);
                    spin_until(|| Ok(port.state.read().filter(|m| m.echo_seq == k).map(|_| ())))
                })?;
            }
        }
        Exchange::Udp => {
            let sock = udp.context("the UDP ping needs its socket")?;
            sock.set_nonblocking(true)?;
            let mut buf = [0u8; 256];
            let mut cmd = [0u8; std::mem::size_of::<JointCommandMsg>()];
            for k in ks {
                time(k, &mut |k| {
                    cmd[..8].copy_from_slice(&k.to_le_bytes());
                    sock.send(&cmd)?;
                    spin_until(|| match sock.recv(&mut buf) {
                        Ok(n) if n >= 8 && buf[..8] == k.to_le_bytes() => Ok(Some(())),
                        Ok(_) => Ok(None),
                        Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => Ok(None),
                        Err(e) => Err(e.into()),
                    })
                })?;
            }
        }
    }
    Ok(h)
}
