//! The energy through one port of the channel, split by direction as the time-domain passivity
//! approach observes it (Ryu and Hannaford): what went into the channel there, what came out,
//! and what the port's compensation took out of the loop.
//!
//! Sign convention, both ports: power *into* the channel is the force the outside pushes the
//! channel with, times the velocity along it. At the master port the channel pushes the device
//! with the rendered force F_r, so P = −F_r·ẋ_m; at the server port the law pushes the master it
//! sees (velocity ẋ_l) with F, so P = F·ẋ_l. Without delay F_r = F and ẋ_l = ẋ_m: the two cancel
//! and the channel stores nothing. The channel is passive while
//! E_in(master) + E_in(server) − E_out(master) − E_out(server) ≥ 0.

use serde::Serialize;

#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct PortEnergy {
    /// Energy that entered the channel at this port (J, non-decreasing).
    pub input: f64,
    /// Energy that left the channel at this port (J, non-decreasing).
    pub output: f64,
    /// Energy the port's passivity controller dissipated (J, non-decreasing).
    pub dissipated: f64,
}

impl PortEnergy {
    /// One tick of power `p_in` (W, into the channel) held for `h` seconds.
    pub fn account(&mut self, p_in: f64, h: f64) {
        if p_in >= 0.0 {
            self.input += p_in * h;
        } else {
            self.output -= p_in * h;
        }
    }
}
