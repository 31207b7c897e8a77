//! Figures of the continuum whole-arm grasp (the thesis planned it and drew none) from a
//! recording: the arm's backbone in the grasp plane (from its recorded lengths) at the key
//! moments with the end effector's path and the object; the grasp's progress (‖β‖ against η₀, contact depth, how far the
//! body lies along the object, the worst joint error); and the actuator lengths per section.

use super::draw::{self, Figure, Panel, Series, BLUE_, GREEN_, ORANGE_, RED_};
use super::{Format, MAX_POINTS, PATH_SIZE};
use crate::record::continuum_grasp::GraspRecording;
use plotters::style::RGBColor;
use std::path::{Path, PathBuf};
use teleop_core::continuum::grasp::GraspTick;
use teleop_plants::continuum::contact::in_plane;
use teleop_plants::continuum::kinematics::ContinuumKinematics;

const GREY: RGBColor = RGBColor(120, 120, 120);
const ACTUAL: [RGBColor; 3] = [BLUE_, ORANGE_, GREEN_];
const DESIRED: [RGBColor; 3] = [RGBColor(140, 180, 220), RGBColor(250, 190, 130), RGBColor(150, 210, 150)];

/// The backbone at a tick, from its actuator lengths: the base, then 16 points per section.
fn body_at(kin: &ContinuumKinematics, t: &GraspTick) -> Vec<(f64, f64)> {
    let q_m = t.q * 0.01;
    std::iter::once((0.0, 0.0))
        .chain((0..3).flat_map(|s| (1..=16).map(move |k| (s, k as f64 / 16.0))).map(|(s, f)| {
            let p = in_plane(&kin.backbone_point(&q_m, s, f));
            (p[0], p[1])
        }))
        .collect()
}

pub fn figures(rec: &GraspRecording, out_dir: &Path, format: Format) -> super::Result<Vec<PathBuf>> {
    let ticks = &rec.ticks[..];
    super::prepare(ticks, out_dir)?;
    let (name, o, eta0) = (&rec.scenario.name, &rec.scenario.object, rec.scenario.planner.eta0);
    let kin = ContinuumKinematics::octarm();

    let mut body = vec![Series {
        label: "end effector".into(),
        color: RED_,
        points: super::decimated(ticks, MAX_POINTS).filter(|t| t.grasping).map(|t| (t.x_ee[0], t.x_ee[1])).collect(),
    }];
    body.push(Series {
        label: "contact radius".into(),
        color: GREY,
        points: super::circle(o.centre, o.contact_radius()),
    });
    let poses = [
        ("planner starts", ticks.iter().find(|t| t.grasping), RGBColor(190, 190, 190)),
        ("first contact", ticks.iter().find(|t| t.touching > 0), RGBColor(130, 130, 130)),
        ("stop rule", ticks.iter().find(|t| t.stopped), RGBColor(70, 70, 70)),
        ("end", ticks.last(), RGBColor(0, 0, 0)),
    ];
    for (label, t, color) in poses {
        if let Some(t) = t {
            body.push(Series { label: format!("body at {label} (t = {:.1} s)", t.t), color, points: body_at(&kin, t) });
        }
    }
    let body = Figure {
        size: PATH_SIZE,
        title: None,
        cols: 1,
        panels: vec![Panel::Path {
            title: format!("The body in the grasp plane (y, z in cm), the object dashed — {name}"),
            series: body,
            contour: Some(super::circle(o.centre, o.radius)),
            contour_label: "object",
            axes: ["y (cm)", "z (cm)"],
        }],
    };

    let time = |title: &str, y: &str, series: Vec<Series>| Panel::Time {
        title: title.to_string(),
        y_desc: y.to_string(),
        series,
        log: false,
        marks: Vec::new(),
    };
    let one = |label: &str, color, f: &dyn Fn(&GraspTick) -> f64| {
        vec![Series { label: label.to_string(), color, points: super::over_time(ticks, |t| t.t, f) }]
    };
    let mut beta = one("|β|", BLUE_, &|t| t.beta_norm);
    beta.push(Series { label: "η₀".into(), color: GREY, points: super::over_time(ticks, |t| t.t, |_| eta0) });
    let progress = Figure {
        size: (1200, 1300),
        title: Some(format!("Grasp progress — {name}")),
        cols: 1,
        panels: vec![
            time("|β| of (3.37) and the stop rule's η₀", "cm²", beta),
            time(
                "deepest backbone sample into the contact radius (≤ 0: clear)",
                "cm",
                one("depth", RED_, &|t| t.depth),
            ),
            time(
                &format!("body along the object (within {} cm of the contact radius)", rec.scenario.goal.gap),
                "deg",
                one("wrap", GREEN_, &|t| t.wrap.to_degrees()),
            ),
            time("largest joint tracking error", "cm", one("max |e₁|", ORANGE_, &|t| t.e1.amax())),
        ],
    };

    let lengths = Figure {
        size: (1200, 1100),
        title: Some(format!("Actual (dark) and desired (light) actuator lengths — {name}")),
        cols: 1,
        panels: (0..3)
            .map(|s| {
                let series = (0..3)
                    .flat_map(|a| {
                        let j = 3 * s + a;
                        [
                            Series {
                                label: format!("q{}", j + 1),
                                color: ACTUAL[a],
                                points: super::over_time(ticks, |t| t.t, |t| t.q[j]),
                            },
                            Series {
                                label: format!("q{}_d", j + 1),
                                color: DESIRED[a],
                                points: super::over_time(ticks, |t| t.t, |t| t.q_d[j]),
                            },
                        ]
                    })
                    .collect();
                time(&format!("section {}", s + 1), "length (cm)", series)
            })
            .collect(),
    };

    let mut written = Vec::new();
    for (stem, fig) in [("grasp_body", body), ("grasp_progress", progress), ("grasp_lengths", lengths)] {
        let path = out_dir.join(format!("{stem}.{}", format.extension()));
        draw::render(&fig, &path, format)?;
        written.push(path);
    }
    Ok(written)
}
