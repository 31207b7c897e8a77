//! A slave-side task drawn for a live view, as [`super`] draws a teleoperation session: the
//! same `foxglove.SceneUpdate`, in the task's plane (in space for a 3-D one), from a tick and its
//! scenario. Pure.
//!
//! - The whole-arm grasp (Chapter 2): the planar three-link WAM as a line strip from its base
//!   through its link ends (the body points (2.17) at the links' ends), the object disc, the
//!   end effector's desired position x_d (2.29) as a sphere.
//! - The continuum experiment (Chapter 3, Table 3.1) and its whole-arm grasp: the backbone of
//!   the three sections (constant curvature, 16 samples each) from the actuator lengths, with
//!   the desired one (q_d, (3.25)) fainter, in the grasp plane (y, z), and the grasp's object.
//! - The 3-D teleoperation session (Chapter 4 in n = 3), in space: the slave WAM as a line
//!   strip from its base through every joint's origin to its tool, the desk device (the
//!   master) likewise and fainter, each from where its base sits in the task frame; the assist
//!   contour; the environment's planes (a 0.4 m square about their point), balls and boxes
//!   (their twelve edges); and the master's desired trajectory ξ as a small sphere.

use super::*;
use teleop_core::task::{TaskScenario, TaskTick};
use teleop_plants::continuum::contact::in_plane;
use teleop_plants::continuum::kinematics::ContinuumKinematics;
use teleop_plants::spatial::environment::Object3;
use teleop_plants::spatial::SpatialChain;

/// The frame the tasks are drawn in.
pub const TASK_FRAME: &str = "task_base";
const M_PER_CM: f64 = 0.01;
const ARM: Color = SLAVE;
const DESIRED: Color = Color { r: 0.902, g: 0.624, b: 0.0, a: 0.35 };
/// The 3-D session's master, fainter than the slave it commands.
const MASTER_3D: Color = Color { a: 0.45, ..MASTER };
/// The environment's balls: see-through, so that the tool shows inside one.
const BALL: Color = Color { a: 0.3, ..ENVIRONMENT };
/// Half the side of the square a plane is drawn as (m): planes are infinite.
const PLANE_HALF_SIDE: f64 = 0.2;

/// What a task's drawing needs of its scenario.
#[derive(Clone, Debug)]
pub enum TaskScene {
    Grasp {
        order: [(usize, f64); 6],
        object: Vec<Point>,
    },
    Continuum {
        kin: Box<ContinuumKinematics>,
        object: Vec<Point>,
    },
    /// Both arms' chains with their bases in the task frame, and what does not move: the
    /// assist contour and the environment's outlines (lines) and balls (spheres).
    Teleop3 {
        master: Box<SpatialChain<3>>,
        slave: Box<SpatialChain<4>>,
        bases: [[f64; 3]; 2],
        world: Vec<Line>,
        balls: Vec<Sphere>,
    },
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
            TaskScenario::Teleop3(sc) => {
                let (world, balls) = environment3(sc);
                Self::Teleop3 {
                    master: Box::new(sc.master.chain::<3>()),
                    slave: Box::new(sc.slave.chain::<4>()),
                    bases: [sc.master.base, sc.slave.base],
                    world,
                    balls,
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
            (Self::Teleop3 { master, slave, bases, world: outlines, balls }, TaskTick::Teleop3(t)) => {
                world.lines.extend(outlines.iter().cloned());
                world.spheres.extend(balls.iter().copied());
                arm.lines.push(line(LINE_STRIP, spatial_arm(master, &t.q_m, bases[0]), MASTER_3D, 0.012));
                arm.lines.push(line(LINE_STRIP, spatial_arm(slave, &t.q_s, bases[1]), ARM, 0.02));
                arm.spheres.push(ball(t.xi, 0.015, TARGET));
            }
            // A tick of another kind than the scenario's: nothing to draw it with.
            _ => {}
        }
        SceneUpdate { deletions: Vec::new(), entities: vec![world, arm] }
    }
}

fn point(p: [f64; 3]) -> Point {
    Point { x: p[0], y: p[1], z: p[2] }
}

/// A sphere of `diameter` about `centre`, in space.
fn ball(centre: [f64; 3], diameter: f64, color: Color) -> Sphere {
    Sphere {
        pose: Pose { position: point(centre), ..Pose::IDENTITY },
        size: Point { x: diameter, y: diameter, z: diameter },
        color,
    }
}

/// A spatial arm at joint angles `q`: its base (at `base` in the task frame), every joint's
/// origin, then its tool point.
fn spatial_arm<const N: usize>(chain: &SpatialChain<N>, q: &[f64; N], base: [f64; 3]) -> Vec<Point> {
    let q = nalgebra::SVector::<f64, N>::from(*q);
    let base = nalgebra::Vector3::from(base);
    std::iter::once(base)
        .chain(chain.link_poses(&q).iter().map(|(_, origin)| base + origin))
        .chain(std::iter::once(base + chain.tool_position(&q)))
        .map(|p| point(p.into()))
        .collect()
}

/// What does not move in a 3-D session's drawing: the assist contour (90 chords), then each
/// plane's square and each box's edges as lines, and the balls as spheres.
fn environment3(sc: &teleop_core::spatial::Scenario3) -> (Vec<Line>, Vec<Sphere>) {
    let line = Line::plain;
    let contour = sc.contour().polyline(90).into_iter().map(point).collect();
    let mut lines = vec![line(LINE_LOOP, contour, CONTOUR, 0.004)];
    let mut balls = Vec::new();
    for o in &sc.environment.objects {
        match *o {
            Object3::Plane { point: p, normal, .. } => {
                let (u, v) = teleop_plants::spatial::operator::plane_basis(&normal.into());
                let (p, u, v) = (nalgebra::Vector3::from(p), u * PLANE_HALF_SIDE, v * PLANE_HALF_SIDE);
                let square = [p + u + v, p - u + v, p - u - v, p + u - v].map(|c| point(c.into()));
                lines.push(line(LINE_LOOP, square.to_vec(), ENVIRONMENT, 0.004));
            }
            Object3::Sphere { centre, radius, .. } => {
                balls.push(ball(centre, 2.0 * radius, BALL));
            }
            Object3::Box { centre, half_extents: h, .. } => {
                // Corner i has the sign of bit k of i on axis k.
                let corner =
                    |i: usize| point(std::array::from_fn(|k| centre[k] + if i >> k & 1 == 1 { h[k] } else { -h[k] }));
                // The faces z = −h and z = +h round their edges, then the four edges between them.
                for z in [0, 4] {
                    lines.push(line(LINE_LOOP, [0, 1, 3, 2].map(|i| corner(i + z)).to_vec(), ENVIRONMENT, 0.004));
                }
                for i in 0..4 {
                    lines.push(line(LINE_STRIP, vec![corner(i), corner(i + 4)], ENVIRONMENT, 0.004));
                }
            }
        }
    }
    (lines, balls)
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
                if let (TaskScenario::Teleop3(sc), TaskTick::Teleop3(t)) = (&sc, &tick) {
                    let end = arm.last().unwrap();
                    let off = (end.x - t.x_s[0]).abs().max((end.y - t.x_s[1]).abs()).max((end.z - t.x_s[2]).abs());
                    assert!(off < 1e-9, "{name}: the slave ends {off} m from x_s");
                    let start = arm[0];
                    assert_eq!([start.x, start.y, start.z], sc.slave.base, "{name}: from the slave's base");
                    let lines = &scene.entities[1].lines;
                    let master = &lines[lines.len() - 2].points;
                    let tool = master.last().unwrap();
                    let off = (tool.x - t.x_m[0]).abs().max((tool.y - t.x_m[1]).abs()).max((tool.z - t.x_m[2]).abs());
                    assert!(master.len() == 5 && off < 1e-9, "{name}: the master ends {off} m from x_m");
                    assert_eq!([master[0].x, master[0].y, master[0].z], sc.master.base, "{name}");
                    let xi = scene.entities[1].spheres[0].pose.position;
                    assert_eq!([xi.x, xi.y, xi.z], t.xi, "{name}: ξ drawn");
                    // The contour in space, every point on the scenario's.
                    let contour = &scene.entities[0].lines[0].points;
                    let c = sc.contour();
                    assert!(
                        contour.iter().all(|p| c.distance(&nalgebra::Vector3::new(p.x, p.y, p.z)) < 1e-12),
                        "{name}: the contour"
                    );
                    assert!(contour.iter().any(|p| p.z != 0.0), "{name}: drawn in space");
                }
            }
        }
    }

    /// A 3-D session's environment is drawn in space: a plane as a square about its point
    /// in its plane, a ball as a sphere, a box as its twelve edges.
    #[test]
    fn the_3d_environment_is_drawn_in_space() {
        use teleop_core::spatial::{Scenario3, Session3};
        let mut sc = Scenario3::from_toml(teleop_core::spatial::scenario::BUILTIN[1].1).unwrap();
        let (k, b) = (1e3, 10.0);
        sc.environment.objects = vec![
            Object3::Plane { point: [0.6, 0.1, 0.2], normal: [0.0, 1.0, 1.0], stiffness: k, damping: b },
            Object3::Sphere { centre: [0.5, -0.2, 0.3], radius: 0.05, stiffness: k, damping: b },
            Object3::Box { centre: [0.7, 0.0, 0.1], half_extents: [0.1, 0.05, 0.02], stiffness: k, damping: b },
        ];
        let tick = TaskTick::Teleop3(Session3::new(&sc).unwrap().tick().unwrap());
        let u = TaskScene::new(&TaskScenario::Teleop3(sc)).update(&tick, 0);
        let world = &u.entities[0];
        assert_eq!(world.lines.len(), 1 + 1 + 6, "the contour, the square, the box's two faces and four edges");
        let v = |p: &Point| nalgebra::Vector3::new(p.x, p.y, p.z);
        let square = &world.lines[1];
        assert_eq!((square.kind, square.points.len()), (LINE_LOOP, 4));
        let (centre, normal) =
            (nalgebra::Vector3::new(0.6, 0.1, 0.2), nalgebra::Vector3::new(0.0, 1.0, 1.0).normalize());
        for (i, p) in square.points.iter().enumerate() {
            assert!((v(p) - centre).dot(&normal).abs() < 1e-12, "corner {i} off the plane");
            assert!(((v(p) - centre).norm() - PLANE_HALF_SIDE * 2f64.sqrt()).abs() < 1e-12, "corner {i}");
            let next = &square.points[(i + 1) % 4];
            assert!(((v(next) - v(p)).norm() - 2.0 * PLANE_HALF_SIDE).abs() < 1e-12, "side {i}");
        }
        let ball = &world.spheres[0];
        assert_eq!([ball.pose.position.x, ball.pose.position.y, ball.pose.position.z], [0.5, -0.2, 0.3]);
        assert_eq!(ball.size.x, 0.1);
        // Every edge of the box once: each joins two corners that differ on one axis only.
        let mut edges = Vec::new();
        for l in &world.lines[2..] {
            let n = l.points.len();
            let closing = usize::from(l.kind == LINE_LOOP);
            for i in 0..n - 1 + closing {
                edges.push((v(&l.points[i]), v(&l.points[(i + 1) % n])));
            }
        }
        assert_eq!(edges.len(), 12);
        let h = [0.1, 0.05, 0.02];
        let mut along = [0; 3];
        for (i, (a, b)) in edges.iter().enumerate() {
            let d = b - a;
            let axis = (0..3).find(|&k| d[k].abs() > 1e-9).unwrap();
            assert!((d[axis].abs() - 2.0 * h[axis]).abs() < 1e-12 && d.norm() - d[axis].abs() < 1e-12, "edge {i}");
            along[axis] += 1;
            for k in 0..3 {
                let c = [0.7, 0.0, 0.1][k];
                assert!(((a[k] - c).abs() - h[k]).abs() < 1e-12, "edge {i} from a corner");
            }
        }
        assert_eq!(along, [4, 4, 4], "four edges along each axis");
        assert!(
            edges
                .iter()
                .enumerate()
                .all(|(i, e)| edges[..i].iter().all(|f| (e.0 - f.0).norm() + (e.1 - f.1).norm() > 1e-9
                    && (e.0 - f.1).norm() + (e.1 - f.0).norm() > 1e-9)),
            "no edge twice"
        );
    }
}
