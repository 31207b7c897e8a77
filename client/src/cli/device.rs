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
        DeviceSpec::Ros2 { namespace } => anyhow::bail!("--device ros2:{namespace}: not available in this build yet"),
    }
}
