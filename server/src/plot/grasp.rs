//! The thesis' figures 2.3–2.6 from a grasp recording: desired and actual joint angles, the
//! joint tracking error, the joint torques, and the paths of the six points with the object —
//! plus the arm drawn at the start, at first contact and at the end.

use super::draw::{self, Figure, Panel, Series, BLUE_, GREEN_, ORANGE_, PALETTE, RED_};
use super::{Format, MAX_POINTS, PATH_SIZE, TIME_SIZE};
use crate::record::grasp::GraspRecording;
use plotters::style::RGBColor;
use std::path::{Path, PathBuf};
use teleop_core::grasp::GraspTick;

const PURPLE: RGBColor = RGBColor(148, 103, 189);
const BROWN: RGBColor = RGBColor(140, 86, 75);
const GREY: RGBColor = RGBColor(120, 120, 120);
const SIX: [RGBColor; 6] = [BLUE_, ORANGE_, GREEN_, RED_, PURPLE, BROWN];

/// A joint quantity of a tick.
type JointOf = dyn Fn(&GraspTick, usize) -> f64;

fn decimated(ticks: &[GraspTick]) -> impl Iterator<Item = &GraspTick> + Clone {
    super::decimated(ticks, MAX_POINTS)
}

/// The arm's centre line at a tick: base, elbow, wrist, end effector (found in the recorded
/// points through the scenario's point order).
fn arm_at(t: &GraspTick, order: &[(usize, f64); 6]) -> Vec<(f64, f64)> {
    let mut line = vec![(0.0, 0.0)];
    for link in 0..3 {
        if let Some(i) = order.iter().position(|&(l, s)| l == link && s == 1.0) {
            line.push((t.points[2 * i], t.points[2 * i + 1]));
        }
    }
    line
}

pub fn figures(rec: &GraspRecording, out_dir: &Path, format: Format) -> super::Result<Vec<PathBuf>> {
    let ticks = &rec.ticks[..];
    super::prepare(ticks, out_dir)?;
    let name = &rec.scenario.name;
    let time_panel = |title: String, y: &str, series: Vec<Series>| Panel::Time {
        title,
        y_desc: y.to_string(),
        series,
        log: false,
        marks: Vec::new(),
    };
    let per_joint = |caption: &str, y: &str, f: &JointOf, desired: Option<&JointOf>| Figure {
        size: (1200, 1100),
        title: Some(format!("{caption} — {name}")),
        cols: 1,
        panels: (0..3)
            .map(|j| {
                let mut series = vec![Series {
                    label: format!("q{}", j + 1),
                    color: BLUE_,
                    points: super::over_time(ticks, |t| t.t, |t| f(t, j)),
                }];
                if let Some(d) = desired {
                    series.push(Series {
                        label: format!("q{}_d", j + 1),
                        color: ORANGE_,
                        points: super::over_time(ticks, |t| t.t, |t| d(t, j)),
                    });
                }
                time_panel(format!("joint {}", j + 1), y, series)
            })
            .collect(),
    };
    let deg = |v: f64| v.to_degrees();
    let fig3 = per_joint(
        "Fig. 2.3 — desired and actual joint angles",
        "angle (deg)",
        &|t, j| t.q[j].to_degrees(),
        Some(&|t: &GraspTick, j: usize| t.q_d[j].to_degrees()),
    );
    let fig4 = Figure {
        size: TIME_SIZE,
        title: None,
        cols: 1,
        panels: vec![time_panel(
            format!("Fig. 2.4 — joint tracking error e₁ = q_d − q — {name}"),
            "e₁ (deg)",
            (0..3)
                .map(|j| Series {
                    label: format!("e₁,{}", j + 1),
                    color: PALETTE[j],
                    points: super::over_time(ticks, |t| t.t, |t| deg(t.e1[j])),
                })
                .collect(),
        )],
    };
    let fig5 = Figure {
        size: TIME_SIZE,
        title: None,
        cols: 1,
        panels: vec![time_panel(
            format!("Fig. 2.5 — joint torques τ — {name}"),
            "τ (N·m)",
            (0..3)
                .map(|j| Series {
                    label: format!("τ{}", j + 1),
                    color: PALETTE[j],
                    points: super::over_time(ticks, |t| t.t, |t| t.tau[j]),
                })
                .collect(),
        )],
    };
    let names = ["mid 1", "elbow", "mid 2", "wrist", "mid 3", "end effector"];
    let order = rec.scenario.controller.points.points();
    let mut series: Vec<Series> = order
        .iter()
        .enumerate()
        .map(|(i, &(link, s))| {
            // Index into the recorded points (always in the scenario's order).
            let label = names[link * 2 + usize::from(s == 1.0)];
            Series {
                label: label.to_string(),
                color: SIX[i],
                points: decimated(ticks).map(|t| (t.points[2 * i], t.points[2 * i + 1])).collect(),
            }
        })
        .collect();
    let o = &rec.scenario.object;
    series.push(Series {
        label: "contact radius".into(),
        color: GREY,
        points: super::circle(o.centre, o.radius + o.half_width),
    });
    let first_contact = ticks.iter().find(|t| t.depth.iter().any(|d| *d > 0.0));
    let poses = [
        ("arm at start", ticks.first(), RGBColor(170, 170, 170)),
        ("arm at first contact", first_contact, RGBColor(100, 100, 100)),
        ("arm at the end", ticks.last(), RGBColor(20, 20, 20)),
    ];
    for (label, t, color) in poses {
        if let Some(t) = t {
            series.push(Series { label: format!("{label} (t = {:.1} s)", t.t), color, points: arm_at(t, &order) });
        }
    }
    let fig6 = Figure {
        size: PATH_SIZE,
        title: None,
        cols: 1,
        panels: vec![Panel::Path {
            title: format!("Fig. 2.6 — paths of the six points, the object (dashed) — {name}"),
            series,
            contour: Some(super::circle(o.centre, o.radius)),
            contour_label: "object",
            axes: draw::METRES,
        }],
    };
    let mut written = Vec::new();
    for (stem, fig) in [
        ("fig2_03_joint_angles", fig3),
        ("fig2_04_tracking_error", fig4),
        ("fig2_05_torques", fig5),
        ("fig2_06_points", fig6),
    ] {
        let path = out_dir.join(format!("{stem}.{}", format.extension()));
        draw::render(&fig, &path, format)?;
        written.push(path);
    }
    Ok(written)
}
