//! `--device`: opens the operator's device for `run`.

use teleop_client::device::{Device, DeviceSpec, SimDevice};
use teleop_client::Connection;
use teleop_core::sim::Scenario;

/// The device `spec` names, for the session `conn` joined with scenario `sc`.
pub fn open(spec: &DeviceSpec, sc: &Scenario, conn: &Connection) -> anyhow::Result<Box<dyn Device>> {
    let _ = conn;
    match spec {
        DeviceSpec::Sim => Ok(Box::new(SimDevice::of(sc))),
        other => anyhow::bail!("--device {other}: not available in this build"),
    }
}
