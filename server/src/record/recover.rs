//! Recovering a recording cut short — by `kill -9`, a crash, a full disk, a pulled plug — or
//! damaged: its records are read from the start, one at a time, and stop at the first that is
//! incomplete or does not parse; whatever came before is written to a new, complete MCAP file
//! with its summary section rebuilt (statistics, chunk and metadata indexes), under the same
//! schema and channel ids, with the same messages, metadata and attachments.
//!
//! Nothing here trusts the bytes: every length is checked against what is there before
//! anything is read or allocated by it, chunks are decompressed to at most the size they claim
//! (itself bounded) and their CRC checked, and a chunk counts only when all of it reads. Any
//! input gives a [`Recovered`] or a [`RecoverError`], never a panic.

use mcap::records::{op, ChunkHeader, Record};
use std::collections::BTreeMap;
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

/// What was recovered, and what was not.
#[derive(Clone, Debug, PartialEq)]
pub struct Recovered {
    pub messages: u64,
    /// Messages per channel, by channel id: its topic and count.
    pub channels: BTreeMap<u16, (String, u64)>,
    /// The earliest and latest log time of the messages (ns).
    pub log_time: Option<(u64, u64)>,
    pub metadata: u64,
    pub attachments: u64,
    /// The input's length, and how much of it (from the end) was not read into the output.
    pub input_bytes: u64,
    pub dropped_bytes: u64,
    pub ending: Ending,
}

/// How the input ended.
#[derive(Clone, Debug, PartialEq)]
pub enum Ending {
    /// A footer after a summary section: the file was complete.
    Summary,
    /// A footer without summary: the file as a checkpoint leaves it (a recording whose process
    /// was killed), or one written without summary.
    NoSummary,
    /// No footer: reading stopped at byte `at`, for this reason.
    Cut { at: u64, why: String },
}

impl std::fmt::Display for Ending {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Ending::Summary => write!(f, "the file was complete (it had its summary)"),
            Ending::NoSummary => write!(f, "the file ended at a checkpoint (a footer without summary)"),
            Ending::Cut { at, why } => write!(f, "reading stopped at byte {at}: {why}"),
        }
    }
}

impl std::fmt::Display for Recovered {
    /// One line: the messages, their channels and time span, and what was dropped.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} messages", self.messages)?;
        if let Some((a, b)) = self.log_time {
            // A recording on the wall clock is told by its start; one made before log times
            // were (they began at 0) by its span.
            if a >= super::WALL_CLOCK_SINCE_NS {
                write!(f, " ({:.3} s of log time from {})", (b - a) as f64 / 1e9, super::utc(a))?;
            } else {
                write!(f, " ({:.3}–{:.3} s of log time)", a as f64 / 1e9, b as f64 / 1e9)?;
            }
        }
        let per: Vec<String> = self.channels.values().map(|(topic, n)| format!("{topic} {n}")).collect();
        write!(f, " on {} channels: {}", self.channels.len(), per.join(", "))?;
        write!(f, "; {} metadata, {} attachments", self.metadata, self.attachments)?;
        write!(f, "; {} of {} bytes dropped at the tail: {}", self.dropped_bytes, self.input_bytes, self.ending)
    }
}

/// Why nothing was written.
#[derive(Debug, thiserror::Error)]
pub enum RecoverError {
    #[error("cannot read {}", path.display())]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{} is not an MCAP file: it does not begin with the MCAP magic bytes (recover reads MCAP recordings, such as `serve --record`'s session-<id>.mcap)", path.display())]
    NotMcap { path: PathBuf },
    #[error("nothing to recover from {}: no whole message before the end of what reads ({ending})", path.display())]
    Nothing { path: PathBuf, ending: Ending },
    #[error("cannot write {}", path.display())]
    Write {
        path: PathBuf,
        #[source]
        source: mcap::McapError,
    },
    #[error("cannot write {}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// [`recover`] of the file `input` into `output`, written beside it first (`output` with
/// `.partial` appended) and renamed when complete, so that a failure leaves no half file.
pub fn recover_file(input: &Path, output: &Path) -> Result<Recovered, RecoverError> {
    let bytes = std::fs::read(input).map_err(|source| RecoverError::Read { path: input.into(), source })?;
    let mut partial = output.as_os_str().to_os_string();
    partial.push(".partial");
    let partial = PathBuf::from(partial);
    let io = |source| RecoverError::Io { path: output.into(), source };
    let file = std::fs::File::create(&partial).map_err(io)?;
    let result = recover(&bytes, std::io::BufWriter::new(file));
    let done = match result {
        Ok((rec, out)) => out.into_inner().map_err(|e| e.into_error()).and_then(|f| f.sync_all()).map(|()| rec),
        Err(e) => {
            let _ = std::fs::remove_file(&partial);
            return Err(match e {
                Failure::NotMcap => RecoverError::NotMcap { path: input.into() },
                Failure::Nothing(ending) => RecoverError::Nothing { path: input.into(), ending },
                Failure::Write(source) => RecoverError::Write { path: output.into(), source },
            });
        }
    };
    let rec = done.and_then(|rec| std::fs::rename(&partial, output).map(|()| rec));
    rec.map_err(|e| {
        let _ = std::fs::remove_file(&partial);
        io(e)
    })
}

/// Why [`recover`] wrote nothing whole.
#[derive(Debug)]
pub enum Failure {
    /// The bytes do not begin with the MCAP magic.
    NotMcap,
    /// No message could be read.
    Nothing(Ending),
    /// The output failed.
    Write(mcap::McapError),
}

/// Reads `bytes` as far as they read (see the module's documentation) and writes what was read
/// to `out` as a complete MCAP file, which it hands back.
pub fn recover<W: Write + Seek>(bytes: &[u8], out: W) -> Result<(Recovered, W), Failure> {
    if !bytes.starts_with(mcap::MAGIC) {
        return Err(Failure::NotMcap);
    }
    let mut r = Rewriter::new(out);
    let mut at = mcap::MAGIC.len();
    let ending = loop {
        let (op, body, end) = match next_record(bytes, at) {
            Ok(Some(record)) => record,
            Ok(None) => break Ending::Cut { at: at as u64, why: "the file ends here, without a footer".into() },
            Err(why) => break Ending::Cut { at: at as u64, why },
        };
        match r.top_level(op, body) {
            Ok(Some(ending)) => {
                at = end;
                // The closing magic is part of what was read.
                if bytes[at..].starts_with(mcap::MAGIC) {
                    at += mcap::MAGIC.len();
                }
                break ending;
            }
            Ok(None) => at = end,
            Err(Stop::Damaged(why)) => break Ending::Cut { at: at as u64, why },
            Err(Stop::Write(e)) => return Err(Failure::Write(e)),
        }
    };
    if r.stats.messages == 0 {
        return Err(Failure::Nothing(ending));
    }
    let mut writer = r.writer().map_err(Failure::Write)?;
    writer.finish().map_err(Failure::Write)?;
    let out = writer.into_inner();
    let mut stats = r.stats;
    stats.input_bytes = bytes.len() as u64;
    stats.dropped_bytes = (bytes.len() - at) as u64;
    stats.ending = ending;
    Ok((stats, out))
}

/// Why reading stopped before a footer: the input is damaged there, or the output failed.
enum Stop {
    Damaged(String),
    Write(mcap::McapError),
}

/// A record in the bytes: its opcode, its body, and where it ends.
type Found<'a> = (u8, &'a [u8], usize);

/// The record at `at`; `None` at the end of `bytes`; an error when there is not all of it.
fn next_record(bytes: &[u8], at: usize) -> Result<Option<Found<'_>>, String> {
    let rest = &bytes[at..];
    if rest.is_empty() {
        return Ok(None);
    }
    if rest.len() < 9 {
        return Err(format!("{} bytes of a record's opcode and length (9)", rest.len()));
    }
    let op = rest[0];
    let len = u64::from_le_bytes(rest[1..9].try_into().expect("8 bytes"));
    let available = (rest.len() - 9) as u64;
    if len > available {
        return Err(format!("{} record of {len} bytes, {available} of them in the file", name(op)));
    }
    let end = at + 9 + len as usize;
    Ok(Some((op, &bytes[at + 9..end], end)))
}

fn name(op: u8) -> String {
    match op {
        op::HEADER => "a header".into(),
        op::FOOTER => "a footer".into(),
        op::SCHEMA => "a schema".into(),
        op::CHANNEL => "a channel".into(),
        op::MESSAGE => "a message".into(),
        op::CHUNK => "a chunk".into(),
        op::MESSAGE_INDEX => "a message index".into(),
        op::METADATA => "a metadata".into(),
        op::ATTACHMENT => "an attachment".into(),
        op::DATA_END => "a data end".into(),
        other => format!("an opcode-0x{other:02x}"),
    }
}

/// A field of a record, as far as checking its lengths goes.
#[derive(Clone, Copy)]
enum Field {
    /// Fixed-size fields, this many bytes.
    Fixed(usize),
    /// A string: u32 length, bytes.
    Str,
    /// A map of strings to strings: u32 byte length, then key and value strings.
    Map,
    /// Bytes with a u32 length.
    Bytes32,
    /// Bytes with a u64 length.
    Bytes64,
}

/// The layout of the records whose parsing allocates by a length they hold (strings, maps,
/// data), as the MCAP specification gives them; records of other opcodes hold none.
fn layout(op: u8) -> &'static [Field] {
    use Field::*;
    match op {
        op::HEADER => &[Str, Str],
        op::SCHEMA => &[Fixed(2), Str, Str, Bytes32],
        op::CHANNEL => &[Fixed(4), Str, Str, Map],
        op::MESSAGE => &[Fixed(22)],
        op::CHUNK => &[Fixed(28), Str, Bytes64],
        op::ATTACHMENT => &[Fixed(16), Str, Str, Bytes64, Fixed(4)],
        op::METADATA => &[Str, Map],
        op::FOOTER => &[Fixed(20)],
        _ => &[],
    }
}

/// Whether every length in `body` fits in it, for a record of opcode `op`: the parser then
/// reserves no more than the body holds.
fn fits(op: u8, body: &[u8]) -> bool {
    let mut at = 0usize;
    let take = |at: &mut usize, n: u64| -> Option<()> {
        let n = usize::try_from(n).ok()?;
        *at = at.checked_add(n).filter(|&end| end <= body.len())?;
        Some(())
    };
    let u32_at = |at: usize| body.get(at..at + 4).map(|b| u32::from_le_bytes(b.try_into().expect("4 bytes")) as u64);
    let u64_at = |at: usize| body.get(at..at + 8).map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")));
    let mut field = |f: Field| -> Option<()> {
        match f {
            Field::Fixed(n) => take(&mut at, n as u64),
            Field::Str | Field::Bytes32 => {
                let n = u32_at(at)?;
                take(&mut at, 4)?;
                take(&mut at, n)
            }
            Field::Bytes64 => {
                let n = u64_at(at)?;
                take(&mut at, 8)?;
                take(&mut at, n)
            }
            Field::Map => {
                let n = u32_at(at)?;
                take(&mut at, 4)?;
                let end = at.checked_add(usize::try_from(n).ok()?).filter(|&e| e <= body.len())?;
                while at < end {
                    for _ in 0..2 {
                        let len = u32_at(at).filter(|_| at + 4 <= end)?;
                        take(&mut at, 4)?;
                        take(&mut at, len).filter(|_| at <= end)?;
                    }
                }
                Some(())
            }
        }
    };
    layout(op).iter().all(|&f| field(f).is_some())
}

/// The largest chunk decompressed (uncompressed bytes): far above the 1 MiB this project's
/// recordings and the MCAP writers' defaults use, and a bound on what a damaged size can make
/// this allocate.
const MAX_CHUNK: u64 = 256 * 1024 * 1024;

/// A chunk's records, decompressed and checked against its CRC.
fn chunk_content(header: &ChunkHeader, data: &[u8]) -> Result<Vec<u8>, String> {
    let size = header.uncompressed_size;
    if size > MAX_CHUNK {
        return Err(format!("a chunk claims {size} bytes uncompressed (more than the {MAX_CHUNK} read)"));
    }
    let content = match header.compression.as_str() {
        "" => data.to_vec(),
        "lz4" => {
            let mut out = Vec::with_capacity(size as usize);
            let mut decoder = lz4::Decoder::new(data).map_err(|e| format!("a chunk's LZ4 stream: {e}"))?;
            // One byte more than claimed tells a chunk that holds more than it says.
            let mut limited = (&mut decoder).take(size + 1);
            let mut buf = [0u8; 16 * 1024];
            loop {
                match limited.read(&mut buf) {
                    Ok(0) => break,
                    Ok(n) => out.extend_from_slice(&buf[..n]),
                    Err(e) => return Err(format!("a chunk's LZ4 stream does not decompress: {e}")),
                }
            }
            out
        }
        other => return Err(format!("a chunk compressed with {other:?}, which this build does not read")),
    };
    if content.len() as u64 != size {
        return Err(format!("a chunk holds {} bytes uncompressed where its header says {size}", content.len()));
    }
    if header.uncompressed_crc != 0 {
        let crc = crc32fast::hash(&content);
        if crc != header.uncompressed_crc {
            return Err(format!("a chunk's CRC is {crc:08x}, its header says {:08x}", header.uncompressed_crc));
        }
    }
    Ok(content)
}

/// Whether a chunk reads whole: decompressed to the size it claims (itself bounded), its CRC
/// right, and every record in it complete with lengths that fit in it. What the `mcap`
/// crate's readers take on trust before they allocate by those lengths.
pub(super) fn check_chunk(header: &ChunkHeader, data: &[u8]) -> Result<(), String> {
    let content = chunk_content(header, data)?;
    let mut at = 0;
    while let Some((op, body, end)) = next_record(&content, at).map_err(|why| format!("in a chunk, {why}"))? {
        if !fits(op, body) {
            return Err(format!("in a chunk, {} record whose fields do not fit in its {} bytes", name(op), body.len()));
        }
        at = end;
    }
    Ok(())
}

/// [`check_chunk`] for every chunk of a file, up to its footer or as far as it is whole.
pub(super) fn check_chunks(bytes: &[u8]) -> Result<(), String> {
    let mut at = mcap::MAGIC.len().min(bytes.len());
    while let Some((op, body, end)) = next_record(bytes, at)? {
        match op {
            op::FOOTER => break,
            op::CHUNK => match parse(op, body)? {
                Record::Chunk { header, data } => check_chunk(&header, &data)?,
                _ => return Err("a chunk record that is not a chunk".into()),
            },
            _ => {}
        }
        at = end;
    }
    Ok(())
}

/// Where each chunk's records lie in a file (its compressed bytes), for tests that damage them.
#[cfg(test)]
pub(super) fn chunk_spans(bytes: &[u8]) -> Vec<std::ops::Range<usize>> {
    let mut spans = Vec::new();
    let mut at = mcap::MAGIC.len();
    while let Ok(Some((op, body, end))) = next_record(bytes, at) {
        if op == op::CHUNK {
            if let Ok(Record::Chunk { data, .. }) = parse(op, body) {
                spans.push(end - data.len()..end);
            }
        }
        at = end;
    }
    spans
}

/// A record's body parsed, once its lengths are known to fit.
fn parse(op: u8, body: &[u8]) -> Result<Record<'_>, String> {
    if !fits(op, body) {
        return Err(format!("{} record whose fields do not fit in its {} bytes", name(op), body.len()));
    }
    mcap::parse_record(op, body).map_err(|e| format!("{} record that does not parse: {e}", name(op)))
}

/// The output as it is written, and the tally.
struct Rewriter<W: Write + Seek> {
    out: Option<W>,
    writer: Option<mcap::Writer<W>>,
    header: mcap::records::Header,
    stats: Recovered,
}

impl<W: Write + Seek> Rewriter<W> {
    fn new(out: W) -> Self {
        Self {
            out: Some(out),
            writer: None,
            header: mcap::records::Header { profile: String::new(), library: String::new() },
            stats: Recovered {
                messages: 0,
                channels: BTreeMap::new(),
                log_time: None,
                metadata: 0,
                attachments: 0,
                input_bytes: 0,
                dropped_bytes: 0,
                ending: Ending::Summary,
            },
        }
    }

    /// The output's writer, started (with the input's header) on first use.
    fn started(&mut self) -> Result<&mut mcap::Writer<W>, mcap::McapError> {
        if self.writer.is_none() {
            let out = self.out.take().expect("the output is taken once");
            let w = mcap::WriteOptions::new()
                .compression(Some(mcap::Compression::Lz4))
                .profile(self.header.profile.clone())
                .library(self.header.library.clone())
                .create(out)?;
            self.writer = Some(w);
        }
        Ok(self.writer.as_mut().expect("started above"))
    }

    fn writer(&mut self) -> Result<mcap::Writer<W>, mcap::McapError> {
        self.started()?;
        Ok(self.writer.take().expect("started above"))
    }

    /// Takes a top-level record; `Some` at the footer.
    fn top_level(&mut self, op: u8, body: &[u8]) -> Result<Option<Ending>, Stop> {
        match op {
            op::HEADER
            | op::FOOTER
            | op::SCHEMA
            | op::CHANNEL
            | op::MESSAGE
            | op::CHUNK
            | op::METADATA
            | op::ATTACHMENT => {}
            // Indexes, statistics and the data end are rebuilt; unknown records are skipped.
            _ => return Ok(None),
        }
        match parse(op, body).map_err(Stop::Damaged)? {
            Record::Header(h) if self.writer.is_none() => self.header = h,
            Record::Header(_) => return Err(Stop::Damaged("a second header record".into())),
            Record::Footer(f) => {
                return Ok(Some(if f.summary_start == 0 { Ending::NoSummary } else { Ending::Summary }))
            }
            Record::Chunk { header, data } => {
                let content = chunk_content(&header, &data).map_err(Stop::Damaged)?;
                // A chunk counts only whole: its records are parsed before any is written.
                let mut records = Vec::new();
                let mut at = 0;
                while let Some((op, body, end)) = next_record(&content, at).map_err(|why| inner(at, why))? {
                    if matches!(op, op::SCHEMA | op::CHANNEL | op::MESSAGE) {
                        records.push(parse(op, body).map_err(|why| inner(at, why))?);
                    }
                    at = end;
                }
                for record in records {
                    self.take(record)?;
                }
            }
            other => self.take(other)?,
        }
        Ok(None)
    }

    /// Writes a schema, channel, message, metadata or attachment.
    fn take(&mut self, record: Record<'_>) -> Result<(), Stop> {
        let damaged = |e: mcap::McapError| match e {
            mcap::McapError::ConflictingSchemas(_)
            | mcap::McapError::ConflictingChannels(_)
            | mcap::McapError::UnknownSchema(..)
            | mcap::McapError::InvalidSchemaId => Stop::Damaged(format!("{e}")),
            other => Stop::Write(other),
        };
        self.started().map_err(Stop::Write)?;
        let (w, stats) = (self.writer.as_mut().expect("started above"), &mut self.stats);
        match record {
            Record::Schema { header, data } => {
                w.add_schema_with_id(header.id, &header.name, &header.encoding, &data).map_err(damaged)?;
            }
            Record::Channel(c) => {
                w.add_channel_with_id(c.id, c.schema_id, &c.topic, &c.message_encoding, &c.metadata)
                    .map_err(damaged)?;
                stats.channels.entry(c.id).or_insert((c.topic, 0));
            }
            Record::Message { header, data } => {
                let Some(ch) = stats.channels.get_mut(&header.channel_id) else {
                    return Err(Stop::Damaged(format!(
                        "a message on channel {}, which no channel record before it defines",
                        header.channel_id
                    )));
                };
                w.write_to_known_channel(&header, &data).map_err(Stop::Write)?;
                ch.1 += 1;
                stats.messages += 1;
                let t = header.log_time;
                stats.log_time = Some(stats.log_time.map_or((t, t), |(a, b)| (a.min(t), b.max(t))));
            }
            Record::Metadata(m) => {
                w.write_metadata(&m).map_err(Stop::Write)?;
                stats.metadata += 1;
            }
            Record::Attachment { header, data, .. } => {
                let a = mcap::Attachment {
                    log_time: header.log_time,
                    create_time: header.create_time,
                    name: header.name,
                    media_type: header.media_type,
                    data,
                };
                w.attach(&a).map_err(Stop::Write)?;
                stats.attachments += 1;
            }
            _ => {}
        }
        Ok(())
    }
}

/// Damage inside a chunk, placed in its uncompressed content.
fn inner(at: usize, why: String) -> Stop {
    Stop::Damaged(format!("inside a chunk, at byte {at} of its content: {why}"))
}

#[cfg(test)]
mod tests;
