//! The time-domain passivity approach on the two ports of the channel (Ryu and Hannaford 2002;
//! the two-port network form of Ryu, Artigas and Preusche 2010, used by DLR across the ISS link).
//!
//! Each port's passivity observer compares the energy the channel has put out at that port
//! with the energy that has entered it at the *other* port, as the other side last reported it
//! (cumulative, so a lost or late report only makes the observer more conservative, and no
//! clock is shared):
//!
//! * master port: W_M(t) = E_in,S(t − T_down) − E_out,M(t) ≥ 0,
//! * server port: W_S(t) = E_in,M(t − T_up) − E_out,S(t) ≥ 0,
//!
//! and since E_in only grows, W_M ≥ 0 and W_S ≥ 0 make the whole channel passive for any
//! delay, jitter or loss. Each port's passivity controller is a variable damper of its
//! causality, acting only on the tick the observer would go negative, by exactly the excess:
//!
//! * the master port outputs a force (impedance causality), so its controller is in series:
//!   F_r = F − α ẋ_m, α ≥ 0;
//! * the server port outputs a velocity to the law (admittance causality), so its controller
//!   is in parallel: ẋ_l = ẋ_m,delayed + β F, β ≥ 0, with the force of the tick before (the law
//!   computes F from ẋ_l; the observer settles the difference on the next tick).
//!
//! The thesis' laws take the master's position too: the server port's controller moves the
//! position the law sees by ∫βF dt (the drift). The drift is taken back at `drift_rate`, but
//! only with energy the server observer has in hand (Artigas, Ryu, Preusche, 2010: "position
//! drift compensation in time domain passivity based teleoperation"), so passivity holds.

use super::energy::PortEnergy;
use nalgebra::Vector2;

/// Below this squared speed (m²/s²) or force (N²) a port has no direction to dissipate along.
const TINY: f64 = 1e-18;

/// The master's half, on the client at the servo rate.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TdpaMaster {
    pub energy: PortEnergy,
}

impl TdpaMaster {
    /// The force to render for the next `h` seconds: the server's force `f` as received (held
    /// when nothing new came), limited so that what this port puts out never exceeds
    /// `e_in_server`, the energy the server port reported having put in. `xd`: the device's
    /// velocity now.
    pub fn render(&mut self, f: Vector2<f64>, e_in_server: f64, xd: Vector2<f64>, h: f64) -> Vector2<f64> {
        // Never negative: the controller below keeps it so, exactly.
        let available = (e_in_server - self.energy.output).max(0.0);
        let out = f.dot(&xd);
        let v2 = xd.norm_squared();
        let f_r = if out * h > available && v2 > TINY {
            let alpha = (out - available / h) / v2;
            self.energy.dissipated += alpha * v2 * h;
            f - xd * alpha
        } else {
            f
        };
        self.energy.account(-f_r.dot(&xd), h);
        f_r
    }

    /// E_in at the master port, reported up with every sample.
    pub fn reported(&self) -> f64 {
        self.energy.input
    }
}

/// The server's half, on the servo thread.
///
/// The law computes its force from the velocity this port shows it, so the port's effort on a
/// tick is the force of the tick before: it is known before the controller acts, the observer
/// is exact, and the channel carries each force one tick later (1 ms at 1 kHz, beside network
/// delays of tens of milliseconds).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TdpaServer {
    pub energy: PortEnergy,
    /// What the law sees minus what the master sent (m).
    pub drift: Vector2<f64>,
    effort: Vector2<f64>,
    drift_rate: f64,
}

impl TdpaServer {
    pub fn new(drift_rate: f64) -> Self {
        Self { drift_rate, ..Self::default() }
    }

    /// The master as the law sees it this tick, from the master `x`, `xd` as received (held and
    /// extrapolated when late) and `e_in_master`, the energy the master port reported.
    pub fn seen(
        &mut self,
        x: Vector2<f64>,
        xd: Vector2<f64>,
        e_in_master: f64,
        h: f64,
    ) -> (Vector2<f64>, Vector2<f64>) {
        let f = self.effort;
        let available = e_in_master - self.energy.output;
        let f2 = f.norm_squared();
        // Out of the channel at this port: −F·ẋ_l.
        let mut xd_l = xd;
        let out = -f.dot(&xd);
        if out * h > available && f2 > TINY {
            let beta = (out - available.max(0.0) / h) / f2;
            xd_l += f * beta;
            self.energy.dissipated += beta * f2 * h;
            self.drift += f * (beta * h);
        }
        // Take the drift back with what the observer has left this tick.
        let correction = self.drift * (-self.drift_rate);
        let left = available - (-f.dot(&xd_l)).max(0.0) * h;
        let cost = -f.dot(&correction) * h;
        let share = if cost <= 0.0 { 1.0 } else { (left / cost).clamp(0.0, 1.0) };
        let correction = correction * share;
        xd_l += correction;
        self.drift += correction * h;
        self.energy.account(f.dot(&xd_l), h);
        (x + self.drift, xd_l)
    }

    /// After the law: takes the force it computed and returns the one the channel carries this
    /// tick (the one before).
    pub fn sent(&mut self, f: Vector2<f64>) -> Vector2<f64> {
        std::mem::replace(&mut self.effort, f)
    }

    /// E_in at the server port, reported down with every force.
    pub fn reported(&self) -> f64 {
        self.energy.input
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::line::SplitMix;

    /// Random forces and velocities through a channel of 80 ticks up and 120 down: whatever
    /// the ports are fed, what comes out never exceeds what went in.
    #[test]
    fn the_two_ports_keep_any_delayed_channel_passive() {
        let h = 1e-3;
        let mut rng = SplitMix::new(3);
        let mut r = move || 2.0 * rng.unit() - 1.0;
        let (mut m, mut s) = (TdpaMaster::default(), TdpaServer::new(2.0));
        let (mut up, mut down) = (std::collections::VecDeque::new(), std::collections::VecDeque::new());
        let (mut f_recv, mut e_s_recv, mut e_m_recv, mut xd_recv) = (Vector2::zeros(), 0.0, 0.0, Vector2::zeros());
        let mut min_w = f64::INFINITY;
        let mut dissipated = 0.0;
        for _ in 0..20_000 {
            let xd_m = Vector2::new(r(), r()) * 0.5;
            m.render(f_recv, e_s_recv, xd_m, h);
            up.push_back((xd_m, m.reported()));
            if up.len() > 80 {
                (xd_recv, e_m_recv) = up.pop_front().unwrap();
            }
            let (_, xd_l) = s.seen(Vector2::zeros(), xd_recv, e_m_recv, h);
            // A law that pushes hard and changes its mind every tick.
            let f = s.sent(Vector2::new(r(), r()) * 40.0 - xd_l * 5.0);
            down.push_back((f, s.reported()));
            if down.len() > 120 {
                (f_recv, e_s_recv) = down.pop_front().unwrap();
            }
            let w = m.energy.input + s.energy.input - m.energy.output - s.energy.output;
            min_w = min_w.min(w);
            dissipated = m.energy.dissipated + s.energy.dissipated;
        }
        assert!(min_w > -1e-9, "the channel generated {min_w} J");
        assert!(dissipated > 1.0, "nothing to dissipate: the test does not exercise the controllers");
    }

    #[test]
    fn without_a_delay_next_to_nothing_is_dissipated() {
        let h = 1e-3;
        let (mut m, mut s) = (TdpaMaster::default(), TdpaServer::new(2.0));
        let (mut f, mut e_s) = (Vector2::zeros(), 0.0);
        for k in 0..5000 {
            let t = k as f64 * h;
            let xd = Vector2::new((3.0 * t).sin(), (2.0 * t).cos()) * 0.2;
            m.render(f, e_s, xd, h);
            let (_, xd_l) = s.seen(Vector2::zeros(), xd, m.reported(), h);
            f = s.sent(Vector2::new(5.0 * (t * 4.0).cos(), 3.0) - xd_l * 2.0);
            e_s = s.reported();
        }
        // What is left is the one tick the client's loop always adds (it renders the force of
        // the tick before): a sliver of the energy through the channel.
        let through = m.energy.input + m.energy.output;
        assert!(m.energy.dissipated + s.energy.dissipated < 0.01 * through, "{:?} {:?}", m.energy, s.energy);
        assert!(s.drift.norm() < 1e-4, "drift {:?}", s.drift);
    }
}
