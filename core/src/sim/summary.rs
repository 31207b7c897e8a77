//! The end-of-run summary of a session: tail errors, passivity, how well ξ₁ holds the contour,
//! and what the law cost per tick.

use super::scenario::Scenario;
use super::session::{SimError, Tick};
use serde::Serialize;

#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    pub scenario: String,
    pub law: String,
    pub assist: bool,
    pub rate_hz: f64,
    pub duration: f64,
    pub ticks: u64,
    /// Why the run stopped before `duration`, if it did.
    pub stopped_early: Option<String>,
    /// Start of the tail window (s).
    pub tail_from: f64,
    pub e11_max_tail: f64,
    pub e12_max_tail: f64,
    /// RMS of ‖e₁₂‖ over the tail (m): beside the max, which one outlier sets.
    pub e12_rms_tail: f64,
    pub e11_final: f64,
    pub e12_final: f64,
    pub passivity_min: f64,
    pub passivity_final: f64,
    /// Mean and standard deviation of ‖ξ₁ − contour centre‖ over the tail (m).
    pub xi_radius_mean_tail: f64,
    pub xi_radius_std_tail: f64,
    pub contour_radius: Option<f64>,
    /// Distance the master's end effector travelled over the whole run (m): tells a converged
    /// run from one where nothing moved.
    pub master_travel: f64,
    /// Law compute time per tick (ns): mean, median, 99th percentile (within 6 %), max.
    pub law_ns_mean: f64,
    pub law_ns_p50: u64,
    pub law_ns_p99: u64,
    pub law_ns_max: u64,
    /// A run across a link (the scenario's `[link]`): the channel's energy, the coordination
    /// under delay and what the operator feels.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub link: Option<crate::link::LinkSummary>,
}

/// Tail error (m) below which a run counts as converged in [`Summary::verdict`].
pub const CONVERGED_TOL: f64 = 0.01;

impl Summary {
    /// Ran to the end with finite signals and the arms clear of singularities.
    pub fn completed(&self) -> bool {
        self.stopped_early.is_none()
    }

    /// One word for the stability table: `diverged` (stopped early), `converged` (both tail
    /// errors below [`CONVERGED_TOL`]) or `bounded` (ran to the end, errors larger).
    pub fn verdict(&self) -> &'static str {
        if !self.completed() {
            "diverged"
        } else if self.e11_max_tail < CONVERGED_TOL && self.e12_max_tail < CONVERGED_TOL {
            "converged"
        } else {
            "bounded"
        }
    }
}

pub struct SummaryBuilder {
    s: Summary,
    centre: Option<[f64; 2]>,
    r_n: u64,
    r_mean: f64,
    r_m2: f64,
    e12_sq: f64,
    e12_n: u64,
    last_x_m: Option<[f64; 2]>,
    law_ns: crate::metrics::Histogram,
    rate_hz: f64,
}

impl SummaryBuilder {
    pub fn new(sc: &Scenario) -> Self {
        let contour_radius = match sc.field.contour {
            crate::laws::Contour::Circle { radius, .. } => Some(radius),
            _ => None,
        };
        Self {
            s: Summary {
                scenario: sc.name.clone(),
                law: sc.law.name().into(),
                assist: sc.law.assist(),
                rate_hz: sc.run.rate_hz,
                duration: 0.0,
                ticks: 0,
                stopped_early: None,
                tail_from: (sc.run.duration - sc.run.tail).max(0.0),
                e11_max_tail: 0.0,
                e12_max_tail: 0.0,
                e12_rms_tail: f64::NAN,
                e11_final: f64::NAN,
                e12_final: f64::NAN,
                passivity_min: 0.0,
                passivity_final: 0.0,
                xi_radius_mean_tail: f64::NAN,
                xi_radius_std_tail: f64::NAN,
                contour_radius,
                master_travel: 0.0,
                law_ns_mean: 0.0,
                law_ns_p50: 0,
                law_ns_p99: 0,
                law_ns_max: 0,
                link: None,
            },
            centre: sc.field.contour.centre(),
            r_n: 0,
            r_mean: 0.0,
            r_m2: 0.0,
            e12_sq: 0.0,
            e12_n: 0,
            last_x_m: None,
            law_ns: crate::metrics::Histogram::new(),
            rate_hz: sc.run.rate_hz,
        }
    }

    pub fn add(&mut self, t: &Tick, law_ns: u64) {
        let norm = |v: [f64; 2]| (v[0] * v[0] + v[1] * v[1]).sqrt();
        let (e11, e12) = (norm(t.e11), norm(t.e12));
        self.s.ticks += 1;
        self.s.duration = self.s.ticks as f64 / self.rate_hz;
        self.s.e11_final = e11;
        self.s.e12_final = e12;
        self.s.passivity_min = self.s.passivity_min.min(t.passivity);
        self.s.passivity_final = t.passivity;
        if let Some(p) = self.last_x_m {
            self.s.master_travel += norm([t.x_m[0] - p[0], t.x_m[1] - p[1]]);
        }
        self.last_x_m = Some(t.x_m);
        if t.t >= self.s.tail_from {
            self.s.e11_max_tail = self.s.e11_max_tail.max(e11);
            self.s.e12_max_tail = self.s.e12_max_tail.max(e12);
            (self.e12_sq, self.e12_n) = (self.e12_sq + e12 * e12, self.e12_n + 1);
            if let Some(c) = self.centre {
                let r = norm([t.xi[0] - c[0], t.xi[1] - c[1]]);
                self.r_n += 1;
                let d = r - self.r_mean;
                self.r_mean += d / self.r_n as f64;
                self.r_m2 += d * (r - self.r_mean);
            }
        }
        self.law_ns.record(law_ns);
    }

    pub fn finish(mut self, stopped: Option<SimError>) -> Summary {
        self.s.stopped_early = stopped.map(|e| e.to_string());
        if self.s.stopped_early.is_some() {
            self.s.e11_max_tail = f64::INFINITY;
            self.s.e12_max_tail = f64::INFINITY;
        }
        self.s.e12_rms_tail = match (self.s.stopped_early.is_some(), self.e12_n) {
            (true, _) => f64::INFINITY,
            (false, 0) => f64::NAN,
            (false, n) => (self.e12_sq / n as f64).sqrt(),
        };
        if self.r_n > 0 {
            self.s.xi_radius_mean_tail = self.r_mean;
            self.s.xi_radius_std_tail = (self.r_m2 / self.r_n as f64).sqrt();
        }
        if self.law_ns.count() > 0 {
            self.s.law_ns_mean = self.law_ns.mean();
            self.s.law_ns_p50 = self.law_ns.quantile(0.5);
            self.s.law_ns_p99 = self.law_ns.quantile(0.99);
            self.s.law_ns_max = self.law_ns.max();
        }
        self.s
    }
}

impl std::fmt::Display for Summary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let s = self;
        writeln!(
            f,
            "scenario      {} ({}, assist {}, {} Hz)",
            s.scenario,
            s.law,
            if s.assist { "on" } else { "off" },
            s.rate_hz
        )?;
        match &s.stopped_early {
            Some(why) => writeln!(f, "result        STOPPED after {} ticks: {why}", s.ticks)?,
            None => writeln!(f, "result        completed {} ticks ({:.3} s)", s.ticks, s.duration)?,
        }
        writeln!(f, "tail window   t ≥ {:.2} s", s.tail_from)?;
        writeln!(f, "‖e11‖         max over tail {:.3e} m, final {:.3e} m", s.e11_max_tail, s.e11_final)?;
        writeln!(
            f,
            "‖e12‖         max over tail {:.3e} m, RMS {:.3e} m, final {:.3e} m",
            s.e12_max_tail, s.e12_rms_tail, s.e12_final
        )?;
        writeln!(f, "master travel {:.3} m", s.master_travel)?;
        writeln!(f, "passivity ∫   min {:.4e} J, final {:.4e} J", s.passivity_min, s.passivity_final)?;
        if s.xi_radius_mean_tail.is_finite() {
            write!(
                f,
                "ξ₁ to centre  mean {:.4} m, std {:.4} m over tail",
                s.xi_radius_mean_tail, s.xi_radius_std_tail
            )?;
            match s.contour_radius {
                Some(r) => writeln!(f, " (circle radius {r} m)")?,
                None => writeln!(f)?,
            }
        }
        if let Some(l) = &s.link {
            writeln!(
                f,
                "link          {} compensation; up {:.1} ± {:.1} ms, {:.1} % lost; down {:.1} ± {:.1} ms, {:.1} % lost",
                l.compensation,
                l.up_delay_ms,
                l.up_jitter_ms,
                l.up_loss * 100.0,
                l.down_delay_ms,
                l.down_jitter_ms,
                l.down_loss * 100.0
            )?;
            writeln!(
                f,
                "across it     {}: coordination (slave vs master as last known) max over tail {:.3e} m, same time {:.3e} m",
                l.verdict, l.coordination_max_tail, l.same_time_max_tail
            )?;
            writeln!(
                f,
                "channel       energy min {:.4e} J, final {:.4e} J; dissipated {:.4e} J (master port {:.4e}, server port {:.4e})",
                l.channel_energy_min, l.channel_energy_final, l.dissipated, l.master_port.dissipated, l.server_port.dissipated
            )?;
            writeln!(
                f,
                "operator      peak force {:.3} N, ripple {:.3e} N RMS over tail",
                l.peak_force, l.force_ripple_tail
            )?;
            writeln!(
                f,
                "watchdog      {} trips, {} safe ticks in the tail; {} delay spikes, {} loss bursts, longest gap {} ticks",
                l.watchdog_trips, l.safe_ticks_tail, l.delay_spikes, l.loss_bursts, l.longest_gap
            )?;
        }
        writeln!(
            f,
            "law compute   mean {:.0} ns, p50 {} ns, p99 {} ns, max {} ns per tick ({:.2} % of the tick at p99)",
            s.law_ns_mean,
            s.law_ns_p50,
            s.law_ns_p99,
            s.law_ns_max,
            s.law_ns_p99 as f64 * s.rate_hz * 1e-7
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The tail's RMS is over the tail's ticks only, and a run that stopped has none finite.
    #[test]
    fn the_tail_rms_of_e12_is_over_the_tail_only() {
        let sc = Scenario::from_toml(crate::sim::scenario::builtin("umif-assist").unwrap()).unwrap();
        let tail_from = (sc.run.duration - sc.run.tail).max(0.0);
        let at = |t: f64, e12: [f64; 2]| Tick { t, e12, ..Default::default() };
        let mut b = SummaryBuilder::new(&sc);
        b.add(&at(tail_from - 1.0, [1.0, 0.0]), 0); // before the tail: not counted
        b.add(&at(tail_from, [3e-3, 4e-3]), 0);
        b.add(&at(tail_from + 1.0, [0.0, 1e-3]), 0);
        let s = b.finish(None);
        assert!((s.e12_rms_tail - 13e-6f64.sqrt()).abs() < 1e-15, "{}", s.e12_rms_tail);
        assert!((s.e12_max_tail - 5e-3).abs() < 1e-15);
        let mut b = SummaryBuilder::new(&sc);
        b.add(&at(tail_from, [3e-3, 4e-3]), 0);
        assert_eq!(b.finish(Some(SimError::Diverged(1.0))).e12_rms_tail, f64::INFINITY);
    }
}
