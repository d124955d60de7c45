//! EVT3 decode, and decode + 5 ms Pos windows (+ Sobel frames at the model's 256x256 input, as the
//! node makes them), in events per second on one core, on the
//! real Prophesee EVK4 recording (fetched by tests/setup.sh) and on a dense synthetic stream; the
//! `evt3` crate decodes the same bytes in the same run for comparison.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use evox::codec::raw::RawFile;
use evox::codec::{Event, EventVec, Evt3Decoder, Evt3Encoder};
use evox::frame::{FrameMode, FrameRenderer, Representation, WindowAccumulator};
use std::hint::black_box;
use std::path::PathBuf;

const WINDOW_NS: u64 = 5_000_000;

struct Stream {
    name: &'static str,
    width: u32,
    height: u32,
    bytes: Vec<u8>,
    events: u64,
}

/// 1280x720, 20 ms at ~1 Gev/s: each microsecond one row, ~80% of its pixels, like a bright edge
/// sweeping the IMX636 at its peak rate. The encoder packs it into VECT_12 words as sensors do.
fn dense() -> Stream {
    let (w, h) = (1280u16, 720u16);
    let mut rng = 0x9E37_79B9_7F4A_7C15u64;
    let mut events = Vec::new();
    for t_us in 0..20_000u64 {
        let y = ((t_us * 7) % u64::from(h)) as u16;
        for x in 0..w {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            if rng % 10 < 8 {
                events.push(Event { t: t_us * 1000, x, y, p: (t_us / 50) % 2 == 0 });
            }
        }
    }
    let mut bytes = Vec::new();
    Evt3Encoder::new().encode(&events, &mut bytes);
    Stream { name: "dense-synthetic", width: w.into(), height: h.into(), bytes, events: events.len() as u64 }
}

fn real() -> Option<Stream> {
    let path = std::env::var_os("EVOX_TESTDATA").map(PathBuf::from).unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../target/testdata/evt3.raw")));
    let raw = RawFile::open(&path, None).ok()?;
    let bytes = raw.data()[..raw.data().len() & !1].to_vec();
    let (evs, _) = evox::codec::evt3::decode_all(&bytes, raw.width, raw.height);
    Some(Stream { name: "evk4-real", width: raw.width, height: raw.height, bytes, events: evs.len() as u64 })
}

fn streams() -> Vec<Stream> {
    let mut v = vec![dense()];
    match real() {
        Some(r) => v.insert(0, r),
        None => eprintln!("target/testdata/evt3.raw missing (run tests/setup.sh): benchmarking the synthetic stream only"),
    }
    for s in &v {
        eprintln!("{}: {}x{}, {} events, {} bytes ({:.2} bytes/event)", s.name, s.width, s.height, s.events, s.bytes.len(), s.bytes.len() as f64 / s.events as f64);
    }
    v
}

fn bench(c: &mut Criterion) {
    let streams = streams();
    let mut g = c.benchmark_group("evt3_decode");
    g.sample_size(10);
    for s in &streams {
        g.throughput(Throughput::Elements(s.events));
        let mut sink = EventVec::new();
        g.bench_with_input(BenchmarkId::new("evox", s.name), s, |b, s| {
            b.iter(|| {
                sink.events.clear();
                let mut d = Evt3Decoder::new(s.width, s.height);
                d.decode(&s.bytes, &mut sink).unwrap();
                black_box(sink.events.len())
            })
        });
        let (mut cd, mut trig) = (Vec::new(), Vec::new());
        g.bench_with_input(BenchmarkId::new("evt3-crate", s.name), s, |b, s| {
            b.iter(|| {
                cd.clear();
                trig.clear();
                let mut d = evt3::Evt3Decoder::new();
                d.decode_bytes(&s.bytes, &mut cd, &mut trig).unwrap();
                black_box(cd.len())
            })
        });
    }
    g.finish();

    let mut g = c.benchmark_group("decode_pos_windows");
    g.sample_size(10);
    for s in &streams {
        g.throughput(Throughput::Elements(s.events));
        g.bench_with_input(BenchmarkId::new("accumulate", s.name), s, |b, s| {
            b.iter(|| {
                let mut d = Evt3Decoder::new(s.width, s.height);
                let mut acc = WindowAccumulator::new(s.width, s.height, WINDOW_NS);
                for chunk in s.bytes.chunks(1 << 16) {
                    d.decode(chunk, &mut acc).unwrap();
                    acc.out.clear();
                }
                acc.finish();
                black_box(acc.out.len())
            })
        });
        g.bench_with_input(BenchmarkId::new("accumulate+sobel", s.name), s, |b, s| {
            b.iter(|| {
                let mut d = Evt3Decoder::new(s.width, s.height);
                let mut acc = WindowAccumulator::new(s.width, s.height, WINDOW_NS);
                let mut r = FrameRenderer::new(FrameMode::Pos, Representation::Sobel, Some((256, 256)));
                let mut n = 0.0f32;
                for chunk in s.bytes.chunks(1 << 16) {
                    d.decode(chunk, &mut acc).unwrap();
                    for w in acc.out.drain(..) {
                        n += r.render(&w).data[0];
                    }
                }
                acc.finish();
                black_box(n)
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
