//! The two halves of a session's compensation behind one shape each: [`MasterPort`] on the
//! client (or the simulated master), [`ServerPort`] in the served core. Both account the energy
//! through their port whatever the method, so `none` is measured too — and leaves every force
//! and every position exactly as it was.

use super::config::{Compensation, LinkConfig};
use super::energy::PortEnergy;
use super::model::ModelMaster;
use super::tdpa::{TdpaMaster, TdpaServer};
use super::wave::{WaveMaster, WaveServer};
use crate::sim::Scenario;
use nalgebra::Vector2;

/// What one side of the channel tells the other with every datagram: the energy that entered
/// the channel at its port (cumulative, J; the time-domain passivity approach) and its wave
/// (wave variables). Zero for the methods that do not use them.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PortReport {
    pub energy: f64,
    pub wave: Vector2<f64>,
    /// Server → master: the session is in the safe state (the law not running; the server
    /// sample's state flag). The model-mediated mode's master half ramps its own force down then.
    pub safe: bool,
    /// Server → master: the newest master sample the server used (its `echo_seq`).
    pub echo_seq: u64,
}

/// The master as its half sees it each tick: the device's position, velocity and the
/// operator's force on it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MasterNow {
    pub x: Vector2<f64>,
    pub xd: Vector2<f64>,
    pub f_h: Vector2<f64>,
}

/// The master's half.
#[derive(Clone, Debug)]
pub enum MasterPort {
    None(PortEnergy),
    Tdpa(TdpaMaster),
    Wave(WaveMaster),
    Model(Box<ModelMaster>),
}

impl MasterPort {
    /// The half of `cfg`'s compensation for a session of scenario `sc`; the model-mediated mode
    /// runs `sc`'s law, and without it falls back to none.
    pub fn new(cfg: &LinkConfig, sc: Option<&Scenario>) -> Self {
        match (cfg.compensation, sc) {
            (Compensation::None, _) | (Compensation::Model, None) => Self::None(PortEnergy::default()),
            (Compensation::Tdpa, _) => Self::Tdpa(TdpaMaster::default()),
            (Compensation::Wave, _) => Self::Wave(WaveMaster::new(cfg.wave_impedance)),
            (Compensation::Model, Some(sc)) => Self::Model(Box::new(ModelMaster::new(sc))),
        }
    }

    /// No compensation.
    pub fn none() -> Self {
        Self::None(PortEnergy::default())
    }

    /// The force to render over the next `h` seconds from the newest server sample (its force
    /// and report, held when nothing new came) and the master now.
    pub fn render(&mut self, force: Vector2<f64>, server: &PortReport, m: &MasterNow, h: f64) -> Vector2<f64> {
        match self {
            Self::None(e) => {
                e.account(-force.dot(&m.xd), h);
                force
            }
            Self::Tdpa(p) => p.render(force, server.energy, m.xd, h),
            Self::Wave(p) => p.render(server.wave, m.xd, h),
            Self::Model(p) => p.render(m.x, m.xd, m.f_h, server.wave, server.safe, server.echo_seq, h),
        }
    }

    /// What the next sample carries up.
    pub fn report(&self) -> PortReport {
        match self {
            Self::None(_) => PortReport::default(),
            Self::Tdpa(p) => PortReport { energy: p.reported(), ..PortReport::default() },
            Self::Wave(p) => PortReport { energy: p.energy.input, wave: p.reported(), ..PortReport::default() },
            Self::Model(p) => PortReport { wave: p.f_e_used(), ..PortReport::default() },
        }
    }

    pub fn energy(&self) -> PortEnergy {
        match self {
            Self::None(e) => *e,
            Self::Tdpa(p) => p.energy,
            Self::Wave(p) => p.energy,
            Self::Model(_) => PortEnergy::default(),
        }
    }
}

/// The server's half, in the served core on the servo thread.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ServerPort {
    None {
        energy: PortEnergy,
        xd: Vector2<f64>,
    },
    Tdpa(TdpaServer),
    Wave(WaveServer),
    /// The model-mediated mode's server half: the law sees the master as it arrives; the report
    /// carries the F_E the law used (see [`super::model`]).
    Model {
        f_e: Vector2<f64>,
    },
}

impl ServerPort {
    pub fn new(cfg: &LinkConfig) -> Self {
        match cfg.compensation {
            Compensation::None => Self::None { energy: PortEnergy::default(), xd: Vector2::zeros() },
            Compensation::Tdpa => Self::Tdpa(TdpaServer::new(cfg.drift_rate)),
            Compensation::Wave => Self::Wave(WaveServer::new(cfg.wave_impedance)),
            Compensation::Model => Self::Model { f_e: Vector2::zeros() },
        }
    }

    pub fn of(link: Option<&LinkConfig>) -> Self {
        Self::new(&link.copied().unwrap_or_default())
    }

    /// Whether the law sees the master other than as it sent itself.
    /// The model-mediated mode: the client runs its own copy of the law.
    pub fn is_model(&self) -> bool {
        matches!(self, Self::Model { .. })
    }

    pub fn compensates(&self) -> bool {
        matches!(self, Self::Tdpa(_) | Self::Wave(_))
    }

    /// The environment's force measured this tick (the model-mediated mode reports it down).
    pub fn environment(&mut self, f: Vector2<f64>) {
        if let Self::Model { f_e } = self {
            *f_e = f;
        }
    }

    /// The environment's force the law is given: the one measured, except in the model-mediated
    /// mode, where it is the one the master's copy of the law used with this sample (its
    /// report), so that both ends' targets are driven by the same inputs.
    pub fn law_environment(&self, measured: Vector2<f64>, master: &PortReport) -> Vector2<f64> {
        match self {
            Self::Model { .. } => master.wave,
            _ => measured,
        }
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
            Self::Model { .. } => (x, xd),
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
            Self::Model { .. } => force,
        }
    }

    /// What the next server sample carries down.
    pub fn report(&self) -> PortReport {
        match self {
            Self::None { .. } => PortReport::default(),
            Self::Tdpa(p) => PortReport { energy: p.reported(), ..PortReport::default() },
            Self::Wave(p) => PortReport { energy: p.energy.input, wave: p.reported(), ..PortReport::default() },
            Self::Model { f_e } => PortReport { wave: *f_e, ..PortReport::default() },
        }
    }

    pub fn energy(&self) -> PortEnergy {
        match self {
            Self::None { energy, .. } => *energy,
            Self::Tdpa(p) => p.energy,
            Self::Wave(p) => p.energy,
            Self::Model { .. } => PortEnergy::default(),
        }
    }
}
