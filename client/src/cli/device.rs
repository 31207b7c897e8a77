//! `--device`: opens the operator's device for `run`.

use super::args::RunArgs;
use teleop_client::device::{Device, DeviceSpec, ShmDevice, SimDevice};
use teleop_client::Connection;
use teleop_core::remote::WatchdogConfig;
use teleop_core::sim::Scenario;

/// The device `--device` names, for the session `conn` joined with scenario `sc`.
pub fn open(args: &RunArgs, sc: &Scenario, conn: &Connection) -> anyhow::Result<Box<dyn Device>> {
    let timeout = WatchdogConfig::default_for(conn.rate_hz).timeout;
    match &args.device {
        DeviceSpec::Sim => Ok(Box::new(SimDevice::of(sc))),
        DeviceSpec::Shm { name } => {
            let d = ShmDevice::open(&args.shm.config(), name, sc.mapping, conn.rate_hz, timeout)?;
            if !d.attached() {
                eprintln!(
                    "device shm:{name} is not there yet (start it with `teleop-client device-sim --name {name}` or its \
                     adapter, under the same --shm-root and --shm-prefix); looking for it every {} ms",
                    teleop_client::device::RETRY_TICKS
                );
            }
            Ok(Box::new(d))
        }
        DeviceSpec::Gamepad => gamepad(sc),
        DeviceSpec::Ros2 { namespace } => ros2(args, sc, conn, namespace, timeout),
    }
}

#[cfg(feature = "gamepad")]
fn gamepad(sc: &Scenario) -> anyhow::Result<Box<dyn Device>> {
    use teleop_client::device::gamepad::{GilrsSource, DEFAULT_REACH};
    let source = GilrsSource::open()?;
    Ok(Box::new(teleop_client::device::GamepadDevice::new(source, sc, DEFAULT_REACH)))
}

#[cfg(not(feature = "gamepad"))]
fn gamepad(_: &Scenario) -> anyhow::Result<Box<dyn Device>> {
    anyhow::bail!(
        "--device gamepad: this teleop-client was built without gamepads; build it with \
         `cargo build --release -p teleop-client --features gamepad` (needs libudev: apt-get install libudev-dev pkg-config)"
    )
}

/// A CRTK device on ROS 2: the gateway runs in this process; its operator is present and
/// unclutched (CRTK carries no buttons).
#[cfg(feature = "ros2")]
fn ros2(args: &RunArgs, sc: &Scenario, conn: &Connection, ns: &str, timeout: u32) -> anyhow::Result<Box<dyn Device>> {
    let d = teleop_client::device::Ros2Device::open(args.ros2_domain, ns, sc.mapping, conn.rate_hz, timeout)?;
    // DDS discovery takes a moment: a device that is there is usually heard within it.
    let until = std::time::Instant::now() + std::time::Duration::from_millis(500);
    while !d.heard() && std::time::Instant::now() < until {
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    if !d.heard() {
        eprintln!(
            "device ros2:{ns}: no {ns}/measured_cp (geometry_msgs/PoseStamped) on DDS domain {} yet; waiting for it \
             (it takes {ns}/servo_cf; the domain is --ros2-domain)",
            args.ros2_domain
        );
    }
    Ok(Box::new(d))
}

#[cfg(not(feature = "ros2"))]
fn ros2(_: &RunArgs, _: &Scenario, _: &Connection, ns: &str, _: u32) -> anyhow::Result<Box<dyn Device>> {
    anyhow::bail!(
        "--device ros2:{ns}: this teleop-client was built without ROS 2; build it with its `ros2` feature (on by \
         default: `cargo build --release -p teleop-client`)"
    )
}
