//! `sweep`: teleoperation scenarios at several servo rates, as the stability table; or, with
//! `--delays`, across a link at several one-way delays and compensations, as the delay table.

use super::simulate::{apply_overrides, monotonic_ns};
use super::{Error, OrExit};
use teleop_core::sim::{self, scenario};

#[derive(clap::Args)]
pub struct Args {
    /// Teleoperation scenario files or built-in names (default: every built-in).
    pub scenarios: Vec<String>,
    /// Servo rates (Hz), comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1000,2000,5000,10000,20000", value_name = "HZ,…")]
    pub rates: Vec<f64>,
    /// Override the duration (s).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Print JSON lines (one summary per run) instead of a Markdown table.
    #[arg(long)]
    pub json: bool,
    /// Override any scenario value (repeatable; see `simulate --help`).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// One-way delays (ms, both directions), comma-separated: run every scenario across a
    /// link at each (the delay table) instead of at several rates. The scenario's own `[link]`
    /// settings (seed, per-direction values) stay unless these override them.
    #[arg(long, value_delimiter = ',', value_name = "MS,…")]
    pub delays: Vec<f64>,
    /// With --delays: the compensations to compare, comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "none,tdpa,wave,model",
        value_name = "METHOD,…",
        requires = "delays"
    )]
    pub compensations: Vec<String>,
    /// With --delays: uniform jitter as a fraction of each delay (0.2: ±20 %).
    #[arg(long, default_value_t = 0.0, value_name = "FRACTION", requires = "delays")]
    pub jitter: f64,
    /// With --delays: probability a datagram is lost, both directions.
    #[arg(long, default_value_t = 0.0, value_name = "P", requires = "delays")]
    pub loss: f64,
}

pub fn run(a: Args) -> Result<(), Error> {
    if !a.delays.is_empty() {
        return delays(a);
    }
    let names: Vec<String> = if a.scenarios.is_empty() {
        scenario::BUILTIN.iter().map(|(n, _)| n.to_string()).collect()
    } else {
        a.scenarios.clone()
    };
    // Every scenario at every rate is checked before the first run: a typo in the last one is
    // no reason to wait.
    let mut runs = Vec::new();
    for name in &names {
        let base = teleop_server::scenarios::load(name, &a.sets).usage()?;
        for &rate in &a.rates {
            let mut sc = base.clone();
            apply_overrides(&mut sc, Some(rate), a.duration, "--rates/--duration")?;
            runs.push((sc, rate));
        }
    }
    if !a.json {
        println!("| scenario | rate (Hz) | result | max ‖e11‖ tail (m) | max ‖e12‖ tail (m) | min ∫passivity (J) | ξ₁ radius mean ± std (m) | master travel (m) |");
        println!("|---|---:|---|---:|---:|---:|---:|---:|");
    }
    for (sc, rate) in runs {
        let s = sim::run_timed(&sc, |_| {}, |_| {}, monotonic_ns());
        if a.json {
            println!("{}", serde_json::to_string(&s).map_err(anyhow::Error::from)?);
            continue;
        }
        let result = match &s.stopped_early {
            None => s.verdict().to_string(),
            Some(why) => format!("**diverged**: {why}"),
        };
        let radius = if s.xi_radius_mean_tail.is_finite() {
            format!("{:.4} ± {:.4}", s.xi_radius_mean_tail, s.xi_radius_std_tail)
        } else {
            "—".to_string()
        };
        let err = |v: f64| if v.is_finite() { format!("{v:.2e}") } else { "—".to_string() };
        println!(
            "| {} | {} | {} | {} | {} | {:.3e} | {} | {:.2} |",
            s.scenario,
            rate,
            result,
            err(s.e11_max_tail),
            err(s.e12_max_tail),
            s.passivity_min,
            radius,
            s.master_travel
        );
    }
    Ok(())
}

/// The delay table: every scenario × compensation × one-way delay, at the scenario's rate.
fn delays(a: Args) -> Result<(), Error> {
    let names: Vec<String> =
        if a.scenarios.is_empty() { vec!["umif-assist".into(), "mif-assist".into()] } else { a.scenarios.clone() };
    let mut runs = Vec::new();
    for name in &names {
        for method in &a.compensations {
            for &d in &a.delays {
                let mut sets = a.sets.clone();
                sets.extend([
                    format!("link.delay_ms={d}"),
                    format!("link.jitter_ms={}", d * a.jitter),
                    format!("link.loss={}", a.loss),
                    format!("link.compensation={method}"),
                ]);
                let mut sc = teleop_server::scenarios::load(name, &sets).usage()?;
                apply_overrides(&mut sc, None, a.duration, "--duration")?;
                runs.push(sc);
            }
        }
    }
    if !a.json {
        println!("| scenario | compensation | one-way delay (ms) | result | tail coordination (mm) | tail same-time (mm) | tail ‖e11‖ (mm) | channel energy min / final (J) | dissipated (J) | peak force (N) | force ripple (N RMS) |");
        println!("|---|---|---:|---|---:|---:|---:|---:|---:|---:|---:|");
    }
    for sc in runs {
        let s = sim::run_timed(&sc, |_| {}, |_| {}, monotonic_ns());
        if a.json {
            println!("{}", serde_json::to_string(&s).map_err(anyhow::Error::from)?);
            continue;
        }
        let Some(l) = &s.link else { continue };
        let mm = |v: f64| if v.is_finite() { format!("{:.2}", v * 1e3) } else { "—".to_string() };
        let result = match &s.stopped_early {
            None => l.verdict.clone(),
            Some(why) => format!("**diverged** ({why})"),
        };
        println!(
            "| {} | {} | {} | {} | {} | {} | {} | {:.3} / {:.3} | {:.3} | {:.2} | {:.3} |",
            s.scenario,
            l.compensation,
            l.up_delay_ms,
            result,
            mm(l.coordination_max_tail),
            mm(l.same_time_max_tail),
            mm(l.e11_max_tail),
            l.channel_energy_min,
            l.channel_energy_final,
            l.dissipated,
            l.peak_force,
            l.force_ripple_tail
        );
    }
    Ok(())
}
