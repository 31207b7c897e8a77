//! Slave-side tasks: the thesis' other two systems (Chapter 2's whole-arm grasp, Chapter 3's
//! continuum experiments) as kinds of [`TaskKind`], and a served session's [`Task`], which a
//! supervisor starts and stops; stopped, its simulated world is frozen and its last tick is
//! sent again. Allocation-free per tick when its session is, like every servo-thread session.
//!
//! A new kind is one module implementing [`TaskKind`] (its scenario, session, tick and
//! summary), named once in [`for_each_task_kind!`]; the server adds its recording and figures.
//! Every other place (`simulate`, `scenarios`, a join's scenario, the servo thread, the task
//! samples) reaches it through the enums that macro generates here ([`TaskScenario`],
//! [`HostedTask`], [`TaskTick`]), so the servo thread keeps static dispatch.

use crate::sim::scenario::{with_sets, ScenarioError, SetError};
use teleop_protocol::stream::{MAX_JOINTS, TASK_METRICS};
use teleop_protocol::TaskState;

/// A run a task steps: one tick at a time, with an end and, maybe, a goal.
pub trait Stepped {
    type Tick: Copy;
    type Error: std::fmt::Display;
    fn tick(&mut self) -> Result<Self::Tick, Self::Error>;
    /// The tick the next [`tick`](Self::tick) computes.
    fn tick_index(&self) -> u64;
    /// The run is over.
    fn finished(&self) -> bool;
    /// The run has reached its goal (it may run on after).
    fn completed(&self) -> bool;
}

/// One tick of a task as its samples carry it (PROTOCOL.md, `TaskSample`): its joint vectors
/// (the first `joints` entries used) and eight figures of the task's own.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TaskFrame {
    pub k: u64,
    pub joints: u8,
    pub q: [f64; MAX_JOINTS],
    pub qd: [f64; MAX_JOINTS],
    pub q_d: [f64; MAX_JOINTS],
    /// Joint torques (N·m), or a continuum arm's delivered pressures (psi).
    pub tau: [f64; MAX_JOINTS],
    pub metrics: [f64; TASK_METRICS],
}

impl TaskFrame {
    /// A frame of `k` with the four joint vectors given as slices (each at most
    /// [`MAX_JOINTS`] long, all of one length).
    pub fn of(k: u64, [q, qd, q_d, tau]: [&[f64]; 4], metrics: [f64; TASK_METRICS]) -> Self {
        let pad = |v: &[f64]| {
            let mut o = [0.0; MAX_JOINTS];
            o[..v.len()].copy_from_slice(v);
            o
        };
        Self { k, joints: q.len() as u8, q: pad(q), qd: pad(qd), q_d: pad(q_d), tau: pad(tau), metrics }
    }
}

/// A kind of slave-side task: what its scenario files say, how it runs, what it measures.
pub trait TaskKind: 'static {
    /// What its scenario files declare: `task = "<TASK>"`.
    const TASK: &'static str;
    /// What it is, for people (`teleop-server scenarios`).
    const WHAT: &'static str;
    /// The joints its task samples carry.
    const JOINTS: u8;
    /// Its built-in scenarios: name and TOML (also in `scenarios/`).
    const BUILTIN: &'static [(&'static str, &'static str)];
    type Scenario: Clone + std::fmt::Debug + PartialEq + Send + serde::Serialize + serde::de::DeserializeOwned + 'static;
    type Session: Stepped<Tick = Self::Tick> + Send + 'static;
    type Tick: Copy + std::fmt::Debug + PartialEq + Send + 'static;
    /// What a run concluded, accumulated tick by tick (the headless run and a served task's
    /// recording build it the same way).
    type Summary: Clone
        + std::fmt::Debug
        + std::fmt::Display
        + PartialEq
        + Send
        + serde::Serialize
        + serde::de::DeserializeOwned
        + 'static;

    fn validate(sc: &Self::Scenario) -> Result<(), ScenarioError>;
    fn name(sc: &Self::Scenario) -> &str;
    fn description(sc: &Self::Scenario) -> &str;
    /// The servo rate it runs at (Hz).
    fn rate_hz(sc: &Self::Scenario) -> f64;
    /// The servo rate (Hz) and the longest duration (s) it runs at, as `simulate --rate` and
    /// `--duration` change them (validate after).
    fn set_timing(sc: &mut Self::Scenario, rate_hz: Option<f64>, duration: Option<f64>);
    /// The session at its start.
    fn session(sc: &Self::Scenario) -> Self::Session;
    /// A summary of nothing yet.
    fn summary(sc: &Self::Scenario) -> Self::Summary;
    fn add(summary: &mut Self::Summary, sc: &Self::Scenario, t: &Self::Tick);
    /// The run stopped early, for this reason.
    fn fail(summary: &mut Self::Summary, why: String);
    /// Whether the run reached the scenario's goal (`simulate` exits 3 otherwise).
    fn completed(sc: &Self::Scenario, summary: &Self::Summary) -> bool;
    /// A tick as task samples carry it.
    fn frame(t: &Self::Tick) -> TaskFrame;

    /// The runs `simulate` makes of a scenario, each with the suffix its recording's name
    /// takes: the scenario itself by default; the continuum experiment runs it once per
    /// controller (Table 3.1).
    fn headless_runs(sc: &Self::Scenario) -> Vec<(Option<&'static str>, Self::Scenario)> {
        vec![(None, sc.clone())]
    }

    /// What `simulate` prints after the runs: each summary, by default.
    fn report(sc: &Self::Scenario, runs: &[Self::Summary]) -> String {
        let head = format!("{}: {}\n", Self::name(sc), Self::description(sc));
        runs.iter().fold(head, |s, r| s + &r.to_string() + "\n")
    }
}

/// A scenario of kind `K` from its TOML, validated.
pub fn parse<K: TaskKind>(text: &str) -> Result<K::Scenario, ScenarioError> {
    let sc: K::Scenario = toml::from_str(text)?;
    K::validate(&sc)?;
    Ok(sc)
}

/// A scenario of kind `K` from its TOML with `key.path=value` overrides, validated.
pub fn parse_with_sets<K: TaskKind>(text: &str, sets: &[String]) -> Result<K::Scenario, SetError> {
    if sets.is_empty() {
        // The text as given: its errors quote its own lines.
        return Ok(parse::<K>(text)?);
    }
    with_sets(text, sets, K::validate)
}

pub fn to_toml<K: TaskKind>(sc: &K::Scenario) -> String {
    toml::to_string_pretty(sc).expect("a scenario always serializes")
}

/// Runs a scenario of kind `K` to its end (or until it fails), handing every tick to `sink`.
pub fn run<K: TaskKind>(sc: &K::Scenario, mut sink: impl FnMut(&K::Tick)) -> K::Summary {
    let mut session = K::session(sc);
    let mut summary = K::summary(sc);
    while !session.finished() {
        match session.tick() {
            Ok(t) => {
                K::add(&mut summary, sc, &t);
                sink(&t);
            }
            Err(e) => {
                K::fail(&mut summary, e.to_string());
                break;
            }
        }
    }
    summary
}

/// A task hosted by a served session: its session, started and stopped by the supervisor.
#[derive(Clone, Debug)]
pub struct Task<S: Stepped> {
    session: S,
    running: bool,
    last: Option<S::Tick>,
}

impl<S: Stepped> Task<S> {
    /// A task at its start, not running.
    pub fn of(session: S) -> Self {
        Self { session, running: false, last: None }
    }

    pub fn session(&self) -> &S {
        &self.session
    }

    /// Starts or stops it; returns the task tick the change applies from.
    pub fn set_running(&mut self, on: bool) -> u64 {
        self.running = on;
        self.session.tick_index()
    }

    pub fn state(&self) -> TaskState {
        let finished = self.session.finished();
        TaskState { running: self.running && !finished, completed: self.session.completed(), finished }
    }

    /// One servo tick: a new task tick while running (`true`), else the last one again
    /// (`false`; none before the first start).
    pub fn tick(&mut self) -> Result<Option<(S::Tick, bool)>, S::Error> {
        if self.running && !self.session.finished() {
            let t = self.session.tick()?;
            self.last = Some(t);
            return Ok(Some((t, true)));
        }
        Ok(self.last.map(|t| (t, false)))
    }
}

/// A task's run failed (its plant diverged, its planner found no way).
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("the task's run failed (its plant diverged or its planner failed)")]
pub struct TaskFailed;

/// The task a scenario's text declares (`task = "…"` at its top level), if any.
pub fn declared_task(text: &str) -> Option<String> {
    let table: toml::Table = toml::from_str(text).ok()?;
    table.get("task")?.as_str().map(str::to_string)
}

/// Calls macro `$m` with every task kind, as `Variant => path::to::Kind` pairs: the one list a
/// new kind is added to. The core builds its enums from it; the server its recorders and
/// figures.
#[macro_export]
macro_rules! for_each_task_kind {
    ($m:ident) => {
        $m! {
            Grasp => $crate::grasp::task::Grasp,
            Continuum => $crate::continuum::task::ContinuumTable,
            ContinuumGrasp => $crate::continuum::grasp::ContinuumGrasp,
            Teleop3 => $crate::spatial::task::Teleop3,
        }
    };
}

macro_rules! task_enums {
    ($($v:ident => $k:ty),* $(,)?) => {
        /// A task scenario of any kind.
        #[derive(Clone, Debug, PartialEq)]
        #[allow(clippy::large_enum_variant)]
        pub enum TaskScenario {
            $($v(<$k as TaskKind>::Scenario)),*
        }

        /// A task of any kind as a served session hosts it (static dispatch on the servo
        /// thread; handed to it boxed).
        #[derive(Clone)]
        #[allow(clippy::large_enum_variant)]
        pub enum HostedTask {
            $($v(Task<<$k as TaskKind>::Session>)),*
        }

        /// One tick of a task of any kind.
        #[derive(Clone, Copy, Debug, PartialEq)]
        #[allow(clippy::large_enum_variant)]
        pub enum TaskTick {
            $($v(<$k as TaskKind>::Tick)),*
        }

        /// Every task kind: what scenarios declare (`task = …`), what it is, its built-ins.
        pub const TASK_KINDS: &[(&str, &str, &[(&str, &str)])] =
            &[$((<$k as TaskKind>::TASK, <$k as TaskKind>::WHAT, <$k as TaskKind>::BUILTIN)),*];

        /// How many task kinds this build knows.
        pub const TASK_KIND_COUNT: usize = TASK_KINDS.len();

        impl TaskScenario {
            /// The task scenario `text` is, if it declares a task kind this build knows:
            /// parsed, with `sets` applied, and validated.
            pub fn parse(text: &str, sets: &[String]) -> Option<Result<Self, SetError>> {
                let task = declared_task(text)?;
                $(if task == <$k as TaskKind>::TASK {
                    return Some(parse_with_sets::<$k>(text, sets).map(Self::$v));
                })*
                None
            }

            /// The built-in task scenario `name`, if there is one.
            pub fn builtin(name: &str) -> Option<&'static str> {
                TASK_KINDS.iter().flat_map(|(_, _, b)| b.iter()).find(|(n, _)| *n == name).map(|(_, t)| *t)
            }

            pub fn task(&self) -> &'static str {
                match self { $(Self::$v(_) => <$k as TaskKind>::TASK),* }
            }

            /// Its kind's place in [`TASK_KINDS`].
            pub fn kind_index(&self) -> usize {
                TASK_KINDS.iter().position(|(t, ..)| *t == self.task()).expect("every kind is listed")
            }

            pub fn name(&self) -> &str {
                match self { $(Self::$v(sc) => <$k as TaskKind>::name(sc)),* }
            }

            pub fn description(&self) -> &str {
                match self { $(Self::$v(sc) => <$k as TaskKind>::description(sc)),* }
            }

            pub fn rate_hz(&self) -> f64 {
                match self { $(Self::$v(sc) => <$k as TaskKind>::rate_hz(sc)),* }
            }

            /// The joints its task samples carry.
            pub fn joints(&self) -> u8 {
                match self { $(Self::$v(_) => <$k as TaskKind>::JOINTS),* }
            }

            pub fn to_toml(&self) -> String {
                match self { $(Self::$v(sc) => to_toml::<$k>(sc)),* }
            }

            /// Its task at the start, not running.
            pub fn hosted(&self) -> HostedTask {
                match self { $(Self::$v(sc) => HostedTask::$v(Task::of(<$k as TaskKind>::session(sc)))),* }
            }
        }

        impl HostedTask {
            /// One servo tick ([`Task::tick`]); `Err` when the task's run failed (why is not
            /// kept: the servo thread does not allocate).
            pub fn tick(&mut self) -> Result<Option<(TaskTick, bool)>, TaskFailed> {
                match self {
                    $(Self::$v(t) => t.tick().map(|o| o.map(|(tick, new)| (TaskTick::$v(tick), new))).map_err(|_| TaskFailed)),*
                }
            }

            pub fn set_running(&mut self, on: bool) -> u64 {
                match self { $(Self::$v(t) => t.set_running(on)),* }
            }

            pub fn state(&self) -> TaskState {
                match self { $(Self::$v(t) => t.state()),* }
            }
        }

        $(impl From<<$k as TaskKind>::Scenario> for TaskScenario {
            fn from(sc: <$k as TaskKind>::Scenario) -> Self {
                Self::$v(sc)
            }
        })*

        impl TaskTick {
            pub fn frame(&self) -> TaskFrame {
                match self { $(Self::$v(t) => <$k as TaskKind>::frame(t)),* }
            }
        }
    };
}

for_each_task_kind!(task_enums);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_built_in_task_scenario_is_its_kind_and_round_trips() {
        for (task, _, builtins) in TASK_KINDS {
            for (name, text) in *builtins {
                let sc = TaskScenario::parse(text, &[]).expect("declares a task").unwrap();
                assert_eq!((sc.task(), sc.name()), (*task, *name));
                let back = TaskScenario::parse(&sc.to_toml(), &[]).unwrap().unwrap();
                assert_eq!(back, sc, "{name} does not round-trip through TOML");
                assert_eq!(TaskScenario::builtin(name), Some(*text));
                let frame = sc.hosted().state();
                assert!(!frame.running && !frame.finished, "{name} starts stopped");
            }
        }
        assert!(TaskScenario::parse("name = \"x\"", &[]).is_none(), "no task declared: not a task scenario");
        assert!(TaskScenario::parse("task = \"juggling\"", &[]).is_none(), "an unknown task is no task of this build");
    }

    #[test]
    fn an_override_that_breaks_a_task_scenario_is_named() {
        let text = TaskScenario::builtin("grasp").unwrap();
        let sets = ["run.duration=4".to_string(), "run.bogus=1".to_string()];
        let err = TaskScenario::parse(text, &sets).unwrap().unwrap_err().to_string();
        assert!(err.contains("run.bogus=1") && err.contains("bogus") && !err.contains("line"), "{err}");
        let err = TaskScenario::parse(text, &["run.rate_hz=-1".into()]).unwrap().unwrap_err().to_string();
        assert!(err.starts_with("run.rate_hz:"), "{err}");
    }

    #[test]
    fn a_task_runs_only_while_started_and_repeats_its_last_tick_when_stopped() {
        let sc = TaskScenario::parse(TaskScenario::builtin("grasp").unwrap(), &[]).unwrap().unwrap();
        let mut task = sc.hosted();
        assert_eq!(task.tick(), Ok(None), "nothing before the first start");
        assert_eq!(task.set_running(true), 0);
        let (first, new) = task.tick().unwrap().unwrap();
        assert!(new && first.frame().k == 0 && first.frame().joints == 3);
        assert_eq!(task.set_running(false), 1, "stopped after one tick");
        assert_eq!(task.tick(), Ok(Some((first, false))), "stopped: the last tick again");
    }
}
