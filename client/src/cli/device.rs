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
        DeviceSpec::Ros2 { namespace } => anyhow::bail!("--device ros2:{namespace}: not available in this build yet"),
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
