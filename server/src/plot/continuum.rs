//! The thesis' figures 3.3–3.8 from a continuum recording: actual and desired actuator lengths,
//! the tracking error and the control pressure, per section — 3.3–3.5 for the law without the
//! network, 3.6–3.8 with it (a PID run gets the same three figures, unnumbered).

use super::draw::{self, Figure, Panel, Series, BLUE_, GREEN_, ORANGE_};
use super::Format;
use crate::record::continuum::ContinuumRecording;
use plotters::style::RGBColor;
use std::path::{Path, PathBuf};
use teleop_core::continuum::{ContinuumTick, Which};

/// The three actuators of a section, and the same paler for their desired lengths.
const ACTUAL: [RGBColor; 3] = [BLUE_, ORANGE_, GREEN_];
const DESIRED: [RGBColor; 3] = [RGBColor(140, 180, 220), RGBColor(250, 190, 130), RGBColor(150, 210, 150)];

fn series(ticks: &[ContinuumTick], label: String, color: RGBColor, f: impl Fn(&ContinuumTick) -> f64) -> Series {
    Series { label, color, points: super::over_time(ticks, |t| t.t, f) }
}

pub fn figures(rec: &ContinuumRecording, out_dir: &Path, format: Format) -> super::Result<Vec<PathBuf>> {
    let ticks = &rec.ticks[..];
    super::prepare(ticks, out_dir)?;
    let which = rec.summary.as_ref().map(|s| s.controller);
    let (numbers, what) = match which {
        Some(Which::Rise) => ([Some("3.3"), Some("3.4"), Some("3.5")], "without the neural network"),
        Some(Which::RiseNn) => ([Some("3.6"), Some("3.7"), Some("3.8")], "with the neural network"),
        _ => ([None; 3], "PID"),
    };
    let caption = |n: Option<&str>, s: &str| match n {
        Some(n) => format!("Fig. {n} — {s} {what}"),
        None => format!("{s} — {what}"),
    };
    let per_section = |title: String, y: &str, f: &dyn Fn(usize) -> Vec<Series>| Figure {
        size: (1200, 1100),
        title: Some(format!("{title} — {}", rec.scenario.name)),
        cols: 1,
        panels: (0..3)
            .map(|s| Panel::Time {
                title: format!("section {}", s + 1),
                y_desc: y.to_string(),
                series: f(s),
                log: false,
                marks: Vec::new(),
            })
            .collect(),
    };
    let lengths =
        per_section(caption(numbers[0], "actual (dark) and desired (light) actuator lengths"), "length (cm)", &|s| {
            (0..3)
                .flat_map(|a| {
                    let j = 3 * s + a;
                    [
                        series(ticks, format!("q{}", j + 1), ACTUAL[a], move |t| t.q[j]),
                        series(ticks, format!("q{}_d", j + 1), DESIRED[a], move |t| t.q_d[j]),
                    ]
                })
                .collect()
        });
    let error = per_section(caption(numbers[1], "tracking error e₁ = q_d − q"), "e₁ (cm)", &|s| {
        (0..3).map(|a| series(ticks, format!("e₁,{}", 3 * s + a + 1), ACTUAL[a], move |t| t.e1[3 * s + a])).collect()
    });
    let pressure = per_section(caption(numbers[2], "control pressure u"), "u (psi)", &|s| {
        (0..3).map(|a| series(ticks, format!("u{}", 3 * s + a + 1), ACTUAL[a], move |t| t.u[3 * s + a])).collect()
    });
    let stem = |n: Option<&str>, s: &str| match n {
        Some(n) => format!("fig{}_{s}", n.replace('.', "_0")),
        None => format!("pid_{s}"),
    };
    let mut written = Vec::new();
    for (name, fig) in [
        (stem(numbers[0], "lengths"), lengths),
        (stem(numbers[1], "tracking_error"), error),
        (stem(numbers[2], "pressure"), pressure),
    ] {
        let path = out_dir.join(format!("{name}.{}", format.extension()));
        draw::render(&fig, &path, format)?;
        written.push(path);
    }
    Ok(written)
}
