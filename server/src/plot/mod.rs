//! Figures from recordings: the plots of the thesis' Chapter 4 experiments (N. Nath 2006),
//! drawn with `plotters` as PNG or SVG.
//!
//! * MIF (figures 4.2–4.8): the desired end-effector path ξ_p, the master and slave paths,
//!   the errors e₁₁ = ξ − x_m and e₁₂ = x_s − x_m, and the task-space forces T₁, T₂;
//! * UMIF (figures 4.9–4.16): the same for ξ₁, plus the force observer F̂ (4.61);
//! * `overview`: the desired path, |e₁₁| and |e₁₂| on a log scale, and the passivity
//!   integral P(t) (4.6), in a 2×2 grid.
//!
//! * `master_slave_paths`: the master's and the slave's paths overlaid, and the desired one.
//!
//! Path figures draw the assist contour of the recording's scenario (dashed, light grey),
//! mark the start, and use equal metres per pixel on both axes. Every time figure marks what
//! happened to the session (its recorded events: reconfigured, the safe state, …) and when the
//! assist was switched or the safe state entered, as the ticks' flags say. [`Options`] draws
//! the errors' magnitudes on a log scale (their sub-millimetre tail is a flat line at 0 on a
//! linear one). A compared run is drawn in vermillion beside this run's blue on the desired
//! path and on the overview's errors. Colours are the Okabe–Ito palette, told apart with the
//! common colour-vision deficiencies. Long recordings are decimated to at most [`MAX_POINTS`]
//! (+1) points per series by keeping every k-th tick and the last.

pub mod continuum;
pub mod continuum_grasp;
mod draw;
pub mod grasp;
pub mod teleop3;

use crate::record::{RecordError, Recording};
use draw::{Figure, Mark, Panel, Series, BLUE_, ORANGE_, PALETTE, RED_};
use std::path::{Path, PathBuf};
use teleop_core::sim::{LawConfig, Tick};

/// Why figures could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// A recording without ticks: `which` ("the recording", "the recording to compare with").
    #[error("cannot plot: {which} has no ticks")]
    NoTicks { which: &'static str },
    /// The directory the figures go into could not be created.
    #[error("cannot create the plot directory {}", path.display())]
    Dir {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The font embedded in the binary could not be registered with plotters.
    #[error("cannot load the embedded plot font (Ubuntu Light from epaint_default_fonts)")]
    Font,
    /// A figure could not be drawn or its file written. `why` is plotters' message: its errors
    /// are generic over the backend, so only their text is kept.
    #[error("cannot draw or write {}: {why}", path.display())]
    Draw { path: PathBuf, why: String },
    /// The recording the figures are drawn from could not be read.
    #[error(transparent)]
    Recording(#[from] RecordError),
}

/// What the figures' functions return.
pub type Result<T, E = PlotError> = std::result::Result<T, E>;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    Png,
    Svg,
}

impl Format {
    pub fn extension(self) -> &'static str {
        match self {
            Format::Png => "png",
            Format::Svg => "svg",
        }
    }
}

/// At most this many points (plus the last tick) are drawn per series.
pub const MAX_POINTS: usize = 4000;

/// How the figures are drawn.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Options {
    /// The error figures (e₁₁, e₁₂) as magnitudes |e_x|, |e_y| and ‖e‖ on a log scale.
    pub log_errors: bool,
}

/// At most this many marks on a time figure (a session reconfigured every second would
/// otherwise be a grey wall).
const MAX_MARKS: usize = 24;

/// What happened when: the recording's events, and the moments its ticks' flags say the assist
/// was switched or the safe state entered or left (a headless run has flags but no events); a
/// flag's change within a tick of an event is that event's, not a second mark. Each mark is at
/// its tick's own time; an event whose tick the recording lacks is placed by the scenario's
/// rate, or not at all without one.
fn marks_of(rec: &Recording) -> Vec<Mark> {
    let rate = rec.scenario.as_ref().map(|s| s.run.rate_hz).filter(|r| r.is_finite() && *r > 0.0);
    let time_of = |k: u64| match rec.ticks.binary_search_by_key(&k, |t| t.k) {
        Ok(i) => Some(rec.ticks[i].t),
        Err(_) => rate.map(|r| k as f64 / r),
    };
    let mut marks: Vec<(u64, String)> = rec.events.iter().map(|e| (e.tick, e.what.replace('_', " "))).collect();
    let near_event = |k: u64| rec.events.iter().any(|e| e.tick.abs_diff(k) <= 1);
    for w in rec.ticks.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        if near_event(b.k) {
            continue;
        }
        if a.assist != b.assist {
            marks.push((b.k, if b.assist { "assist on" } else { "assist off" }.into()));
        }
        if a.safe_state != b.safe_state {
            marks.push((b.k, if b.safe_state { "safe state" } else { "left the safe state" }.into()));
        }
    }
    marks.sort_by_key(|m| m.0);
    marks.truncate(MAX_MARKS);
    marks.into_iter().filter_map(|(k, label)| Some(Mark { t: time_of(k)?, label })).collect()
}

/// |v_x|, |v_y| and ‖v‖ of a planar error, each clamped to a floor for a log axis.
fn magnitudes(ticks: &[Tick], sym: &str, f: impl Fn(&Tick) -> [f64; 2] + Copy) -> Vec<Series> {
    vec![
        norm_series(ticks, &format!("|{sym},x|"), PALETTE[0], |t| [f(t)[0], 0.0]),
        norm_series(ticks, &format!("|{sym},y|"), PALETTE[1], |t| [0.0, f(t)[1]]),
        norm_series(ticks, &format!("‖{sym}‖"), PALETTE[2], f),
    ]
}

const PATH_SIZE: (u32, u32) = (1200, 860);
const TIME_SIZE: (u32, u32) = (1200, 720);
const OVERVIEW_SIZE: (u32, u32) = (1600, 1200);

/// Which law's figures a recording gets.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    Mif,
    Umif,
}

impl Kind {
    fn of(rec: &Recording) -> Self {
        match rec.scenario.as_ref().map(|s| &s.law) {
            Some(LawConfig::Mif { .. }) => Kind::Mif,
            Some(LawConfig::Umif { .. }) => Kind::Umif,
            // Unknown law: only UMIF's observer produces a non-zero F̂.
            None if rec.ticks.iter().any(|t| t.f_hat.iter().any(|v| *v != 0.0)) => Kind::Umif,
            None => Kind::Mif,
        }
    }

    fn name(self) -> &'static str {
        match self {
            Kind::Mif => "MIF",
            Kind::Umif => "UMIF",
        }
    }
}

/// Every k-th tick, plus the last, so that at most `max` + 1 are kept.
fn decimated<T>(ticks: &[T], max: usize) -> impl Iterator<Item = &T> + Clone {
    let k = ticks.len().div_ceil(max.max(1)).max(1);
    let last = match ticks.len() {
        0 => None,
        n if (n - 1) % k != 0 => ticks.last(),
        _ => None,
    };
    ticks.iter().step_by(k).chain(last)
}

/// What every task's figures start with: refuse an empty recording, make the directory, and
/// have the font.
fn prepare<T>(ticks: &[T], out_dir: &Path) -> Result<()> {
    if ticks.is_empty() {
        return Err(PlotError::NoTicks { which: "the recording" });
    }
    create_dir(out_dir)?;
    draw::ensure_font()
}

/// The directory the figures go into.
fn create_dir(out_dir: &Path) -> Result<()> {
    std::fs::create_dir_all(out_dir).map_err(|source| PlotError::Dir { path: out_dir.to_path_buf(), source })
}

/// (t, f(tick)) over the decimated ticks, finite values only.
fn over_time<T>(ticks: &[T], t: impl Fn(&T) -> f64, f: impl Fn(&T) -> f64) -> Vec<(f64, f64)> {
    decimated(ticks, MAX_POINTS).map(|x| (t(x), f(x))).filter(|p| p.1.is_finite()).collect()
}

/// A circle as a closed polyline of 181 points.
fn circle(c: [f64; 2], r: f64) -> Vec<(f64, f64)> {
    (0..=180)
        .map(|i| i as f64 * std::f64::consts::TAU / 180.0)
        .map(|a| (c[0] + r * a.cos(), c[1] + r * a.sin()))
        .collect()
}

/// (x, y) of `f(tick)` over the decimated ticks, finite points only.
fn path_of(ticks: &[Tick], f: impl Fn(&Tick) -> [f64; 2]) -> Vec<(f64, f64)> {
    decimated(ticks, MAX_POINTS).map(f).filter(|p| p[0].is_finite() && p[1].is_finite()).map(|p| (p[0], p[1])).collect()
}

/// (t, f(tick)) over the decimated ticks, finite points only.
fn time_of(ticks: &[Tick], f: impl Fn(&Tick) -> f64) -> Vec<(f64, f64)> {
    decimated(ticks, MAX_POINTS).map(|t| (t.t, f(t))).filter(|p| p.0.is_finite() && p.1.is_finite()).collect()
}

/// The recording's γ as a legend: from its ticks' `assist` flags.
fn assist_label(rec: &Recording) -> &'static str {
    let on = rec.ticks.iter().filter(|t| t.assist).count();
    if on == rec.ticks.len() {
        "assist on (γ = 1)"
    } else if on == 0 {
        "assist off (γ = 0)"
    } else {
        "assist switched (γ = 0/1)"
    }
}

fn contour_of(rec: &Recording) -> Option<Vec<(f64, f64)>> {
    rec.scenario.as_ref().map(|s| s.field.contour.polyline(360).into_iter().map(|p| (p[0], p[1])).collect())
}

/// " [scenario name]" for titles, or nothing.
fn name_suffix(rec: &Recording) -> String {
    match &rec.scenario {
        Some(s) if !s.name.is_empty() => format!(" [{}]", s.name),
        _ => String::new(),
    }
}

/// The desired path's series: this recording's, and the comparison's when given.
fn desired_series(rec: &Recording, compare: Option<&Recording>, sym: &str) -> Vec<Series> {
    let xi = |t: &Tick| t.xi;
    let label = assist_label(rec);
    let mut out = vec![Series { label: format!("{sym}, {label}"), color: BLUE_, points: path_of(&rec.ticks, xi) }];
    if let Some(c) = compare {
        let mut other = assist_label(c).to_string();
        if other == label {
            other.push_str(", compared run");
        }
        out[0].label = label.to_string();
        out.push(Series { label: other, color: RED_, points: path_of(&c.ticks, xi) });
    }
    out
}

fn components(ticks: &[Tick], sym: &str, n: usize, f: impl Fn(&Tick) -> [f64; 4] + Copy) -> Vec<Series> {
    const AXES: [&str; 2] = ["x", "y"];
    (0..n)
        .map(|i| Series {
            label: if n == 2 { format!("{sym},{}", AXES[i]) } else { format!("{sym},{}", i + 1) },
            color: PALETTE[i % PALETTE.len()],
            points: time_of(ticks, |t| f(t)[i]),
        })
        .collect()
}

fn two(a: [f64; 2]) -> [f64; 4] {
    [a[0], a[1], 0.0, 0.0]
}

/// ‖v‖ clamped to a floor, for a log axis: the floor is the smallest positive norm, but at
/// most 10 decades below the largest.
fn norm_series(ticks: &[Tick], label: &str, color: plotters::style::RGBColor, f: impl Fn(&Tick) -> [f64; 2]) -> Series {
    let mut points = time_of(ticks, |t| {
        let v = f(t);
        v[0].hypot(v[1])
    });
    let hi = points.iter().map(|p| p.1).fold(0.0, f64::max);
    let min_pos = points.iter().map(|p| p.1).filter(|v| *v > 0.0).fold(f64::INFINITY, f64::min);
    let floor = if hi > 0.0 { min_pos.max(hi * 1e-10) } else { 1e-12 };
    for p in &mut points {
        p.1 = p.1.max(floor);
    }
    Series { label: label.to_string(), color, points }
}

/// Draws the thesis' figures for the recording's law into `out_dir`; returns the files.
///
/// `compare`, when given, is overlaid on the desired-path figure (4.2 or 4.9), each
/// recording labelled by its γ. Errors (an empty recording, an unwritable directory) are
/// reported, never panicked on.
pub fn figures(rec: &Recording, compare: Option<&Recording>, out_dir: &Path, format: Format) -> Result<Vec<PathBuf>> {
    figures_with(rec, compare, out_dir, format, Options::default())
}

/// [`figures`], drawn as `options` say.
pub fn figures_with(
    rec: &Recording,
    compare: Option<&Recording>,
    out_dir: &Path,
    format: Format,
    options: Options,
) -> Result<Vec<PathBuf>> {
    if rec.ticks.is_empty() {
        return Err(PlotError::NoTicks { which: "the recording" });
    }
    if compare.is_some_and(|c| c.ticks.is_empty()) {
        return Err(PlotError::NoTicks { which: "the recording to compare with" });
    }
    create_dir(out_dir)?;
    draw::ensure_font()?;

    let kind = Kind::of(rec);
    let law = kind.name();
    let suffix = name_suffix(rec);
    let contour = contour_of(rec);
    let ticks = &rec.ticks[..];
    let (first, xi_sym) = match kind {
        Kind::Mif => (2, "ξ_p"),
        Kind::Umif => (9, "ξ₁"),
    };
    let title = |n: u32, caption: &str| format!("Fig. 4.{n} — {law}: {caption}{suffix}");
    let path_fig = |t: String, series: Vec<Series>| Figure {
        size: PATH_SIZE,
        title: None,
        cols: 1,
        panels: vec![Panel::Path {
            title: t,
            series,
            contour: contour.clone(),
            contour_label: "assist contour",
            axes: draw::METRES,
        }],
    };
    let marks = marks_of(rec);
    let time_fig_scaled = |t: String, y_desc: &str, series: Vec<Series>, log: bool| Figure {
        size: TIME_SIZE,
        title: None,
        cols: 1,
        panels: vec![Panel::Time { title: t, y_desc: y_desc.to_string(), series, log, marks: marks.clone() }],
    };
    let time_fig = |t: String, y_desc: &str, series: Vec<Series>| time_fig_scaled(t, y_desc, series, false);
    let error_fig = |t: String, sym: &str, f: fn(&Tick) -> [f64; 2]| {
        if options.log_errors {
            time_fig_scaled(format!("{t}, log scale"), &format!("|{sym}| (m)"), magnitudes(ticks, sym, f), true)
        } else {
            time_fig(t, &format!("{sym} (m)"), components(ticks, sym, 2, |x| two(f(x))))
        }
    };
    // The compared run beside this one on an error's log panel.
    let error_norms = |sym: &str, color, f: fn(&Tick) -> [f64; 2]| {
        let mut series = vec![norm_series(ticks, &format!("|{sym}|"), color, f)];
        if let Some(c) = compare {
            series[0].label = format!("|{sym}|, this run");
            series.push(norm_series(&c.ticks, &format!("|{sym}|, compared run"), RED_, f));
        }
        series
    };

    let desired_caption = match kind {
        Kind::Mif => "desired end-effector path ξ_p".to_string(),
        Kind::Umif => "desired master path ξ₁".to_string(),
    };
    let mut figs: Vec<(String, Figure)> = vec![
        (
            format!("fig4_{first:02}_desired_path"),
            path_fig(title(first, &desired_caption), desired_series(rec, compare, xi_sym)),
        ),
        (
            format!("fig4_{:02}_master_path", first + 1),
            path_fig(
                title(first + 1, "master end-effector path x_m"),
                vec![Series { label: "x_m".into(), color: BLUE_, points: path_of(ticks, |t| t.x_m) }],
            ),
        ),
        (
            format!("fig4_{:02}_slave_path", first + 2),
            path_fig(
                title(first + 2, "slave end-effector path x_s"),
                vec![Series { label: "x_s".into(), color: ORANGE_, points: path_of(ticks, |t| t.x_s) }],
            ),
        ),
        (
            format!("fig4_{:02}_e11", first + 3),
            error_fig(title(first + 3, "tracking error e₁₁ = ξ − x_m"), "e₁₁", |t| t.e11),
        ),
        (
            format!("fig4_{:02}_e12", first + 4),
            error_fig(title(first + 4, "coordination error e₁₂ = x_s − x_m"), "e₁₂", |t| t.e12),
        ),
        (
            format!("fig4_{:02}_t1", first + 5),
            time_fig(
                title(first + 5, "master task-space force T₁"),
                "T₁ (N)",
                components(ticks, "T₁", 2, |t| two(t.t1)),
            ),
        ),
        (
            format!("fig4_{:02}_t2", first + 6),
            time_fig(
                title(first + 6, "slave task-space force T₂"),
                "T₂ (N)",
                components(ticks, "T₂", 2, |t| two(t.t2)),
            ),
        ),
    ];
    if kind == Kind::Umif {
        figs.push((
            "fig4_16_f_hat".to_string(),
            time_fig(
                title(16, "force observer estimate F_hat of (4.61)"),
                "F_hat (N)",
                components(ticks, "F_hat", 4, |t| t.f_hat),
            ),
        ));
    }
    figs.push((
        "master_slave_paths".to_string(),
        path_fig(
            format!("{law}: master and slave paths overlaid{suffix}"),
            vec![
                Series { label: format!("{xi_sym} (desired)"), color: draw::GREEN_, points: path_of(ticks, |t| t.xi) },
                Series { label: "x_m (master)".into(), color: BLUE_, points: path_of(ticks, |t| t.x_m) },
                Series { label: "x_s (slave)".into(), color: ORANGE_, points: path_of(ticks, |t| t.x_s) },
            ],
        ),
    ));
    figs.push((
        "overview".to_string(),
        Figure {
            size: OVERVIEW_SIZE,
            title: Some(format!("{law} overview{suffix}")),
            cols: 2,
            panels: vec![
                Panel::Path {
                    title: format!("Desired path {xi_sym}"),
                    series: desired_series(rec, compare, xi_sym),
                    contour: contour.clone(),
                    contour_label: "assist contour",
                    axes: draw::METRES,
                },
                Panel::Time {
                    title: "Tracking error |e₁₁|, log scale".into(),
                    y_desc: "|e₁₁| (m)".into(),
                    series: error_norms("e₁₁", BLUE_, |t| t.e11),
                    log: true,
                    marks: marks.clone(),
                },
                Panel::Time {
                    title: "Coordination error |e₁₂|, log scale".into(),
                    y_desc: "|e₁₂| (m)".into(),
                    series: error_norms("e₁₂", if compare.is_some() { BLUE_ } else { ORANGE_ }, |t| t.e12),
                    log: true,
                    marks: marks.clone(),
                },
                Panel::Time {
                    title: "Passivity integral P(t), (4.6)".into(),
                    y_desc: "P (J)".into(),
                    series: vec![Series {
                        label: "P".into(),
                        color: draw::GREEN_,
                        points: time_of(ticks, |t| t.passivity),
                    }],
                    log: false,
                    marks: marks.clone(),
                },
            ],
        },
    ));

    let mut written = Vec::with_capacity(figs.len());
    for (stem, fig) in &figs {
        let path = out_dir.join(format!("{stem}.{}", format.extension()));
        draw::render(fig, &path, format)?;
        written.push(path);
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;
    use teleop_core::sim::scenario::{Scenario, BUILTIN};

    /// A built-in scenario with the given law and γ (found by content, not by name).
    fn builtin_scenario(umif: bool, assist: bool) -> Scenario {
        BUILTIN
            .iter()
            .map(|(name, text)| Scenario::from_toml(text).unwrap_or_else(|e| panic!("{name}: {e}")))
            .find(|sc| matches!(sc.law, LawConfig::Umif { .. }) == umif && sc.law.assist() == assist)
            .expect("a built-in scenario for this law and assist")
    }

    /// A point going round the thesis circle (centre (0.5, −0.2), r = 0.2) from inside it,
    /// with small decaying errors; `scenario` from the built-ins when asked for.
    fn synthetic(with_scenario: bool, n: usize, assist: bool, umif: bool) -> Recording {
        let scenario = with_scenario.then(|| builtin_scenario(umif, assist));
        let h = 20.0 / n as f64;
        let ticks = (0..n)
            .map(|k| {
                let t = k as f64 * h;
                let r = if assist { 0.2 - 0.12 * (-0.5 * t).exp() } else { 0.08 + 0.01 * t };
                let a = 0.6 * t - 0.6;
                let xi = [0.5 + r * a.cos(), -0.2 + r * a.sin()];
                let decay = (-t).exp();
                let e11 = [0.01 * decay * (5.0 * t).cos(), 0.008 * decay * (3.0 * t).sin()];
                let e12 = [0.004 * decay * (4.0 * t).sin(), -0.003 * decay * (2.0 * t).cos()];
                let x_m = [xi[0] - e11[0], xi[1] - e11[1]];
                let x_s = [x_m[0] + e12[0], x_m[1] + e12[1]];
                let f_hat = if umif { [2.0 * decay, -decay, 0.5 * t.sin(), 0.2] } else { [0.0; 4] };
                Tick {
                    k: k as u64,
                    t,
                    q_m: [0.0; 2],
                    qd_m: [0.0; 2],
                    q_s: [0.0; 2],
                    qd_s: [0.0; 2],
                    x_m,
                    xd_m: [0.0; 2],
                    x_s,
                    xd_s: [0.0; 2],
                    f_h: [0.0; 2],
                    f_e: [0.1 * t.sin(), 0.0],
                    t1: [3.0 * (0.6 * t).cos(), 2.0 * (0.6 * t).sin()],
                    t2: [-(0.6 * t).sin(), 1.5 * decay],
                    tau_m: [0.0; 2],
                    tau_s: [0.0; 2],
                    e11,
                    e12,
                    xi,
                    xi_full: [xi[0], xi[1], 0.0, 0.0],
                    f_hat,
                    passivity: 0.5 * (1.0 - decay) + 0.01 * t,
                    assist,
                    held: false,
                    watchdog: false,
                    safe_state: false,
                }
            })
            .collect();
        Recording { scenario, summary_json: None, ticks, events: Vec::new() }
    }

    fn scratch(name: &str) -> PathBuf {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/test-scratch").join(format!("plot-{name}"));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    fn names(files: &[PathBuf]) -> Vec<String> {
        files.iter().map(|p| p.file_name().unwrap().to_string_lossy().into_owned()).collect()
    }

    fn check_pngs(files: &[PathBuf]) {
        for f in files {
            let bytes = std::fs::read(f).unwrap();
            assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n"), "{} is not a PNG", f.display());
            assert!(bytes.len() > 10_000, "{} is only {} bytes", f.display(), bytes.len());
        }
    }

    const UMIF_STEMS: [&str; 10] = [
        "fig4_09_desired_path",
        "fig4_10_master_path",
        "fig4_11_slave_path",
        "fig4_12_e11",
        "fig4_13_e12",
        "fig4_14_t1",
        "fig4_15_t2",
        "fig4_16_f_hat",
        "master_slave_paths",
        "overview",
    ];
    const MIF_STEMS: [&str; 9] = [
        "fig4_02_desired_path",
        "fig4_03_master_path",
        "fig4_04_slave_path",
        "fig4_05_e11",
        "fig4_06_e12",
        "fig4_07_t1",
        "fig4_08_t2",
        "master_slave_paths",
        "overview",
    ];

    fn expected(stems: &[&str], ext: &str) -> Vec<String> {
        stems.iter().map(|s| format!("{s}.{ext}")).collect()
    }

    #[test]
    fn umif_figures_png_and_svg() {
        let rec = synthetic(true, 2000, true, true);
        let dir = scratch("umif-png");
        let files = figures(&rec, None, &dir, Format::Png).unwrap();
        assert_eq!(names(&files), expected(&UMIF_STEMS, "png"));
        assert!(files.iter().all(|f| f.starts_with(&dir) && f.is_file()));
        check_pngs(&files);

        let dir = scratch("umif-svg");
        let files = figures(&rec, None, &dir, Format::Svg).unwrap();
        assert_eq!(names(&files), expected(&UMIF_STEMS, "svg"));
        let svg = std::fs::read_to_string(&files[0]).unwrap();
        assert!(svg.starts_with("<svg"), "{}", &svg[..svg.len().min(100)]);
        assert!(svg.contains("Fig. 4.9 —"), "the title is missing");
        assert!(svg.contains("assist on (γ = 1)") && svg.contains("assist contour") && svg.contains("start"));
        let f16 = std::fs::read_to_string(&files[7]).unwrap();
        assert!(f16.contains("4.16") && f16.contains("F_hat,4"));
        let both = std::fs::read_to_string(&files[8]).unwrap();
        assert!(both.contains("x_m (master)") && both.contains("x_s (slave)") && both.contains("ξ₁ (desired)"));
    }

    /// Every time figure marks the recorded events and the flags' changes, once each; the log
    /// option draws the errors' magnitudes on a log axis.
    #[test]
    fn events_are_marked_and_errors_can_be_drawn_on_a_log_scale() {
        let mut rec = synthetic(true, 2000, true, true);
        for t in &mut rec.ticks[1200..] {
            t.assist = false;
        }
        for t in &mut rec.ticks[1500..1600] {
            t.safe_state = true;
        }
        // An event at the assist's switch (a served session's toggle) names it; the flag's
        // change is not marked again.
        rec.events = vec![
            crate::record::Event { tick: 400, what: "reconfigured".into(), detail: "ks 5".into() },
            crate::record::Event { tick: 1200, what: "assist_off".into(), detail: String::new() },
        ];
        let marks = marks_of(&rec);
        let labels: Vec<&str> = marks.iter().map(|m| m.label.as_str()).collect();
        assert_eq!(labels, ["reconfigured", "assist off", "safe state", "left the safe state"]);
        // At the ticks' own times, whatever rate the scenario names (these ticks are 10 ms apart).
        let at: Vec<f64> = marks.iter().map(|m| m.t).collect();
        assert_eq!(at, [rec.ticks[400].t, rec.ticks[1200].t, rec.ticks[1500].t, rec.ticks[1600].t]);
        rec.events.push(crate::record::Event { tick: 5000, what: "ended".into(), detail: String::new() });
        let past_the_end = marks_of(&rec).last().unwrap().t;
        assert_eq!(past_the_end, 5000.0 / rec.scenario.as_ref().unwrap().run.rate_hz, "an event past the ticks");
        let dir = scratch("marks-svg");
        let files = figures_with(&rec, None, &dir, Format::Svg, Options { log_errors: true }).unwrap();
        let e12 = std::fs::read_to_string(&files[4]).unwrap();
        assert!(e12.contains("log scale") && e12.contains("‖e₁₂‖") && e12.contains("|e₁₂,x|"), "the log figure");
        for label in &labels {
            assert!(e12.contains(label), "{label} not marked on e₁₂");
        }
        let t1 = std::fs::read_to_string(&files[5]).unwrap();
        assert!(t1.contains("left the safe state"), "marks on every time figure");
        let path = std::fs::read_to_string(&files[0]).unwrap();
        assert!(!path.contains("reconfigured"), "no marks on a path");
    }

    #[test]
    fn mif_figures_with_a_comparison() {
        let on = synthetic(true, 2000, true, false);
        let off = synthetic(true, 1500, false, false);
        let dir = scratch("mif-compare-png");
        let files = figures(&on, Some(&off), &dir, Format::Png).unwrap();
        assert_eq!(names(&files), expected(&MIF_STEMS, "png"));
        check_pngs(&files);

        let dir = scratch("mif-compare-svg");
        let files = figures(&on, Some(&off), &dir, Format::Svg).unwrap();
        let svg = std::fs::read_to_string(&files[0]).unwrap();
        assert!(svg.contains("Fig. 4.2 —"));
        assert!(svg.contains("assist on (γ = 1)") && svg.contains("assist off (γ = 0)"), "legends missing");
        let overview = std::fs::read_to_string(files.last().unwrap()).unwrap();
        assert!(overview.contains("MIF overview") && overview.contains("Passivity integral"));
        assert!(overview.contains("|e₁₂|, this run") && overview.contains("|e₁₂|, compared run"), "both runs' errors");
    }

    #[test]
    fn unknown_law_is_inferred_from_the_observer() {
        let mut rec = synthetic(false, 300, true, true);
        assert_eq!(Kind::of(&rec), Kind::Umif);
        for t in &mut rec.ticks {
            t.f_hat = [0.0; 4];
        }
        assert_eq!(Kind::of(&rec), Kind::Mif);
        assert!(contour_of(&rec).is_none());
        let dir = scratch("unknown-svg");
        let files = figures(&rec, None, &dir, Format::Svg).unwrap();
        assert_eq!(names(&files), expected(&MIF_STEMS, "svg"));
        let svg = std::fs::read_to_string(&files[0]).unwrap();
        assert!(!svg.contains("assist contour"));
    }

    #[test]
    fn an_open_contour_is_drawn_clipped() {
        let mut rec = synthetic(true, 400, true, true);
        if let Some(sc) = rec.scenario.as_mut() {
            sc.field.contour = teleop_core::laws::Contour::Line { point: [0.5, -0.2], direction: [1.0, 0.5] };
        }
        let dir = scratch("line-contour-svg");
        let files = figures(&rec, None, &dir, Format::Svg).unwrap();
        let svg = std::fs::read_to_string(&files[0]).unwrap();
        assert!(svg.contains("assist contour"));
    }

    #[test]
    fn errors_are_reported_not_panicked() {
        let empty = Recording::default();
        let dir = scratch("errors");
        let err = figures(&empty, None, &dir, Format::Png).unwrap_err().to_string();
        assert!(err.contains("no ticks"), "{err}");

        let rec = synthetic(true, 50, true, true);
        let err = figures(&rec, Some(&empty), &dir, Format::Png).unwrap_err().to_string();
        assert!(err.contains("compare") && err.contains("no ticks"), "{err}");

        // A directory below a regular file cannot be created.
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("not-a-dir");
        std::fs::write(&file, b"x").unwrap();
        let err = figures(&rec, None, &file.join("sub"), Format::Svg).unwrap_err();
        assert!(format!("{err:#}").contains("cannot create the plot directory"), "{err:#}");
    }

    #[test]
    fn decimation_keeps_every_kth_tick_and_the_last() {
        let rec = synthetic(false, 10_001, true, false);
        let kept: Vec<u64> = decimated(&rec.ticks, 4000).map(|t| t.k).collect();
        assert!(kept.len() <= 4001, "{}", kept.len());
        assert_eq!(kept[0], 0);
        assert_eq!(*kept.last().unwrap(), 10_000);
        let k = kept[1] - kept[0];
        assert!(kept.windows(2).rev().skip(1).all(|w| w[1] - w[0] == k));

        let few: Vec<u64> = decimated(&rec.ticks[..10], 4000).map(|t| t.k).collect();
        assert_eq!(few, (0..10).collect::<Vec<_>>());
        let exact: Vec<u64> = decimated(&rec.ticks[..9], 4).map(|t| t.k).collect();
        assert_eq!(exact, [0, 3, 6, 8]);
        let on_stride: Vec<u64> = decimated(&rec.ticks[..7], 3).map(|t| t.k).collect();
        assert_eq!(on_stride, [0, 3, 6]);
        assert_eq!(decimated::<Tick>(&[], 4000).count(), 0);
    }
}
