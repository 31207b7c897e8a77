//! A slave-side task drawn for a live view, as [`super`] draws a teleoperation session: the
//! same `foxglove.SceneUpdate`, in the task's plane, from a tick and its scenario. Pure.
//!
//! - The whole-arm grasp (Chapter 2): the planar three-link WAM as a line strip from its base
//!   through its link ends (the body points (2.17) at the links' ends), the object disc, the
//!   end effector's desired position x_d (2.29) as a sphere.
//! - The continuum experiment (Chapter 3, Table 3.1) and its whole-arm grasp: the backbone of
//!   the three sections (constant curvature, 16 samples each) from the actuator lengths, with
//!   the desired one (q_d, (3.25)) fainter, in the grasp plane (y, z), and the grasp's object.

use super::*;
use teleop_core::task::{TaskScenario, TaskTick};
use teleop_plants::continuum::contact::in_plane;
use teleop_plants::continuum::kinematics::ContinuumKinematics;

/// The frame the tasks are drawn in.
pub const TASK_FRAME: &str = "task_base";
const M_PER_CM: f64 = 0.01;
const ARM: Color = SLAVE;
const DESIRED: Color = Color { r: 0.902, g: 0.624, b: 0.0, a: 0.35 };

/// What a task's drawing needs of its scenario.
#[derive(Clone, Debug)]
pub enum TaskScene {
    Grasp { order: [(usize, f64); 6], object: Vec<Point> },
    Continuum { kin: Box<ContinuumKinematics>, object: Vec<Point> },
}

impl TaskScene {
    pub fn new(sc: &TaskScenario) -> Self {
        match sc {
            TaskScenario::Grasp(g) => {
                Self::Grasp { order: g.controller.points.points(), object: circle(g.object.centre, g.object.radius) }
            }
            TaskScenario::Continuum(_) => {
                Self::Continuum { kin: Box::new(ContinuumKinematics::octarm()), object: Vec::new() }
            }
            TaskScenario::ContinuumGrasp(g) => {
                let o = &g.object;
                Self::Continuum {
                    kin: Box::new(ContinuumKinematics::octarm()),
                    object: circle([o.centre[0] * M_PER_CM, o.centre[1] * M_PER_CM], o.radius * M_PER_CM),
                }
            }
        }
    }

    /// The task at `tick`, stamped `log_ns`, as JSON into `buf` (cleared first).
    pub fn encode(&self, tick: &TaskTick, log_ns: u64, buf: &mut Vec<u8>) {
        encode_update(&self.update(tick, log_ns), buf);
    }

    /// The frames at `log_ns` (the task's under `world`), as JSON into `buf` (cleared first).
    pub fn encode_frames(&self, log_ns: u64, buf: &mut Vec<u8>) {
        encode_identity_frames(&[TASK_FRAME], log_ns, buf);
    }

    /// The task at `tick` as Foxglove's message: the environment, then the arm.
    pub fn update(&self, tick: &TaskTick, log_ns: u64) -> SceneUpdate {
        let stamp = Time::of(log_ns);
        let line = Line::plain;
        let mut world = Entity::new(stamp, TASK_FRAME, "environment");
        let mut arm = Entity::new(stamp, TASK_FRAME, "slave");
        arm.metadata.push(KeyValue { key: "arm", value: "task".into() });
        let xy = |p: [f64; 2]| Point { x: p[0], y: p[1], z: 0.0 };
        match (self, tick) {
            (Self::Grasp { order, object }, TaskTick::Grasp(t)) => {
                world.lines.push(line(LINE_LOOP, object.clone(), ENVIRONMENT, 0.006));
                let mut body = vec![Point::default()];
                for link in 0..3 {
                    if let Some(i) = order.iter().position(|&(l, s)| l == link && s == 1.0) {
                        body.push(xy([t.points[2 * i], t.points[2 * i + 1]]));
                    }
                }
                arm.lines.push(line(LINE_STRIP, body, ARM, 0.02));
                arm.spheres.push(Sphere::at(t.x_d, 0.025, TARGET));
            }
            (Self::Continuum { kin, .. }, TaskTick::Continuum(t)) => {
                arm.lines.push(line(LINE_STRIP, backbone(kin, &t.q_d), DESIRED, 0.012));
                arm.lines.push(line(LINE_STRIP, backbone(kin, &t.q), ARM, 0.02));
            }
            (Self::Continuum { kin, object }, TaskTick::ContinuumGrasp(t)) => {
                world.lines.push(line(LINE_LOOP, object.clone(), ENVIRONMENT, 0.006));
                arm.lines.push(line(LINE_STRIP, backbone(kin, &t.q_d), DESIRED, 0.012));
                arm.lines.push(line(LINE_STRIP, backbone(kin, &t.q), ARM, 0.02));
            }
            // A tick of another kind than the scenario's: nothing to draw it with.
            _ => {}
        }
        SceneUpdate { deletions: Vec::new(), entities: vec![world, arm] }
    }
}

/// The backbone at actuator lengths `q` (cm): the base, then 16 samples per section, in the
/// grasp plane (m).
fn backbone(kin: &ContinuumKinematics, q: &teleop_core::continuum::controller::Q) -> Vec<Point> {
    let q_m = q * M_PER_CM;
    std::iter::once(Point::default())
        .chain((0..3).flat_map(|s| (1..=16).map(move |k| (s, k as f64 / 16.0))).map(|(s, f)| {
            let p = in_plane(&kin.backbone_point(&q_m, s, f)) * M_PER_CM;
            Point { x: p[0], y: p[1], z: 0.0 }
        }))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each built-in task is drawn from its own tick: the grasp's arm ends where its end
    /// effector is, the continuum backbone starts at its base and bends with its lengths, and
    /// a grasp's object is drawn where the scenario puts it.
    #[test]
    fn every_task_kind_is_drawn_from_its_tick() {
        for (task, _, builtins) in teleop_core::task::TASK_KINDS {
            for (name, _) in builtins.iter() {
                let text = TaskScenario::builtin(name).expect("a built-in");
                let sc = TaskScenario::parse(text, &[]).expect("a task").expect("valid");
                let mut hosted = sc.hosted();
                let mut last = None;
                for _ in 0..200 {
                    hosted.set_running(true);
                    if let Ok(Some((tick, _))) = hosted.tick() {
                        last = Some(tick);
                    }
                }
                let tick = last.unwrap_or_else(|| panic!("{task}/{name} ticked"));
                let scene = TaskScene::new(&sc).update(&tick, 0);
                let arm = &scene.entities[1].lines.last().expect("the arm drawn").points;
                assert!(arm.len() >= 4, "{task}/{name}: {} points", arm.len());
                assert_eq!((arm[0].x, arm[0].y), (0.0, 0.0), "{task}/{name}: from the base");
                assert!(
                    arm.iter().all(|p| p.x.is_finite() && p.y.is_finite() && p.x.hypot(p.y) < 2.0),
                    "{task}/{name}"
                );
                if let (TaskScenario::Grasp(g), TaskTick::Grasp(t)) = (&sc, &tick) {
                    let end = arm.last().unwrap();
                    assert!((end.x - t.x_ee[0]).hypot(end.y - t.x_ee[1]) < 1e-12, "the grasp arm ends at x_ee");
                    let o = &scene.entities[0].lines[0].points[0];
                    assert!(
                        ((o.x - g.object.centre[0]).hypot(o.y - g.object.centre[1]) - g.object.radius).abs() < 1e-12
                    );
                }
            }
        }
    }
}
