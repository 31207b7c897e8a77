//! Reading recordings back: whole (a teleoperation session's ticks, [`read`]), raw (any
//! recorded kind's payloads, [`read_raw`]) or as a task's ([`read_task`]). Anything that is not
//! a well-formed recording of the kind asked for is an error that says where, never a panic:
//! recordings come from disk and may be truncated or foreign.

use super::{
    cdr, msg, Event, RecordError, Recorded, Recording, Result, EVENT_TOPIC, SCENARIO_KEY, SCENARIO_METADATA,
    SUMMARY_KEY, SUMMARY_METADATA, TICK_TOPIC,
};
use crate::error::Chain;
use std::collections::HashSet;
use std::path::Path;
use teleop_core::sim::{Scenario, Tick};

/// Reads a recording whole. Anything that is not a well-formed tick recording is an error
/// that says where, never a panic: recordings come from disk and may be truncated or foreign.
pub fn read(path: &Path) -> Result<Recording> {
    read_bytes(&read_file(path)?).map_err(|e| e.in_file(path, "teleop"))
}

/// [`read`] on a recording already in memory.
pub fn read_bytes(bytes: &[u8]) -> Result<Recording> {
    let raw = read_raw::<Tick>(bytes)?;
    let scenario = match &raw.scenario_toml {
        Some(text) => Some(Scenario::from_toml(text).map_err(|e| {
            RecordError::metadata(format!("the scenario in metadata `{SCENARIO_METADATA}`"), Chain(&e).to_string())
        })?),
        None => None,
    };
    let rate_hz = scenario.as_ref().map(|s| s.run.rate_hz);
    let mut ticks = Vec::with_capacity(raw.messages.len());
    for (i, m) in raw.messages.iter().enumerate() {
        let (ns, mut tick) = msg::decode(&m.data).map_err(|e| {
            RecordError::not_a_recording(format!("{}: cannot decode the tick: {e}", m.place(TICK_TOPIC, i)))
        })?;
        tick.t = exact_time(tick.k, ns, rate_hz);
        ticks.push(tick);
    }
    Ok(Recording { scenario, summary_json: raw.summary_json, ticks, events: raw.events })
}

/// A recording with its main topic's payloads still encoded.
#[derive(Clone, Debug, Default)]
pub struct RawRecording {
    pub scenario_toml: Option<String>,
    pub summary_json: Option<String>,
    /// Every payload on `M::TOPIC`, in file order.
    pub messages: Vec<RawMessage>,
    pub events: Vec<Event>,
}

/// One payload, with where it was in the file (for error messages).
#[derive(Clone, Debug, Default)]
pub struct RawMessage {
    pub channel: u16,
    /// Its position among all the file's messages.
    pub index: usize,
    pub data: Vec<u8>,
}

impl RawMessage {
    /// "channel C (topic), message I of the file (tick #T on the topic)".
    pub fn place(&self, topic: &str, nth: usize) -> String {
        format!("channel {} ({topic}), message {} of the file (tick #{nth} on the topic)", self.channel, self.index)
    }
}

/// Every payload of a raw recording decoded by `decode`; the first that fails is named by its
/// place in the file.
pub fn decode_all<M: Recorded>(
    raw: &RawRecording,
    decode: impl Fn(&[u8]) -> Result<M, cdr::CdrError>,
) -> Result<Vec<M>> {
    raw.messages
        .iter()
        .enumerate()
        .map(|(i, m)| {
            decode(&m.data).map_err(|e| RecordError::not_a_recording(format!("{}: {e}", m.place(M::TOPIC, i))))
        })
        .collect()
}

/// A task's recording read back: the scenario and summary of its metadata, every tick, and
/// what happened to it served (empty for headless runs).
#[derive(Clone, Debug)]
pub struct TaskRecording<S, Sum, M> {
    pub scenario: S,
    pub summary: Option<Sum>,
    pub ticks: Vec<M>,
    pub events: Vec<Event>,
}

/// Reads a task's recording of `M` ticks: its scenario parsed by `scenario`, its summary from
/// JSON, every tick decoded by `decode` (which knows the scenario's tick length).
pub fn read_task<M: Recorded, S, Sum: serde::de::DeserializeOwned, E: std::error::Error>(
    bytes: &[u8],
    scenario: impl FnOnce(&str) -> Result<S, E>,
    decode: impl Fn(&[u8], &S) -> Result<M, cdr::CdrError>,
) -> Result<TaskRecording<S, Sum, M>> {
    let raw = read_raw::<M>(bytes)?;
    let text = raw
        .scenario_toml
        .as_deref()
        .ok_or_else(|| RecordError::metadata(format!("metadata `{SCENARIO_METADATA}`"), "the recording has none"))?;
    let scenario = scenario(text)
        .map_err(|e| RecordError::metadata("the scenario in the recording's metadata", Chain(&e).to_string()))?;
    let summary = match &raw.summary_json {
        Some(j) => Some(
            serde_json::from_str(j)
                .map_err(|e| RecordError::metadata("the summary in the recording's metadata", e.to_string()))?,
        ),
        None => None,
    };
    let ticks = decode_all(&raw, |data| decode(data, &scenario))?;
    Ok(TaskRecording { scenario, summary, ticks, events: raw.events })
}

/// [`read_task`] of a file, its errors naming the file and the `kind` of recording it should
/// have been.
pub fn read_task_file<M: Recorded, S, Sum: serde::de::DeserializeOwned, E: std::error::Error>(
    path: &Path,
    kind: &'static str,
    scenario: impl FnOnce(&str) -> Result<S, E>,
    decode: impl Fn(&[u8], &S) -> Result<M, cdr::CdrError>,
) -> Result<TaskRecording<S, Sum, M>> {
    read_task(&read_file(path)?, scenario, decode).map_err(|e| e.in_file(path, kind))
}

/// A recording file's bytes.
pub(super) fn read_file(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|source| RecordError::Io { what: "cannot read", path: path.into(), source })
}

/// Whether a file is an MCAP recording with a channel on `topic` (what `plot` dispatches on).
pub fn has_topic(path: &Path, topic: &str) -> bool {
    std::fs::read(path).ok().is_some_and(|b| has_topic_in(&b, topic))
}

/// [`has_topic`] of a file's bytes.
pub fn has_topic_in(b: &[u8], topic: &str) -> bool {
    match mcap::read::Summary::read(b) {
        Ok(Some(s)) => s.channels.values().any(|c| c.topic == topic),
        // No summary (a recording as a kill left it): its channel records are in its data,
        // read once its chunks are known to read (see `read_raw`).
        _ if super::recover::check_chunks(b).is_err() => false,
        _ => mcap::read::ChunkFlattener::new_with_options(b, mcap::read::Options::IgnoreEndMagic.into()).is_ok_and(
            |records| {
                records
                    .map_while(|r| r.ok())
                    .any(|r| matches!(r, mcap::records::Record::Channel(c) if c.topic == topic))
            },
        ),
    }
}

/// Reads the metadata, the events and the payloads of `M`'s topic, checking that the topic
/// has `M`'s schema and every chunk its CRC. Errors say where; nothing panics on a damaged
/// or foreign file.
pub fn read_raw<M: Recorded>(bytes: &[u8]) -> Result<RawRecording> {
    let not_mcap = |e: mcap::McapError| RecordError::not_a_recording(format!("not an MCAP file: {}", Chain(&e)));
    let mut rec = RawRecording::default();
    // Metadata records sit between chunks; one cheap pass over the top-level records finds
    // them (and fails early on a file that is not MCAP or is cut short).
    for record in mcap::read::LinearReader::new(bytes).map_err(not_mcap)? {
        let record = match record {
            Err(mcap::McapError::BadMagic) => {
                return Err(RecordError::not_a_recording("not an MCAP file (no MCAP magic bytes at both ends)"))
            }
            other => other.map_err(|e| {
                RecordError::not_a_recording(format!(
                    "damaged or truncated MCAP file: {} (`teleop-server recover` writes what reads of it to a new file)",
                    Chain(&e)
                ))
            })?,
        };
        // The `mcap` crate's message stream reserves whatever a record's length inside a
        // chunk says, and a damaged chunk's garbage length can abort the process (capacity
        // overflow, or an allocation the machine cannot give): each chunk is checked here,
        // decompressed within bounds, its CRC and every record's length, before that stream
        // reads it.
        if let mcap::records::Record::Chunk { header, data } = &record {
            super::recover::check_chunk(header, data).map_err(|why| {
                RecordError::not_a_recording(format!(
                    "damaged MCAP file: {why} (`teleop-server recover` writes what reads of it to a new file)"
                ))
            })?;
            continue;
        }
        if let mcap::records::Record::Metadata(m) = record {
            let (slot, key) = match m.name.as_str() {
                SCENARIO_METADATA => (&mut rec.scenario_toml, SCENARIO_KEY),
                SUMMARY_METADATA => (&mut rec.summary_json, SUMMARY_KEY),
                _ => continue,
            };
            let value = m.metadata.get(key).ok_or_else(|| {
                RecordError::metadata(format!("metadata `{}`", m.name), format!("it has no `{key}` key"))
            })?;
            *slot = Some(value.clone());
        }
    }
    let mut checked = HashSet::new();
    // Chunk CRCs are checked: a flipped bit inside a chunk would otherwise decode into wrong
    // numbers that nothing downstream could tell from real ones.
    let options = mcap::read::Options::ValidateChunkCrcs.into();
    for (i, message) in mcap::MessageStream::new_with_options(bytes, options).map_err(not_mcap)?.enumerate() {
        let m = message.map_err(|e| RecordError::not_a_recording(format!("reading message {i}: {}", Chain(&e))))?;
        if m.channel.topic == EVENT_TOPIC {
            let event: Event = serde_json::from_slice(&m.data).map_err(|e| {
                RecordError::not_a_recording(format!("message {i} on {EVENT_TOPIC} is not an event: {e}"))
            })?;
            rec.events.push(event);
            continue;
        }
        if m.channel.topic != M::TOPIC {
            continue;
        }
        if checked.insert(m.channel.id) {
            let nth = rec.messages.len();
            check_channel::<M>(&m.channel).map_err(|why| {
                RecordError::not_a_recording(format!(
                    "channel {} ({}), message {i} of the file (tick #{nth} on the topic): {why}",
                    m.channel.id,
                    M::TOPIC
                ))
            })?;
        }
        rec.messages.push(RawMessage { channel: m.channel.id, index: i, data: m.data.into_owned() });
    }
    Ok(rec)
}

/// Whether a channel carries `M`'s messages; if not, why.
fn check_channel<M: Recorded>(ch: &mcap::Channel) -> Result<(), String> {
    if ch.message_encoding != msg::MESSAGE_ENCODING {
        return Err(format!("message encoding is `{}`, expected `{}`", ch.message_encoding, msg::MESSAGE_ENCODING));
    }
    let Some(schema) = &ch.schema else {
        return Err(format!("the channel has no schema, expected `{}`", M::SCHEMA_NAME));
    };
    if schema.name != M::SCHEMA_NAME || schema.encoding != msg::SCHEMA_ENCODING {
        return Err(format!(
            "schema is `{}` ({}), expected `{}` ({})",
            schema.name,
            schema.encoding,
            M::SCHEMA_NAME,
            msg::SCHEMA_ENCODING
        ));
    }
    Ok(())
}

/// The tick's time as the session computed it. The stamp holds t only to the nanosecond, but
/// consumers compare recordings with live runs bit for bit; a session's clock is t_k = k·h
/// with h = 1 / rate (`Session::time`), so when that value rounds to the stored stamp it is taken
/// as the recorded t (and is exactly it for every tick a session writes). Ticks not on that
/// clock, or a recording without its scenario, get the stamp.
pub(super) fn exact_time(k: u64, stamp_ns: u64, rate_hz: Option<f64>) -> f64 {
    if let Some(rate) = rate_hz {
        let t = k as f64 * (1.0 / rate);
        if msg::time_ns(t) == stamp_ns {
            return t;
        }
    }
    stamp_ns as f64 / 1e9
}
