use super::*;
use crate::record::checkpoint::tests::Shared;
use crate::record::msg::synthetic_tick;
use crate::record::Recorder;
use proptest::prelude::*;
use std::io::Cursor;
use std::sync::OnceLock;
use teleop_core::sim::scenario::{builtin, DEFAULT_SCENARIO};
use teleop_core::sim::Scenario;

/// Every message of an MCAP file, as (channel, sequence, log time, payload), read by the mcap
/// crate's own reader.
fn messages(bytes: &[u8]) -> Vec<(u16, u32, u64, Vec<u8>)> {
    mcap::MessageStream::new(bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            (m.channel.id, m.sequence, m.log_time, m.data.into_owned())
        })
        .collect()
}

/// A recording of `ticks` synthetic ticks (with the CRTK view and an event), a checkpoint every
/// 50 ticks, as the file stood at each checkpoint: (committed bytes, messages in them), and
/// every message written. `finish`: closed with its summary, else left as a kill leaves it.
struct Written {
    bytes: Vec<u8>,
    checkpoints: Vec<(usize, usize)>,
    messages: usize,
}

fn record(ticks: u64, finish: bool) -> Written {
    let sc = Scenario::from_toml(builtin(DEFAULT_SCENARIO).unwrap()).unwrap();
    let file = Shared::default();
    let mut rec = Recorder::to_sink(Box::new(file.clone()), Path::new("test"), &sc).unwrap();
    let mut checkpoints = vec![(file.bytes().len() - checkpoint_end(), 0)];
    let h = 1.0 / sc.run.rate_hz;
    for k in 0..ticks {
        rec.write(&synthetic_tick(k, h)).unwrap();
        if k == 7 {
            rec.write_event(&crate::record::Event { tick: k, what: "safe_state".into(), detail: "x".into() }).unwrap();
        }
        if k % 50 == 49 {
            rec.checkpoint().unwrap();
            let bytes = file.bytes();
            checkpoints.push((bytes.len() - checkpoint_end(), messages(&bytes).len()));
        }
    }
    if finish {
        rec.finish(&serde_json::json!({"ticks": ticks})).unwrap();
    } else {
        // As kill -9 leaves it: nothing of the recorder runs again.
        std::mem::forget(rec);
    }
    let bytes = file.bytes();
    let messages = if finish { messages(&bytes).len() } else { checkpoints.last().unwrap().1 };
    Written { bytes, checkpoints, messages }
}

fn checkpoint_end() -> usize {
    crate::record::checkpoint::PROVISIONAL_END.len()
}

fn recover_bytes(bytes: &[u8]) -> Result<(Recovered, Vec<u8>), Failure> {
    recover(bytes, Cursor::new(Vec::new())).map(|(r, out)| (r, out.into_inner()))
}

/// One recording, made once for all the property tests.
fn killed() -> &'static Written {
    static W: OnceLock<Written> = OnceLock::new();
    W.get_or_init(|| record(400, false))
}

#[test]
fn a_complete_recording_is_recovered_whole_with_its_summary() {
    let w = record(300, true);
    let (rec, out) = recover_bytes(&w.bytes).unwrap();
    assert_eq!(rec.ending, Ending::Summary);
    assert_eq!((rec.dropped_bytes, rec.input_bytes), (0, w.bytes.len() as u64));
    assert_eq!(messages(&out), messages(&w.bytes));
    assert_eq!(rec.messages as usize, w.messages);
    // The scenario, the clock and the summary.
    assert_eq!(rec.metadata, 3);
    let summary = mcap::read::Summary::read(&out).unwrap().expect("a summary section");
    let stats = summary.stats.unwrap();
    assert_eq!(stats.message_count, rec.messages);
    assert_eq!(stats.metadata_count, 3);
    for (id, (topic, n)) in &rec.channels {
        assert_eq!(summary.channels[id].topic, *topic);
        assert_eq!(stats.channel_message_counts.get(id).copied().unwrap_or(0), *n, "{topic}");
    }
    assert_eq!(rec.channels[&1], ("/teleop/tick".to_string(), 300));
    let line = rec.to_string();
    assert!(
        line.starts_with(&format!("{} messages (0.299 s of log time from 20", rec.messages))
            && line.contains(" UTC) on 14 channels:"),
        "{line}"
    );
    assert!(line.contains("/teleop/tick 300, /teleop/event 1, /teleop/master/measured_cp 30"), "{line}");
    assert!(
        line.ends_with(&format!(
            "0 of {} bytes dropped at the tail: the file was complete (it had its summary)",
            w.bytes.len()
        )),
        "{line}"
    );
}

#[test]
fn a_killed_recording_is_recovered_to_its_last_checkpoint() {
    let w = killed();
    let (rec, out) = recover_bytes(&w.bytes).unwrap();
    assert_eq!(rec.ending, Ending::NoSummary);
    assert_eq!(rec.dropped_bytes, 0);
    assert_eq!(rec.messages as usize, w.messages);
    assert_eq!(rec.channels[&1].1, 400);
    assert_eq!(messages(&out), messages(&w.bytes));
    let summary = mcap::read::Summary::read(&out).unwrap().expect("a summary section");
    assert_eq!(summary.stats.unwrap().message_count, rec.messages);
    // The scenario and the clock are there; the run's summary never was.
    assert_eq!(rec.metadata, 2);
}

#[test]
fn a_file_cut_inside_a_record_loses_that_record_and_says_where() {
    let w = killed();
    let (at, before) = w.checkpoints[3];
    let cut = &w.bytes[..at + 1000];
    let (rec, _) = recover_bytes(cut).unwrap();
    assert_eq!(rec.messages as usize, before);
    assert_eq!(rec.dropped_bytes, 1000);
    let Ending::Cut { at: stopped, why } = &rec.ending else { panic!("{:?}", rec.ending) };
    assert_eq!(*stopped as usize, at);
    assert!(why.starts_with("a chunk record of ") && why.ends_with(" of them in the file"), "{why}");
}

#[test]
fn a_file_written_the_old_way_is_recovered_to_its_last_whole_chunk() {
    // The writer's defaults as recordings were made before checkpoints: chunks written into the
    // file as they fill, the last one's length a placeholder until it is closed.
    let file = Shared::default();
    let mut w = mcap::WriteOptions::new().compression(Some(mcap::Compression::Lz4)).create(file.clone()).unwrap();
    let ch = w.add_channel(0, "/x", "raw", &BTreeMap::new()).unwrap();
    for k in 0..3000u32 {
        let header = mcap::records::MessageHeader { channel_id: ch, sequence: k, log_time: k.into(), publish_time: 0 };
        // Incompressible enough that several 1 MiB chunks fill.
        let payload: Vec<u8> = (0..1000u32).map(|i| (i.wrapping_mul(2654435761).wrapping_add(k) >> 13) as u8).collect();
        w.write_to_known_channel(&header, &payload).unwrap();
    }
    let bytes = file.bytes();
    std::mem::forget(w);
    let (rec, _) = recover_bytes(&bytes).unwrap();
    assert!(rec.messages >= 2000 && rec.messages < 3000, "{rec}");
    let Ending::Cut { why, .. } = &rec.ending else { panic!("{:?}", rec.ending) };
    assert!(why.contains(&format!("a chunk record of {} bytes", u64::MAX)), "{why}");
}

#[test]
fn what_is_not_a_recording_is_refused_with_the_reason() {
    assert!(matches!(recover_bytes(b""), Err(Failure::NotMcap)));
    assert!(matches!(recover_bytes(b"%PDF-1.7 and more bytes"), Err(Failure::NotMcap)));
    let Err(Failure::Nothing(Ending::Cut { at: 8, why })) = recover_bytes(mcap::MAGIC) else { panic!() };
    assert_eq!(why, "the file ends here, without a footer");
    // A header and schemas but no message.
    let w = killed();
    let Err(Failure::Nothing(ending)) = recover_bytes(&w.bytes[..w.checkpoints[0].0]) else { panic!() };
    assert!(matches!(ending, Ending::Cut { .. }), "{ending:?}");
}

#[test]
fn a_record_that_claims_more_than_it_holds_is_damage_not_an_allocation() {
    // A channel whose topic claims 4 GiB, inside a record of 20 bytes.
    let mut body = vec![1, 0, 0, 0];
    body.extend_from_slice(&u32::MAX.to_le_bytes());
    body.extend_from_slice(&[0; 12]);
    assert!(!fits(op::CHANNEL, &body));
    let mut file = mcap::MAGIC.to_vec();
    file.push(op::CHANNEL);
    file.extend_from_slice(&(body.len() as u64).to_le_bytes());
    file.extend_from_slice(&body);
    let Err(Failure::Nothing(Ending::Cut { at: 8, why })) = recover_bytes(&file) else { panic!() };
    assert!(why.contains("do not fit"), "{why}");
    // An attachment too short for its CRC (the parser would slice past its end).
    let mut body = vec![0u8; 16];
    body.extend_from_slice(&[0; 8]); // two empty strings
    body.extend_from_slice(&0u64.to_le_bytes());
    assert!(!fits(op::ATTACHMENT, &body));
    body.extend_from_slice(&[0; 4]);
    assert!(fits(op::ATTACHMENT, &body));
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]

    /// Cut anywhere, a recording gives back a prefix of its messages, no fewer than its last
    /// checkpoint before the cut held.
    #[test]
    fn a_cut_recording_gives_a_prefix_of_its_messages(cut in 0.0..=1.0f64) {
        let w = killed();
        let cut = (cut * w.bytes.len() as f64) as usize;
        let all = messages(&w.bytes);
        let at_least = w.checkpoints.iter().filter(|(end, _)| *end <= cut).map(|(_, n)| *n).max().unwrap_or(0);
        match recover_bytes(&w.bytes[..cut]) {
            Ok((rec, out)) => {
                let got = messages(&out);
                prop_assert_eq!(got.len() as u64, rec.messages);
                prop_assert!(got.len() >= at_least, "{} < {at_least} at {cut}", got.len());
                prop_assert_eq!(&all[..got.len()], &got[..]);
                prop_assert_eq!(rec.input_bytes, cut as u64);
                prop_assert!(rec.dropped_bytes <= cut as u64);
            }
            Err(Failure::NotMcap) => prop_assert!(cut < 8),
            Err(Failure::Nothing(_)) => prop_assert_eq!(at_least, 0),
            Err(Failure::Write(e)) => prop_assert!(false, "{e}"),
        }
    }

    /// Bytes overwritten anywhere: an error or a file whose messages read back, never a panic.
    #[test]
    fn a_damaged_recording_never_panics(
        at in 0.0..1.0f64,
        junk in proptest::collection::vec(any::<u8>(), 1..64),
        cut in proptest::option::of(0.0..=1.0f64),
    ) {
        let w = killed();
        let mut bytes = w.bytes.clone();
        let at = (at * bytes.len() as f64) as usize;
        let end = (at + junk.len()).min(bytes.len());
        bytes[at..end].copy_from_slice(&junk[..end - at]);
        if let Some(cut) = cut {
            bytes.truncate((cut * bytes.len() as f64) as usize);
        }
        if let Ok((rec, out)) = recover_bytes(&bytes) {
            prop_assert_eq!(messages(&out).len() as u64, rec.messages);
        }
    }

    /// Any bytes after the magic.
    #[test]
    fn random_bytes_never_panic(tail in proptest::collection::vec(any::<u8>(), 0..4096)) {
        let mut bytes = mcap::MAGIC.to_vec();
        bytes.extend_from_slice(&tail);
        let _ = recover_bytes(&bytes);
    }
}
