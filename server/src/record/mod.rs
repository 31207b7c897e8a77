//! MCAP recording of sessions: every tick on one topic, in a `ros2msg` schema with CDR
//! payloads, so that Foxglove and the Python `mcap` + `mcap-ros2-support` readers decode it
//! without this project's code — the recording is the evidence, so it must be checkable by an
//! independent reader.
//!
//! The scenario (TOML) and the end-of-run summary (JSON) ride along as MCAP metadata records,
//! so a recording alone says what produced it and what the run concluded.
//!
//! Log times are on the wall clock: a message's `log_time` is the moment the recording began
//! (ns since the Unix epoch, in the [`CLOCK_METADATA`] record) plus its tick's session time, so
//! a viewer shows a recording at the time it was made and aligns it with other logs. The
//! session time stays in the messages' own stamps. A headless run computes faster than real
//! time, so its log times are the wall clock at its start plus simulated time.
//!
//! A teleoperation recording also carries its scene for Foxglove's 3D panel
//! ([`crate::scene`]: the arms, the contour, the target and the forces) on
//! [`SCENE_TOPIC`](crate::scene::SCENE_TOPIC), with its frames on
//! [`TF_TOPIC`](crate::scene::TF_TOPIC), at the scenario's `record.scene_hz`.
//!
//! Writing and reading fail with a [`RecordError`]: the file or disk, or bytes that are not a
//! recording of the kind asked for, named by file and by place in it.

/// A tick message's `ros2msg` schema as ROS 2 tooling stores it: its definition in the ROS 2
/// package `ros2/teleop_msgs` (what `ros2 bag` and Foxglove decode it with, and the one source
/// of it), then its one dependency after a line of 80 `=` and a `MSG:` line.
macro_rules! schema_text {
    ($msg:literal) => {
        concat!(
            include_str!(concat!("../../../ros2/teleop_msgs/msg/", $msg, ".msg")),
            "================================================================================\n",
            "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
        )
    };
}
use schema_text;

/// What an MCAP message record adds to its payload: the record's opcode and length (9 bytes)
/// and the message header (22).
const MESSAGE_OVERHEAD: usize = 9 + 22;

pub mod cdr;
pub mod checkpoint;
pub mod continuum;
pub mod continuum_grasp;
mod error;
pub mod grasp;
pub mod msg;
mod read;
pub mod recover;
pub mod task;
pub mod teleop3;

pub use error::{RecordError, RecordingFile, Result};
pub use read::{
    decode_all, has_topic, read, read_bytes, read_raw, read_task, read_task_file, RawMessage, RawRecording,
    TaskRecording,
};

use checkpoint::CheckpointSink;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{Seek, Write};
use std::path::{Path, PathBuf};
use std::sync::mpsc::{sync_channel, RecvTimeoutError, SyncSender};
use std::thread::JoinHandle;
use std::time::Instant;
use teleop_core::sim::{Scenario, Tick};

/// A recording read back: the scenario it was made from (stored as MCAP metadata), the
/// summary JSON (metadata), and every tick.
#[derive(Clone, Debug, Default)]
pub struct Recording {
    pub scenario: Option<Scenario>,
    pub summary_json: Option<String>,
    pub ticks: Vec<Tick>,
    /// What happened to a served session, in order (empty for headless runs).
    pub events: Vec<Event>,
}

/// Something that happened to a session at a tick: it entered the safe state, was
/// reconfigured, lost its connection… Recorded on [`EVENT_TOPIC`] as JSON, beside the ticks.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Event {
    /// The session tick it happened at (the next tick for things that arrive between ticks).
    pub tick: u64,
    /// A name from a small fixed set (see `serve::events`).
    pub what: String,
    /// Free text for people: the settings changed, the reason…
    #[serde(default)]
    pub detail: String,
}

/// The topic session events are published on.
pub const EVENT_TOPIC: &str = "/teleop/event";
/// JSON Schema of an [`Event`] message, for Foxglove and other generic readers.
pub const EVENT_SCHEMA_NAME: &str = "teleop_msgs/Event";
pub const EVENT_SCHEMA: &str = r#"{"type":"object","title":"teleop session event","properties":{"tick":{"type":"integer","minimum":0,"description":"session tick"},"what":{"type":"string"},"detail":{"type":"string"}},"required":["tick","what","detail"],"additionalProperties":false}"#;

/// The topic every tick is published on.
pub const TICK_TOPIC: &str = "/teleop/tick";

/// Metadata record holding the scenario, under key [`SCENARIO_KEY`].
pub const SCENARIO_METADATA: &str = "scenario";
pub const SCENARIO_KEY: &str = "toml";
/// Metadata record holding the summary, under key [`SUMMARY_KEY`].
pub const SUMMARY_METADATA: &str = "summary";
pub const SUMMARY_KEY: &str = "json";
/// Metadata record holding the wall-clock moment of session time 0, under key
/// [`CLOCK_ORIGIN_KEY`] (ns since the Unix epoch, decimal): every `log_time` is that plus the
/// message's session time.
pub const CLOCK_METADATA: &str = "clock";
pub const CLOCK_ORIGIN_KEY: &str = "origin_unix_ns";

/// Now on the wall clock (ns since the Unix epoch); 0 on a clock set before 1970.
pub fn wall_clock_ns() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64)
}

/// Log times from this one on (2000-01-01) are taken as the wall clock's; earlier ones as a
/// session's time from 0 (recordings made before log times were on the wall clock).
pub const WALL_CLOCK_SINCE_NS: u64 = 946_684_800 * 1_000_000_000;

/// A wall-clock time (ns since the Unix epoch) as `YYYY-MM-DD hh:mm:ss.mmm UTC`.
pub fn utc(ns: u64) -> String {
    let secs = ns / 1_000_000_000;
    let (days, rem) = ((secs / 86_400) as i64, secs % 86_400);
    // Days to the civil date (H. Hinnant's algorithm, proleptic Gregorian calendar).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    let ms = (ns / 1_000_000) % 1000;
    format!("{year:04}-{month:02}-{day:02} {:02}:{:02}:{:02}.{ms:03} UTC", rem / 3600, rem / 60 % 60, rem % 60)
}

/// Ticks queued between the session and the writer thread: a second at 1 kHz, to ride out a
/// slow chunk compression or a disk hiccup (the slot's outbox adds a quarter of a second
/// before a tick is lost, and counted). Each queued tick is 368 bytes, allocated for the whole
/// queue when the recording starts: 4096 of them were 1.5 MB of every recorded session's
/// 2.1 MB.
pub const QUEUE_TICKS: usize = 1024;

/// What a recording holds on its main topic, one message per tick: the teleoperation
/// [`Tick`], or another task's (the grasp's).
pub trait Recorded: Send + 'static {
    const TOPIC: &'static str;
    const SCHEMA_NAME: &'static str;
    /// The `ros2msg` definition; payloads are CDR in its field order.
    const SCHEMA_TEXT: &'static str;
    fn encode(&self, buf: &mut Vec<u8>);
    /// The tick's time (ns) and index.
    fn stamp_ns(&self) -> u64;
    fn index(&self) -> u64;
    /// Further channels the tick is also written on, as standard messages (a teleoperation
    /// tick as the CRTK messages the ROS 2 bridge publishes), under `/teleop/`.
    const VIEWS: &'static [crate::crtk::Topic] = &[];
    /// Those messages' payloads, each with its index into [`VIEWS`](Self::VIEWS), built in
    /// `scratch` (kept by the caller from tick to tick, so that they need no allocation).
    fn encode_views(
        &self,
        _scratch: &mut Option<crate::crtk::CrtkMessages>,
        _buf: &mut Vec<u8>,
        _f: &mut dyn FnMut(usize, &[u8]),
    ) {
    }
    /// The tick as the recording's scene draws it.
    fn drawn(&self) -> Option<Drawn<'_>> {
        None
    }
}

/// Every how many ticks at `rate_hz` a task's recording draws its scene: at 30 Hz, the
/// teleoperation default (`record.scene_hz`), which task scenarios do not all have.
pub fn task_scene_every(rate_hz: f64) -> u64 {
    teleop_core::sim::scenario::every(30.0, rate_hz)
}

/// A tick as a scene draws it: a teleoperation session's, or a task's (a copy, made only for
/// the ticks drawn: not worth a box each).
#[allow(clippy::large_enum_variant)]
pub enum Drawn<'a> {
    Teleop(&'a Tick),
    Task(teleop_core::task::TaskTick),
}

/// What a recording's scene is drawn with.
pub enum SceneOf {
    Teleop(crate::scene::Scene),
    Task(crate::scene::task::TaskScene),
}

impl Recorded for Tick {
    const TOPIC: &'static str = TICK_TOPIC;
    const SCHEMA_NAME: &'static str = msg::SCHEMA_NAME;
    const SCHEMA_TEXT: &'static str = msg::SCHEMA_TEXT;
    fn encode(&self, buf: &mut Vec<u8>) {
        msg::encode(self, buf)
    }
    fn stamp_ns(&self) -> u64 {
        msg::time_ns(self.t)
    }
    fn index(&self) -> u64 {
        self.k
    }
    const VIEWS: &'static [crate::crtk::Topic] = &crate::crtk::TOPICS;
    fn drawn(&self) -> Option<Drawn<'_>> {
        Some(Drawn::Teleop(self))
    }
    fn encode_views(
        &self,
        scratch: &mut Option<crate::crtk::CrtkMessages>,
        buf: &mut Vec<u8>,
        f: &mut dyn FnMut(usize, &[u8]),
    ) {
        match scratch {
            Some(m) => m.set(self, 0),
            None => *scratch = Some(crate::crtk::CrtkMessages::of(self, 0)),
        }
        scratch.as_ref().expect("set above").encode_each(buf, f)
    }
}

/// [`Recorded`] for a task's tick type `$tick` (fields `t`, its time, and `k`, its index; the
/// `TaskTick::$kind` variant), in a
/// module that defines `TOPIC`, `SCHEMA_NAME`, `SCHEMA_TEXT` and `fn encode(&$tick, &mut Vec<u8>)`.
macro_rules! recorded_task {
    ($tick:ty, $kind:ident) => {
        impl $crate::record::Recorded for $tick {
            const TOPIC: &'static str = TOPIC;
            const SCHEMA_NAME: &'static str = SCHEMA_NAME;
            const SCHEMA_TEXT: &'static str = SCHEMA_TEXT;
            fn encode(&self, buf: &mut Vec<u8>) {
                encode(self, buf)
            }
            fn stamp_ns(&self) -> u64 {
                $crate::record::msg::time_ns(self.t)
            }
            fn index(&self) -> u64 {
                self.k
            }
            fn drawn(&self) -> Option<$crate::record::Drawn<'_>> {
                Some($crate::record::Drawn::Task(teleop_core::task::TaskTick::$kind(*self)))
            }
        }
    };
}
pub(crate) use recorded_task;

/// The topic a view channel is written on: `/teleop/` and the topic's name under a live
/// session's namespace (the bridge's `<ns>/session_<id>/master/measured_cp` is the
/// recording's `/teleop/master/measured_cp`).
pub fn view_topic(t: &crate::crtk::Topic) -> String {
    format!("/teleop/{}", t.name)
}

/// Where a recording goes: a file, or (in tests) a stream that fails on purpose.
pub trait Sink: Write + Seek + Send {}
impl<T: Write + Seek + Send> Sink for T {}

/// Writes one recording synchronously. [`RecorderThread`] runs one on its own thread; tests
/// and tools that already own a thread use it directly.
///
/// What is written reaches the file at checkpoints ([`checkpoint`](Self::checkpoint), which
/// the thread makes every [`CHECKPOINT_EVERY`](checkpoint::CHECKPOINT_EVERY), and this makes
/// itself every [`CHECKPOINT_BYTES`](checkpoint::CHECKPOINT_BYTES)); at each the file is a
/// complete MCAP file (see [`checkpoint`]).
pub struct Recorder<M: Recorded = Tick> {
    writer: mcap::Writer<CheckpointSink>,
    /// Uncompressed bytes written since the last checkpoint (messages and their headers).
    unsaved: u64,
    checkpoints: u64,
    channel: u16,
    event_channel: u16,
    events: u32,
    rate_hz: f64,
    /// Reused for every payload: a recording is millions of same-sized messages.
    buf: Vec<u8>,
    written: u64,
    path: PathBuf,
    /// The view channels (see [`Recorded::VIEWS`]), written every `view_every`-th tick (never
    /// when 0).
    views: Vec<u16>,
    view_every: u64,
    view_buf: Vec<u8>,
    /// The view's messages, rewritten each view tick (see [`Recorded::encode_views`]).
    view_msgs: Option<crate::crtk::CrtkMessages>,
    view_seq: u32,
    /// The wall clock at session time 0 (ns since the Unix epoch): added to every log time.
    origin_ns: u64,
    scene: Option<SceneChannels>,
    kind: std::marker::PhantomData<M>,
}

/// The scene's drawing and its channels in one recording, written every `every`-th tick.
struct SceneChannels {
    scene: SceneOf,
    every: u64,
    scene_channel: u16,
    tf_channel: u16,
    seq: u32,
    buf: Vec<u8>,
}

impl Recorder<Tick> {
    /// Creates (truncates) `path` and writes the schema, the channel and the scenario, so that
    /// even a recording cut short by a crash says what it was a recording of.
    /// With the CRTK view at the scenario's `record.crtk_hz`.
    pub fn create(path: &Path, scenario: &Scenario) -> Result<Self> {
        Self::to_sink(Box::new(create_file(path)?), path, scenario)
    }

    /// [`create`](Self::create) on any seekable stream; `path` only names it in errors.
    pub fn to_sink(sink: Box<dyn Sink>, path: &Path, scenario: &Scenario) -> Result<Self> {
        let rate = scenario.run.rate_hz;
        let every = scenario.record.view_every(rate);
        let mut rec = Self::open(sink, path, &scenario.to_toml(), rate, every)?;
        let scene_every = scenario.record.scene_every(rate);
        if scene_every > 0 {
            rec.add_scene(SceneOf::Teleop(crate::scene::Scene::new(scenario)), scene_every)?;
        }
        Ok(rec)
    }
}

impl<M: Recorded> Recorder<M> {
    /// Adds the scene's channels, written every `every`-th tick from now on (0: never).
    pub fn add_scene(&mut self, scene: SceneOf, every: u64) -> Result<()> {
        if every == 0 {
            return Ok(());
        }
        use crate::scene::*;
        let path = self.path.clone();
        let start =
            |source| RecordError::Mcap { what: "cannot start an MCAP file at".into(), path: path.clone(), source };
        let w = &mut self.writer;
        let schema = w.add_schema(SCENE_SCHEMA_NAME, "jsonschema", SCENE_SCHEMA.as_bytes()).map_err(start)?;
        let scene_channel = w.add_channel(schema, SCENE_TOPIC, "json", &BTreeMap::new()).map_err(start)?;
        let schema = w.add_schema(TF_SCHEMA_NAME, "jsonschema", TF_SCHEMA.as_bytes()).map_err(start)?;
        let tf_channel = w.add_channel(schema, TF_TOPIC, "json", &BTreeMap::new()).map_err(start)?;
        w.flush().map_err(start)?;
        self.scene =
            Some(SceneChannels { scene, every, scene_channel, tf_channel, seq: 0, buf: Vec::with_capacity(4096) });
        Ok(())
    }

    /// A recording of `M` ticks at `rate_hz`, with the scenario's TOML as metadata.
    pub fn create_for(path: &Path, scenario_toml: &str, rate_hz: f64) -> Result<Self> {
        Self::open(Box::new(create_file(path)?), path, scenario_toml, rate_hz, 0)
    }

    fn open(sink: Box<dyn Sink>, path: &Path, scenario_toml: &str, rate_hz: f64, view_every: u64) -> Result<Self> {
        let start =
            |source| RecordError::Mcap { what: "cannot start an MCAP file at".into(), path: path.into(), source };
        // Chunks are closed by checkpoints, not by size (`chunk_size(None)`), and buffered by the
        // writer until closed (`disable_seeking`): only whole chunks, their lengths known,
        // reach the sink.
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Lz4))
            .profile("ros2")
            .chunk_size(None)
            .disable_seeking(true)
            .create(CheckpointSink::new(sink))
            .map_err(start)?;
        let schema =
            writer.add_schema(M::SCHEMA_NAME, msg::SCHEMA_ENCODING, M::SCHEMA_TEXT.as_bytes()).map_err(start)?;
        let channel = writer.add_channel(schema, M::TOPIC, msg::MESSAGE_ENCODING, &BTreeMap::new()).map_err(start)?;
        let event_schema =
            writer.add_schema(EVENT_SCHEMA_NAME, "jsonschema", EVENT_SCHEMA.as_bytes()).map_err(start)?;
        let event_channel = writer.add_channel(event_schema, EVENT_TOPIC, "json", &BTreeMap::new()).map_err(start)?;
        let mut views = Vec::new();
        if view_every > 0 {
            let mut schemas = BTreeMap::new();
            for t in M::VIEWS {
                let name = format!("{}/msg/{}", t.package, t.type_name);
                let schema = match schemas.get(&name) {
                    Some(&id) => id,
                    None => {
                        let id =
                            writer.add_schema(&name, msg::SCHEMA_ENCODING, t.definition.as_bytes()).map_err(start)?;
                        schemas.insert(name, id);
                        id
                    }
                };
                let topic = view_topic(t);
                views.push(writer.add_channel(schema, &topic, msg::MESSAGE_ENCODING, &BTreeMap::new()).map_err(start)?);
            }
        }
        writer
            .write_metadata(&mcap::records::Metadata {
                name: SCENARIO_METADATA.into(),
                metadata: BTreeMap::from([(SCENARIO_KEY.into(), scenario_toml.to_string())]),
            })
            .map_err(start)?;
        let origin_ns = wall_clock_ns();
        writer
            .write_metadata(&mcap::records::Metadata {
                name: CLOCK_METADATA.into(),
                metadata: BTreeMap::from([(CLOCK_ORIGIN_KEY.into(), origin_ns.to_string())]),
            })
            .map_err(start)?;
        // On disk at once: a recording killed before its first tick still says what it was.
        writer.flush().map_err(start)?;
        Ok(Self {
            writer,
            unsaved: 0,
            checkpoints: 1,
            channel,
            event_channel,
            events: 0,
            rate_hz,
            buf: Vec::with_capacity(512),
            written: 0,
            path: path.to_path_buf(),
            views,
            view_every,
            view_buf: Vec::with_capacity(512),
            view_msgs: None,
            view_seq: 0,
            origin_ns,
            scene: None,
            kind: std::marker::PhantomData,
        })
    }

    /// Writes an event, stamped with its tick's time.
    pub fn write_event(&mut self, event: &Event) -> Result<()> {
        let json =
            serde_json::to_vec(event).map_err(|source| RecordError::Json { what: "serializing an event", source })?;
        let ns = self.origin_ns + msg::time_ns(event.tick as f64 / self.rate_hz);
        let header = mcap::records::MessageHeader {
            channel_id: self.event_channel,
            sequence: self.events,
            log_time: ns,
            publish_time: ns,
        };
        self.events += 1;
        self.writer.write_to_known_channel(&header, &json).map_err(|source| RecordError::Mcap {
            what: format!("writing event {:?} to", event.what),
            path: self.path.clone(),
            source,
        })?;
        self.wrote(json.len())
    }

    /// Counts a message of `len` payload bytes against the checkpoint by size.
    fn wrote(&mut self, len: usize) -> Result<()> {
        self.unsaved += (len + MESSAGE_OVERHEAD) as u64;
        if self.unsaved >= checkpoint::CHECKPOINT_BYTES {
            self.checkpoint()?;
        }
        Ok(())
    }

    /// Closes the open chunk and writes everything so far to the file, which is then a complete
    /// MCAP file without summary (see [`checkpoint`]). Does nothing to the file when nothing
    /// was written since the last.
    pub fn checkpoint(&mut self) -> Result<()> {
        if self.unsaved == 0 {
            return Ok(());
        }
        self.unsaved = 0;
        self.checkpoints += 1;
        self.writer.flush().map_err(|source| RecordError::Mcap {
            what: "writing a checkpoint of".into(),
            path: self.path.clone(),
            source,
        })
    }

    /// Checkpoints made so far (the first, at creation, included).
    pub fn checkpoints(&self) -> u64 {
        self.checkpoints
    }

    pub fn write(&mut self, tick: &M) -> Result<()> {
        tick.encode(&mut self.buf);
        let ns = self.origin_ns + tick.stamp_ns();
        let header = mcap::records::MessageHeader {
            channel_id: self.channel,
            sequence: tick.index().min(u32::MAX as u64) as u32,
            log_time: ns,
            publish_time: ns,
        };
        self.writer.write_to_known_channel(&header, &self.buf).map_err(|source| RecordError::Mcap {
            what: format!("writing tick {} to", tick.index()),
            path: self.path.clone(),
            source,
        })?;
        self.written += 1;
        let mut bytes = self.buf.len();
        if self.view_every > 0 && tick.index() % self.view_every == 0 {
            let (writer, views, seq) = (&mut self.writer, &self.views, self.view_seq);
            let mut failed = None;
            tick.encode_views(&mut self.view_msgs, &mut self.view_buf, &mut |i, payload| {
                let header = mcap::records::MessageHeader {
                    channel_id: views[i],
                    sequence: seq,
                    log_time: ns,
                    publish_time: ns,
                };
                bytes += payload.len() + MESSAGE_OVERHEAD;
                if let Err(e) = writer.write_to_known_channel(&header, payload) {
                    failed.get_or_insert(e);
                }
            });
            self.view_seq = seq.wrapping_add(1);
            if let Some(source) = failed {
                return Err(RecordError::Mcap {
                    what: format!("writing tick {}'s CRTK view to", tick.index()),
                    path: self.path.clone(),
                    source,
                });
            }
        }
        let k = tick.index();
        // Only the ticks drawn are asked for their drawing (a task's is copied out).
        if let Some((sc, drawn)) =
            self.scene.as_mut().filter(|sc| k % sc.every == 0).and_then(|sc| Some((sc, tick.drawn()?)))
        {
            let header = |channel_id| mcap::records::MessageHeader {
                channel_id,
                sequence: sc.seq,
                log_time: ns,
                publish_time: ns,
            };
            let fail = |source| RecordError::Mcap {
                what: format!("writing tick {k}'s scene to"),
                path: self.path.clone(),
                source,
            };
            match &sc.scene {
                SceneOf::Teleop(s) => s.encode_frames(ns, &mut sc.buf),
                SceneOf::Task(s) => s.encode_frames(ns, &mut sc.buf),
            }
            self.writer.write_to_known_channel(&header(sc.tf_channel), &sc.buf).map_err(fail)?;
            bytes += sc.buf.len() + MESSAGE_OVERHEAD;
            // A tick of another kind than the scene's is not drawn (no recorder makes one).
            match (&sc.scene, drawn) {
                (SceneOf::Teleop(s), Drawn::Teleop(t)) => s.encode(t, ns, &mut sc.buf),
                (SceneOf::Task(s), Drawn::Task(t)) => s.encode(&t, ns, &mut sc.buf),
                _ => sc.buf.clear(),
            }
            if !sc.buf.is_empty() {
                self.writer.write_to_known_channel(&header(sc.scene_channel), &sc.buf).map_err(fail)?;
                bytes += sc.buf.len() + MESSAGE_OVERHEAD;
            }
            sc.seq = sc.seq.wrapping_add(1);
        }
        self.wrote(bytes)
    }

    /// Ticks written so far.
    pub fn written(&self) -> u64 {
        self.written
    }

    /// Writes the summary, closes the MCAP (summary section, footer) and writes the file, so
    /// that an error on the last bytes is reported rather than lost in a drop.
    pub fn finish<S: serde::Serialize>(self, summary: &S) -> Result<u64> {
        let Recorder { mut writer, written, path, .. } = self;
        let json = serde_json::to_string(summary)
            .map_err(|source| RecordError::Json { what: "serializing the summary", source })?;
        let fail = |source| RecordError::Mcap { what: "finishing".into(), path: path.clone(), source };
        writer
            .write_metadata(&mcap::records::Metadata {
                name: SUMMARY_METADATA.into(),
                metadata: BTreeMap::from([(SUMMARY_KEY.into(), json)]),
            })
            .map_err(fail)?;
        writer.finish().map_err(fail)?;
        // The summary section and footer overwrite the provisional end; flushed here, so that
        // an error on the last bytes is returned, not lost in a drop.
        writer.into_inner().flush().map_err(|source| RecordError::Io {
            what: "finishing",
            path: path.clone(),
            source,
        })?;
        Ok(written)
    }
}

/// Writes recordings on its own thread, so that compression and disk latency stay out of the
/// servo loop, with a checkpoint at most [`CHECKPOINT_EVERY`](checkpoint::CHECKPOINT_EVERY)
/// after anything it is handed: a process killed loses at most that much of its recording
/// beyond what was still queued.
pub struct RecorderThread<M: Recorded = Tick> {
    /// `None` only once `finish` or `drop` has closed the queue.
    tx: Option<SyncSender<Item<M>>>,
    /// Hands the recorder back (to finish it) or the first error that stopped it.
    handle: Option<JoinHandle<Result<Recorder<M>>>>,
}

/// What a [`RecorderThread`] is handed. Ticks are the common case and travel inline (no
/// allocation per tick); the rare event is the smaller variant.
#[allow(clippy::large_enum_variant)]
enum Item<M> {
    Tick(M),
    Event(Event),
}

impl RecorderThread<Tick> {
    /// Creates the file here, not on the thread, so that a bad path fails the call at once.
    pub fn spawn(path: &Path, scenario: &Scenario) -> Result<Self> {
        Self::start(Recorder::create(path, scenario)?)
    }
}

impl<M: Recorded> RecorderThread<M> {
    /// Moves a recorder onto a new thread.
    pub fn start(mut recorder: Recorder<M>) -> Result<Self> {
        let (tx, rx) = sync_channel::<Item<M>>(QUEUE_TICKS);
        let handle = std::thread::Builder::new()
            .name("teleop-recorder".into())
            .spawn(move || {
                // On an error the thread returns, dropping `rx`: later sends fail at once
                // instead of blocking on a queue nobody drains.
                let every = checkpoint::CHECKPOINT_EVERY;
                // When the oldest item not yet in the file was written: it waits at most
                // `every` for its checkpoint, however the items come.
                let mut unsaved_since: Option<Instant> = None;
                loop {
                    let item = match unsaved_since {
                        None => rx.recv().map_err(|_| RecvTimeoutError::Disconnected),
                        Some(t) => rx.recv_timeout((t + every).saturating_duration_since(Instant::now())),
                    };
                    match item {
                        Ok(Item::Tick(tick)) => recorder.write(&tick)?,
                        Ok(Item::Event(event)) => recorder.write_event(&event)?,
                        Err(RecvTimeoutError::Timeout) => {}
                        Err(RecvTimeoutError::Disconnected) => break,
                    }
                    let now = Instant::now();
                    let since = *unsaved_since.get_or_insert(now);
                    if now.duration_since(since) >= every {
                        recorder.checkpoint()?;
                        unsaved_since = None;
                    }
                }
                Ok(recorder)
            })
            .map_err(RecordError::Thread)?;
        Ok(Self { tx: Some(tx), handle: Some(handle) })
    }

    /// Queues a tick; blocks when the queue is full (a headless run never drops ticks).
    /// Never fails: if the writer has stopped on an error, the tick is discarded and the error
    /// comes out of [`finish`](Self::finish), where the caller can act on it.
    pub fn send(&self, tick: M) {
        if let Some(tx) = &self.tx {
            let _ = tx.send(Item::Tick(tick));
        }
    }

    /// Queues an event, like [`send`](Self::send).
    pub fn send_event(&self, event: Event) {
        if let Some(tx) = &self.tx {
            let _ = tx.send(Item::Event(event));
        }
    }

    /// Flushes, writes the summary metadata and returns the number of ticks written.
    pub fn finish<S: serde::Serialize>(mut self, summary: &S) -> Result<u64> {
        drop(self.tx.take());
        let handle = self.handle.take().expect("the recorder thread is joined only once");
        let recorder = handle.join().map_err(|_| RecordError::Panicked)??;
        recorder.finish(summary)
    }
}

impl<M: Recorded> Drop for RecorderThread<M> {
    /// Without `finish` (an early return or a panic in the caller), still let the thread write
    /// what it has queued; the MCAP writer then closes the file without a summary.
    fn drop(&mut self) {
        drop(self.tx.take());
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

/// A file created for writing a recording.
fn create_file(path: &Path) -> Result<File> {
    File::create(path).map_err(|source| RecordError::Io { what: "cannot create", path: path.into(), source })
}

#[cfg(test)]
mod tests {
    use super::msg::{assert_bits_eq, synthetic_tick};
    use super::read::exact_time;
    use super::*;
    use crate::error::Chain;
    use teleop_core::sim::scenario::{builtin, DEFAULT_SCENARIO};
    use teleop_core::sim::{Summary, SummaryBuilder};

    /// A fresh file under the workspace's target dir, unique per test and process (the debug
    /// and release test binaries may run at the same time).
    fn scratch_file(name: &str) -> PathBuf {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/test-scratch/record-unit");
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(format!("{name}-{}.mcap", std::process::id()))
    }

    fn scenario() -> Scenario {
        Scenario::from_toml(builtin(DEFAULT_SCENARIO).unwrap()).unwrap()
    }

    fn summary_of(sc: &Scenario, ticks: &[Tick]) -> Summary {
        let mut b = SummaryBuilder::new(sc);
        for t in ticks {
            b.add(t, 100);
        }
        b.finish(None)
    }

    #[test]
    fn a_thousand_ticks_read_back_bit_for_bit_with_scenario_and_summary() {
        let sc = scenario();
        let h = 1.0 / sc.run.rate_hz;
        let ticks: Vec<Tick> = (0..1000).map(|k| synthetic_tick(k, h)).collect();
        let path = scratch_file("thousand");
        let mut rec = Recorder::create(&path, &sc).unwrap();
        for t in &ticks {
            rec.write(t).unwrap();
        }
        assert_eq!(rec.finish(&summary_of(&sc, &ticks)).unwrap(), 1000);

        let back = read(&path).unwrap();
        assert_eq!(back.ticks.len(), 1000);
        for (a, b) in ticks.iter().zip(&back.ticks) {
            assert_bits_eq(a, b);
        }
        assert_eq!(back.scenario.as_ref(), Some(&sc));
        let summary: serde_json::Value = serde_json::from_str(back.summary_json.as_deref().unwrap()).unwrap();
        assert_eq!(summary["ticks"], 1000);
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn the_thread_writes_every_tick_through_a_full_queue() {
        let sc = scenario();
        let h = 1.0 / sc.run.rate_hz;
        let n = 3 * QUEUE_TICKS as u64;
        let ticks: Vec<Tick> = (0..n).map(|k| synthetic_tick(k, h)).collect();
        let path = scratch_file("thread");
        let rt = RecorderThread::spawn(&path, &sc).unwrap();
        for t in &ticks {
            rt.send(*t);
        }
        assert_eq!(rt.finish(&summary_of(&sc, &ticks)).unwrap(), n);
        let back = read(&path).unwrap();
        assert_eq!(back.ticks.len() as u64, n);
        assert_bits_eq(&ticks[n as usize - 1], &back.ticks[n as usize - 1]);
        std::fs::remove_file(&path).unwrap();
    }

    /// A disk that fills up after `room` bytes.
    struct FillsUp {
        data: std::io::Cursor<Vec<u8>>,
        room: u64,
    }

    impl Write for FillsUp {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            if self.data.position() + buf.len() as u64 > self.room {
                return Err(std::io::Error::new(std::io::ErrorKind::StorageFull, "disk full"));
            }
            self.data.write(buf)
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    impl Seek for FillsUp {
        fn seek(&mut self, pos: std::io::SeekFrom) -> std::io::Result<u64> {
            self.data.seek(pos)
        }
    }

    #[test]
    fn a_write_error_on_the_thread_comes_out_of_finish_not_send() {
        let sc = scenario();
        let sink = FillsUp { data: Default::default(), room: 200_000 };
        let rec = Recorder::to_sink(Box::new(sink), Path::new("the full disk"), &sc).unwrap();
        let rt = RecorderThread::start(rec).unwrap();
        // Several 1 MiB chunks' worth: the first chunk written overflows the room.
        for k in 0..20_000 {
            rt.send(synthetic_tick(k, 1e-3));
        }
        let err = rt.finish(&summary_of(&sc, &[])).unwrap_err();
        assert!(matches!(&err, RecordError::Mcap { path, .. } if path == Path::new("the full disk")), "{err:?}");
        let err = Chain(&err).to_string();
        assert!(err.contains("the full disk") && err.contains("disk full"), "{err}");
    }

    #[test]
    fn ticks_off_the_session_clock_keep_their_stamp() {
        let (k, rate) = (3, 10.0);
        assert_eq!(exact_time(k, 300_000_000, Some(rate)).to_bits(), (3.0 * (1.0 / 10.0f64)).to_bits());
        assert_eq!(exact_time(k, 300_000_001, Some(rate)), 0.300_000_001);
        assert_eq!(exact_time(k, 300_000_000, None), 0.3);
    }

    #[test]
    fn a_file_that_is_not_mcap_is_an_error() {
        let path = scratch_file("not-mcap");
        std::fs::write(&path, b"this is not an MCAP file, just some bytes\n".repeat(10)).unwrap();
        let err = read(&path).unwrap_err();
        assert!(format!("{err:#}").contains("not an MCAP file"), "{err:#}");
        assert!(format!("{err:#}").contains("not-mcap"), "{err:#}");
        std::fs::remove_file(&path).unwrap();
        assert!(read_bytes(&[]).is_err());
    }

    /// A file with a tick channel whose schema or payload is not ours.
    fn foreign(schema_name: &str, payload: &[u8]) -> Vec<u8> {
        let mut out = std::io::Cursor::new(Vec::new());
        {
            let mut w = mcap::Writer::new(&mut out).unwrap();
            let s = w.add_schema(schema_name, msg::SCHEMA_ENCODING, msg::SCHEMA_TEXT.as_bytes()).unwrap();
            let c = w.add_channel(s, TICK_TOPIC, msg::MESSAGE_ENCODING, &BTreeMap::new()).unwrap();
            let header = mcap::records::MessageHeader { channel_id: c, sequence: 0, log_time: 0, publish_time: 0 };
            w.write_to_known_channel(&header, payload).unwrap();
            w.finish().unwrap();
        }
        out.into_inner()
    }

    #[test]
    fn a_wrong_schema_or_a_bad_payload_names_the_channel_and_message() {
        let mut good = Vec::new();
        msg::encode(&synthetic_tick(0, 1e-3), &mut good);
        assert_eq!(read_bytes(&foreign(msg::SCHEMA_NAME, &good)).unwrap().ticks.len(), 1);

        let err = format!("{:#}", read_bytes(&foreign("geometry_msgs/msg/Point", &good)).unwrap_err());
        assert!(err.contains("channel 1") && err.contains("message 0"), "{err}");
        assert!(err.contains("geometry_msgs/msg/Point"), "{err}");

        let err = format!("{:#}", read_bytes(&foreign(msg::SCHEMA_NAME, &good[..100])).unwrap_err());
        assert!(err.contains("channel 1") && err.contains("message 0") && err.contains("cannot decode"), "{err}");
    }

    /// The error of reading `path` as a teleoperation recording, checked to be `NotARecording`
    /// of that file, its message saying so first.
    fn not_a_recording(path: &Path) -> String {
        let err = read(path).unwrap_err();
        let file = RecordingFile { path: path.to_path_buf(), kind: "teleop" };
        assert!(matches!(&err, RecordError::NotARecording { file: Some(f), .. } if *f == file), "{err:?}");
        assert_eq!(err.path(), Some(path));
        let msg = err.to_string();
        assert!(msg.starts_with(&format!("{} is not a readable teleop recording: ", path.display())), "{msg}");
        // Said once: the reason is in the message, not again under it.
        assert!(std::error::Error::source(&err).is_none(), "{err:?}");
        assert_eq!(Chain(&err).to_string(), msg);
        msg
    }

    #[test]
    fn a_truncated_or_foreign_file_is_not_a_recording_of_that_file() {
        let sc = scenario();
        let path = scratch_file("whole");
        let mut rec = Recorder::create(&path, &sc).unwrap();
        let ticks: Vec<Tick> = (0..200).map(|k| synthetic_tick(k, 1.0 / sc.run.rate_hz)).collect();
        for t in &ticks {
            rec.write(t).unwrap();
        }
        rec.finish(&summary_of(&sc, &ticks)).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        std::fs::remove_file(&path).unwrap();

        let cut = scratch_file("cut");
        std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
        let msg = not_a_recording(&cut);
        assert!(msg.contains("truncated"), "{msg}");

        let other = scratch_file("foreign");
        std::fs::write(&other, b"%PDF-1.7 not a recording at all\n".repeat(20)).unwrap();
        let msg = not_a_recording(&other);
        assert!(msg.contains("not an MCAP file"), "{msg}");

        // Another program's MCAP: its channel on the tick topic is named with its schema.
        let mut good = Vec::new();
        msg::encode(&synthetic_tick(0, 1e-3), &mut good);
        std::fs::write(&other, foreign("geometry_msgs/msg/Point", &good)).unwrap();
        let msg = not_a_recording(&other);
        assert!(
            msg.contains("channel 1 (/teleop/tick), message 0") && msg.contains("geometry_msgs/msg/Point"),
            "{msg}"
        );

        // Read as a task's recording, the file is named with that kind.
        let err = grasp::read(&cut).unwrap_err();
        assert!(matches!(&err, RecordError::NotARecording { file: Some(f), .. } if f.kind == "grasp"), "{err:?}");
        assert!(err.to_string().starts_with(&format!("{} is not a readable grasp recording: ", cut.display())));

        // A file that is not there is an I/O error on it, the system's reason under it.
        std::fs::remove_file(&cut).unwrap();
        let err = read(&cut).unwrap_err();
        assert!(matches!(&err, RecordError::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound));
        assert_eq!(err.to_string(), format!("cannot read {}", cut.display()));
        std::fs::remove_file(&other).unwrap();
    }

    #[test]
    fn metadata_that_does_not_parse_is_a_metadata_error_of_the_file() {
        let path = scratch_file("bad-metadata");
        let mut rec = Recorder::<Tick>::create_for(&path, "name = \"x\"\nwobble = 3\n", 1000.0).unwrap();
        rec.write(&synthetic_tick(0, 1e-3)).unwrap();
        rec.finish(&serde_json::json!({})).unwrap();
        let err = read(&path).unwrap_err();
        assert!(
            matches!(&err, RecordError::Metadata { file: Some(f), what, .. }
                if f.path == path && what == "the scenario in metadata `scenario`"),
            "{err:?}"
        );
        let msg = err.to_string();
        assert!(msg.starts_with(&format!("{} is not a readable teleop recording: the scenario", path.display())));
        assert_eq!(msg.matches(&*path.display().to_string()).count(), 1, "{msg}");
        std::fs::remove_file(&path).unwrap();
    }

    /// A recording of 500 synthetic ticks: the ticks and the file's bytes.
    fn five_hundred_ticks(name: &str) -> (Vec<Tick>, Vec<u8>) {
        let sc = scenario();
        let ticks: Vec<Tick> = (0..500).map(|k| synthetic_tick(k, 1.0 / sc.run.rate_hz)).collect();
        let path = scratch_file(name);
        let mut rec = Recorder::create(&path, &sc).unwrap();
        for t in &ticks {
            rec.write(t).unwrap();
        }
        rec.finish(&summary_of(&sc, &ticks)).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        (ticks, bytes)
    }

    #[test]
    fn a_truncated_or_corrupted_recording_is_an_error() {
        let (ticks, bytes) = five_hundred_ticks("truncated");
        for cut in [0, 7, 8, 100, bytes.len() / 2, bytes.len() - 9, bytes.len() - 1] {
            assert!(read_bytes(&bytes[..cut]).is_err(), "a recording cut to {cut} of {} bytes read", bytes.len());
        }
        // One flipped bit anywhere in a chunk's records: the chunk's CRC refuses it, or LZ4
        // already cannot decompress it or decompresses to another size (which depends on the
        // bytes, and they change with the wall-clock origin each recording carries). A flip
        // that made garbage of a record's length inside the chunk once aborted the reader (the
        // `mcap` crate reserved what it said: `capacity overflow`), one run in a hundred. Every
        // 251st byte of every chunk, each bit: refused with a reason, or (an LZ4 match's
        // offset moved onto the same bytes: the content and its CRC are unchanged) read back
        // bit for bit as written.
        let spans = recover::chunk_spans(&bytes);
        assert!(!spans.is_empty());
        let (mut refused, mut same) = (0, 0);
        for at in spans.into_iter().flat_map(|s| s.step_by(251)) {
            for bit in 0..8 {
                let mut flipped = bytes.clone();
                flipped[at] ^= 1 << bit;
                match read_bytes(&flipped) {
                    Err(err) => {
                        let err = format!("{err:#}");
                        assert!(
                            err.contains("damaged MCAP file: ") && err.contains("chunk"),
                            "byte {at} bit {bit}: {err}"
                        );
                        refused += 1;
                    }
                    Ok(r) => {
                        assert_eq!(r.ticks.len(), ticks.len(), "byte {at} bit {bit}");
                        r.ticks.iter().zip(&ticks).for_each(|(a, b)| assert_bits_eq(a, b));
                        same += 1;
                    }
                }
            }
        }
        assert!(refused > 20 * same, "{refused} flips refused, {same} harmless");
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig { cases: 256, ..Default::default() })]

        /// Bytes overwritten anywhere in a recording, then maybe cut: read back or refused,
        /// never a panic or an abort.
        #[test]
        fn a_damaged_recording_is_read_or_refused_never_a_panic(
            at in 0.0..1.0f64,
            junk in proptest::collection::vec(proptest::prelude::any::<u8>(), 1..32),
            cut in proptest::option::of(0.0..=1.0f64),
        ) {
            let mut bytes = DAMAGE_ME.with(|b| b.clone());
            let at = (at * bytes.len() as f64) as usize;
            let end = (at + junk.len()).min(bytes.len());
            bytes[at..end].copy_from_slice(&junk[..end - at]);
            if let Some(cut) = cut {
                bytes.truncate((cut * bytes.len() as f64) as usize);
            }
            // What reads is what was written: the chunk's CRC guards the ticks.
            if let Ok(r) = read_bytes(&bytes) {
                let k: Vec<u64> = r.ticks.iter().map(|t| t.k).collect();
                proptest::prop_assert_eq!(k, (0..500).collect::<Vec<u64>>());
            }
            let _ = read::has_topic_in(&bytes, TICK_TOPIC);
        }
    }

    thread_local! {
        /// A 500-tick recording to damage.
        static DAMAGE_ME: Vec<u8> = five_hundred_ticks("damage-me").1;
    }

    /// `ros2/teleop_msgs` defines every tick message a recording carries (the recording's schema
    /// is read from it: [`schema_text`]) and builds it with its dependencies: `ros2 bag` and
    /// Foxglove decode recordings from the package.
    #[test]
    fn the_ros2_package_defines_every_recorded_message() {
        let pkg = Path::new(env!("CARGO_MANIFEST_DIR")).join("../ros2/teleop_msgs");
        let cmake = std::fs::read_to_string(pkg.join("CMakeLists.txt")).unwrap();
        let package = std::fs::read_to_string(pkg.join("package.xml")).unwrap();
        for (name, text) in [
            (msg::SCHEMA_NAME, msg::SCHEMA_TEXT),
            (grasp::SCHEMA_NAME, grasp::SCHEMA_TEXT),
            (continuum::SCHEMA_NAME, continuum::SCHEMA_TEXT),
            (continuum_grasp::SCHEMA_NAME, continuum_grasp::SCHEMA_TEXT),
            (teleop3::SCHEMA_NAME, teleop3::SCHEMA_TEXT),
        ] {
            let ty = name.strip_prefix("teleop_msgs/msg/").expect("a teleop_msgs message");
            assert!(text.is_ascii(), "{ty}: not every consumer of ros2msg text decodes UTF-8");
            let (_, deps) = text.split_once(&"=".repeat(80)).expect("the schema names its dependencies");
            assert!(cmake.contains(&format!("\"msg/{ty}.msg\"")), "CMakeLists.txt does not build {ty}");
            for dep in deps.lines().filter_map(|l| l.strip_prefix("MSG: ")) {
                let pkg_name = dep.split('/').next().unwrap();
                assert!(package.contains(&format!("<depend>{pkg_name}</depend>")), "package.xml lacks {pkg_name}");
                assert!(
                    cmake.contains(&format!("find_package({pkg_name} REQUIRED)")),
                    "CMakeLists.txt lacks {pkg_name}"
                );
            }
        }
    }

    #[test]
    fn wall_clock_times_read_as_dates() {
        assert_eq!(utc(0), "1970-01-01 00:00:00.000 UTC");
        assert_eq!(utc(WALL_CLOCK_SINCE_NS), "2000-01-01 00:00:00.000 UTC");
        // 2024-02-29 (a leap day) 12:34:56.789.
        assert_eq!(utc(1_709_210_096_789_000_000), "2024-02-29 12:34:56.789 UTC");
        assert_eq!(utc(4_102_444_799_999_999_999), "2099-12-31 23:59:59.999 UTC");
    }
}
