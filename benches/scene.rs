//! What a live view costs per session: one frame of Foxglove live (the scene, its frames and
//! the tick for plots, each serialized to JSON as `serve/foxglove.rs` sends them) and the scene
//! and frames a recording carries at `record.scene_hz`, beside, in the same run, what the
//! recorder does with every tick (its CDR encoding). The view sends 30 frames a second per
//! session; the figures, a servo tick's cost (`--bench laws`) and the arithmetic for 64 sessions
//! are in BENCHMARKS.md.

use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use teleop_core::sim::scenario::builtin;
use teleop_core::sim::{Scenario, Tick};
use teleop_server::scene::{LiveTick, Scene};

fn scenario() -> Scenario {
    Scenario::from_toml(builtin("umif-assist").unwrap()).unwrap()
}

/// A tick from the middle of a headless run: forces and errors as a session has them.
fn a_tick(sc: &Scenario) -> Tick {
    let mut short = sc.clone();
    short.run.duration = 2.0;
    let mut last = Tick::default();
    teleop_core::sim::run(&short, |t| last = *t, |_| {});
    last
}

fn live(c: &mut Criterion) {
    let sc = scenario();
    let tick = a_tick(&sc);
    let scene = Scene::new(&sc);
    let mut buf = Vec::with_capacity(16 << 10);
    let log_ns = 1_766_282_400_000_000_000;
    let mut g = c.benchmark_group("live_view");
    g.bench_function("frame_json", |b| {
        b.iter(|| {
            scene.encode(black_box(&tick), log_ns, &mut buf);
            let scene_len = buf.len();
            scene.encode_frames(log_ns, &mut buf);
            buf.clear();
            serde_json::to_writer(&mut buf, &LiveTick::of(black_box(&tick), log_ns)).unwrap();
            black_box(scene_len + buf.len())
        })
    });
    // What the recorder writes at record.scene_hz: the scene and its frames, no plot tick.
    g.bench_function("recorded_scene_json", |b| {
        b.iter(|| {
            scene.encode(black_box(&tick), log_ns, &mut buf);
            let scene_len = buf.len();
            scene.encode_frames(log_ns, &mut buf);
            black_box(scene_len + buf.len())
        })
    });
    scene.encode(&tick, log_ns, &mut buf);
    println!("scene JSON: {} bytes a frame", buf.len());
    // The baseline: the recorder's encoding of every tick.
    g.bench_function("recorder_tick_cdr", |b| {
        b.iter(|| {
            teleop_server::record::msg::encode(black_box(&tick), &mut buf);
            black_box(buf.len())
        })
    });
    g.finish();
}

criterion_group!(benches, live);
criterion_main!(benches);
