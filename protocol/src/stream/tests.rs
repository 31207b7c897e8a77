use super::*;
use crate::auth::{ReplayWindow, KEY_LEN};
use proptest::prelude::*;

fn key() -> SessionKey {
    SessionKey::new(&[0x42; KEY_LEN])
}

fn master() -> MasterSample {
    MasterSample {
        session: 0x1122_3344_5566_7788,
        seq: 9,
        send_time_ns: 123_456_789,
        dim: 2,
        position: [0.578, -0.132, 0.0, 0.0, 0.0, 0.0],
        velocity: [0.1, -0.2, 0.0, 0.0, 0.0, 0.0],
        wrench: [1.5, -2.5, 0.0, 0.0, 0.0, 0.0],
        wrench_measured: true,
        force_not_rendered: false,
        clutch: false,
        deadman: true,
        echo_server_send_ns: 555_000,
        hold_ns: 321,
        link: LinkReport { energy: 0.25, wave: [0.5, -1.5, 0.0, 0.0, 0.0, 0.0] },
    }
}

fn server() -> ServerSample {
    ServerSample {
        session: 7,
        seq: 1000,
        send_time_ns: 55,
        echo_seq: 9,
        echo_send_time_ns: 123_456_789,
        recv_time_ns: 44,
        wait_ns: 250_000,
        dim: 2,
        state: SessionState { running: true, assist: true, clutched: true, ..Default::default() },
        force: [3.0, -1.0, 0.0, 0.0, 0.0, 0.0],
        slave_position: [0.5, -0.2, 0.0, 0.0, 0.0, 0.0],
        slave_velocity: [0.0, 0.1, 0.0, 0.0, 0.0, 0.0],
        e11: [1e-4, -2e-4, 0.0, 0.0, 0.0, 0.0],
        e12: [3e-4, 0.0, 0.0, 0.0, 0.0, 0.0],
        f_hat: [0.1, 0.2, 0.3, 0.4, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        passivity: -0.016,
        link: LinkReport { energy: 1.75, wave: [-2.0, 0.125, 0.0, 0.0, 0.0, 0.0] },
    }
}

fn encoded_master(m: &MasterSample) -> [u8; MASTER_LEN] {
    let mut buf = [0u8; MASTER_LEN];
    m.encode(&key(), &mut buf);
    buf
}

/// Seals a datagram given in the clear (after tampering with its payload), to reach the checks
/// behind the tag.
fn resign(buf: &mut [u8]) {
    seal(buf, &key());
}

/// A datagram sealed under [`key`] with its payload decrypted: the bytes as laid out in
/// PROTOCOL.md (its tag left as it was).
fn clear<const N: usize>(sealed: &[u8; N]) -> [u8; N] {
    let mut b = *sealed;
    let (kind, seq) = (b[6], u64::from_le_bytes(b[16..24].try_into().unwrap()));
    let (header, rest) = b.split_at_mut(HEADER_LEN);
    let (body, tag) = rest.split_at_mut(N - HEADER_LEN - TAG_LEN);
    let tag = tag.to_vec();
    assert!(key().open(kind, seq, header, body, &tag), "sealed under another key");
    b
}

/// `clear` sealed again: the datagram as sent.
fn resealed<const N: usize>(clear: &[u8; N]) -> [u8; N] {
    let mut b = *clear;
    resign(&mut b);
    b
}

#[test]
fn layout_matches_protocol_md() {
    let sent = encoded_master(&master());
    let b = clear(&sent);
    assert_ne!(&sent[32..256], &b[32..256], "the payload travels encrypted");
    assert_eq!(&sent[..32], &b[..32], "the header in the clear");
    assert_eq!(&b[0..4], b"TLOP");
    assert_eq!(u16::from_le_bytes([b[4], b[5]]), PROTOCOL_VERSION);
    assert_eq!(b[6], 1, "kind at 6");
    assert_eq!(b[7], 1, "flags at 7: wrench measured");
    assert_eq!(u64::from_le_bytes(b[8..16].try_into().unwrap()), 0x1122_3344_5566_7788);
    assert_eq!(u64::from_le_bytes(b[16..24].try_into().unwrap()), 9);
    assert_eq!(u64::from_le_bytes(b[24..32].try_into().unwrap()), 123_456_789);
    assert_eq!(b[32], 2, "dim at 32");
    assert_eq!(b[33], 2, "buttons at 33: dead-man");
    assert_eq!(f64::from_le_bytes(b[40..48].try_into().unwrap()), 0.578, "position at 40");
    assert_eq!(f64::from_le_bytes(b[88..96].try_into().unwrap()), 0.1, "velocity at 88");
    assert_eq!(f64::from_le_bytes(b[136..144].try_into().unwrap()), 1.5, "wrench at 136");
    assert_eq!(u64::from_le_bytes(b[184..192].try_into().unwrap()), 555_000, "echo of the server's time at 184");
    assert_eq!(u64::from_le_bytes(b[192..200].try_into().unwrap()), 321, "hold at 192");
    assert_eq!(f64::from_le_bytes(b[200..208].try_into().unwrap()), 0.25, "link energy at 200");
    assert_eq!(f64::from_le_bytes(b[216..224].try_into().unwrap()), -1.5, "link wave at 208");
    assert_eq!(resealed(&b), sent, "tag at 256: sealing the clear bytes gives the datagram sent");

    let mut sent = [0u8; SERVER_LEN];
    server().encode(&key(), &mut sent);
    let s = clear(&sent);
    assert_eq!(s[6], 2);
    assert_eq!(u64::from_le_bytes(s[32..40].try_into().unwrap()), 9, "echo_seq at 32");
    assert_eq!(u64::from_le_bytes(s[40..48].try_into().unwrap()), 123_456_789, "echo time at 40");
    assert_eq!(u64::from_le_bytes(s[48..56].try_into().unwrap()), 44, "recv time at 48");
    assert_eq!(s[56], 2, "dim at 56");
    assert_eq!(s[57], 0b1_0011, "state at 57: running, assist, clutched");
    assert_eq!(i32::from_le_bytes(s[58..62].try_into().unwrap()), 250_000, "wait at 58");
    assert_eq!(&s[62..64], &[0, 0], "reserved at 62");
    assert_eq!(f64::from_le_bytes(s[64..72].try_into().unwrap()), 3.0, "force at 64");
    assert_eq!(f64::from_le_bytes(s[112..120].try_into().unwrap()), 0.5, "slave position at 112");
    assert_eq!(f64::from_le_bytes(s[160..168].try_into().unwrap()), 0.0, "slave velocity at 160");
    assert_eq!(f64::from_le_bytes(s[208..216].try_into().unwrap()), 1e-4, "e11 at 208");
    assert_eq!(f64::from_le_bytes(s[256..264].try_into().unwrap()), 3e-4, "e12 at 256");
    assert_eq!(f64::from_le_bytes(s[304..312].try_into().unwrap()), 0.1, "f_hat at 304");
    assert_eq!(f64::from_le_bytes(s[400..408].try_into().unwrap()), -0.016, "passivity at 400");
    assert_eq!(f64::from_le_bytes(s[408..416].try_into().unwrap()), 1.75, "link energy at 408");
    assert_eq!(f64::from_le_bytes(s[416..424].try_into().unwrap()), -2.0, "link wave at 416");
    assert_eq!(resealed(&s), sent, "tag at 464");
}

#[test]
fn every_refusal_is_named() {
    let k = key();
    let good = encoded_master(&master());
    assert_eq!(MasterSample::decode(&good, &k), Ok(master()));

    let err = |b: &[u8]| MasterSample::decode(b, &k).unwrap_err();
    assert_eq!(err(&good[..MASTER_LEN - 1]), DecodeError::BadLength { got: 271, want: 272 }, "truncated");
    assert_eq!(err(&good[..10]), DecodeError::BadLength { got: 10, want: 32 }, "shorter than a header");
    let mut long = [0u8; MASTER_LEN + 1];
    long[..MASTER_LEN].copy_from_slice(&good);
    assert_eq!(err(&long), DecodeError::BadLength { got: 273, want: 272 }, "oversized");

    let mut b = good;
    b[0] = b'X';
    assert_eq!(err(&b), DecodeError::BadMagic);
    let mut b = good;
    b[4] = 1;
    assert_eq!(err(&b), DecodeError::UnsupportedVersion(1), "a version-1 client");
    let mut b = good;
    b[6] = 9;
    assert_eq!(err(&b), DecodeError::UnknownKind(9));

    let mut b = good;
    b[256..].fill(0);
    assert_eq!(err(&b), DecodeError::BadTag, "unauthenticated");
    let mut b = good;
    b[50] ^= 0x01;
    assert_eq!(err(&b), DecodeError::BadTag, "forged body");
    assert_eq!(
        MasterSample::decode(&good, &SessionKey::new(&[1; KEY_LEN])).unwrap_err(),
        DecodeError::BadTag,
        "other key"
    );

    // Behind a valid tag: the field checks.
    let mut b = clear(&good);
    b[40..48].copy_from_slice(&f64::NAN.to_le_bytes());
    resign(&mut b);
    assert_eq!(err(&b), DecodeError::NonFinite { field: "position", index: 0 });
    let mut b = clear(&good);
    b[144..152].copy_from_slice(&f64::INFINITY.to_le_bytes());
    resign(&mut b);
    assert_eq!(err(&b), DecodeError::NonFinite { field: "wrench", index: 1 });
    let mut b = clear(&good);
    b[88..96].copy_from_slice(&1e5f64.to_le_bytes());
    resign(&mut b);
    assert!(matches!(err(&b), DecodeError::OutOfRange { field: "velocity", index: 0, .. }));
    let mut b = clear(&good);
    b[56..64].copy_from_slice(&1.0f64.to_le_bytes());
    resign(&mut b);
    assert_eq!(err(&b), DecodeError::UnusedNotZero { field: "position", index: 2 });
    let mut b = clear(&good);
    b[32] = 7;
    resign(&mut b);
    assert_eq!(err(&b), DecodeError::BadDimension(7));
    let mut b = clear(&good);
    b[7] = 0x81;
    resign(&mut b);
    assert_eq!(err(&b), DecodeError::UnknownFlags(0x81));
    let mut b = clear(&good);
    b[7] = 0x04;
    resign(&mut b);
    assert_eq!(err(&b), DecodeError::UnknownFlags(0x04), "flags: bit 0 measured, bit 1 no force, no other");
    let mut b = clear(&good);
    b[35] = 1;
    resign(&mut b);
    assert_eq!(err(&b), DecodeError::ReservedNotZero);
    let mut b = clear(&good);
    b[192..200].copy_from_slice(&(MAX_HOLD_NS + 1).to_le_bytes());
    resign(&mut b);
    assert!(matches!(err(&b), DecodeError::OutOfRange { field: "hold_ns", .. }), "a hold over 10 s");
    let mut b = clear(&good);
    b[184..192].fill(0);
    resign(&mut b);
    assert!(matches!(err(&b), DecodeError::OutOfRange { field: "hold_ns", .. }), "a hold without an echo");
    let mut b = clear(&good);
    b[200..208].copy_from_slice(&(-1.0f64).to_le_bytes());
    resign(&mut b);
    assert!(
        matches!(err(&b), DecodeError::OutOfRange { field: "link_energy", .. }),
        "energy that left, reported as in"
    );
    let mut b = clear(&good);
    b[200..208].copy_from_slice(&f64::NAN.to_le_bytes());
    resign(&mut b);
    assert_eq!(err(&b), DecodeError::NonFinite { field: "link_energy", index: 0 });
    let mut b = clear(&good);
    b[208..216].copy_from_slice(&2e5f64.to_le_bytes());
    resign(&mut b);
    assert!(matches!(err(&b), DecodeError::OutOfRange { field: "link_wave", index: 0, .. }));
    let mut b = clear(&good);
    b[224..232].copy_from_slice(&1.0f64.to_le_bytes());
    resign(&mut b);
    assert_eq!(err(&b), DecodeError::UnusedNotZero { field: "link_wave", index: 2 });

    let mut s = [0u8; SERVER_LEN];
    server().encode(&k, &mut s);
    assert_eq!(MasterSample::decode(&s, &k).unwrap_err(), DecodeError::WrongKind { got: 2, want: 1 });
    assert_eq!(ServerSample::decode(&s, &k), Ok(server()));
    let mut bad_state = clear(&s);
    bad_state[57] |= 0x80;
    resign(&mut bad_state);
    assert_eq!(ServerSample::decode(&bad_state, &k).unwrap_err(), DecodeError::ReservedNotZero, "state bit 7");
    let mut bad_wait = clear(&s);
    bad_wait[58..62].copy_from_slice(&(-1i32).to_le_bytes());
    resign(&mut bad_wait);
    assert!(matches!(
        ServerSample::decode(&bad_wait, &k).unwrap_err(),
        DecodeError::OutOfRange { field: "wait_ns", .. }
    ));
    let mut bad_reserved = clear(&s);
    bad_reserved[63] = 1;
    resign(&mut bad_reserved);
    assert_eq!(ServerSample::decode(&bad_reserved, &k).unwrap_err(), DecodeError::ReservedNotZero, "byte 63");
}

#[test]
fn replayed_datagrams_are_refused_after_authentication() {
    let k = key();
    let mut window = ReplayWindow::new();
    let mut accept = |b: &[u8]| MasterSample::decode(b, &k).and_then(|m| window.accept(m.seq).map(|_| m.seq));
    let mut m = master();
    let first = encoded_master(&m);
    m.seq = 10;
    let second = encoded_master(&m);
    assert_eq!(accept(&first), Ok(9));
    assert_eq!(accept(&second), Ok(10));
    assert_eq!(accept(&first), Err(DecodeError::Replayed(9)));
    assert_eq!(accept(&second), Err(DecodeError::Replayed(10)));
}

#[test]
fn every_reason_has_a_distinct_name() {
    let all = [
        DecodeError::BadLength { got: 0, want: 0 },
        DecodeError::BadMagic,
        DecodeError::UnsupportedVersion(0),
        DecodeError::UnknownKind(0),
        DecodeError::WrongKind { got: 0, want: 0 },
        DecodeError::UnknownFlags(0),
        DecodeError::ReservedNotZero,
        DecodeError::BadDimension(0),
        DecodeError::NonFinite { field: "", index: 0 },
        DecodeError::OutOfRange { field: "", index: 0, limit: 0.0 },
        DecodeError::UnusedNotZero { field: "", index: 0 },
        DecodeError::BadTag,
        DecodeError::Replayed(0),
        DecodeError::Stale { seq: 0, newest: 0 },
    ];
    let names: std::collections::HashSet<_> = all.iter().map(|e| e.reason()).collect();
    assert_eq!(names.len(), all.len());
}

fn vec6(dim: usize, lim: f64) -> impl Strategy<Value = [f64; 6]> {
    proptest::array::uniform6(-lim..lim).prop_map(move |mut a| {
        a.iter_mut().skip(dim).for_each(|x| *x = 0.0);
        a
    })
}

fn arb_master() -> impl Strategy<Value = MasterSample> {
    (1usize..=6).prop_flat_map(|dim| {
        (
            any::<u64>(),
            any::<u64>(),
            any::<u64>(),
            vec6(dim, 100.0),
            vec6(dim, 1000.0),
            vec6(dim, 1e4),
            any::<[bool; 4]>(),
            (1u64.., 0..=MAX_HOLD_NS),
            (0.0..=1e9f64, vec6(dim, MAX_WAVE)),
        )
            .prop_map(move |(session, seq, t, position, velocity, wrench, b, (echo, hold), (energy, wave))| {
                MasterSample {
                    session,
                    seq,
                    send_time_ns: t,
                    dim: dim as u8,
                    position,
                    velocity,
                    wrench,
                    wrench_measured: b[0],
                    force_not_rendered: b[3],
                    clutch: b[1],
                    deadman: b[2],
                    echo_server_send_ns: echo,
                    hold_ns: hold,
                    link: LinkReport { energy, wave },
                }
            })
    })
}

proptest! {
    #[test]
    fn master_round_trips(m in arb_master()) {
        prop_assert_eq!(MasterSample::decode(&encoded_master(&m), &key()), Ok(m));
    }

    #[test]
    fn server_round_trips(dim in 2usize..=6, f in vec6(6, 1e4), p in -1e9..1e9f64, state in 0u8..16, seq in any::<u64>(), e in 0.0..=1e9f64, wave in vec6(6, MAX_WAVE), wait in 0..=i32::MAX) {
        let mut s = server();
        s.wait_ns = wait;
        s.dim = dim as u8;
        s.seq = seq;
        s.force = f;
        s.force.iter_mut().skip(dim).for_each(|x| *x = 0.0);
        s.passivity = p;
        s.state = SessionState::from_bits(state);
        s.link = LinkReport { energy: e, wave };
        s.link.wave.iter_mut().skip(dim).for_each(|x| *x = 0.0);
        let mut buf = [0u8; SERVER_LEN];
        s.encode(&key(), &mut buf);
        prop_assert_eq!(ServerSample::decode(&buf, &key()), Ok(s));
    }

    /// Any byte string decodes or is refused — never a panic — as either message kind.
    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..500)) {
        let _ = MasterSample::decode(&bytes, &key());
        let _ = ServerSample::decode(&bytes, &key());
        let _ = peek(&bytes);
    }

    /// Correctly framed, correctly signed datagrams with random bodies: still never a panic,
    /// and whatever decodes re-encodes to the same bytes.
    #[test]
    fn signed_random_bodies_never_panic(body in proptest::collection::vec(any::<u8>(), MASTER_LEN - HEADER_LEN - TAG_LEN)) {
        let mut buf = encoded_master(&master());
        buf[HEADER_LEN..MASTER_LEN - TAG_LEN].copy_from_slice(&body);
        resign(&mut buf);
        if let Ok(m) = MasterSample::decode(&buf, &key()) {
            prop_assert_eq!(encoded_master(&m), buf);
        }
    }
}

fn task() -> TaskSample {
    let mut q = [0.0; MAX_JOINTS];
    q[..3].copy_from_slice(&[1.7, 0.8, -0.5]);
    TaskSample {
        session: 0x55,
        seq: 4,
        send_time_ns: 99,
        tick: 1234,
        joints: 3,
        state: TaskState { running: true, completed: false, finished: false },
        q,
        qd: [0.0; MAX_JOINTS],
        q_d: q,
        tau: [0.0; MAX_JOINTS],
        metrics: [0.9, 4.2, 0.36, -0.88, 0.36, -0.88, -0.16, 0.0],
    }
}

/// Task samples round-trip and refuse, by name, a bad joint count, unused joints that are not
/// zero, non-finite metrics and a forged tag.
#[test]
fn task_samples_round_trip_and_are_validated() {
    let k = key();
    let mut b = [0u8; TASK_LEN];
    task().encode(&k, &mut b);
    assert_eq!(TaskSample::decode(&b, &k), Ok(task()));
    let sent = b;
    let b = clear(&sent);
    assert_eq!(b[6], 3, "kind 3");
    assert_eq!(u64::from_le_bytes(b[32..40].try_into().unwrap()), 1234, "tick at 32");
    assert_eq!((b[40], b[41]), (3, 0b001), "joints at 40, state at 41");
    assert_eq!(f64::from_le_bytes(b[48..56].try_into().unwrap()), 1.7, "q at 48");
    assert_eq!(f64::from_le_bytes(b[336..344].try_into().unwrap()), 0.9, "metrics at 336");
    assert_eq!(resealed(&b), sent, "tag at 400");
    let err = |b: &[u8]| TaskSample::decode(b, &k).unwrap_err();
    let mut x = b;
    x[40] = 10;
    resign(&mut x);
    assert_eq!(err(&x), DecodeError::BadDimension(10));
    let mut x = b;
    x[48 + 3 * 8..48 + 4 * 8].copy_from_slice(&1.0f64.to_le_bytes());
    resign(&mut x);
    assert_eq!(err(&x), DecodeError::UnusedNotZero { field: "q", index: 3 });
    let mut x = b;
    x[336..344].copy_from_slice(&f64::NAN.to_le_bytes());
    resign(&mut x);
    assert_eq!(err(&x), DecodeError::NonFinite { field: "metrics", index: 0 });
    let mut x = b;
    x[100] ^= 1;
    assert_eq!(err(&x), DecodeError::BadTag);
    assert_eq!(MasterSample::decode(&b, &k).unwrap_err(), DecodeError::WrongKind { got: 3, want: 1 });
}
