//! Wave variables (Niemeyer and Slotine 1991, 2004): instead of the master's velocity and the
//! law's force, the channel carries their waves
//!
//!   u = (f + b ẋ)/√(2b) (master → server),   v = (f − b ẋ)/√(2b) (server → master),
//!
//! with f the force pushing into the channel along ẋ (the sign convention of
//! [`super::energy`]: f_m = −F_r at the master, f_l = −F at the server) and b the wave
//! impedance. Since f ẋ = (u² − v²)/2 at each end, the energy in the channel is that of the
//! waves in transit, never negative, for any constant delay.
//!
//! * master (velocity in, force out): f_m = √(2b) v_m + b ẋ_m, so F_r = −√(2b) v_m − b ẋ_m;
//!   u_m = v_m + √(2b) ẋ_m goes up.
//! * server (force in, velocity out): ẋ_l = (√(2b) u_l + F)/b, v_l = −u_l − √(2/b) F goes
//!   down. The law computes F from ẋ_l, so the server closes the loop on the force of the tick
//!   before. The position the law sees is ∫ẋ_l dt from the first sample's position: wave
//!   variables transmit no position, and what the law sees drifts from the master by whatever
//!   the waves lose (the method's known price; the master's position is still sent, and the
//!   coordination error is measured against it).
//!
//! A lost or late wave is held. That is exact for a constant delay and an approximation under
//! jitter (a held wave can carry energy twice); the channel's energy is measured in every run.

use super::energy::PortEnergy;
use nalgebra::Vector2;

/// Cut-off (Hz) of the first-order low-pass each end puts on the wave it receives. A velocity
/// source (the master) and a force source (the law) reflect waves whole, so without it the
/// channel rings at the round trip's period; a low-pass of unit gain passes no more energy than
/// it gets (Niemeyer and Slotine 2004, wave filtering), so passivity holds.
pub const WAVE_FILTER_HZ: f64 = 10.0;

/// A first-order low-pass on a wave, discretised exactly for a held input.
#[derive(Clone, Copy, Debug, PartialEq)]
struct WaveFilter {
    y: Vector2<f64>,
}

impl WaveFilter {
    fn step(&mut self, w: Vector2<f64>, h: f64) -> Vector2<f64> {
        let a = 1.0 - (-2.0 * std::f64::consts::PI * WAVE_FILTER_HZ * h).exp();
        self.y += (w - self.y) * a;
        self.y
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WaveMaster {
    b: f64,
    u: Vector2<f64>,
    filter: WaveFilter,
    pub energy: PortEnergy,
}

impl WaveMaster {
    pub fn new(b: f64) -> Self {
        Self { b, u: Vector2::zeros(), filter: WaveFilter { y: Vector2::zeros() }, energy: PortEnergy::default() }
    }

    /// The force to render from the newest wave `v` from the server and the device's velocity
    /// `xd` now; prepares the wave this sample carries up.
    pub fn render(&mut self, v: Vector2<f64>, xd: Vector2<f64>, h: f64) -> Vector2<f64> {
        let v = self.filter.step(v, h);
        let s = (2.0 * self.b).sqrt();
        let f_r = -(v * s + xd * self.b);
        self.u = v + xd * s;
        self.energy.account(-f_r.dot(&xd), h);
        f_r
    }

    /// u_m, sent up with the sample.
    pub fn reported(&self) -> Vector2<f64> {
        self.u
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WaveServer {
    b: f64,
    x_l: Option<Vector2<f64>>,
    xd_l: Vector2<f64>,
    /// The force of the tick before: the port's effort this tick.
    last_force: Vector2<f64>,
    v: Vector2<f64>,
    filter: WaveFilter,
    pub energy: PortEnergy,
}

impl WaveServer {
    pub fn new(b: f64) -> Self {
        Self {
            b,
            x_l: None,
            xd_l: Vector2::zeros(),
            last_force: Vector2::zeros(),
            v: Vector2::zeros(),
            filter: WaveFilter { y: Vector2::zeros() },
            energy: PortEnergy::default(),
        }
    }

    /// The master as the law sees it this tick from the newest wave `u` (held when late); `x`
    /// (the master's sent position) only places the first tick.
    ///
    /// The law computes its force from what it is shown, so the port's effort this tick is the
    /// force of the tick before: the velocity and the wave going down are both computed from it,
    /// which keeps f ẋ = (u² − v²)/2 exact at this port (the new force enters the channel one
    /// tick later, as part of its delay).
    pub fn seen(&mut self, x: Vector2<f64>, u: Vector2<f64>, h: f64) -> (Vector2<f64>, Vector2<f64>) {
        let u = self.filter.step(u, h);
        let s = (2.0 * self.b).sqrt();
        let f = self.last_force;
        let xd_l = (u * s + f) / self.b;
        self.v = (-f - xd_l * self.b) / s;
        self.energy.account(f.dot(&xd_l), h);
        let x_l = match self.x_l {
            None => x,
            Some(p) => p + self.xd_l * h,
        };
        (self.x_l, self.xd_l) = (Some(x_l), xd_l);
        (x_l, xd_l)
    }

    /// After the law: takes the force it computed (the port's effort next tick) and returns
    /// this tick's.
    pub fn sent(&mut self, f: Vector2<f64>) -> Vector2<f64> {
        std::mem::replace(&mut self.last_force, f)
    }

    /// v_l, sent down with the force.
    pub fn reported(&self) -> Vector2<f64> {
        self.v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::line::SplitMix;

    #[test]
    fn a_constant_delay_stores_energy_and_never_makes_it() {
        let (h, b) = (1e-3, 20.0);
        let mut rng = SplitMix::new(11);
        let mut r = move || 2.0 * rng.unit() - 1.0;
        let (mut m, mut s) = (WaveMaster::new(b), WaveServer::new(b));
        let (mut up, mut down) = (std::collections::VecDeque::new(), std::collections::VecDeque::new());
        let (mut u_recv, mut v_recv) = (Vector2::zeros(), Vector2::zeros());
        let mut min_w = f64::INFINITY;
        for _ in 0..20_000 {
            let xd_m = Vector2::new(r(), r()) * 0.5;
            m.render(v_recv, xd_m, h);
            up.push_back(m.reported());
            if up.len() > 100 {
                u_recv = up.pop_front().unwrap();
            }
            let (_, xd_l) = s.seen(Vector2::zeros(), u_recv, h);
            let f = Vector2::new(r(), r()) * 30.0 - xd_l * 3.0;
            s.sent(f);
            down.push_back(s.reported());
            if down.len() > 100 {
                v_recv = down.pop_front().unwrap();
            }
            min_w = min_w.min(m.energy.input + s.energy.input - m.energy.output - s.energy.output);
        }
        assert!(min_w > -1e-9, "the channel generated {min_w} J");
    }

    #[test]
    fn in_steady_state_the_waves_pass_force_and_velocity_through() {
        let (h, b) = (1e-3, 20.0);
        let (mut m, mut s) = (WaveMaster::new(b), WaveServer::new(b));
        let xd = Vector2::new(0.1, -0.05);
        let f = Vector2::new(2.0, 1.0);
        let (mut f_r, mut xd_l) = (Vector2::zeros(), Vector2::zeros());
        // The filters settle in a few of their time constants (16 ms each).
        for _ in 0..2000 {
            f_r = m.render(s.reported(), xd, h);
            xd_l = s.seen(Vector2::zeros(), m.reported(), h).1;
            s.sent(f);
        }
        assert!((xd_l - xd).norm() < 1e-6, "{xd_l:?}");
        assert!((f_r - f).norm() < 1e-4, "{f_r:?}");
    }
}
