//! The simulated master: the scenario's master arm pushed by its simulated operator, with the
//! scenario's button script — everything a served session needs without hardware.

use super::{Device, DeviceError, DeviceStats, HandleSample, Read};
use teleop_core::buttons::ButtonScript;
use teleop_core::sim::Scenario;
use teleop_plants::SimMaster;

pub struct SimDevice {
    pub master: SimMaster,
    buttons: ButtonScript,
    stats: DeviceStats,
}

impl SimDevice {
    /// The scenario's master and operator, at its start pose, with its `[buttons]`.
    pub fn of(sc: &Scenario) -> Self {
        let master = SimMaster::new(sc.master.arm(), sc.master.q0(), sc.operator, sc.run.step_config());
        Self::new(master, sc.buttons.clone())
    }

    pub fn new(master: SimMaster, buttons: ButtonScript) -> Self {
        Self { master, buttons, stats: DeviceStats::default() }
    }
}

/// Steps a simulated master under the rendered force, or says it diverged.
pub(super) fn step(master: &mut SimMaster, force: [f64; 2], h: f64) -> Result<(), DeviceError> {
    if master.step(force, h) {
        Ok(())
    } else {
        Err(DeviceError::Diverged)
    }
}

/// The bare simulated master is a device too: its operator present, never clutched.
impl Device for SimMaster {
    fn name(&self) -> String {
        "sim".into()
    }

    fn read(&mut self, _t: f64) -> Read {
        let (x, xd, f_h) = self.sample();
        Read::Fresh(HandleSample { x, xd, f_h, wrench_measured: true, buttons: Default::default() })
    }

    fn render(&mut self, force: [f64; 2], _safe: bool, h: f64) -> Result<(), DeviceError> {
        step(self, force, h)
    }

    fn stats(&self) -> DeviceStats {
        DeviceStats::default()
    }
}

impl Device for SimDevice {
    fn name(&self) -> String {
        "sim".into()
    }

    fn read(&mut self, t: f64) -> Read {
        let (x, xd, f_h) = self.master.sample();
        self.stats.fresh += 1;
        Read::Fresh(HandleSample { x, xd, f_h, wrench_measured: true, buttons: self.buttons.at(t) })
    }

    fn render(&mut self, force: [f64; 2], _safe: bool, h: f64) -> Result<(), DeviceError> {
        step(&mut self.master, force, h)
    }

    fn stats(&self) -> DeviceStats {
        self.stats
    }
}
