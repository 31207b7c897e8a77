//! The scenario a command names, loaded here as the server will load it, and what to send the
//! server for it: a built-in by name, anything else (a file, overrides) as its TOML.

use super::args::{TaskScenarioArgs, TeleopScenarioArgs};
use anyhow::bail;
use std::cell::Cell;
use teleop_client::SimMaster;
use teleop_core::catalog::{self, Named};
use teleop_core::sim::Scenario;
use teleop_core::task::TaskScenario;
use teleop_protocol::control::ScenarioRequest;

/// A teleoperation scenario and the request that joins a session with it.
pub struct Teleop {
    pub scenario: Scenario,
    pub request: ScenarioRequest,
}

impl Teleop {
    pub fn load(args: &TeleopScenarioArgs) -> anyhow::Result<Self> {
        let (scenario, builtin) = from_files(|read| catalog::load_teleop(&args.scenario, &args.sets, read))?;
        let request = request(&args.scenario, builtin && args.sets.is_empty(), || scenario.to_toml());
        Ok(Self { scenario, request })
    }

    /// The scenario's master, as the server's law is told of it: its arm model and start pose,
    /// integrated as the scenario says, pushed by the scenario's operator.
    pub fn master(&self) -> SimMaster {
        let sc = &self.scenario;
        SimMaster::new(sc.master.arm(), sc.master.q0(), sc.operator, sc.run.step_config())
    }
}

/// A 3-D teleoperation scenario (`task = "teleop-3d"`) and the request that joins a session
/// with it as its master.
pub struct Spatial {
    pub scenario: teleop_core::spatial::Scenario3,
    pub request: ScenarioRequest,
}

impl Spatial {
    /// The 3-D scenario the arguments name, if they name one (None for anything else, which
    /// [`Teleop::load`] then loads, or says what is wrong with).
    pub fn load(args: &TeleopScenarioArgs) -> Option<Self> {
        let (named, builtin) = from_files(|read| catalog::load(&args.scenario, &args.sets, read)).ok()?;
        let Named::Task(TaskScenario::Teleop3(scenario)) = named else { return None };
        let request = request(&args.scenario, builtin && args.sets.is_empty(), || {
            TaskScenario::Teleop3(scenario.clone()).to_toml()
        });
        Some(Self { scenario, request })
    }
}

/// A task scenario and the request that opens a task session with it.
pub struct Task {
    pub scenario: TaskScenario,
    pub request: ScenarioRequest,
}

impl Task {
    pub fn load(args: &TaskScenarioArgs) -> anyhow::Result<Self> {
        let (named, builtin) = from_files(|read| catalog::load(&args.scenario, &args.sets, read))?;
        let scenario = match named {
            Named::Task(t) => t,
            Named::Teleop(sc) => {
                let tasks: Vec<&str> =
                    catalog::builtins().iter().filter(|b| b.task.is_some()).map(|b| b.name).collect();
                bail!(
                    "{} is a teleoperation scenario (`run` joins those); `task` opens task scenarios: {}",
                    sc.name,
                    tasks.join(", ")
                )
            }
        };
        let request = request(&args.scenario, builtin && args.sets.is_empty(), || scenario.to_toml());
        Ok(Self { scenario, request })
    }
}

/// Loads with the file system, and says whether the scenario was a built-in: the catalog
/// prefers a file at the path, so it was one exactly when no file was read.
fn from_files<T>(
    load: impl FnOnce(catalog::ReadFile) -> Result<T, catalog::LoadError>,
) -> Result<(T, bool), catalog::LoadError> {
    let read_a_file = Cell::new(false);
    let read = |path: &std::path::Path| {
        let text = std::fs::read_to_string(path);
        read_a_file.set(text.is_ok());
        text
    };
    let loaded = load(&read)?;
    Ok((loaded, !read_a_file.get()))
}

fn request(arg: &str, plain_builtin: bool, toml: impl FnOnce() -> String) -> ScenarioRequest {
    if plain_builtin {
        ScenarioRequest::Builtin { name: arg.to_string() }
    } else {
        ScenarioRequest::Toml { text: toml() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn teleop(scenario: &str, sets: &[&str]) -> anyhow::Result<Teleop> {
        Teleop::load(&TeleopScenarioArgs {
            scenario: scenario.into(),
            sets: sets.iter().map(|s| s.to_string()).collect(),
        })
    }

    #[test]
    fn a_built_in_goes_by_name_and_anything_changed_as_its_toml() {
        let plain = teleop("umif-trainee-assist", &[]).unwrap();
        assert_eq!(plain.request, ScenarioRequest::Builtin { name: "umif-trainee-assist".into() });
        let changed = teleop("umif-assist", &["law.ks=25"]).unwrap();
        let ScenarioRequest::Toml { text } = &changed.request else { panic!("{:?}", changed.request) };
        let sent = Scenario::from_toml(text).unwrap();
        assert_eq!(sent, changed.scenario, "the server gets what the client's master is built from");
        assert!(matches!(sent.law, teleop_core::sim::scenario::LawConfig::Umif { ks, .. } if ks == 25.0));
        // A file goes whole, its driver with it (unit tests run in the crate's directory).
        let file = teleop("../scenarios/remote-driver.toml", &[]).unwrap();
        let ScenarioRequest::Toml { text } = &file.request else { panic!("{:?}", file.request) };
        assert_eq!(Scenario::from_toml(text).unwrap().slave.driver.as_deref(), Some("arm0"));
    }

    #[test]
    fn the_master_is_the_scenarios_own() {
        let trainee = teleop("umif-trainee-assist", &["master.q0_deg=[-40.0, 95.0]"]).unwrap();
        let master = trainee.master();
        assert_eq!(master.state.q, trainee.scenario.master.q0());
        assert!((master.state.q[0] - (-40f64).to_radians()).abs() < 1e-12);
        let (_, _, f_h) = master.sample();
        let idle = teleop("umif-assist", &[]).unwrap().master();
        assert_eq!(idle.sample().2, [0.0, 0.0], "nobody at umif-assist's handle");
        // The trainee's hand (a spring toward a point on its circle) pulls from the first tick.
        assert!(f_h[0].hypot(f_h[1]) > 0.05, "the trainee's hand does not pull: {f_h:?}");
    }

    #[test]
    fn a_missing_file_is_a_missing_file_and_kinds_are_not_mixed() {
        let e = teleop("nosuch.toml", &[]).err().unwrap().to_string();
        assert_eq!(e, "nosuch.toml: no such scenario file");
        let e = teleop("grasp", &[]).err().unwrap().to_string();
        assert!(e.contains("grasp scenario"), "{e}");
        let args = TaskScenarioArgs { scenario: "umif-assist".into(), sets: vec![] };
        let e = Task::load(&args).err().unwrap().to_string();
        assert!(e.contains("umif-assist is a teleoperation scenario") && e.contains("grasp"), "{e}");
        let grasp = Task::load(&TaskScenarioArgs { scenario: "grasp".into(), sets: vec![] }).unwrap();
        assert_eq!(grasp.request, ScenarioRequest::Builtin { name: "grasp".into() });
    }
}
