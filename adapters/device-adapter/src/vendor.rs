//! The one place a vendor SDK goes: [`Vendor`] is what the adapter needs from a device, and
//! [`Demo`] a device without hardware so that the adapter runs anywhere. Replace `Demo` with
//! your SDK's calls (README.md maps them for common SDKs).

use teleop_plants::SimMaster;

/// One reading of the handle, in the device's own frame and SI units (convert the SDK's mm).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Reading {
    /// Handle position (m) and velocity (m/s); a 3-DOF device fills three coordinates.
    pub position: [f64; 3],
    pub velocity: [f64; 3],
    /// The hand's force on the handle (N), if the device has a force sensor.
    pub hand_force: Option<[f64; 3]>,
    pub clutch: bool,
    /// The operator-present switch (a stylus button, a pedal, a capacitive grip).
    pub deadman: bool,
}

/// What the adapter needs from a device.
pub trait Vendor {
    /// Reads the handle now (called once per adapter tick).
    fn read(&mut self) -> anyhow::Result<Reading>;
    /// Commands the force (N, device frame) to render until the next call.
    fn set_force(&mut self, force: [f64; 3]) -> anyhow::Result<()>;
    /// Advances a simulated device by `h` seconds (a real one moves by itself).
    fn advance(&mut self, _h: f64) -> anyhow::Result<()> {
        Ok(())
    }
}

/// A demo 3-DOF device: in its plane, the scenario's master arm pushed by its operator (the
/// dynamics the session's law is told the master has — a real device's must be measured and
/// written into the scenario's `[master]` the same way); off the plane, a 0.1 kg handle with
/// 1 N·s/m of damping, which the client's mapping holds at z = 0 with its spring.
pub struct Demo {
    master: SimMaster,
    z: f64,
    zd: f64,
    force: [f64; 3],
}

impl Demo {
    pub fn new(master: SimMaster, z0: f64) -> Self {
        Self { master, z: z0, zd: 0.0, force: [0.0; 3] }
    }
}

impl Vendor for Demo {
    fn read(&mut self) -> anyhow::Result<Reading> {
        let (x, xd, f) = self.master.sample();
        Ok(Reading {
            position: [x[0], x[1], self.z],
            velocity: [xd[0], xd[1], self.zd],
            hand_force: Some([f[0], f[1], 0.0]),
            clutch: false,
            deadman: true,
        })
    }

    fn set_force(&mut self, force: [f64; 3]) -> anyhow::Result<()> {
        self.force = force;
        Ok(())
    }

    fn advance(&mut self, h: f64) -> anyhow::Result<()> {
        anyhow::ensure!(self.master.step([self.force[0], self.force[1]], h), "the demo device diverged");
        self.zd += (self.force[2] - 1.0 * self.zd) / 0.1 * h;
        self.z += self.zd * h;
        Ok(())
    }
}
