//! `teleop-device-adapter`: a haptic device's adapter process, in the shape every real one
//! takes. Each tick, against absolute deadlines: read the vendor SDK, publish the handle on
//! the local path (`teleop/device/<name>/state`, a `DeviceStateMsg`), take the newest force
//! the reader (the client's `--device shm:NAME`, or the server's servo loop for a local
//! device) wants rendered (`…/force`, a `DeviceForceMsg`) and hand it to the SDK. With no
//! new force for `--watchdog-ms` it renders none: the device protects its operator by itself.

mod vendor;

use clap::Parser;
use std::time::{Duration, Instant};
use teleop_protocol::shm::{device_buttons, DeviceStateMsg};
use teleop_shm::sim::ShmArgs;
use teleop_shm::{monotonic_ns, DeviceEnd};
use vendor::{Demo, Vendor};

#[derive(Parser, Debug)]
#[command(version, about = "A haptic device's adapter: its handle on the local path, its force back")]
struct Args {
    /// The device's name, as the client's `--device shm:NAME` (or a scenario's master.device) gives it
    #[arg(long)]
    name: String,
    /// The adapter's tick rate (Hz): the SDK's servo rate, typically 1 kHz
    #[arg(long, default_value_t = 1000.0)]
    rate: f64,
    /// Run this long (s); default: until SIGINT/SIGTERM
    #[arg(long)]
    seconds: Option<f64>,
    /// Render no force when none came for this long (ms)
    #[arg(long, default_value_t = 30.0)]
    watchdog_ms: f64,
    /// The demo device: the master and operator of this scenario (file or built-in name), a
    /// handle starting this far off the plane (m)
    #[arg(long, default_value = "umif-assist")]
    demo_scenario: String,
    #[arg(long, default_value_t = 0.01, allow_negative_numbers = true)]
    demo_z0: f64,
    #[command(flatten)]
    shm: ShmArgs,
}

static STOP: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, std::sync::atomic::Ordering::Relaxed);
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    anyhow::ensure!(a.rate.is_finite() && (10.0..=100_000.0).contains(&a.rate), "--rate must be in [10, 100000] Hz");
    anyhow::ensure!(a.watchdog_ms.is_finite() && a.watchdog_ms > 0.0, "--watchdog-ms must be > 0");
    anyhow::ensure!(a.demo_z0.is_finite() && a.demo_z0.abs() <= 0.1, "--demo-z0 must be within ±0.1 m");
    let sc = teleop_core::catalog::load_teleop(&a.demo_scenario, &[], &|p| std::fs::read_to_string(p))?;
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
    }
    let mut end = DeviceEnd::create(&a.shm.config(), &a.name)
        .map_err(|e| anyhow::anyhow!("cannot create the device {}'s blackboards: {e}", a.name))?;
    // Replace with your SDK: open the device, enable forces.
    let master = teleop_plants::SimMaster::new(sc.master.arm(), sc.master.q0(), sc.operator, sc.run.step_config());
    let mut device = Demo::new(master, a.demo_z0);
    println!("device {} up: teleop/device/{}/{{state,force}} at {} Hz", a.name, a.name, a.rate);
    let h = 1.0 / a.rate;
    let watchdog = (a.watchdog_ms * 1e-3 * a.rate).ceil() as u64;
    let ticks = a.seconds.map_or(u64::MAX, |s| (s * a.rate) as u64);
    let (mut echo, mut last_force, mut force) = (0u64, None::<u64>, [0.0; 3]);
    let start = Instant::now();
    for k in 0..ticks {
        if STOP.load(std::sync::atomic::Ordering::Relaxed) {
            break;
        }
        if let Some(f) = end.force.read() {
            // Already validated: finite, within range, zeros past its dimension.
            force = [f.force[0], f.force[1], f.force[2]];
            (echo, last_force) = (f.seq, Some(k));
        }
        if last_force.is_none_or(|l| k - l > watchdog) {
            force = [0.0; 3];
        }
        device.set_force(force)?;
        let r = device.read()?;
        let pad = |v: [f64; 3]| [v[0], v[1], v[2], 0.0, 0.0, 0.0];
        end.state.write(DeviceStateMsg {
            seq: k + 1,
            stamp_ns: monotonic_ns(),
            echo_seq: echo,
            dim: 3,
            has_f_h: u32::from(r.hand_force.is_some()),
            buttons: (u32::from(r.clutch) * device_buttons::CLUTCH) | (u32::from(r.deadman) * device_buttons::DEADMAN),
            reserved: 0,
            x: pad(r.position),
            xd: pad(r.velocity),
            f_h: pad(r.hand_force.unwrap_or([0.0; 3])),
        });
        device.advance(h)?;
        let deadline = start + Duration::from_secs_f64((k + 1) as f64 * h);
        if let Some(wait) = deadline.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
    }
    // Replace with your SDK: zero the force, close the device.
    device.set_force([0.0; 3])?;
    Ok(())
}
