//! Scenario files: everything a headless master+slave session needs, in TOML.
//!
//! See `scenarios/*.toml` for complete examples and the README for the format.

use crate::laws::{Contour, VelocityField};
use serde::{Deserialize, Serialize};
use teleop_plants::environment::{Contact, Environment};
use teleop_plants::operator::{ForceProfile, HandTarget, Operator};
use teleop_plants::{CoriolisForm, CoulombModel, Integrator};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    pub name: String,
    #[serde(default)]
    pub description: String,
    pub run: RunConfig,
    pub law: LawConfig,
    /// The assist field (used when the law's `assist` is on, and for the summary's contour
    /// statistics). Defaults to the thesis' circle.
    #[serde(default = "VelocityField::thesis")]
    pub field: VelocityField,
    #[serde(default)]
    pub master: ArmConfig,
    #[serde(default)]
    pub slave: ArmConfig,
    #[serde(default)]
    pub operator: Operator,
    #[serde(default)]
    pub environment: Environment,
    #[serde(default)]
    pub record: RecordConfig,
    /// The network between a remote master and the server, and its delay compensation (see
    /// [`crate::link`]). Absent: a headless run is the plain tick loop, as always; present, it
    /// runs through the served core across this link.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub link: Option<crate::link::LinkConfig>,
    /// The operator's clutch and dead-man over time, for headless runs (see [`crate::buttons`]);
    /// a scenario with a script runs through the served core. A served session takes the
    /// buttons from its master's samples instead.
    #[serde(default, skip_serializing_if = "crate::buttons::ButtonScript::is_empty")]
    pub buttons: crate::buttons::ButtonScript,
    /// How a haptic device's frame maps onto the task frame (scaling, rotation, offset,
    /// workspace; see [`crate::device`]): applied by the client to a device master; the
    /// simulated master is already in the task frame.
    #[serde(default, skip_serializing_if = "is_identity")]
    pub mapping: crate::device::Mapping,
}

fn is_identity(m: &crate::device::Mapping) -> bool {
    *m == crate::device::Mapping::default()
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// Simulated seconds.
    pub duration: f64,
    /// Servo rate (Hz): the law runs once per tick, outputs held in between.
    pub rate_hz: f64,
    /// Length (s) of the final window the summary's "tail" statistics cover.
    #[serde(default = "RunConfig::default_tail")]
    pub tail: f64,
    #[serde(default)]
    pub integrator: Integrator,
    /// How the plants realise Coulomb friction (`stick_slip`, physical; or `sgn`, the printed
    /// F_s sgn(q̇) as a naive simulation evaluates it).
    #[serde(default)]
    pub coulomb: CoulombModel,
    /// Plant integration steps per servo tick (the physics may run finer than the law).
    #[serde(default = "RunConfig::default_substeps")]
    pub plant_substeps: u32,
}

impl RunConfig {
    /// How the plants are integrated.
    pub fn step_config(&self) -> teleop_plants::StepConfig {
        teleop_plants::StepConfig { integrator: self.integrator, coulomb: self.coulomb }
    }

    fn default_tail() -> f64 {
        5.0
    }
    fn default_substeps() -> u32 {
        1
    }
}

/// Which law, with its gains and target impedance (diagonals).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum LawConfig {
    /// (4.26), (4.34) with the target (4.20)–(4.21): n = 2 diagonals.
    Mif { assist: bool, ks: f64, beta: f64, alpha1: f64, alpha2: f64, m_t: [f64; 2], b_t: [f64; 2], k_t: [f64; 2] },
    /// (4.54), (4.57), (4.61) with the target (4.48)–(4.49): 2n = 4 diagonals.
    Umif { assist: bool, ks: f64, beta: f64, alpha: f64, m_t: [f64; 4], b_t: [f64; 4], k_t: [f64; 4] },
}

impl LawConfig {
    pub fn assist(&self) -> bool {
        match self {
            LawConfig::Mif { assist, .. } | LawConfig::Umif { assist, .. } => *assist,
        }
    }

    pub fn name(&self) -> &'static str {
        match self {
            LawConfig::Mif { .. } => "MIF",
            LawConfig::Umif { .. } => "UMIF",
        }
    }
}

/// A two-link WAM (4.69)–(4.71) as master or slave.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmConfig {
    /// Start pose in degrees for joints 1 and 4 (the thesis: −45°, 100°).
    #[serde(default = "ArmConfig::default_q0")]
    pub q0_deg: [f64; 2],
    #[serde(default)]
    pub qd0: [f64; 2],
    /// [p₁, p₂, p₃] (kg·m²).
    #[serde(default = "ArmConfig::default_p")]
    pub p: [f64; 3],
    /// Viscous friction f_d per joint (N·m·s).
    #[serde(default = "ArmConfig::default_friction")]
    pub viscous: [f64; 2],
    /// Coulomb friction f_s per joint (N·m).
    #[serde(default = "ArmConfig::default_friction")]
    pub coulomb: [f64; 2],
    #[serde(default)]
    pub coriolis: CoriolisForm,
    /// Master only: the local haptic device (on the server's host, over shared memory) that is
    /// this session's master. Absent: the master is remote (a network client).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub device: Option<String>,
    /// Slave only: the arm driver (on the server's host, over shared memory) that is this
    /// session's slave; the arm's model above is what the law is told of it. Absent: the slave
    /// is simulated in the server's virtual environment.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub driver: Option<String>,
    /// The ROS 2 namespace of an arm (slave) or haptic device (master) that speaks only ROS 2
    /// (CRTK topics: an arm's `measured_js` in and `servo_jf` out, a device's `measured_cp`,
    /// `measured_cv`, `measured_cf` in and `servo_cf` out); the server's ROS 2 bridge stands in
    /// for its driver on the local path, so it is handled exactly as a driver or local device.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ros2: Option<String>,
}

impl ArmConfig {
    /// The start pose in radians.
    pub fn q0(&self) -> nalgebra::Vector2<f64> {
        nalgebra::Vector2::new(self.q0_deg[0].to_radians(), self.q0_deg[1].to_radians())
    }

    fn default_q0() -> [f64; 2] {
        [-45.0, 100.0]
    }
    fn default_p() -> [f64; 3] {
        [teleop_plants::Wam2::P1, teleop_plants::Wam2::P2, teleop_plants::Wam2::P3]
    }
    fn default_friction() -> [f64; 2] {
        [teleop_plants::Wam2::FRICTION; 2]
    }

    pub fn arm(&self) -> teleop_plants::Wam2 {
        let mut a = teleop_plants::Wam2::thesis().with_coriolis(self.coriolis);
        a.p1 = self.p[0];
        a.p2 = self.p[1];
        a.p3 = self.p[2];
        a.friction = teleop_plants::Friction { viscous: self.viscous, coulomb: self.coulomb };
        a
    }
}

impl Default for ArmConfig {
    fn default() -> Self {
        Self {
            q0_deg: Self::default_q0(),
            qd0: [0.0; 2],
            p: Self::default_p(),
            viscous: Self::default_friction(),
            coulomb: Self::default_friction(),
            coriolis: CoriolisForm::Christoffel,
            device: None,
            driver: None,
            ros2: None,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordConfig {
    /// Write an MCAP recording of every tick.
    #[serde(default = "RecordConfig::default_enabled")]
    pub enabled: bool,
    /// Where (default `out/<name>.mcap`).
    #[serde(default)]
    pub path: Option<String>,
    /// Also write the session as the CRTK messages the ROS 2 bridge publishes (`/teleop/master/
    /// measured_cp`, …, `/teleop/coordination`), this many times a second (0: not; at most the
    /// servo rate). Teleoperation sessions only.
    #[serde(default = "RecordConfig::default_crtk_hz")]
    pub crtk_hz: f64,
    /// Also write the session's scene for Foxglove's 3D panel (`/teleop/scene`, the arms, the
    /// contour, the target and the forces, with its frames on `/teleop/tf`), this many times a
    /// second (0: not; at most the servo rate). Teleoperation sessions only.
    #[serde(default = "RecordConfig::default_scene_hz")]
    pub scene_hz: f64,
}

impl RecordConfig {
    /// Where the recording of scenario `name` goes: `path`, else `out/<name>.mcap`.
    pub fn path_for(&self, name: &str) -> std::path::PathBuf {
        match &self.path {
            Some(p) => p.into(),
            None => std::path::Path::new("out").join(format!("{name}.mcap")),
        }
    }

    fn default_enabled() -> bool {
        true
    }

    fn default_crtk_hz() -> f64 {
        100.0
    }

    /// A display's rate: smooth to the eye, a small part of a recording.
    fn default_scene_hz() -> f64 {
        30.0
    }

    /// Every how many ticks at `rate_hz` the CRTK view is written (0: never).
    pub fn view_every(&self, rate_hz: f64) -> u64 {
        every(self.crtk_hz, rate_hz)
    }

    /// Every how many ticks at `rate_hz` the scene is written (0: never).
    pub fn scene_every(&self, rate_hz: f64) -> u64 {
        every(self.scene_hz, rate_hz)
    }
}

/// Every how many ticks at `rate_hz` something wanted `hz` times a second comes (0: never).
pub fn every(hz: f64, rate_hz: f64) -> u64 {
    if hz > 0.0 && hz.is_finite() {
        (rate_hz / hz).round().max(1.0) as u64
    } else {
        0
    }
}

impl Default for RecordConfig {
    fn default() -> Self {
        Self { enabled: true, path: None, crtk_hz: Self::default_crtk_hz(), scene_hz: Self::default_scene_hz() }
    }
}

/// Why a scenario is refused, in words that say what to change. Every kind of scenario (the
/// teleoperation ones and every task's) is refused this way.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ScenarioError {
    /// Not TOML, or not a scenario of this kind (an unknown or missing field, a wrong type):
    /// the TOML reader's message, which quotes the offending line of the text.
    #[error("{0}")]
    Parse(String),
    #[error("{field}: {why}")]
    Invalid { field: &'static str, why: String },
    /// Invalid, with the field's path inside the message (for fields whose path is built, such
    /// as `environment.objects[2].radius`).
    #[error("{0}")]
    Named(String),
}

impl From<toml::de::Error> for ScenarioError {
    fn from(e: toml::de::Error) -> Self {
        Self::Parse(e.to_string().trim_end().to_string())
    }
}

fn invalid(field: &'static str, why: impl Into<String>) -> ScenarioError {
    ScenarioError::Invalid { field, why: why.into() }
}

fn positive(field: &'static str, v: &[f64]) -> Result<(), ScenarioError> {
    if v.iter().all(|x| x.is_finite() && *x > 0.0) {
        Ok(())
    } else {
        Err(invalid(field, format!("must be finite and > 0, got {v:?}")))
    }
}

fn finite(field: &'static str, v: &[f64]) -> Result<(), ScenarioError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(invalid(field, format!("must be finite, got {v:?}")))
    }
}

fn nonzero_vector(field: &'static str, v: [f64; 2]) -> Result<(), ScenarioError> {
    finite(field, &v)?;
    if v[0] == 0.0 && v[1] == 0.0 {
        return Err(invalid(field, "must not be the zero vector"));
    }
    Ok(())
}

fn non_negative(field: &'static str, v: &[f64]) -> Result<(), ScenarioError> {
    if v.iter().all(|x| x.is_finite() && *x >= 0.0) {
        Ok(())
    } else {
        Err(invalid(field, format!("must be finite and ≥ 0, got {v:?}")))
    }
}

pub(crate) fn validate_contour(c: &Contour) -> Result<(), ScenarioError> {
    match *c {
        Contour::Circle { centre, radius } => {
            finite("field.contour.centre", &centre)?;
            positive("field.contour.radius", &[radius])
        }
        Contour::Ellipse { centre, semi_axes, angle } => {
            finite("field.contour.centre/angle", &[centre[0], centre[1], angle])?;
            positive("field.contour.semi_axes", &semi_axes)
        }
        Contour::Line { point, direction } => {
            finite("field.contour.point", &point)?;
            nonzero_vector("field.contour.direction", direction)
        }
    }
}

fn validate_profile(p: &ForceProfile) -> Result<(), ScenarioError> {
    match *p {
        ForceProfile::Constant { force, start, end, ramp } => {
            finite("operator force profile", &[force[0], force[1], start, end.unwrap_or(0.0)])?;
            non_negative("operator force profile ramp", &[ramp])
        }
        ForceProfile::Sine { amplitude, frequency, phase, offset, start } => {
            finite(
                "operator force profile",
                &[amplitude[0], amplitude[1], phase[0], phase[1], offset[0], offset[1], start],
            )?;
            non_negative("operator force profile frequency", &[frequency])
        }
    }
}

fn validate_operator(op: &Operator) -> Result<(), ScenarioError> {
    match op {
        Operator::HandsOff => Ok(()),
        Operator::Force { profile } => validate_profile(profile),
        Operator::SpringDamper { stiffness, damping, target, push } => {
            non_negative("operator.stiffness/damping", &[*stiffness, *damping])?;
            match *target {
                HandTarget::Fixed { point } => finite("operator.target.point", &point)?,
                HandTarget::Hold => {}
                HandTarget::Circle { centre, radius, period, phase } => {
                    finite("operator.target.centre/phase", &[centre[0], centre[1], phase])?;
                    non_negative("operator.target.radius", &[radius])?;
                    if !(period.is_finite() && period != 0.0) {
                        return Err(invalid(
                            "operator.target.period",
                            "must be finite and non-zero (negative: clockwise)",
                        ));
                    }
                }
            }
            push.as_ref().map_or(Ok(()), validate_profile)
        }
    }
}

fn validate_environment(env: &Environment) -> Result<(), ScenarioError> {
    if let Some(f) = env.thesis_force {
        finite("environment.thesis_force.scale", &[f.scale])?;
    }
    for c in &env.contacts {
        match *c {
            Contact::Wall { point, normal, stiffness, damping } => {
                finite("environment.contacts.point", &point)?;
                nonzero_vector("environment.contacts.normal", normal)?;
                non_negative("environment.contacts.stiffness/damping", &[stiffness, damping])?;
            }
            Contact::Disc { centre, radius, stiffness, damping } => {
                finite("environment.contacts.centre", &centre)?;
                positive("environment.contacts.radius", &[radius])?;
                non_negative("environment.contacts.stiffness/damping", &[stiffness, damping])?;
            }
        }
    }
    Ok(())
}

/// Highest servo rate accepted (the laws are cheap; this bounds memory of a recording).
pub const MAX_RATE_HZ: f64 = 100_000.0;
/// Why a `KEY=VALUE` override could not be applied.
#[derive(Debug, thiserror::Error)]
pub enum SetError {
    #[error("{set:?}: expected KEY=VALUE, e.g. law.ks=30")]
    NotKeyValue { set: String },
    #[error("{set:?}: {value:?} is not a TOML value")]
    NotAValue { set: String, value: String },
    #[error("{set:?}: {part} is not a table")]
    NotATable { set: String, part: String },
    /// The override leaves no scenario of this kind (an unknown key, a value of the wrong type).
    #[error("{set:?}: {why}")]
    Rejected { set: String, why: String },
    #[error(transparent)]
    Invalid(#[from] ScenarioError),
}

/// Longest simulated run accepted.
pub const MAX_DURATION_S: f64 = 3600.0;

impl Scenario {
    pub fn from_toml(text: &str) -> Result<Self, ScenarioError> {
        let sc: Scenario = toml::from_str(text)?;
        sc.validate()?;
        Ok(sc)
    }

    /// This scenario with `key.path=value` overrides (TOML values: `law.ks=30`,
    /// `run.coulomb="sgn"`, `master.coulomb=[0,0]`), validated. Used by `simulate --set` and by
    /// live reconfiguration, so both read the same way.
    pub fn with_sets(&self, sets: &[String]) -> Result<Self, SetError> {
        if sets.is_empty() {
            return Ok(self.clone());
        }
        with_sets(&self.to_toml(), sets, Self::validate)
    }

    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("a scenario always serializes")
    }
}

/// Whether a scenario file's text says `task = "<task>"` (how task scenarios are told from
/// teleoperation ones, and from each other).
pub fn declares_task(text: &str, task: &str) -> bool {
    toml::from_str::<toml::Table>(text).is_ok_and(|t| t.get("task").and_then(|v| v.as_str()) == Some(task))
}

/// A scenario of any kind from its TOML `text` with `key.path=value` overrides, validated by
/// `validate`. An override that leaves no scenario (an unknown key, a wrong type) is named by
/// itself, never by a line of the document it produced.
pub fn with_sets<T: serde::de::DeserializeOwned>(
    text: &str,
    sets: &[String],
    validate: impl Fn(&T) -> Result<(), ScenarioError>,
) -> Result<T, SetError> {
    let parsed = |n: usize| -> Result<T, SetError> {
        let doc = apply_sets(text, &sets[..n])?;
        toml::from_str::<T>(&doc).map_err(|e| match n.checked_sub(1) {
            Some(i) => SetError::Rejected { set: sets[i].clone(), why: e.message().to_string() },
            None => SetError::Invalid(e.into()),
        })
    };
    let sc = match parsed(sets.len()) {
        Ok(sc) => sc,
        // The first override after which the text is no scenario any more is the one to name.
        Err(_) => return Err((0..=sets.len()).map(parsed).find_map(Result::err).expect("the full set fails")),
    };
    validate(&sc)?;
    Ok(sc)
}

/// `key.path=value` overrides (TOML values) applied to any scenario file's text, unvalidated.
pub fn apply_sets(text: &str, sets: &[String]) -> Result<String, SetError> {
    let mut root: toml::Table = toml::from_str(text).map_err(ScenarioError::from)?;
    for set in sets {
        let (key, value) = set.split_once('=').ok_or_else(|| SetError::NotKeyValue { set: set.clone() })?;
        let parsed: toml::Table = toml::from_str(&format!("v = {value}"))
            .or_else(|_| toml::from_str(&format!("v = {value:?}")))
            .map_err(|_| SetError::NotAValue { set: set.clone(), value: value.to_string() })?;
        let parts: Vec<&str> = key.trim().split('.').collect();
        let mut table = &mut root;
        for part in &parts[..parts.len() - 1] {
            table = table
                .entry(part.to_string())
                .or_insert_with(|| toml::Value::Table(Default::default()))
                .as_table_mut()
                .ok_or_else(|| SetError::NotATable { set: set.clone(), part: part.to_string() })?;
        }
        table.insert(parts[parts.len() - 1].to_string(), parsed["v"].clone());
    }
    // A table read from TOML writes back; should it not, that is this input's fault, not a panic.
    toml::to_string(&root).map_err(|e| SetError::Rejected { set: sets.join(" "), why: e.to_string() })
}

impl Scenario {
    pub fn validate(&self) -> Result<(), ScenarioError> {
        let r = &self.run;
        if !(r.duration.is_finite() && r.duration > 0.0 && r.duration <= MAX_DURATION_S) {
            return Err(invalid("run.duration", format!("must be in (0, {MAX_DURATION_S}] s, got {}", r.duration)));
        }
        if !(r.rate_hz.is_finite() && (10.0..=MAX_RATE_HZ).contains(&r.rate_hz)) {
            return Err(invalid("run.rate_hz", format!("must be in [10, {MAX_RATE_HZ}] Hz, got {}", r.rate_hz)));
        }
        if !(r.tail.is_finite() && r.tail > 0.0) {
            return Err(invalid("run.tail", format!("must be > 0 s, got {}", r.tail)));
        }
        for (field, hz) in [("record.crtk_hz", self.record.crtk_hz), ("record.scene_hz", self.record.scene_hz)] {
            if !(hz.is_finite() && (0.0..=r.rate_hz).contains(&hz)) {
                return Err(invalid(field, format!("must be in [0, run.rate_hz = {}] Hz, got {hz}", r.rate_hz)));
            }
        }
        if r.plant_substeps == 0 || r.plant_substeps > 1000 {
            return Err(invalid("run.plant_substeps", "must be in 1..=1000"));
        }
        match &self.law {
            LawConfig::Mif { ks, beta, alpha1, alpha2, m_t, b_t, k_t, .. } => {
                positive("law.ks/beta/alpha1/alpha2", &[*ks, *beta, *alpha1, *alpha2])?;
                positive("law.m_t", m_t)?;
                positive("law.b_t", b_t)?;
                positive("law.k_t", k_t)?;
            }
            LawConfig::Umif { ks, beta, alpha, m_t, b_t, k_t, .. } => {
                positive("law.ks/beta/alpha", &[*ks, *beta, *alpha])?;
                positive("law.m_t", m_t)?;
                positive("law.b_t", b_t)?;
                positive("law.k_t", k_t)?;
            }
        }
        let f = &self.field;
        positive("field.k0/eps/c0", &[f.k0, f.eps, f.c0])?;
        if !(f.mu.is_finite() && f.mu >= 0.0) {
            return Err(invalid("field.mu", "must be ≥ 0"));
        }
        validate_contour(&self.field.contour)?;
        if let Some(link) = &self.link {
            link.validate().map_err(|(field, why)| invalid(field, why))?;
        }
        self.buttons.validate().map_err(|(field, why)| invalid(field, why))?;
        self.mapping.validate().map_err(|(field, why)| invalid(field, why))?;
        validate_operator(&self.operator)?;
        validate_environment(&self.environment)?;
        for arm in [&self.master, &self.slave] {
            finite("master/slave.q0_deg/qd0", &[arm.q0_deg[0], arm.q0_deg[1], arm.qd0[0], arm.qd0[1]])?;
            positive("master/slave.p", &arm.p)?;
            if arm.p[0] * arm.p[2] - arm.p[2] * arm.p[2] - arm.p[1] * arm.p[1] <= 0.0 {
                return Err(invalid("master/slave.p", "p₁p₃ − p₃² − p₂² must be > 0 for M to be positive definite"));
            }
            finite("master/slave.viscous/coulomb", &[arm.viscous[0], arm.viscous[1], arm.coulomb[0], arm.coulomb[1]])?;
            if arm.viscous.iter().chain(arm.coulomb.iter()).any(|v| *v < 0.0) {
                return Err(invalid("master/slave.viscous/coulomb", "friction must be ≥ 0"));
            }
        }
        if self.master.driver.is_some() {
            return Err(invalid("master.driver", "a master is a device: name it with master.device"));
        }
        if self.slave.device.is_some() {
            return Err(invalid("slave.device", "a slave is an arm: name its driver with slave.driver"));
        }
        for (key, name) in [("master.device", &self.master.device), ("slave.driver", &self.slave.driver)] {
            if let Some(n) = name {
                crate::names::check_name(n).map_err(|e| invalid(key, e))?;
                if crate::names::is_gateway(n) {
                    return Err(invalid(
                        key,
                        format!(
                            "{n:?}: names starting with \"ros2-\" are the ROS 2 bridge's; name a ROS 2 side with {}",
                            key.replace("device", "ros2").replace("driver", "ros2")
                        ),
                    ));
                }
            }
        }
        for (key, arm, other) in
            [("master.ros2", &self.master, "master.device"), ("slave.ros2", &self.slave, "slave.driver")]
        {
            if let Some(ns) = &arm.ros2 {
                crate::names::check_ros2_namespace(ns).map_err(|e| invalid(key, e))?;
                if arm.device.is_some() || arm.driver.is_some() {
                    return Err(invalid(key, format!("{key} and {other} both name what this side is: keep one")));
                }
            }
        }
        Ok(())
    }

    /// Whether a part of the session lives in another process on this host (or behind the
    /// server's ROS 2 bridge).
    pub fn is_local(&self) -> bool {
        self.master.device.is_some()
            || self.slave.driver.is_some()
            || self.master.ros2.is_some()
            || self.slave.ros2.is_some()
    }

    /// Whether the master is on the server's side (a local device or a ROS 2 device), not a
    /// network client.
    pub fn has_local_master(&self) -> bool {
        self.master.device.is_some() || self.master.ros2.is_some()
    }

    /// Whether the slave is an arm measured by a driver (local, or ROS 2 through the bridge),
    /// not simulated here.
    pub fn is_driven(&self) -> bool {
        self.slave.driver.is_some() || self.slave.ros2.is_some()
    }

    /// Output path of the recording.
    pub fn record_path(&self) -> std::path::PathBuf {
        self.record.path_for(&self.name)
    }
}

/// The scenarios shipped with the binary (also in `scenarios/`).
pub const BUILTIN: &[(&str, &str)] = &[
    ("umif-assist", include_str!("../../../scenarios/umif-assist.toml")),
    ("umif-noassist", include_str!("../../../scenarios/umif-noassist.toml")),
    ("mif-assist", include_str!("../../../scenarios/mif-assist.toml")),
    ("mif-noassist", include_str!("../../../scenarios/mif-noassist.toml")),
    ("mif-wall", include_str!("../../../scenarios/mif-wall.toml")),
    ("umif-trainee-assist", include_str!("../../../scenarios/umif-trainee-assist.toml")),
    ("umif-trainee-noassist", include_str!("../../../scenarios/umif-trainee-noassist.toml")),
    ("mif-trainee-assist", include_str!("../../../scenarios/mif-trainee-assist.toml")),
    ("mif-trainee-noassist", include_str!("../../../scenarios/mif-trainee-noassist.toml")),
    ("umif-seed-assist", include_str!("../../../scenarios/umif-seed-assist.toml")),
    ("umif-seed-noassist", include_str!("../../../scenarios/umif-seed-noassist.toml")),
    ("mif-seed-assist", include_str!("../../../scenarios/mif-seed-assist.toml")),
    ("mif-seed-noassist", include_str!("../../../scenarios/mif-seed-noassist.toml")),
];

/// The embedded default: the seed's UMIF experiment (seed gains) with the assist on.
pub const DEFAULT_SCENARIO: &str = "umif-assist";

pub fn builtin(name: &str) -> Option<&'static str> {
    BUILTIN.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_builtin_scenario_parses_and_validates() {
        for (name, text) in BUILTIN {
            let sc = Scenario::from_toml(text).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(&sc.name, name);
            let back = Scenario::from_toml(&sc.to_toml()).unwrap();
            assert_eq!(back, sc, "{name} does not round-trip through TOML");
        }
    }

    #[test]
    fn bad_values_are_refused_with_the_field_named() {
        let text = builtin(DEFAULT_SCENARIO).unwrap().replace("rate_hz = 1000", "rate_hz = -5");
        let err = Scenario::from_toml(&text).unwrap_err().to_string();
        assert!(err.contains("run.rate_hz"), "{err}");
        for (from, to, field) in [
            ("radius = 0.2 }", "radius = 0.0 }", "field.contour.radius"),
            ("kind = \"hands_off\"", "kind = \"spring_damper\"\nstiffness = 5.0\ndamping = 1.0\ntarget = { kind = \"circle\", centre = [0.5, -0.2], radius = 0.1, period = 0.0 }", "operator.target.period"),
            ("[environment]", "[[environment.contacts]]\nkind = \"wall\"\npoint = [0.6, 0.0]\nnormal = [0.0, 0.0]\nstiffness = 100.0\ndamping = 1.0\n\n[environment]", "environment.contacts.normal"),
        ] {
            let text = builtin(DEFAULT_SCENARIO).unwrap().replacen(from, to, 1);
            let err = Scenario::from_toml(&text).map(|_| ()).unwrap_err().to_string();
            assert!(err.contains(field), "{field}: {err}");
        }
        let text = builtin(DEFAULT_SCENARIO).unwrap().replace("[run]", "[run]\nbogus = 1");
        let err = Scenario::from_toml(&text).unwrap_err().to_string();
        assert!(err.contains("bogus"), "{err}");
        let sc = Scenario::from_toml(builtin(DEFAULT_SCENARIO).unwrap()).unwrap();
        for bad in ["record.crtk_hz=-1", "record.crtk_hz=2000", "record.crtk_hz=nan"] {
            let err = sc.with_sets(&[bad.to_string()]).map(|_| ()).unwrap_err().to_string();
            assert!(err.contains("record.crtk_hz"), "{bad}: {err}");
        }
        assert_eq!(sc.with_sets(&["record.crtk_hz=0".into()]).unwrap().record.view_every(1000.0), 0);
        assert_eq!(sc.record.view_every(1000.0), 10);
        for bad in ["record.scene_hz=-1", "record.scene_hz=2000", "record.scene_hz=inf"] {
            let err = sc.with_sets(&[bad.to_string()]).map(|_| ()).unwrap_err().to_string();
            assert!(err.contains("record.scene_hz"), "{bad}: {err}");
        }
        assert_eq!(sc.with_sets(&["record.scene_hz=0".into()]).unwrap().record.scene_every(1000.0), 0);
        assert_eq!(sc.record.scene_every(1000.0), 33, "30 Hz at 1 kHz: every 33rd tick");
        for (bad, field) in [
            ("mapping.position_scale=0", "mapping.position_scale"),
            ("mapping.force_scale=-2", "mapping.force_scale"),
            ("mapping.rotation=[[1,0,0],[0,1,0],[0,0,-1]]", "mapping.rotation"),
            ("mapping.offset=[0,nan,0]", "mapping.offset"),
            ("buttons.clutch=[[3,1]]", "buttons.clutch"),
        ] {
            let err = sc.with_sets(&[bad.to_string()]).map(|_| ()).unwrap_err().to_string();
            assert!(err.contains(field), "{bad}: {err}");
        }
        let scaled = sc.with_sets(&["mapping.position_scale=0.5".into()]).unwrap();
        assert_eq!(Scenario::from_toml(&scaled.to_toml()).unwrap().mapping.position_scale, 0.5, "round-trips");
    }

    #[test]
    fn a_side_is_named_once_and_ros2_namespaces_are_checked() {
        let text = builtin(DEFAULT_SCENARIO).unwrap();
        let with = |side: &str, line: &str| text.replacen(&format!("[{side}]"), &format!("[{side}]\n{line}"), 1);
        let err = |t: String| Scenario::from_toml(&t).map(|_| ()).unwrap_err().to_string();
        let ok = Scenario::from_toml(&with("slave", "ros2 = \"/lab/wam\"")).unwrap();
        assert!(ok.is_driven() && !ok.has_local_master() && ok.is_local());
        let dev = Scenario::from_toml(&with("master", "ros2 = \"/mtm\"")).unwrap();
        assert!(dev.has_local_master() && !dev.is_driven());
        assert!(err(with("slave", "ros2 = \"wam\"")).contains("slave.ros2"));
        assert!(err(with("master", "ros2 = \"/mtm\"\ndevice = \"d0\"")).contains("keep one"));
        assert!(err(with("slave", "ros2 = \"/a b\"")).contains("slave.ros2"));
        // A local driver may not take a name the bridge uses for a ROS 2 arm.
        let e = err(with("slave", "driver = \"ros2-wam\""));
        assert!(e.contains("slave.driver") && e.contains("slave.ros2"), "{e}");
    }
}
