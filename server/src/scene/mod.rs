//! A teleoperation session drawn for Foxglove's 3D panel: its well-known
//! `foxglove.SceneUpdate` and `foxglove.FrameTransforms` messages, JSON-encoded, built from a
//! tick and the scenario that produced it. Pure: the same tick and scenario give the same bytes,
//! so a recording's scene and a live one are one drawing.
//!
//! What is drawn, all in the task plane (z = 0) of the thesis' two-link arms (Chapter 4's
//! experiments use joints 1 and 4 of the WAM, so the arm moves in a plane):
//! - the master and the slave arm as line strips from the base through the elbow to the tool,
//!   in frames `master_base` and `slave_base`. A tick whose joint angles do not put the tool at
//!   its x (a served session's master: the wire carries the master's task-space pose, not its
//!   joints) has its arm drawn from x by the two-link inverse kinematics, on the elbow branch
//!   the scenario starts on. Both bases sit at the origin of `world`: the
//!   laws coordinate x_s with x_m in one task frame (e₁₂ = x_s − x_m), so the gap between the
//!   two tools *is* the coordination error;
//! - the contour of the velocity field (4.76)–(4.77) the operator is guided along, and the
//!   virtual environment's walls and discs, in `world`;
//! - the target ξ (the master's desired trajectory: ξ_d of (4.20) for MIF, ξ₁ of (4.48) for
//!   UMIF) as a sphere;
//! - the force the operator's device renders (the master's task-space control force T₁) at the
//!   master's tool, and the environment's force F_E at the slave's, as arrows of
//!   [`METRES_PER_NEWTON`].
//!
//! The JSON Schemas written beside them describe exactly the fields emitted here (a subset of
//! Foxglove's published schemas, whose names Foxglove recognises).

pub mod task;

use serde::Serialize;
use teleop_core::sim::{Scenario, Tick};
use teleop_plants::environment::Contact;

/// The topic of the scene.
pub const SCENE_TOPIC: &str = "/teleop/scene";
pub const SCENE_SCHEMA_NAME: &str = "foxglove.SceneUpdate";
/// The topic of the frames.
pub const TF_TOPIC: &str = "/teleop/tf";
pub const TF_SCHEMA_NAME: &str = "foxglove.FrameTransforms";
pub const WORLD_FRAME: &str = "world";
pub const MASTER_FRAME: &str = "master_base";
pub const SLAVE_FRAME: &str = "slave_base";
/// Length of a force arrow per newton (m/N): the thesis' operator forces are a few newtons to
/// tens of newtons, drawn a few centimetres to decimetres long beside arms of 0.88 m.
pub const METRES_PER_NEWTON: f64 = 0.01;
/// Half the length of a wall drawn (m): walls are infinite lines.
const WALL_HALF_LENGTH: f64 = 0.5;

/// The drawing of one scenario's session: what does not move (the contour, the environment,
/// the arms' link lengths) computed once.
#[derive(Clone, Debug)]
pub struct Scene {
    master: teleop_plants::Wam2,
    slave: teleop_plants::Wam2,
    /// The sign of q₂ the scenario starts each arm with: the branch drawn from a tool position.
    elbows: [f64; 2],
    contour: Vec<Point>,
    walls: Vec<[Point; 2]>,
    discs: Vec<Vec<Point>>,
}

impl Scene {
    pub fn new(sc: &Scenario) -> Self {
        let xy = |p: [f64; 2]| Point { x: p[0], y: p[1], z: 0.0 };
        let mut walls = Vec::new();
        let mut discs = Vec::new();
        for c in &sc.environment.contacts {
            match *c {
                Contact::Wall { point, normal, .. } => {
                    let len = normal[0].hypot(normal[1]).max(f64::MIN_POSITIVE);
                    let along = [-normal[1] / len * WALL_HALF_LENGTH, normal[0] / len * WALL_HALF_LENGTH];
                    walls.push([
                        xy([point[0] - along[0], point[1] - along[1]]),
                        xy([point[0] + along[0], point[1] + along[1]]),
                    ]);
                }
                Contact::Disc { centre, radius, .. } => discs.push(circle(centre, radius)),
            }
        }
        Self {
            master: sc.master.arm(),
            slave: sc.slave.arm(),
            elbows: [sc.master.q0_deg[1], sc.slave.q0_deg[1]],
            // 90 chords: within 0.12 mm of the thesis' circle, half the bytes of 180.
            contour: sc.field.contour.polyline(90).into_iter().map(xy).collect(),
            walls,
            discs,
        }
    }

    /// The scene at `tick`, stamped `log_ns` (ns since the Unix epoch), as JSON into `buf`
    /// (cleared first).
    pub fn encode(&self, tick: &Tick, log_ns: u64, buf: &mut Vec<u8>) {
        encode_update(&self.update(tick, log_ns), buf);
    }

    /// The frames at `log_ns`, as JSON into `buf` (cleared first).
    pub fn encode_frames(&self, log_ns: u64, buf: &mut Vec<u8>) {
        encode_identity_frames(&[MASTER_FRAME, SLAVE_FRAME], log_ns, buf);
    }

    /// The scene at `tick` as Foxglove's message.
    pub fn update(&self, tick: &Tick, log_ns: u64) -> SceneUpdate {
        let stamp = Time::of(log_ns);
        let arm = |arm: &teleop_plants::Wam2, q: [f64; 2], x: [f64; 2], elbow: f64| -> Vec<Point> {
            let x = nalgebra::Vector2::from(x);
            let q = nalgebra::Vector2::from(q);
            let mut p = arm.chain.joint_positions(&q);
            // The tool not at x: q is absent (zeros, a served master's); drawn from x.
            if (p[2] - x).norm() > 1e-9 {
                if let Some(q) = arm.chain.inverse(&x, elbow) {
                    p = arm.chain.joint_positions(&q);
                }
            }
            p[..3].iter().map(|v| Point { x: v[0], y: v[1], z: 0.0 }).collect()
        };
        let line = Line::plain;
        let mut world = Entity::new(stamp, WORLD_FRAME, "environment");
        world.lines.push(line(LINE_LOOP, self.contour.clone(), CONTOUR, 0.004));
        for w in &self.walls {
            world.lines.push(line(LINE_STRIP, w.to_vec(), ENVIRONMENT, 0.01));
        }
        for d in &self.discs {
            world.lines.push(line(LINE_LOOP, d.clone(), ENVIRONMENT, 0.006));
        }
        let mut master = Entity::new(stamp, MASTER_FRAME, "master");
        master.lines.push(line(LINE_STRIP, arm(&self.master, tick.q_m, tick.x_m, self.elbows[0]), MASTER, 0.02));
        master.spheres.push(Sphere::at(tick.xi, 0.025, TARGET));
        master.arrows.extend(Arrow::force(tick.x_m, tick.t1, RENDERED));
        let mut slave = Entity::new(stamp, SLAVE_FRAME, "slave");
        slave.lines.push(line(LINE_STRIP, arm(&self.slave, tick.q_s, tick.x_s, self.elbows[1]), SLAVE, 0.02));
        slave.arrows.extend(Arrow::force(tick.x_s, tick.f_e, ENV_FORCE));
        for (e, what) in [(&mut master, "master"), (&mut slave, "slave")] {
            e.metadata.push(KeyValue { key: "arm", value: what.into() });
        }
        SceneUpdate { deletions: Vec::new(), entities: vec![world, master, slave] }
    }
}

/// `update` as JSON into `buf` (cleared first).
fn encode_update(update: &SceneUpdate, buf: &mut Vec<u8>) {
    buf.clear();
    serde_json::to_writer(&mut *buf, update).expect("a scene serializes to memory");
}

/// A circle of `radius` about `centre` in the plane, as a closed polyline of 72 chords.
fn circle(centre: [f64; 2], radius: f64) -> Vec<Point> {
    (0..=72)
        .map(|i| {
            let a = std::f64::consts::TAU * i as f64 / 72.0;
            Point { x: centre[0] + radius * a.cos(), y: centre[1] + radius * a.sin(), z: 0.0 }
        })
        .collect()
}

/// `children`, each where `world` is, at `log_ns`, as `foxglove.FrameTransforms` JSON into `buf`
/// (cleared first).
fn encode_identity_frames(children: &[&'static str], log_ns: u64, buf: &mut Vec<u8>) {
    buf.clear();
    let stamp = Time::of(log_ns);
    let identity = |&child: &&'static str| Transform {
        timestamp: stamp,
        parent_frame_id: WORLD_FRAME,
        child_frame_id: child,
        translation: Point::default(),
        rotation: Quaternion::IDENTITY,
    };
    let frames = FrameTransforms { transforms: children.iter().map(identity).collect() };
    serde_json::to_writer(&mut *buf, &frames).expect("frames serialize to memory");
}

const LINE_STRIP: u8 = 0;
const LINE_LOOP: u8 = 1;

/// Colours told apart by people with the common colour-vision deficiencies (Okabe–Ito).
const MASTER: Color = Color { r: 0.0, g: 0.447, b: 0.698, a: 1.0 };
const SLAVE: Color = Color { r: 0.902, g: 0.624, b: 0.0, a: 0.9 };
const TARGET: Color = Color { r: 0.0, g: 0.620, b: 0.451, a: 1.0 };
const RENDERED: Color = Color { r: 0.835, g: 0.369, b: 0.0, a: 1.0 };
const ENV_FORCE: Color = Color { r: 0.800, g: 0.475, b: 0.655, a: 1.0 };
const CONTOUR: Color = Color { r: 0.6, g: 0.6, b: 0.6, a: 1.0 };
const ENVIRONMENT: Color = Color { r: 0.3, g: 0.3, b: 0.3, a: 1.0 };

/// `foxglove.SceneUpdate`.
#[derive(Clone, Debug, Serialize)]
pub struct SceneUpdate {
    pub deletions: Vec<()>,
    pub entities: Vec<Entity>,
}

/// `foxglove.SceneEntity`, with the primitives drawn here (the others always empty).
#[derive(Clone, Debug, Serialize)]
pub struct Entity {
    pub timestamp: Time,
    pub frame_id: &'static str,
    pub id: &'static str,
    pub lifetime: Time,
    pub frame_locked: bool,
    pub metadata: Vec<KeyValue>,
    pub arrows: Vec<Arrow>,
    pub cubes: Vec<()>,
    pub spheres: Vec<Sphere>,
    pub cylinders: Vec<()>,
    pub lines: Vec<Line>,
    pub triangles: Vec<()>,
    pub texts: Vec<()>,
    pub models: Vec<()>,
}

impl Entity {
    fn new(timestamp: Time, frame_id: &'static str, id: &'static str) -> Self {
        Self {
            timestamp,
            frame_id,
            id,
            // Zero: shown until the next update replaces the entity of the same id.
            lifetime: Time { sec: 0, nsec: 0 },
            frame_locked: true,
            metadata: Vec::new(),
            arrows: Vec::new(),
            cubes: Vec::new(),
            spheres: Vec::new(),
            cylinders: Vec::new(),
            lines: Vec::new(),
            triangles: Vec::new(),
            texts: Vec::new(),
            models: Vec::new(),
        }
    }
}

/// Foxglove's `time` (and, for lifetimes, `duration`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Time {
    pub sec: u64,
    pub nsec: u32,
}

impl Time {
    pub fn of(ns: u64) -> Self {
        Self { sec: ns / 1_000_000_000, nsec: (ns % 1_000_000_000) as u32 }
    }
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Point {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Quaternion {
    const IDENTITY: Self = Self { x: 0.0, y: 0.0, z: 0.0, w: 1.0 };

    /// A rotation by `angle` (rad) about z.
    fn about_z(angle: f64) -> Self {
        Self { x: 0.0, y: 0.0, z: (angle / 2.0).sin(), w: (angle / 2.0).cos() }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Pose {
    pub position: Point,
    pub orientation: Quaternion,
}

impl Pose {
    const IDENTITY: Self = Self { position: Point { x: 0.0, y: 0.0, z: 0.0 }, orientation: Quaternion::IDENTITY };
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Color {
    pub r: f64,
    pub g: f64,
    pub b: f64,
    pub a: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct KeyValue {
    pub key: &'static str,
    pub value: String,
}

/// `foxglove.LinePrimitive`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Line {
    #[serde(rename = "type")]
    pub kind: u8,
    pub pose: Pose,
    pub thickness: f64,
    pub scale_invariant: bool,
    pub points: Vec<Point>,
    pub color: Color,
    pub colors: Vec<Color>,
    pub indices: Vec<u32>,
}

impl Line {
    /// A line of one colour in its frame, `thickness` in metres.
    fn plain(kind: u8, points: Vec<Point>, color: Color, thickness: f64) -> Self {
        Self {
            kind,
            pose: Pose::IDENTITY,
            thickness,
            scale_invariant: false,
            points,
            color,
            colors: Vec::new(),
            indices: Vec::new(),
        }
    }
}

/// `foxglove.ArrowPrimitive`: from its pose's position along its pose's +x.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Arrow {
    pub pose: Pose,
    pub shaft_length: f64,
    pub shaft_diameter: f64,
    pub head_length: f64,
    pub head_diameter: f64,
    pub color: Color,
}

impl Arrow {
    /// A planar force `f` (N) applied at `at`; none for a force too small to point anywhere.
    fn force(at: [f64; 2], f: [f64; 2], color: Color) -> Option<Self> {
        let length = f[0].hypot(f[1]) * METRES_PER_NEWTON;
        if length.is_nan() || length <= 1e-4 {
            return None;
        }
        let head = (0.25 * length).min(0.03);
        Some(Self {
            pose: Pose {
                position: Point { x: at[0], y: at[1], z: 0.0 },
                orientation: Quaternion::about_z(f[1].atan2(f[0])),
            },
            shaft_length: length - head,
            shaft_diameter: 0.008,
            head_length: head,
            head_diameter: 0.02,
            color,
        })
    }
}

/// `foxglove.SpherePrimitive`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Sphere {
    pub pose: Pose,
    pub size: Point,
    pub color: Color,
}

impl Sphere {
    fn at(p: [f64; 2], diameter: f64, color: Color) -> Self {
        Self {
            pose: Pose { position: Point { x: p[0], y: p[1], z: 0.0 }, orientation: Quaternion::IDENTITY },
            size: Point { x: diameter, y: diameter, z: diameter },
            color,
        }
    }
}

/// `foxglove.FrameTransforms`.
#[derive(Clone, Debug, Serialize)]
pub struct FrameTransforms {
    pub transforms: Vec<Transform>,
}

/// `foxglove.FrameTransform`.
#[derive(Clone, Debug, Serialize)]
pub struct Transform {
    pub timestamp: Time,
    pub parent_frame_id: &'static str,
    pub child_frame_id: &'static str,
    pub translation: Point,
    pub rotation: Quaternion,
}

/// A tick's coordination signals for a live view's plots: what Foxglove's plot panel draws
/// (‖e₁₁‖, ‖e₁₂‖, the passivity integral), with the positions and forces the scene is drawn
/// from, stamped like the scene.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct LiveTick {
    pub timestamp: Time,
    /// The session's tick index and time (s).
    pub k: u64,
    pub t: f64,
    pub x_m: [f64; 2],
    pub x_s: [f64; 2],
    pub xi: [f64; 2],
    pub e11: [f64; 2],
    pub e12: [f64; 2],
    pub e11_norm: f64,
    pub e12_norm: f64,
    pub t1: [f64; 2],
    pub f_e: [f64; 2],
    pub passivity: f64,
    pub assist: bool,
    pub safe_state: bool,
}

impl LiveTick {
    pub fn of(t: &Tick, log_ns: u64) -> Self {
        Self {
            timestamp: Time::of(log_ns),
            k: t.k,
            t: t.t,
            x_m: t.x_m,
            x_s: t.x_s,
            xi: t.xi,
            e11: t.e11,
            e12: t.e12,
            e11_norm: t.e11[0].hypot(t.e11[1]),
            e12_norm: t.e12[0].hypot(t.e12[1]),
            t1: t.t1,
            f_e: t.f_e,
            passivity: t.passivity,
            assist: t.assist,
            safe_state: t.safe_state,
        }
    }
}

/// The JSON Schema of a [`LiveTick`].
pub const TICK_SCHEMA: &str = concat!(
    r##"{"title":"teleop.LiveTick","description":"A teleop session's coordination signals at one tick (SI units)","type":"object","properties":{"##,
    r##""timestamp":{"type":"object","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}},"required":["sec","nsec"]},"##,
    r##""k":{"type":"integer","minimum":0},"t":{"type":"number"},"##,
    r##""x_m":{"type":"array","items":{"type":"number"}},"x_s":{"type":"array","items":{"type":"number"}},"xi":{"type":"array","items":{"type":"number"}},"##,
    r##""e11":{"type":"array","items":{"type":"number"}},"e12":{"type":"array","items":{"type":"number"}},"e11_norm":{"type":"number"},"e12_norm":{"type":"number"},"##,
    r##""t1":{"type":"array","items":{"type":"number"}},"f_e":{"type":"array","items":{"type":"number"}},"passivity":{"type":"number"},"assist":{"type":"boolean"},"safe_state":{"type":"boolean"}},"##,
    r##""required":["timestamp","k","t","x_m","x_s","xi","e11","e12","e11_norm","e12_norm","t1","f_e","passivity","assist","safe_state"]}"##
);

/// The JSON Schema of what [`Scene::update`] emits, under Foxglove's name for it.
pub const SCENE_SCHEMA: &str = concat!(
    r##"{"title":"foxglove.SceneUpdate","description":"A teleop session drawn in its task plane (the fields teleop emits of Foxglove's schema)","type":"object","##,
    r##""$defs":{"time":{"type":"object","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}},"required":["sec","nsec"]},"##,
    r##""vector3":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}},"required":["x","y","z"]},"##,
    r##""quaternion":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"w":{"type":"number"}},"required":["x","y","z","w"]},"##,
    r##""pose":{"type":"object","properties":{"position":{"$ref":"#/$defs/vector3"},"orientation":{"$ref":"#/$defs/quaternion"}},"required":["position","orientation"]},"##,
    r##""color":{"type":"object","properties":{"r":{"type":"number"},"g":{"type":"number"},"b":{"type":"number"},"a":{"type":"number"}},"required":["r","g","b","a"]}},"##,
    r##""properties":{"deletions":{"type":"array","maxItems":0},"entities":{"type":"array","items":{"type":"object","properties":{"##,
    r##""timestamp":{"$ref":"#/$defs/time"},"frame_id":{"type":"string"},"id":{"type":"string"},"lifetime":{"$ref":"#/$defs/time"},"frame_locked":{"type":"boolean"},"##,
    r##""metadata":{"type":"array","items":{"type":"object","properties":{"key":{"type":"string"},"value":{"type":"string"}},"required":["key","value"]}},"##,
    r##""arrows":{"type":"array","items":{"type":"object","properties":{"pose":{"$ref":"#/$defs/pose"},"shaft_length":{"type":"number"},"shaft_diameter":{"type":"number"},"head_length":{"type":"number"},"head_diameter":{"type":"number"},"color":{"$ref":"#/$defs/color"}},"required":["pose","shaft_length","shaft_diameter","head_length","head_diameter","color"]}},"##,
    r##""spheres":{"type":"array","items":{"type":"object","properties":{"pose":{"$ref":"#/$defs/pose"},"size":{"$ref":"#/$defs/vector3"},"color":{"$ref":"#/$defs/color"}},"required":["pose","size","color"]}},"##,
    r##""lines":{"type":"array","items":{"type":"object","properties":{"type":{"type":"integer","enum":[0,1,2]},"pose":{"$ref":"#/$defs/pose"},"thickness":{"type":"number"},"scale_invariant":{"type":"boolean"},"points":{"type":"array","items":{"$ref":"#/$defs/vector3"}},"color":{"$ref":"#/$defs/color"},"colors":{"type":"array","maxItems":0},"indices":{"type":"array","maxItems":0}},"required":["type","pose","thickness","scale_invariant","points","color","colors","indices"]}},"##,
    r##""cubes":{"type":"array","maxItems":0},"cylinders":{"type":"array","maxItems":0},"triangles":{"type":"array","maxItems":0},"texts":{"type":"array","maxItems":0},"models":{"type":"array","maxItems":0}},"##,
    r##""required":["timestamp","frame_id","id","lifetime","frame_locked","metadata","arrows","cubes","spheres","cylinders","lines","triangles","texts","models"]}}},"##,
    r##""required":["deletions","entities"]}"##
);

/// The JSON Schema of what [`Scene::encode_frames`] emits, under Foxglove's name for it.
pub const TF_SCHEMA: &str = concat!(
    r##"{"title":"foxglove.FrameTransforms","description":"The frames of a teleop session's scene","type":"object","properties":{"transforms":{"type":"array","items":{"type":"object","properties":{"##,
    r##""timestamp":{"type":"object","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}},"required":["sec","nsec"]},"##,
    r##""parent_frame_id":{"type":"string"},"child_frame_id":{"type":"string"},"##,
    r##""translation":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}},"required":["x","y","z"]},"##,
    r##""rotation":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"w":{"type":"number"}},"required":["x","y","z","w"]}},"##,
    r##""required":["timestamp","parent_frame_id","child_frame_id","translation","rotation"]}}},"required":["transforms"]}"##
);

#[cfg(test)]
mod tests {
    use super::*;
    use teleop_core::sim::scenario::builtin;

    fn scenario(name: &str) -> Scenario {
        Scenario::from_toml(builtin(name).unwrap()).unwrap()
    }

    fn first_tick(sc: &Scenario) -> Tick {
        let mut first = None;
        let mut short = sc.clone();
        short.run.duration = 0.2;
        teleop_core::sim::run(&short, |t| _ = first.get_or_insert(*t), |_| {});
        first.unwrap()
    }

    /// The arms end where the tick says the tools are, each link as long as the arm's, and the
    /// arrows start at the tools, pointing along the forces, 1 cm per newton.
    #[test]
    fn the_scene_draws_the_tick() {
        let sc = scenario("umif-assist");
        let mut tick = first_tick(&sc);
        (tick.t1, tick.f_e) = ([3.0, -4.0], [0.0, 10.0]);
        let u = Scene::new(&sc).update(&tick, 1_766_282_400_123_456_789);
        let [world, master, slave] = &u.entities[..] else { panic!("three entities: {u:?}") };
        assert_eq!((world.id, master.id, slave.id), ("environment", "master", "slave"));
        assert_eq!(master.timestamp, Time { sec: 1_766_282_400, nsec: 123_456_789 });
        for (e, q, x, len) in
            [(master, tick.q_m, tick.x_m, sc.master.arm()), (slave, tick.q_s, tick.x_s, sc.slave.arm())]
        {
            let p = &e.lines[0].points;
            assert_eq!(p.len(), 3);
            assert_eq!((p[0].x, p[0].y), (0.0, 0.0), "{}: from the base", e.id);
            assert!((p[2].x - x[0]).abs() < 1e-12 && (p[2].y - x[1]).abs() < 1e-12, "{}: the tool at {x:?}", e.id);
            let l1 = (p[1].x.hypot(p[1].y) - len.chain.lengths[0]).abs();
            let l2 = ((p[2].x - p[1].x).hypot(p[2].y - p[1].y) - len.chain.lengths[1]).abs();
            assert!(l1 < 1e-12 && l2 < 1e-12, "{}: link lengths off by {l1}, {l2} (q {q:?})", e.id);
        }
        let a = &master.arrows[0];
        assert_eq!((a.pose.position.x, a.pose.position.y), (tick.x_m[0], tick.x_m[1]));
        assert!((a.shaft_length + a.head_length - 0.05).abs() < 1e-12, "5 N is 5 cm");
        let angle = 2.0 * a.pose.orientation.z.atan2(a.pose.orientation.w);
        assert!((angle - (-4.0f64).atan2(3.0)).abs() < 1e-12);
        let s = &slave.arrows[0];
        assert!((s.shaft_length + s.head_length - 0.1).abs() < 1e-12);
        assert!((2.0 * s.pose.orientation.z.atan2(s.pose.orientation.w) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert_eq!(master.spheres[0].pose.position.x, tick.xi[0]);
        // The contour: every point on the circle of the scenario.
        let c = &world.lines[0].points;
        assert!(c.iter().all(|p| ((p.x - 0.5).hypot(p.y + 0.2) - 0.2).abs() < 1e-12), "the thesis' circle");
    }

    /// A served session's master has no joint angles in the tick: its arm is drawn from x_m,
    /// on the scenario's elbow branch, links as long as the arm's.
    #[test]
    fn an_arm_without_joint_angles_is_drawn_from_its_tool() {
        let sc = scenario("umif-assist");
        let mut tick = first_tick(&sc);
        let q = tick.q_m;
        tick.q_m = [0.0; 2];
        let u = Scene::new(&sc).update(&tick, 0);
        let p = &u.entities[1].lines[0].points;
        assert!((p[2].x - tick.x_m[0]).abs() < 1e-12 && (p[2].y - tick.x_m[1]).abs() < 1e-12);
        let elbow = sc.master.arm().chain.joint_positions(&nalgebra::Vector2::from(q))[1];
        assert!((p[1].x - elbow[0]).abs() < 1e-9 && (p[1].y - elbow[1]).abs() < 1e-9, "the scenario's elbow branch");
    }

    /// A force of zero draws no arrow (it has no direction); the JSON matches its schema's
    /// required fields at every level that has them, and the live tick its schema exactly.
    #[test]
    fn no_force_no_arrow_and_the_json_has_every_required_field() {
        let sc = scenario("umif-noassist");
        let mut tick = first_tick(&sc);
        tick.f_e = [0.0, 0.0];
        let scene = Scene::new(&sc);
        let mut buf = Vec::new();
        scene.encode(&tick, 5, &mut buf);
        let v: serde_json::Value = serde_json::from_slice(&buf).unwrap();
        assert_eq!(v["entities"][2]["arrows"].as_array().map(Vec::len), Some(0));
        let schema: serde_json::Value = serde_json::from_str(SCENE_SCHEMA).unwrap();
        let entity = &schema["properties"]["entities"]["items"];
        for key in entity["required"].as_array().unwrap() {
            assert!(v["entities"][0].get(key.as_str().unwrap()).is_some(), "entity field {key} missing");
        }
        scene.encode_frames(5, &mut buf);
        let f: serde_json::Value = serde_json::from_slice(&buf).unwrap();
        let tf: serde_json::Value = serde_json::from_str(TF_SCHEMA).unwrap();
        for key in tf["properties"]["transforms"]["items"]["required"].as_array().unwrap() {
            assert!(f["transforms"][0].get(key.as_str().unwrap()).is_some(), "transform field {key} missing");
        }
        assert_eq!(f["transforms"][1]["child_frame_id"], SLAVE_FRAME);
        // The live tick's schema names exactly the fields it has, every one required.
        let live = serde_json::to_value(LiveTick::of(&tick, 5)).unwrap();
        let fields: std::collections::BTreeSet<&str> = live.as_object().unwrap().keys().map(String::as_str).collect();
        let schema: serde_json::Value = serde_json::from_str(TICK_SCHEMA).unwrap();
        let required: std::collections::BTreeSet<&str> =
            schema["required"].as_array().unwrap().iter().map(|k| k.as_str().unwrap()).collect();
        let described: std::collections::BTreeSet<&str> =
            schema["properties"].as_object().unwrap().keys().map(String::as_str).collect();
        assert_eq!(fields, required, "TICK_SCHEMA's required fields");
        assert_eq!(fields, described, "TICK_SCHEMA's properties");
    }

    /// A wall is drawn as a segment through its point, across its normal; a disc as its circle.
    #[test]
    fn the_environment_is_drawn() {
        let mut sc = scenario("umif-assist");
        sc.environment.contacts = vec![
            Contact::Wall { point: [0.6, 0.0], normal: [-2.0, 0.0], stiffness: 1e3, damping: 10.0 },
            Contact::Disc { centre: [0.4, -0.1], radius: 0.05, stiffness: 1e3, damping: 10.0 },
        ];
        let u = Scene::new(&sc).update(&first_tick(&sc), 0);
        let lines = &u.entities[0].lines;
        assert_eq!(lines.len(), 3);
        let w = &lines[1].points;
        assert!(w.iter().all(|p| (p.x - 0.6).abs() < 1e-12), "the wall x = 0.6: {w:?}");
        assert!(((w[1].y - w[0].y).abs() - 2.0 * WALL_HALF_LENGTH).abs() < 1e-12);
        assert!(lines[2].points.iter().all(|p| ((p.x - 0.4).hypot(p.y + 0.1) - 0.05).abs() < 1e-12));
    }
}
