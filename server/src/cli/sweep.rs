//! `sweep`: teleoperation scenarios at several servo rates, as the stability table.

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
}

pub fn run(a: Args) -> Result<(), Error> {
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
