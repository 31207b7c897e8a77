//! Recordings that survive `kill -9`: at every checkpoint the file on disk is a complete MCAP
//! file without summary, so that a reader of such files — the official Python `mcap` reader as
//! a user calls it, this project's own — reads everything up to the last checkpoint of a process
//! that died.
//!
//! A file without a footer is what defeats the ordinary readers. The Python `make_reader` (the
//! seeking reader, for a file) reads the file's last 37 bytes as its footer before it yields
//! anything: in a file cut short they are none, and it raises (a record length past 4 GiB, a
//! record that is no footer). Its way for a file without summary, reading from the start,
//! sorts every message by log time before it yields the first, so a half-written chunk at the
//! end (`EndOfFile`) leaves it nothing either; only the stream reader asked for file order
//! gives the messages before the cut. So between checkpoints nothing reaches the file; at a
//! checkpoint the bytes written since the last one (whole chunks: the MCAP writer buffers each
//! chunk and hands it over only when it is closed, its length known) go to the file in one
//! write at the end of the previous checkpoint's data, followed by a provisional end: a Data
//! End record, a Footer that says there is no summary section, and the closing magic. The next
//! checkpoint overwrites that provisional end with its data and a new one; closing the file
//! overwrites it with the real summary section and footer.
//!
//! A reader that finds the footer without a summary reads the file from its start, to the
//! footer. The only window in which a kill leaves a file those readers refuse is the write of a
//! checkpoint itself (a single `write` of about one chunk, microseconds every
//! [`CHECKPOINT_EVERY`]); `teleop-server recover` reads such a file to its last whole record.

use super::Sink;
use mcap::records::op;
use std::io::{Seek, SeekFrom, Write};
use std::time::Duration;

/// How long written data may wait in memory before it is checkpointed to the file: half the
/// 100 ms a recording may lose to a kill, so that the tick queue and the write itself have the
/// other half.
pub const CHECKPOINT_EVERY: Duration = Duration::from_millis(50);

/// Uncompressed bytes after which a checkpoint is made whatever the clock says (the MCAP
/// writer's own default chunk size): bounds the memory a fast writer (a headless run) holds.
pub const CHECKPOINT_BYTES: u64 = 1024 * 1024;

/// Length of [`PROVISIONAL_END`].
const END_LEN: usize = 13 + 29 + 8;

/// The provisional end of a checkpointed file: a Data End record (data section CRC 0: not
/// computed), a Footer with no summary section (summary start, summary offset start and summary
/// CRC all 0, as the MCAP specification says a file without summary has), and the magic.
pub const PROVISIONAL_END: [u8; END_LEN] = provisional_end();

const fn provisional_end() -> [u8; END_LEN] {
    let mut b = [0u8; END_LEN];
    // Data End: opcode, record length 4, data_section_crc 0.
    b[0] = op::DATA_END;
    b[1] = 4;
    // Footer: opcode, record length 20, then 8 + 8 + 4 zero bytes.
    b[13] = op::FOOTER;
    b[14] = 20;
    let mut i = 0;
    while i < 8 {
        b[42 + i] = MAGIC[i];
        i += 1;
    }
    b
}

const MAGIC: [u8; 8] = [0x89, b'M', b'C', b'A', b'P', 0x30, b'\r', b'\n'];

/// Whether `bytes` end in a Footer record and the magic: the end of a file the MCAP writer has
/// finished, which must not get a provisional end after it.
fn ends_in_footer(bytes: &[u8]) -> bool {
    let n = bytes.len();
    n >= 37 && bytes[n - 37] == op::FOOTER && bytes[n - 36..n - 28] == 20u64.to_le_bytes() && bytes[n - 8..] == MAGIC
}

/// What the MCAP writer writes through: its bytes are held in memory until [`flush`], the
/// checkpoint (see the module's documentation). The writer must not seek it (chunks are
/// buffered by the writer, `WriteOptions::disable_seeking`); it asks only for its position.
///
/// [`flush`]: Write::flush
pub struct CheckpointSink {
    inner: Box<dyn Sink>,
    /// Bytes of the recording in the file, before its provisional end.
    committed: u64,
    /// Bytes written since, reused from checkpoint to checkpoint.
    pending: Vec<u8>,
}

impl CheckpointSink {
    pub fn new(inner: Box<dyn Sink>) -> Self {
        Self { inner, committed: 0, pending: Vec::with_capacity(64 * 1024) }
    }

    /// Writes what is pending at the end of the committed data, with a provisional end unless
    /// the writer has just finished the file (its own footer is then the end), in one write.
    fn checkpoint(&mut self) -> std::io::Result<()> {
        // Nothing new: the file already ends as it should (after the writer's own footer, the
        // writer flushes once more).
        if self.pending.is_empty() {
            return Ok(());
        }
        let data = self.pending.len();
        let finished = ends_in_footer(&self.pending);
        if !finished {
            self.pending.extend_from_slice(&PROVISIONAL_END);
        }
        let written = self.write_pending();
        // On failure too: what is pending stays pending (its provisional end dropped).
        self.pending.truncate(data);
        written?;
        self.committed += data as u64;
        self.pending.clear();
        Ok(())
    }

    fn write_pending(&mut self) -> std::io::Result<()> {
        self.inner.seek(SeekFrom::Start(self.committed))?;
        self.inner.write_all(&self.pending)?;
        self.inner.flush()
    }
}

impl Write for CheckpointSink {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.pending.extend_from_slice(buf);
        Ok(buf.len())
    }

    /// The checkpoint: `mcap::Writer::flush` closes the open chunk and then flushes its stream.
    fn flush(&mut self) -> std::io::Result<()> {
        self.checkpoint()
    }
}

impl Seek for CheckpointSink {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        match pos {
            SeekFrom::Current(0) => self.stream_position(),
            _ => Err(std::io::Error::new(
                std::io::ErrorKind::Unsupported,
                "a checkpointed recording is written in order (the MCAP writer must buffer its chunks)",
            )),
        }
    }

    fn stream_position(&mut self) -> std::io::Result<u64> {
        Ok(self.committed + self.pending.len() as u64)
    }
}

impl Drop for CheckpointSink {
    /// Whatever is pending still goes out (a writer dropped unfinished leaves the file at its
    /// last data with a provisional end; a finished one, as finished).
    fn drop(&mut self) {
        let _ = self.checkpoint();
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use std::io::Cursor;
    use std::sync::{Arc, Mutex};

    /// A sink whose bytes the test can look at while the writer holds it (the recover tests'
    /// file too).
    #[derive(Clone, Default)]
    pub(crate) struct Shared(Arc<Mutex<Cursor<Vec<u8>>>>);

    impl Write for Shared {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().write(buf)
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    impl Seek for Shared {
        fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
            self.0.lock().unwrap().seek(pos)
        }
    }

    impl Shared {
        pub(crate) fn bytes(&self) -> Vec<u8> {
            self.0.lock().unwrap().get_ref().clone()
        }
    }

    fn writer(file: &Shared) -> mcap::Writer<CheckpointSink> {
        mcap::WriteOptions::new()
            .disable_seeking(true)
            .chunk_size(None)
            .create(CheckpointSink::new(Box::new(file.clone())))
            .unwrap()
    }

    fn messages(bytes: &[u8]) -> usize {
        mcap::MessageStream::new(bytes).unwrap().inspect(|m| assert!(m.is_ok(), "{m:?}")).count()
    }

    #[test]
    fn the_provisional_end_is_a_data_end_a_footer_without_summary_and_the_magic() {
        let mut file = mcap::MAGIC.to_vec();
        file.extend_from_slice(&PROVISIONAL_END);
        let records: Vec<_> = mcap::read::LinearReader::new(&file).unwrap().map(|r| r.unwrap()).collect();
        assert!(matches!(records[0], mcap::records::Record::DataEnd(mcap::records::DataEnd { data_section_crc: 0 })));
        let mcap::records::Record::Footer(f) = &records[1] else { panic!("{records:?}") };
        assert_eq!((f.summary_start, f.summary_offset_start, f.summary_crc), (0, 0, 0));
        assert_eq!(records.len(), 2);
        assert!(ends_in_footer(&file));
        assert_eq!(mcap::read::footer(&file).unwrap().summary_start, 0);
    }

    #[test]
    fn at_every_checkpoint_the_file_is_a_complete_mcap_of_what_was_written() {
        let file = Shared::default();
        let mut w = writer(&file);
        let ch = w.add_channel(0, "/x", "raw", &Default::default()).unwrap();
        w.flush().unwrap();
        assert_eq!(messages(&file.bytes()), 0);
        for k in 0..30u32 {
            let header =
                mcap::records::MessageHeader { channel_id: ch, sequence: k, log_time: k.into(), publish_time: 0 };
            w.write_to_known_channel(&header, &[k as u8; 100]).unwrap();
            let before = file.bytes();
            if k % 10 == 9 {
                w.flush().unwrap();
                // Read as a file cut at this moment is.
                assert_eq!(messages(&file.bytes()), k as usize + 1);
                assert!(file.bytes().len() > before.len());
            } else {
                // Nothing reaches the file between checkpoints.
                assert_eq!(messages(&before), (k as usize / 10) * 10);
            }
        }
        w.finish().unwrap();
        drop(w);
        let bytes = file.bytes();
        assert_eq!(messages(&bytes), 30);
        let summary = mcap::read::Summary::read(&bytes).unwrap().expect("the finished file has its summary");
        assert_eq!(summary.stats.unwrap().message_count, 30);
        // The channel's record in a chunk of its own (the first checkpoint), one per checkpoint
        // after.
        assert_eq!(summary.chunk_indexes.len(), 4);
        // The provisional end was overwritten, not left behind the real one.
        assert_eq!(bytes.windows(8).filter(|w| *w == mcap::MAGIC).count(), 2);
    }

    #[test]
    fn seeking_anywhere_but_here_is_refused() {
        let mut s = CheckpointSink::new(Box::new(Cursor::new(Vec::new())));
        s.write_all(b"abc").unwrap();
        assert_eq!(s.stream_position().unwrap(), 3);
        assert!(s.seek(SeekFrom::Start(0)).is_err());
    }
}
