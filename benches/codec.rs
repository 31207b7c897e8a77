//! Cost of protecting one datagram: sealing and opening a master sample (272 bytes) and a
//! server sample (480 bytes) with AES-256-GCM — encode and decode whole, as the client
//! and the server run them — beside, in the same run, the HMAC-SHA-256 tag over the same bytes
//! that protocol version 3 used (authentication without encryption). A round trip is one
//! master sample sealed and opened and one server sample sealed and opened. Figures and the
//! command are in BENCHMARKS.md.

use criterion::{criterion_group, criterion_main, Criterion};
use hmac::{Hmac, KeyInit, Mac};
use sha2::Sha256;
use std::hint::black_box;
use teleop_benches::{master_sample, server_sample};
use teleop_protocol::{MasterSample, ServerSample, SessionKey, MASTER_LEN, SERVER_LEN};

fn datagrams(c: &mut Criterion) {
    let key = SessionKey::new(&[0x42; 32]);
    let mac = <Hmac<Sha256> as KeyInit>::new_from_slice(&[0x42; 32]).unwrap();
    let mut g = c.benchmark_group("datagram");
    let (m, s) = (master_sample(), server_sample());
    let (mut mb, mut sb) = ([0u8; MASTER_LEN], [0u8; SERVER_LEN]);
    m.encode(&key, &mut mb);
    s.encode(&key, &mut sb);
    g.bench_function("master_encode_aead", |b| b.iter(|| black_box(&m).encode(&key, black_box(&mut mb))));
    g.bench_function("master_decode_aead", |b| b.iter(|| MasterSample::decode(black_box(&mb), &key).unwrap()));
    g.bench_function("server_encode_aead", |b| b.iter(|| black_box(&s).encode(&key, black_box(&mut sb))));
    g.bench_function("server_decode_aead", |b| b.iter(|| ServerSample::decode(black_box(&sb), &key).unwrap()));
    // The baseline: version 3's tag alone over the same bytes (no encryption, no field checks).
    let tag = |bytes: &[u8]| {
        let mut h = mac.clone();
        h.update(bytes);
        h.finalize().into_bytes()
    };
    g.bench_function("master_hmac_tag_v3", |b| b.iter(|| black_box(tag(black_box(&mb[..MASTER_LEN - 16])))));
    g.bench_function("server_hmac_tag_v3", |b| b.iter(|| black_box(tag(black_box(&sb[..SERVER_LEN - 16])))));
    g.finish();
}

criterion_group!(benches, datagrams);
criterion_main!(benches);
