//! Task kinds as the server records, reads back and draws them: [`RecordedKind`], beside the
//! core's [`TaskKind`]. A new kind implements both; everything here that goes over every kind
//! (a served task's [`TaskRecorder`], telling a recording's kind, drawing it, [`visit`]ing a
//! scenario with code generic over the kind) is generated from the core's one list,
//! `teleop_core::for_each_task_kind!`.

use super::{cdr::CdrError, Event, Recorded, RecorderThread, Result, TaskRecording};
use std::path::Path;
#[cfg(feature = "plot")]
use std::path::PathBuf;
use teleop_core::task::{self, TaskKind, TaskScenario, TaskTick};

/// A task kind whose ticks the server records.
pub trait RecordedKind: TaskKind<Tick: Recorded, Scenario: Into<teleop_core::task::TaskScenario>> {
    /// One tick of a recording made of `sc` (whose rate gives the tick's exact time).
    fn decode(data: &[u8], sc: &Self::Scenario) -> Result<Self::Tick, CdrError>;

    /// Its figures, drawn from a recording into `dir`.
    #[cfg(feature = "plot")]
    fn figures(rec: &RecordingOf<Self>, dir: &Path, format: crate::plot::Format) -> crate::plot::Result<Vec<PathBuf>>;
}

/// A recording of kind `K`, read back.
pub type RecordingOf<K> = TaskRecording<<K as TaskKind>::Scenario, <K as TaskKind>::Summary, <K as TaskKind>::Tick>;

/// Reads a recording of kind `K`; errors name the file and what it should have been.
pub fn read<K: RecordedKind>(path: &Path) -> Result<RecordingOf<K>> {
    super::read_task_file(path, K::TASK, task::parse::<K>, K::decode)
}

/// [`read`] on a recording in memory.
pub fn read_bytes<K: RecordedKind>(bytes: &[u8]) -> Result<RecordingOf<K>> {
    super::read_task(bytes, task::parse::<K>, K::decode)
}

/// Whether a recording file holds kind `K` (its main topic is `K`'s).
pub fn holds<K: RecordedKind>(path: &Path) -> bool {
    super::has_topic(path, <K::Tick as Recorded>::TOPIC)
}

/// Code generic over the task kind, run on a scenario of whichever kind it is ([`visit`]).
pub trait TaskVisitor {
    type Output;
    fn visit<K: RecordedKind>(self, sc: K::Scenario) -> Self::Output;
}

impl RecordedKind for teleop_core::grasp::task::Grasp {
    fn decode(data: &[u8], sc: &Self::Scenario) -> Result<Self::Tick, CdrError> {
        super::grasp::decode(data, sc.run.rate_hz)
    }
    #[cfg(feature = "plot")]
    fn figures(rec: &RecordingOf<Self>, dir: &Path, format: crate::plot::Format) -> crate::plot::Result<Vec<PathBuf>> {
        crate::plot::grasp::figures(rec, dir, format)
    }
}

impl RecordedKind for teleop_core::continuum::task::ContinuumTable {
    fn decode(data: &[u8], sc: &Self::Scenario) -> Result<Self::Tick, CdrError> {
        super::continuum::decode(data, sc.run.rate_hz)
    }
    #[cfg(feature = "plot")]
    fn figures(rec: &RecordingOf<Self>, dir: &Path, format: crate::plot::Format) -> crate::plot::Result<Vec<PathBuf>> {
        crate::plot::continuum::figures(rec, dir, format)
    }
}

impl RecordedKind for teleop_core::continuum::grasp::ContinuumGrasp {
    fn decode(data: &[u8], sc: &Self::Scenario) -> Result<Self::Tick, CdrError> {
        super::continuum_grasp::decode(data, sc.run.rate_hz)
    }
    #[cfg(feature = "plot")]
    fn figures(rec: &RecordingOf<Self>, dir: &Path, format: crate::plot::Format) -> crate::plot::Result<Vec<PathBuf>> {
        crate::plot::continuum_grasp::figures(rec, dir, format)
    }
}

impl RecordedKind for teleop_core::spatial::task::Teleop3 {
    fn decode(data: &[u8], sc: &Self::Scenario) -> Result<Self::Tick, CdrError> {
        super::teleop3::decode(data, sc.run.rate_hz)
    }
    #[cfg(feature = "plot")]
    fn figures(rec: &RecordingOf<Self>, dir: &Path, format: crate::plot::Format) -> crate::plot::Result<Vec<PathBuf>> {
        crate::plot::teleop3::figures(rec, dir, format)
    }
}

macro_rules! server_task_kinds {
    ($($v:ident => $k:ty),* $(,)?) => {
        /// A served task's recording, with the summary it builds from the ticks (the same way
        /// the headless run does) and writes when it closes.
        pub enum TaskRecorder {
            $($v(RecorderThread<<$k as TaskKind>::Tick>, <$k as TaskKind>::Summary, Box<<$k as TaskKind>::Scenario>)),*
        }

        impl TaskRecorder {
            /// Creates `path` for a task of scenario `sc` (the file is created here, so a bad
            /// path fails the call).
            pub fn create(path: &Path, sc: &TaskScenario) -> Result<Self> {
                Ok(match sc {
                    $(TaskScenario::$v(sc) => {
                        let rate = <$k as TaskKind>::rate_hz(sc);
                        let mut rec = super::Recorder::create_for(path, &task::to_toml::<$k>(sc), rate)?;
                        rec.add_scene(super::SceneOf::Task(crate::scene::task::TaskScene::new(&sc.clone().into())), super::task_scene_every(rate))?;
                        Self::$v(RecorderThread::start(rec)?, <$k as TaskKind>::summary(sc), Box::new(sc.clone()))
                    })*
                })
            }

            /// Records a new task tick (a tick of another kind is not this recording's).
            pub fn send(&mut self, tick: &TaskTick) {
                match (self, tick) {
                    $((Self::$v(rec, summary, sc), TaskTick::$v(t)) => {
                        <$k as TaskKind>::add(summary, sc, t);
                        rec.send(*t);
                    })*
                    #[allow(unreachable_patterns)]
                    _ => {}
                }
            }

            pub fn send_event(&self, event: Event) {
                match self {
                    $(Self::$v(rec, ..) => rec.send_event(event)),*
                }
            }

            /// Closes the file with its summary (failed, for this reason, if it did); the ticks
            /// written.
            pub fn finish(self, failure: Option<String>) -> Result<u64> {
                match self {
                    $(Self::$v(rec, mut summary, _) => {
                        if let Some(why) = failure {
                            <$k as TaskKind>::fail(&mut summary, why);
                        }
                        rec.finish(&summary)
                    })*
                }
            }
        }

        /// Runs `v` on the scenario, generic over its kind.
        pub fn visit<V: TaskVisitor>(sc: TaskScenario, v: V) -> V::Output {
            match sc {
                $(TaskScenario::$v(sc) => v.visit::<$k>(sc)),*
            }
        }

        /// The task kind (what its scenarios declare) a recording file holds, if it holds one.
        pub fn kind_of_recording(path: &Path) -> Option<&'static str> {
            $(if holds::<$k>(path) {
                return Some(<$k as TaskKind>::TASK);
            })*
            None
        }

        /// Draws a task recording's figures into `dir`; `None` if the file is no task
        /// recording.
        #[cfg(feature = "plot")]
        pub fn figures(
            path: &Path,
            dir: &Path,
            format: crate::plot::Format,
        ) -> Option<crate::plot::Result<Vec<PathBuf>>> {
            $(if holds::<$k>(path) {
                return Some(
                    read::<$k>(path)
                        .map_err(crate::plot::PlotError::from)
                        .and_then(|rec| <$k as RecordedKind>::figures(&rec, dir, format)),
                );
            })*
            None
        }
    };
}

teleop_core::for_each_task_kind!(server_task_kinds);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_served_tasks_recording_reads_back_as_its_kind_with_the_summary_it_built() {
        let dir = std::env::temp_dir().join(format!("teleop-task-rec-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for (task, _, builtins) in task::TASK_KINDS {
            let (name, text) = builtins[0];
            let sc = TaskScenario::parse(text, &[]).unwrap().unwrap();
            let path = dir.join(format!("{name}.mcap"));
            let mut rec = TaskRecorder::create(&path, &sc).unwrap();
            let mut hosted = sc.hosted();
            hosted.set_running(true);
            for _ in 0..50 {
                let (tick, _) = hosted.tick().unwrap().unwrap();
                rec.send(&tick);
            }
            rec.send_event(Event { tick: 3, what: "started".into(), detail: String::new() });
            assert_eq!(rec.finish(Some("stopped by the test".into())).unwrap(), 50, "{name}");
            assert_eq!(kind_of_recording(&path), Some(*task), "{name}");
            struct Check<'a>(&'a Path);
            impl TaskVisitor for Check<'_> {
                type Output = (usize, usize, String);
                fn visit<K: RecordedKind>(self, _: K::Scenario) -> Self::Output {
                    let back = read::<K>(self.0).unwrap();
                    let summary = serde_json::to_string(&back.summary).unwrap();
                    (back.ticks.len(), back.events.len(), summary)
                }
            }
            let every = super::super::task_scene_every(sc.rate_hz());
            let (ticks, events, summary) = visit(sc, Check(&path));
            assert_eq!((ticks, events), (50, 1), "{name}");
            assert!(summary.contains("stopped by the test"), "{name}: {summary}");
            // The live view's drawing of the task rides along, as a teleoperation recording's.
            let bytes = std::fs::read(&path).unwrap();
            let mut scenes = 0;
            let mut frames = 0;
            for m in mcap::MessageStream::new(&bytes).unwrap() {
                let m = m.unwrap();
                let v: serde_json::Value = match m.channel.topic.as_str() {
                    crate::scene::SCENE_TOPIC => serde_json::from_slice(&m.data).unwrap(),
                    crate::scene::TF_TOPIC => {
                        frames += 1;
                        continue;
                    }
                    _ => continue,
                };
                scenes += 1;
                let arm =
                    v["entities"][1]["lines"].as_array().unwrap().last().unwrap()["points"].as_array().unwrap().len();
                assert!(arm >= 4, "{name}: the arm drawn with {arm} points");
            }
            assert_eq!(
                (scenes, frames),
                (50u64.div_ceil(every), 50u64.div_ceil(every)),
                "{name}: one scene every {every} ticks"
            );
        }
        let _ = std::fs::remove_dir_all(dir);
    }
}
