//! Every scenario a user can name: the built-ins of every kind (teleoperation, and each
//! [`TaskKind`](crate::task::TaskKind)), and scenario files. A file's kind is what it declares
//! (`task = "grasp"`, …; none: teleoperation). Errors name the file, the built-in or the
//! `--set` override at fault, once.
//!
//! Pure like the rest of the core: the shells hand it the file system as a [`ReadFile`].

use crate::sim::scenario::{self, Scenario, SetError};
use crate::task::{declared_task, TaskScenario, TASK_KINDS};

/// Reads a file's text: how a shell hands the core its file system (`std::fs::read_to_string`,
/// or a map of files in tests).
pub type ReadFile<'a> = &'a dyn Fn(&std::path::Path) -> std::io::Result<String>;

/// What teleoperation scenarios are, for lists (task kinds say their own).
pub const TELEOP_WHAT: &str = "master–slave teleoperation (MIF/UMIF, Chapter 4)";

/// A built-in scenario: its name, what kind of scenario it is, its TOML.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Builtin {
    pub name: &'static str,
    /// `None` for teleoperation, else the task it declares.
    pub task: Option<&'static str>,
    pub what: &'static str,
    pub text: &'static str,
}

/// Every built-in scenario, teleoperation first, then each task kind's.
pub fn builtins() -> Vec<Builtin> {
    let teleop = scenario::BUILTIN.iter().map(|&(name, text)| Builtin { name, task: None, what: TELEOP_WHAT, text });
    let tasks = TASK_KINDS.iter().flat_map(|&(task, what, list)| {
        list.iter().map(move |&(name, text)| Builtin { name, task: Some(task), what, text })
    });
    teleop.chain(tasks).collect()
}

pub fn builtin(name: &str) -> Option<Builtin> {
    builtins().into_iter().find(|b| b.name == name)
}

/// A scenario of any kind.
#[derive(Clone, Debug, PartialEq)]
#[allow(clippy::large_enum_variant)]
pub enum Named {
    Teleop(Scenario),
    Task(TaskScenario),
}

impl Named {
    pub fn name(&self) -> &str {
        match self {
            Named::Teleop(sc) => &sc.name,
            Named::Task(t) => t.name(),
        }
    }

    pub fn description(&self) -> &str {
        match self {
            Named::Teleop(sc) => &sc.description,
            Named::Task(t) => t.description(),
        }
    }

    pub fn to_toml(&self) -> String {
        match self {
            Named::Teleop(sc) => sc.to_toml(),
            Named::Task(t) => t.to_toml(),
        }
    }
}

/// Why a scenario argument (a file or a built-in name) could not be loaded, naming the file,
/// the built-in or the override at fault.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    #[error("{path}: no such scenario file")]
    MissingFile { path: String },
    #[error("cannot read the scenario file {path}: {why}")]
    Unreadable { path: String, why: String },
    #[error("no scenario file or built-in scenario named {name:?}; built-ins: {builtins}")]
    Unknown { name: String, builtins: String },
    #[error("{origin}: {error}")]
    Invalid { origin: String, error: SetError },
    #[error("{origin} is a {task} scenario; {wanted}")]
    WrongKind { origin: String, task: String, wanted: &'static str },
}

/// The text `arg` names, and where it came from (for messages): a file if `read` finds one
/// at that path; else a built-in; a missing path that looks like a file (it ends in `.toml`
/// or names a directory) is a missing file, not an unknown name.
pub fn resolve(arg: &str, read: ReadFile) -> Result<(String, String), LoadError> {
    let path = std::path::Path::new(arg);
    match read(path) {
        Ok(text) => return Ok((text, format!("scenario file {arg}"))),
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
            return Err(LoadError::Unreadable { path: arg.to_string(), why: e.to_string() })
        }
        Err(_) if path.extension().is_some_and(|e| e == "toml") || arg.contains('/') => {
            return Err(LoadError::MissingFile { path: arg.to_string() })
        }
        Err(_) => {}
    }
    match builtin(arg) {
        Some(b) => Ok((b.text.to_string(), format!("built-in scenario {arg}"))),
        None => {
            let names: Vec<&str> = builtins().iter().map(|b| b.name).collect();
            Err(LoadError::Unknown { name: arg.to_string(), builtins: names.join(", ") })
        }
    }
}

/// The scenario `text` is, of whatever kind it declares, with `sets` applied and validated.
pub fn parse(text: &str, sets: &[String]) -> Result<Named, SetError> {
    if let Some(task) = TaskScenario::parse(text, sets) {
        return task.map(Named::Task);
    }
    if let Some(task) = declared_task(text) {
        let known: Vec<&str> = TASK_KINDS.iter().map(|(t, ..)| *t).collect();
        let why = format!("{task:?} is no task this build knows ({})", known.join(", "));
        return Err(SetError::Invalid(scenario::ScenarioError::Invalid { field: "task", why }));
    }
    let sc = Scenario::from_toml(text)?;
    Ok(Named::Teleop(sc.with_sets(sets)?))
}

/// The scenario `arg` names (a file or a built-in), of any kind, with `--set` overrides.
pub fn load(arg: &str, sets: &[String], read: ReadFile) -> Result<Named, LoadError> {
    let (text, origin) = resolve(arg, read)?;
    parse(&text, sets).map_err(|error| LoadError::Invalid { origin, error })
}

/// [`load`] for what only a teleoperation scenario can be (a served master's, a driver's).
pub fn load_teleop(arg: &str, sets: &[String], read: ReadFile) -> Result<Scenario, LoadError> {
    let (text, origin) = resolve(arg, read)?;
    match parse(&text, sets).map_err(|error| LoadError::Invalid { origin: origin.clone(), error })? {
        Named::Teleop(sc) => Ok(sc),
        Named::Task(t) => Err(LoadError::WrongKind {
            origin,
            task: t.task().to_string(),
            wanted: "a teleoperation scenario (MIF/UMIF) is needed here",
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;
    use std::io::{Error, ErrorKind};
    use std::path::Path;

    fn files(map: &[(&str, &str)]) -> impl Fn(&Path) -> std::io::Result<String> {
        let map: HashMap<String, String> = map.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
        move |p: &Path| map.get(p.to_str().unwrap()).cloned().ok_or_else(|| Error::from(ErrorKind::NotFound))
    }

    #[test]
    fn every_built_in_of_every_kind_is_listed_and_loads_as_its_kind() {
        let all = builtins();
        for name in ["umif-assist", "mif-wall", "grasp", "grasp-seed", "continuum-table", "continuum-grasp"] {
            assert!(all.iter().any(|b| b.name == name), "{name} is not listed");
        }
        let none = files(&[]);
        for b in &all {
            let sc = load(b.name, &[], &none).unwrap_or_else(|e| panic!("{}: {e}", b.name));
            assert_eq!(sc.name(), b.name);
            match (&sc, b.task) {
                (Named::Teleop(_), None) => {}
                (Named::Task(t), Some(task)) => assert_eq!(t.task(), task),
                _ => panic!("{} loads as another kind", b.name),
            }
            // What `scenarios --show` prints loads back as the same scenario.
            assert_eq!(parse(&sc.to_toml(), &[]).unwrap(), sc, "{}", b.name);
        }
    }

    #[test]
    fn a_missing_file_is_a_missing_file_and_an_unknown_name_lists_the_built_ins() {
        let none = files(&[]);
        let e = load("mine.toml", &[], &none).unwrap_err().to_string();
        assert_eq!(e, "mine.toml: no such scenario file");
        let e = load("dir/mine", &[], &none).unwrap_err().to_string();
        assert_eq!(e, "dir/mine: no such scenario file");
        let e = load("umif-asist", &[], &none).unwrap_err().to_string();
        assert!(e.contains("\"umif-asist\"") && e.contains("umif-assist") && e.contains("continuum-grasp"), "{e}");
    }

    #[test]
    fn errors_name_the_users_file_or_override_once() {
        let text = builtin("umif-assist").unwrap().text.replace("[run]", "[run]\nbogus = 1");
        let fs = files(&[("my.toml", &text), ("ok.toml", builtin("umif-assist").unwrap().text)]);
        let e = load("my.toml", &[], &fs).unwrap_err().to_string();
        assert!(e.starts_with("scenario file my.toml: ") && e.contains("bogus"), "{e}");
        assert_eq!(e.matches("unknown field").count(), 1, "{e}");
        // An override is named by itself, not by a line of the document it produced.
        let e = load("ok.toml", &["law.ks=\"x\"".into()], &fs).unwrap_err().to_string();
        assert!(e.starts_with("scenario file ok.toml: \"law.ks=\\\"x\\\"\": "), "{e}");
        assert!(!e.contains("line") && !e.contains('|'), "{e}");
        let e = load("umif-assist", &["run.duration=5".into(), "law.kss=3".into()], &fs).unwrap_err().to_string();
        assert!(e.starts_with("built-in scenario umif-assist: \"law.kss=3\": "), "{e}");
        let e = load("umif-assist", &["law.ks=-3".into()], &fs).unwrap_err().to_string();
        assert_eq!(e.matches("law.ks").count(), 1, "{e}");
        assert!(e.contains("must be finite and > 0"), "{e}");
    }

    #[test]
    fn a_task_scenario_where_a_teleoperation_one_is_needed_is_refused_by_kind() {
        let none = files(&[]);
        let e = load_teleop("grasp", &[], &none).unwrap_err().to_string();
        assert!(e.contains("built-in scenario grasp is a grasp scenario"), "{e}");
        let fs = files(&[("t.toml", "task = \"juggling\"\nname = \"x\"\n")]);
        let e = load("t.toml", &[], &fs).unwrap_err().to_string();
        assert!(e.contains("\"juggling\" is no task this build knows"), "{e}");
    }
}
