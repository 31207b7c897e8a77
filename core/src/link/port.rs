//! The two halves of a session's compensation behind one shape each: [`MasterPort`] on the
//! client (or the simulated master), [`ServerPort`] in the served core. Both account the energy
//! through their port whatever the method, so `none` is measured too — and leaves every force
//! and every position exactly as it was.

use super::config::{Compensation, LinkConfig};
use super::energy::PortEnergy;
use super::tdpa::{TdpaMaster, TdpaServer};
use super::wave::{WaveMaster, WaveServer};
use nalgebra::Vector2;

/// What one side of the channel tells the other with every datagram: the energy that entered
/// the channel at its port (cumulative, J; the time-domain passivity approach) and its wave
/// (wave variables). Zero for the methods that do not use them.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PortReport {
    pub energy: f64,
    pub wave: Vector2<f64>,
}

/// The master's half.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MasterPort {
    None(PortEnergy),
    Tdpa(TdpaMaster),
    Wave(WaveMaster),
}

impl MasterPort {
    pub fn new(cfg: &LinkConfig) -> Self {
        match cfg.compensation {
            Compensation::None => Self::None(PortEnergy::default()),
            Compensation::Tdpa => Self::Tdpa(TdpaMaster::default()),
            Compensation::Wave => Self::Wave(WaveMaster::new(cfg.wave_impedance)),
        }
    }

    /// No link section: no compensation.
    pub fn of(link: Option<&LinkConfig>) -> Self {
        Self::new(&link.copied().unwrap_or_default())
    }

    /// The force to render over the next `h` seconds from the newest server sample (its force
    /// and report, held when nothing new came) and the device's velocity now.
    pub fn render(&mut self, force: Vector2<f64>, server: &PortReport, xd: Vector2<f64>, h: f64) -> Vector2<f64> {
        match self {
            Self::None(e) => {
                e.account(-force.dot(&xd), h);
                force
            }
            Self::Tdpa(p) => p.render(force, server.energy, xd, h),
            Self::Wave(p) => p.render(server.wave, xd, h),
        }
    }

    /// What the next sample carries up.
    pub fn report(&self) -> PortReport {
        match self {
            Self::None(_) => PortReport::default(),
            Self::Tdpa(p) => PortReport { energy: p.reported(), wave: Vector2::zeros() },
            Self::Wave(p) => PortReport { energy: p.energy.input, wave: p.reported() },
        }
    }

    pub fn energy(&self) -> PortEnergy {
        match self {
            Self::None(e) => *e,
            Self::Tdpa(p) => p.energy,
            Self::Wave(p) => p.energy,
        }
    }
}

/// The server's half, in the served core on the servo thread.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ServerPort {
    None { energy: PortEnergy, xd: Vector2<f64> },
    Tdpa(TdpaServer),
    Wave(WaveServer),
}

impl ServerPort {
    pub fn new(cfg: &LinkConfig) -> Self {
        match cfg.compensation {
            Compensation::None => Self::None { energy: PortEnergy::default(), xd: Vector2::zeros() },
            Compensation::Tdpa => Self::Tdpa(TdpaServer::new(cfg.drift_rate)),
            Compensation::Wave => Self::Wave(WaveServer::new(cfg.wave_impedance)),
        }
    }

    pub fn of(link: Option<&LinkConfig>) -> Self {
        Self::new(&link.copied().unwrap_or_default())
    }

    pub fn compensates(&self) -> bool {
        !matches!(self, Self::None { .. })
    }

    /// The master as the law sees it this tick, from the newest sample (held and extrapolated
    /// when late: `x`, `xd`) and the master port's report carried with it.
    pub fn seen(
        &mut self,
        x: Vector2<f64>,
        xd: Vector2<f64>,
        master: &PortReport,
        h: f64,
    ) -> (Vector2<f64>, Vector2<f64>) {
        match self {
            Self::None { xd: seen, .. } => {
                *seen = xd;
                (x, xd)
            }
            Self::Tdpa(p) => p.seen(x, xd, master.energy, h),
            Self::Wave(p) => p.seen(x, master.wave, h),
        }
    }

    /// After the law: takes the force it computed for the master (zero on a tick without a
    /// master) and returns the force the channel carries this tick — the same without
    /// compensation; the one of the tick before with (its port's effort, see
    /// [`super::tdpa::TdpaServer`]).
    pub fn sent(&mut self, force: Vector2<f64>, h: f64) -> Vector2<f64> {
        match self {
            Self::None { energy, xd } => {
                energy.account(force.dot(xd), h);
                force
            }
            Self::Tdpa(p) => p.sent(force),
            Self::Wave(p) => p.sent(force),
        }
    }

    /// What the next server sample carries down.
    pub fn report(&self) -> PortReport {
        match self {
            Self::None { .. } => PortReport::default(),
            Self::Tdpa(p) => PortReport { energy: p.reported(), wave: Vector2::zeros() },
            Self::Wave(p) => PortReport { energy: p.energy.input, wave: p.reported() },
        }
    }

    pub fn energy(&self) -> PortEnergy {
        match self {
            Self::None { energy, .. } => *energy,
            Self::Tdpa(p) => p.energy,
            Self::Wave(p) => p.energy,
        }
    }
}
