//! Figures of a 3-D teleoperation run (the Chapter 4 laws in n = 3) from a recording:
//!
//! * `fig3d_01_paths`: ξ, x_m and x_s projected on the x–y, x–z and y–z planes, with the
//!   assist contour projected likewise (dashed), each view with equal metres per pixel;
//! * `fig3d_02_errors`: the coordination error |e₁₂| = |x_s − x_m|, the tracking error
//!   |e₁₁| = |ξ − x_m| (Euclidean norms), and how far ξ is from the assist contour (mm);
//! * `fig3d_03_forces`: the operator's force F_H and the environment's F_E, per axis (N);
//! * `fig3d_04_passivity_contact`: the passivity integral P(t) of (4.6) (J) and the tool's
//!   deepest penetration into the environment (mm).
//!
//! Colours are those of the planar figures (ξ green, the master blue, the slave orange); every
//! time panel marks the recorded events and where the assist was switched, and says so in its
//! title when what it shows is zero throughout the run.

use super::draw::{self, Figure, Mark, Panel, Series, BLUE_, GREEN_, ORANGE_, PALETTE, RED_};
use super::{Format, MAX_POINTS};
use crate::record::task::RecordingOf;
use nalgebra::Vector3;
use std::path::{Path, PathBuf};
use teleop_core::spatial::task::Teleop3;
use teleop_core::spatial::Tick3;

/// Three path views side by side.
const PATHS_SIZE: (u32, u32) = (2100, 820);
/// Stacked time panels: three, and two.
const THREE_SIZE: (u32, u32) = (1200, 1300);
const TWO_SIZE: (u32, u32) = (1200, 1000);
const MM_PER_M: f64 = 1000.0;
/// At most this many marks on a time panel.
const MAX_MARKS: usize = 24;
/// Chords of the drawn contour.
const CONTOUR_CHORDS: usize = 360;

/// The projections drawn: the two coordinates kept, and their axes.
const VIEWS: [(usize, usize, [&str; 2], &str); 3] = [
    (0, 1, ["x (m)", "y (m)"], "x–y (from above)"),
    (0, 2, ["x (m)", "z (m)"], "x–z (from the side)"),
    (1, 2, ["y (m)", "z (m)"], "y–z (from the front)"),
];

/// The recording's figures, drawn into `out_dir`; the files written, in order.
pub fn figures(rec: &RecordingOf<Teleop3>, out_dir: &Path, format: Format) -> super::Result<Vec<PathBuf>> {
    let ticks = &rec.ticks[..];
    super::prepare(ticks, out_dir)?;
    let sc = &rec.scenario;
    let name = &sc.name;
    let law = sc.law.name();
    let xi_sym = match sc.law {
        teleop_core::spatial::scenario::Law3Config::Mif { .. } => "ξ_d",
        teleop_core::spatial::scenario::Law3Config::Umif { .. } => "ξ₁",
    };
    let contour = sc.contour();
    let marks = marks_of(rec);

    // The paths, in three projections.
    let polyline = contour.polyline(CONTOUR_CHORDS);
    let panels = VIEWS
        .iter()
        .map(|&(a, b, axes, view)| {
            let path = |f: fn(&Tick3) -> [f64; 3]| -> Vec<(f64, f64)> {
                super::decimated(ticks, MAX_POINTS)
                    .map(f)
                    .filter(|p| p[a].is_finite() && p[b].is_finite())
                    .map(|p| (p[a], p[b]))
                    .collect()
            };
            Panel::Path {
                title: view.to_string(),
                series: vec![
                    Series { label: format!("{xi_sym} (desired)"), color: GREEN_, points: path(|t| t.xi) },
                    Series { label: "x_m (master)".into(), color: BLUE_, points: path(|t| t.x_m) },
                    Series { label: "x_s (slave)".into(), color: ORANGE_, points: path(|t| t.x_s) },
                ],
                contour: Some(polyline.iter().map(|p| (p[a], p[b])).collect()),
                contour_label: "assist contour",
                axes,
            }
        })
        .collect();
    let paths = Figure {
        size: PATHS_SIZE,
        title: Some(format!("{law} in 3-D: desired, master and slave paths, projected — {name}")),
        cols: 3,
        panels,
    };

    // A quantity that stays zero (no hand on the device, nothing touched) says so: its axis
    // alone would be a line at 0 on a scale of micro-units.
    let time = |title: &str, y: &str, series: Vec<Series>| Panel::Time {
        title: match series.iter().all(|s| s.points.iter().all(|p| p.1 == 0.0)) {
            true => format!("{title} — zero throughout"),
            false => title.to_string(),
        },
        y_desc: y.to_string(),
        series,
        log: false,
        marks: marks.clone(),
    };
    let one = |label: &str, color, f: &dyn Fn(&Tick3) -> f64| {
        vec![Series { label: label.to_string(), color, points: super::over_time(ticks, |t| t.t, f) }]
    };
    let norm_mm = |v: [f64; 3]| Vector3::from(v).norm() * MM_PER_M;
    let errors = Figure {
        size: THREE_SIZE,
        title: Some(format!("{law} in 3-D: errors — {name}")),
        cols: 1,
        panels: vec![
            time("coordination error |e₁₂| = |x_s − x_m|", "|e₁₂| (mm)", one("|e₁₂|", ORANGE_, &|t| norm_mm(t.e12))),
            time(
                &format!("tracking error |e₁₁| = |{xi_sym} − x_m|"),
                "|e₁₁| (mm)",
                one("|e₁₁|", BLUE_, &|t| norm_mm(t.e11)),
            ),
            time(
                &format!("distance of {xi_sym} from the assist contour"),
                "distance (mm)",
                one("distance", GREEN_, &|t| contour.distance(&Vector3::from(t.xi)) * MM_PER_M),
            ),
        ],
    };

    let components = |sym: &str, f: fn(&Tick3) -> [f64; 3]| -> Vec<Series> {
        ["x", "y", "z"]
            .iter()
            .enumerate()
            .map(|(i, axis)| Series {
                label: format!("{sym},{axis}"),
                color: PALETTE[i],
                points: super::over_time(ticks, |t| t.t, |t| f(t)[i]),
            })
            .collect()
    };
    let forces = Figure {
        size: TWO_SIZE,
        title: Some(format!("{law} in 3-D: forces — {name}")),
        cols: 1,
        panels: vec![
            time("operator's force on the master F_H", "F_H (N)", components("F_H", |t| t.f_h)),
            time("environment's force on the slave F_E", "F_E (N)", components("F_E", |t| t.f_e)),
        ],
    };

    let passivity_contact = Figure {
        size: TWO_SIZE,
        title: Some(format!("{law} in 3-D: passivity and contact — {name}")),
        cols: 1,
        panels: vec![
            time("passivity integral P(t), (4.6)", "P (J)", one("P", GREEN_, &|t| t.passivity)),
            time(
                "deepest penetration of the slave's tool into the environment",
                "depth (mm)",
                one("depth", RED_, &|t| t.depth * MM_PER_M),
            ),
        ],
    };

    let mut written = Vec::new();
    for (stem, fig) in [
        ("fig3d_01_paths", paths),
        ("fig3d_02_errors", errors),
        ("fig3d_03_forces", forces),
        ("fig3d_04_passivity_contact", passivity_contact),
    ] {
        let path = out_dir.join(format!("{stem}.{}", format.extension()));
        draw::render(&fig, &path, format)?;
        written.push(path);
    }
    Ok(written)
}

/// What happened when: the recording's events (a served session's) and where the ticks' flags
/// say the assist was switched, unless an event within a tick says so already. Each at its
/// tick's time, or by the scenario's rate for a tick the recording lacks.
fn marks_of(rec: &RecordingOf<Teleop3>) -> Vec<Mark> {
    let rate = rec.scenario.run.rate_hz;
    let time_of = |k: u64| match rec.ticks.binary_search_by_key(&k, |t| t.k) {
        Ok(i) => rec.ticks[i].t,
        Err(_) => k as f64 / rate,
    };
    let mut marks: Vec<(u64, String)> = rec.events.iter().map(|e| (e.tick, e.what.replace('_', " "))).collect();
    let near_event = |k: u64| rec.events.iter().any(|e| e.tick.abs_diff(k) <= 1);
    for w in rec.ticks.windows(2) {
        if w[0].assist != w[1].assist && !near_event(w[1].k) {
            marks.push((w[1].k, if w[1].assist { "assist on" } else { "assist off" }.into()));
        }
    }
    marks.sort_by_key(|m| m.0);
    marks.truncate(MAX_MARKS);
    marks.into_iter().map(|(k, label)| Mark { t: time_of(k), label }).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::Recorder;
    use teleop_core::spatial::scenario::{Scenario3, BUILTIN};
    use teleop_core::task::{self, TaskKind};

    const STEMS: [(&str, (u32, u32)); 4] = [
        ("fig3d_01_paths", PATHS_SIZE),
        ("fig3d_02_errors", THREE_SIZE),
        ("fig3d_03_forces", TWO_SIZE),
        ("fig3d_04_passivity_contact", TWO_SIZE),
    ];

    fn scratch(name: &str) -> PathBuf {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/test-scratch").join(format!("plot-3d-{name}"));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    /// A run of `seconds` of the built-in `text`, recorded to `dir` and read back as the
    /// `plot` command reads it.
    fn recorded(text: &str, seconds: f64, dir: &Path) -> RecordingOf<Teleop3> {
        let mut sc = Scenario3::from_toml(text).unwrap();
        Teleop3::set_timing(&mut sc, None, Some(seconds));
        std::fs::create_dir_all(dir).unwrap();
        let path = dir.join(format!("{}.mcap", sc.name));
        let mut rec = Recorder::<Tick3>::create_for(&path, &task::to_toml::<Teleop3>(&sc), sc.run.rate_hz).unwrap();
        let summary = task::run::<Teleop3>(&sc, |t| rec.write(t).unwrap());
        assert_eq!(summary.error, None, "{}", sc.name);
        rec.finish(&summary).unwrap();
        crate::record::task::read::<Teleop3>(&path).unwrap()
    }

    /// The image's size, from a PNG whose every chunk is whole and checksummed, from its
    /// header through its image data to its end.
    fn png_size(bytes: &[u8]) -> Result<(u32, u32), String> {
        let rest = bytes.strip_prefix(b"\x89PNG\r\n\x1a\n").ok_or("no PNG signature")?;
        let be = |b: &[u8]| u32::from_be_bytes([b[0], b[1], b[2], b[3]]);
        let (mut at, mut size, mut data, mut end) = (0, None, 0usize, false);
        while at < rest.len() {
            let len = be(rest.get(at..at + 4).ok_or("a cut chunk length")?) as usize;
            let chunk = rest.get(at + 4..at + 8 + len).ok_or("a cut chunk")?;
            let crc = be(rest.get(at + 8 + len..at + 12 + len).ok_or("a cut checksum")?);
            if crc32fast::hash(chunk) != crc {
                return Err(format!("a bad checksum on {:?}", String::from_utf8_lossy(&chunk[..4])));
            }
            match &chunk[..4] {
                b"IHDR" if at == 0 && len == 13 => size = Some((be(&chunk[4..8]), be(&chunk[8..12]))),
                b"IDAT" => data += len,
                b"IEND" => end = true,
                _ => {}
            }
            at += 12 + len;
        }
        match (size, data > 0, end) {
            (Some(size), true, true) => Ok(size),
            _ => Err(format!("header {size:?}, {data} bytes of image data, end {end}")),
        }
    }

    /// Every built-in 3-D scenario, two seconds of it recorded and read back, gets its four
    /// figures: whole PNGs of their figure's size, or SVGs that name the run and its views.
    #[test]
    fn every_built_in_3d_run_is_drawn_from_its_recording() {
        for (name, text) in BUILTIN {
            let dir = scratch(name);
            let rec = recorded(text, 2.0, &dir);
            assert_eq!(rec.ticks.len(), 2000, "{name}");
            let files = figures(&rec, &dir.join("png"), Format::Png).unwrap();
            let stems: Vec<String> = STEMS.iter().map(|(s, _)| format!("{s}.png")).collect();
            let got: Vec<String> = files.iter().map(|f| f.file_name().unwrap().to_string_lossy().into()).collect();
            assert_eq!(got, stems, "{name}");
            for (f, (_, size)) in files.iter().zip(STEMS) {
                let bytes = std::fs::read(f).unwrap();
                assert!(bytes.len() > 10_000, "{} is only {} bytes", f.display(), bytes.len());
                assert_eq!(png_size(&bytes), Ok(size), "{}", f.display());
            }

            let files = figures(&rec, &dir.join("svg"), Format::Svg).unwrap();
            assert_eq!(files.len(), STEMS.len(), "{name}");
            let svg: Vec<String> = files.iter().map(|f| std::fs::read_to_string(f).unwrap()).collect();
            assert!(svg.iter().all(|s| s.starts_with("<svg") && s.contains(*name)), "{name}: every figure named");
            for view in ["x–y", "x–z", "y–z", "assist contour", "x_m (master)", "x_s (slave)", "start"] {
                assert!(svg[0].contains(view), "{name}: the paths lack {view:?}");
            }
            assert!(svg[1].contains("|e₁₂| (mm)") && svg[1].contains("from the assist contour"), "{name}");
            assert!(svg[2].contains("F_E,z") && svg[2].contains("F_H,x"), "{name}");
            assert!(svg[3].contains("P (J)") && svg[3].contains("depth (mm)"), "{name}");
            let untouched = rec.scenario.environment.objects.is_empty();
            assert_eq!(svg[3].contains("zero throughout"), untouched, "{name}: a depth of zero said so");
            let _ = std::fs::remove_dir_all(&dir);
        }
    }

    /// Events and the assist's switches are marked on the time panels, once each; an empty
    /// recording is refused, not drawn.
    #[test]
    fn events_are_marked_and_an_empty_recording_is_refused() {
        let dir = scratch("marks");
        let mut rec = recorded(BUILTIN[0].1, 0.5, &dir);
        for t in &mut rec.ticks[200..] {
            t.assist = false;
        }
        for t in &mut rec.ticks[400..] {
            t.assist = true;
        }
        rec.events = vec![crate::record::Event { tick: 400, what: "assist_on".into(), detail: String::new() }];
        let marks = marks_of(&rec);
        let labels: Vec<&str> = marks.iter().map(|m| m.label.as_str()).collect();
        assert_eq!(labels, ["assist off", "assist on"]);
        assert_eq!(marks.iter().map(|m| m.t).collect::<Vec<_>>(), [rec.ticks[200].t, rec.ticks[400].t]);
        let files = figures(&rec, &dir.join("svg"), Format::Svg).unwrap();
        let errors = std::fs::read_to_string(&files[1]).unwrap();
        assert!(errors.contains("assist off") && errors.contains("assist on"), "marks on a time figure");
        let paths = std::fs::read_to_string(&files[0]).unwrap();
        assert!(!paths.contains("assist off"), "no marks on a path");

        rec.ticks.clear();
        let err = figures(&rec, &dir.join("empty"), Format::Png).unwrap_err().to_string();
        assert!(err.contains("no ticks"), "{err}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
