//! The `[link]` section of a scenario: the network between a remote master and the server
//! (delay, jitter, loss per direction, seeded) and the compensation that keeps it passive.
//!
//! In a headless run (`simulate`, `sweep`) every field applies: the run goes through the served
//! core with this link between the simulated master and the session. In a served session the
//! network is the link: only `compensation` and its parameters (`wave_impedance`,
//! `drift_rate`) are used, by the server's half on the servo thread and by the client's half.

use serde::{Deserialize, Serialize};

/// How the channel is kept passive under delay.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Compensation {
    /// Nothing: the laws see the delayed master and the master renders the delayed force, as
    /// they did before any link model (bit for bit the same).
    #[default]
    None,
    /// The time-domain passivity approach: a passivity observer and controller on each port of
    /// the channel (Ryu and Hannaford; Artigas, Ryu, Preusche and Hirzinger), the master's half
    /// on the client; see [`super::tdpa`].
    Tdpa,
    /// Wave variables (Niemeyer and Slotine): the channel carries u = (f + bẋ)/√2b up and
    /// v = (f − bẋ)/√2b down, passive for any constant delay; see [`super::wave`].
    Wave,
    /// Model-mediated: both ends run the session's target ξ; the client renders its own law's
    /// force on its own master, the server's slave follows the master as it arrives; see
    /// [`super::model`].
    Model,
}

impl Compensation {
    pub fn name(self) -> &'static str {
        match self {
            Compensation::None => "none",
            Compensation::Tdpa => "tdpa",
            Compensation::Wave => "wave",
            Compensation::Model => "model",
        }
    }
}

/// One direction of the link.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Direction {
    /// Mean one-way delay (s).
    pub delay: f64,
    /// Uniform jitter ± this around the delay (s; a datagram never arrives before it was sent).
    pub jitter: f64,
    /// Probability a datagram is lost.
    pub loss: f64,
}

/// The link and its compensation, as a scenario's `[link]` table.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkConfig {
    /// One-way delay of both directions (ms), unless `up_delay_ms`/`down_delay_ms` say otherwise.
    #[serde(default)]
    pub delay_ms: f64,
    /// Uniform jitter ± around the delay (ms), both directions.
    #[serde(default)]
    pub jitter_ms: f64,
    /// Probability a datagram is lost, both directions.
    #[serde(default)]
    pub loss: f64,
    /// Master → server (the master's samples).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub up_delay_ms: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub up_jitter_ms: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub up_loss: Option<f64>,
    /// Server → master (the force to render).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub down_delay_ms: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub down_jitter_ms: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub down_loss: Option<f64>,
    /// Seed of the link's jitter and loss (the run is deterministic for a seed).
    #[serde(default)]
    pub seed: u64,
    /// An outage: every datagram sent in [start, end) seconds of session time, either way, is
    /// lost (the watchdog's test: a master that falls silent and comes back).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub outage_s: Option<[f64; 2]>,
    #[serde(default)]
    pub compensation: Compensation,
    /// Wave impedance b (N·s/m) of the `wave` compensation: the damping the operator feels of
    /// the channel itself.
    #[serde(default = "LinkConfig::default_wave_impedance")]
    pub wave_impedance: f64,
    /// Rate (1/s) at which the `tdpa` server port takes back the position drift its
    /// passivity controller caused, spending only energy the observer has in hand.
    #[serde(default = "LinkConfig::default_drift_rate")]
    pub drift_rate: f64,
}

/// Longest one-way delay or jitter a link may have (ms).
pub const MAX_DELAY_MS: f64 = 10_000.0;

impl Default for LinkConfig {
    fn default() -> Self {
        Self {
            delay_ms: 0.0,
            jitter_ms: 0.0,
            loss: 0.0,
            up_delay_ms: None,
            up_jitter_ms: None,
            up_loss: None,
            down_delay_ms: None,
            down_jitter_ms: None,
            down_loss: None,
            seed: 0,
            outage_s: None,
            compensation: Compensation::None,
            wave_impedance: Self::default_wave_impedance(),
            drift_rate: Self::default_drift_rate(),
        }
    }
}

impl LinkConfig {
    /// The value at which MIF runs bounded across the whole delay table (docs/DELAY.md); UMIF
    /// has none (docs/DESIGN.md, "Delay compensation").
    fn default_wave_impedance() -> f64 {
        100.0
    }
    fn default_drift_rate() -> f64 {
        2.0
    }

    /// Master → server.
    pub fn up(&self) -> Direction {
        Direction {
            delay: self.up_delay_ms.unwrap_or(self.delay_ms) * 1e-3,
            jitter: self.up_jitter_ms.unwrap_or(self.jitter_ms) * 1e-3,
            loss: self.up_loss.unwrap_or(self.loss),
        }
    }

    /// Server → master.
    pub fn down(&self) -> Direction {
        Direction {
            delay: self.down_delay_ms.unwrap_or(self.delay_ms) * 1e-3,
            jitter: self.down_jitter_ms.unwrap_or(self.jitter_ms) * 1e-3,
            loss: self.down_loss.unwrap_or(self.loss),
        }
    }

    /// Every value in range; the error names the field.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        let times = [
            ("link.delay_ms", Some(self.delay_ms)),
            ("link.jitter_ms", Some(self.jitter_ms)),
            ("link.up_delay_ms", self.up_delay_ms),
            ("link.up_jitter_ms", self.up_jitter_ms),
            ("link.down_delay_ms", self.down_delay_ms),
            ("link.down_jitter_ms", self.down_jitter_ms),
        ];
        for (field, v) in times {
            if let Some(v) = v {
                if !(v.is_finite() && (0.0..=MAX_DELAY_MS).contains(&v)) {
                    return Err((field, format!("must be in [0, {MAX_DELAY_MS}] ms, got {v}")));
                }
            }
        }
        for (field, v) in
            [("link.loss", Some(self.loss)), ("link.up_loss", self.up_loss), ("link.down_loss", self.down_loss)]
        {
            if let Some(v) = v {
                if !(v.is_finite() && (0.0..1.0).contains(&v)) {
                    return Err((field, format!("is a probability in [0, 1), got {v}")));
                }
            }
        }
        if let Some([a, b]) = self.outage_s {
            if !(a.is_finite() && b.is_finite() && 0.0 <= a && a < b) {
                return Err((
                    "link.outage_s",
                    format!("must be [start, end] seconds with 0 ≤ start < end, got [{a}, {b}]"),
                ));
            }
        }
        if !(self.wave_impedance.is_finite() && self.wave_impedance > 0.0 && self.wave_impedance <= 1e4) {
            return Err(("link.wave_impedance", format!("must be in (0, 10000] N·s/m, got {}", self.wave_impedance)));
        }
        if !(self.drift_rate.is_finite() && (0.0..=1e3).contains(&self.drift_rate)) {
            return Err(("link.drift_rate", format!("must be in [0, 1000] 1/s, got {}", self.drift_rate)));
        }
        Ok(())
    }
}
