//! EVT3 decode, and decode + 5 ms Pos windows (+ Sobel frames at the model's 256x256 input, as the
//! node makes them), in events per second on one core, on the
//! real Prophesee EVK4 recording (fetched by tests/setup.sh) and on a dense synthetic stream; the
//! `evt3` crate decodes the same bytes in the same run for comparison. evox runs on each decode path
//! the CPU has (`portable`, `avx2`).

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use evox::codec::evt3::DecodePath;
use evox::codec::{EventVec, Evt3Decoder};
use evox::frame::{FrameMode, FrameRenderer, Representation, WindowAccumulator};
use evox_bench::{WINDOW_NS, streams};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let streams = streams();
    let mut g = c.benchmark_group("evt3_decode");
    g.sample_size(10);
    for s in &streams {
        g.throughput(Throughput::Elements(s.events));
        let mut sink = EventVec::new();
        for path in DecodePath::available() {
            g.bench_with_input(BenchmarkId::new(format!("evox-{}", path.name()), s.name), s, |b, s| {
                b.iter(|| {
                    sink.events.clear();
                    let mut d = Evt3Decoder::with_path(s.width, s.height, path);
                    d.decode(&s.bytes, &mut sink).unwrap();
                    black_box(sink.events.len())
                })
            });
        }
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

    // One accumulator (and renderer) per stream, as in the node, where it lives as long as the
    // stream; each pass is a new stream (`finish` closes it and the next event starts one). The
    // decoders' vectors above are reused the same way, the `evt3` crate's included.
    let mut g = c.benchmark_group("decode_pos_windows");
    g.sample_size(10);
    for s in &streams {
        g.throughput(Throughput::Elements(s.events));
        for path in DecodePath::available() {
            let mut acc = WindowAccumulator::new(s.width, s.height, WINDOW_NS);
            g.bench_with_input(BenchmarkId::new(format!("accumulate-{}", path.name()), s.name), s, |b, s| {
                b.iter(|| {
                    let mut d = Evt3Decoder::with_path(s.width, s.height, path);
                    for chunk in s.bytes.chunks(1 << 16) {
                        d.decode(chunk, &mut acc).unwrap();
                        acc.out.clear();
                    }
                    acc.finish();
                    let n = acc.out.len();
                    acc.out.clear();
                    black_box(n)
                })
            });
        }
        let mut acc = WindowAccumulator::new(s.width, s.height, WINDOW_NS);
        let mut r = FrameRenderer::new(FrameMode::Pos, Representation::Sobel, Some((256, 256)));
        g.bench_with_input(BenchmarkId::new("accumulate+sobel", s.name), s, |b, s| {
            b.iter(|| {
                let mut d = Evt3Decoder::new(s.width, s.height);
                let mut n = 0.0f32;
                for chunk in s.bytes.chunks(1 << 16) {
                    d.decode(chunk, &mut acc).unwrap();
                    for w in acc.out.drain(..) {
                        n += r.render(&w).data[0];
                    }
                }
                acc.finish();
                for w in acc.out.drain(..) {
                    n += r.render(&w).data[0];
                }
                black_box(n)
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
