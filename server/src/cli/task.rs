//! `simulate` for every task kind, generic over the kind: its headless runs (the continuum
//! experiment makes three), each recorded to MCAP, its figures drawn from the file just
//! written, its report or JSON printed; exit 3 unless every run completed.

use super::simulate::{create_parent, Args, Outputs};
use super::{progress_bar, Error, Exit, OrExit};
use anyhow::Context;
use std::collections::HashSet;
use std::path::{Path, PathBuf};
use teleop_core::sim::scenario::RecordConfig;
use teleop_core::task::{self, TaskKind};
use teleop_server::record::task::{RecordedKind, TaskVisitor};
use teleop_server::record::{Recorded, Recorder, RecorderThread};

/// `simulate` on a task scenario of whichever kind it is.
pub struct Simulate<'a>(pub &'a Args);

impl TaskVisitor for Simulate<'_> {
    type Output = Result<(), Error>;

    fn visit<K: RecordedKind>(self, mut sc: K::Scenario) -> Result<(), Error> {
        let a = self.0;
        K::set_timing(&mut sc, a.rate, a.duration);
        K::validate(&sc).context("with --rate/--duration").usage()?;
        let plan = Plan::of::<K>(&sc);
        let out = Outputs::of(a, plan.record.enabled, plan.record.path_for(K::name(&sc)))?;
        let runs = K::headless_runs(&sc);
        let pb = progress_bar(plan.ticks * runs.len() as u64, a.quiet || a.json, K::name(&sc));
        let mut lines = Vec::new();
        let mut figures = Figures::default();
        let mut summaries = Vec::new();
        let mut incomplete = Vec::new();
        for (i, (suffix, run)) in runs.iter().enumerate() {
            let label = match suffix {
                Some(s) => format!("{} ({s})", K::name(&sc)),
                None => K::name(&sc).to_string(),
            };
            pb.set_message(label);
            let path = out.recording.as_deref().map(|p| run_path(p, *suffix));
            let rec = path.as_deref().map(|p| open::<K>(p, run)).transpose()?;
            let offset = i as u64 * plan.ticks;
            let summary = task::run::<K>(run, |t| {
                if t.index() % 256 == 0 {
                    pb.set_position(offset + t.index());
                }
                if let Some(r) = &rec {
                    r.send(*t);
                }
            });
            if let (Some(r), Some(path)) = (rec, &path) {
                let n = r.finish(&summary).with_context(|| format!("finishing the recording {}", path.display()))?;
                lines.push(format!("recording     {} ({n} ticks on {})", path.display(), <K::Tick as Recorded>::TOPIC));
                if let Some(dir) = &out.plots {
                    figures.draw::<K>(path, dir, a.format)?;
                }
            }
            if !K::completed(run, &summary) {
                incomplete.push(suffix.unwrap_or("the run"));
            }
            summaries.push(summary);
        }
        pb.finish_and_clear();
        if let Some(dir) = &out.plots {
            lines.push(format!("figures       {} files in {}", figures.written.len(), dir.display()));
        }
        if a.json {
            let json = match summaries.as_slice() {
                [one] => serde_json::to_string_pretty(one),
                all => serde_json::to_string_pretty(all),
            };
            println!("{}", json.context("the summary as JSON")?);
        } else {
            for l in &lines {
                println!("{l}");
            }
            print!("{}", K::report(&sc, &summaries));
        }
        if incomplete.is_empty() {
            Ok(())
        } else {
            let (name, which) = (K::name(&sc), incomplete.join(", "));
            Err(Error::new(Exit::Incomplete, anyhow::anyhow!("{name}: {which} did not complete")))
        }
    }
}

/// What a scenario of any kind says about its recording and length. `TaskKind` has no
/// accessors for either; every kind's TOML has `run.duration`, and those that record on their
/// own terms a `[record]` table (the defaults otherwise: recorded to out/<name>.mcap).
struct Plan {
    record: RecordConfig,
    /// Ticks of one run at most (for the progress bar).
    ticks: u64,
}

impl Plan {
    fn of<K: TaskKind>(sc: &K::Scenario) -> Self {
        let table: toml::Table = toml::from_str(&task::to_toml::<K>(sc)).unwrap_or_default();
        let record = table.get("record").and_then(|r| r.clone().try_into().ok()).unwrap_or_default();
        let duration = table.get("run").and_then(|r| r.get("duration")).and_then(toml::Value::as_float);
        let ticks = (duration.unwrap_or(0.0) * K::rate_hz(sc)).round().max(0.0) as u64;
        Self { record, ticks }
    }
}

/// The recording of a run: the base path with the run's suffix before its extension
/// (out/continuum-table.mcap, "pid" → out/continuum-table-pid.mcap).
pub fn run_path(base: &Path, suffix: Option<&str>) -> PathBuf {
    let Some(suffix) = suffix else { return base.to_path_buf() };
    let stem = base.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let name = match base.extension() {
        Some(ext) => format!("{stem}-{suffix}.{}", ext.to_string_lossy()),
        None => format!("{stem}-{suffix}"),
    };
    base.with_file_name(name)
}

/// A run's recording on its own thread (its directory created).
fn open<K: TaskKind>(path: &Path, sc: &K::Scenario) -> anyhow::Result<RecorderThread<K::Tick>>
where
    K::Tick: Recorded,
    K::Scenario: Into<teleop_core::task::TaskScenario>,
{
    // The scene the live view draws, in the recording too.
    create_parent(path)?;
    let mut rec = Recorder::<K::Tick>::create_for(path, &task::to_toml::<K>(sc), K::rate_hz(sc))
        .with_context(|| format!("cannot record to {}", path.display()))?;
    let scene = teleop_server::scene::task::TaskScene::new(&sc.clone().into());
    rec.add_scene(teleop_server::record::SceneOf::Task(scene), teleop_server::record::task_scene_every(K::rate_hz(sc)))
        .with_context(|| format!("cannot record to {}", path.display()))?;
    Ok(RecorderThread::start(rec)?)
}

/// The figures drawn so far, so that no run's figures silently replace another's in the one
/// directory they share.
#[derive(Default)]
struct Figures {
    written: HashSet<PathBuf>,
}

impl Figures {
    #[cfg(feature = "plot")]
    fn draw<K: RecordedKind>(
        &mut self,
        recording: &Path,
        dir: &Path,
        format: super::ImageFormat,
    ) -> anyhow::Result<()> {
        let rec = teleop_server::record::task::read::<K>(recording)?;
        for f in K::figures(&rec, dir, format.into())? {
            if !self.written.insert(f.clone()) {
                anyhow::bail!("the figures of {} replaced another run's {}", recording.display(), f.display());
            }
        }
        Ok(())
    }

    #[cfg(not(feature = "plot"))]
    #[allow(clippy::extra_unused_type_parameters)] // the same signature as with figures
    fn draw<K: RecordedKind>(&mut self, _: &Path, _: &Path, _: super::ImageFormat) -> anyhow::Result<()> {
        anyhow::bail!("figures need a teleop-server built with the `plot` feature")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_runs_recording_takes_its_suffix_before_the_extension() {
        let base = Path::new("out/continuum-table.mcap");
        assert_eq!(run_path(base, None), base);
        assert_eq!(run_path(base, Some("pid")), Path::new("out/continuum-table-pid.mcap"));
        assert_eq!(run_path(Path::new("run"), Some("rise-nn")), Path::new("run-rise-nn"));
    }

    #[test]
    fn every_task_kind_says_its_length_and_takes_the_default_recording() {
        struct Length;
        impl TaskVisitor for Length {
            type Output = (u64, RecordConfig, String);
            fn visit<K: RecordedKind>(self, sc: K::Scenario) -> Self::Output {
                let plan = Plan::of::<K>(&sc);
                (plan.ticks, plan.record, K::name(&sc).to_string())
            }
        }
        for (_, _, builtins) in task::TASK_KINDS {
            for (name, text) in *builtins {
                let sc = task::TaskScenario::parse(text, &[]).unwrap().unwrap();
                let (ticks, record, n) = teleop_server::record::task::visit(sc, Length);
                assert!(ticks >= 1000, "{name}: {ticks} ticks");
                assert!(record.enabled, "{name}");
                assert_eq!(record.path_for(&n), Path::new("out").join(format!("{name}.mcap")));
            }
        }
    }
}
