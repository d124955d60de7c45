//! The stages after decoding, each at the shipped model's input (models/evox-tiny: Sobel Pos,
//! 64x64, 100 frames per scan), so that every stage's budget per item is visible:
//! - one 5 ms window -> Sobel Event Frame at the model's size (Sobel at the sensor's size, then
//!   resized), for a sparse window of the real EVK4 recording and a dense one of the ~1 Gev/s stream;
//! - scan assembly: 100 frames -> one [T, C, H, W] scan;
//! - one reconstruction: the scan through the shipped model (burn-flex);
//! - the simulator's renderer: one 256x256 view of a sphere of 10,000 and of 100,000 faces (the
//!   most a loaded mesh keeps, `sim::mesh::MAX_FACES`), in faces per second: the render time per
//!   face of `evox simulate --mesh`.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use evox::codec::Evt3Decoder;
use evox::frame::{FrameRenderer, WindowAccumulator};
use evox::model::{InputSpec, scan_input};
use evox::payload::{EventFrame, EventWindow};
use evox::scan::{PartialScan, ScanAssembler};
use evox_bench::{Stream, WINDOW_NS, streams};
use std::hint::black_box;

/// The stream's 5 ms windows.
fn windows(s: &Stream) -> Vec<EventWindow> {
    let mut d = Evt3Decoder::new(s.width, s.height);
    let mut acc = WindowAccumulator::new(s.width, s.height, WINDOW_NS);
    d.decode(&s.bytes, &mut acc).unwrap();
    acc.finish();
    std::mem::take(&mut acc.out)
}

/// The frame renderer the node builds for this model's input.
fn renderer(spec: &InputSpec) -> FrameRenderer {
    let f = spec.framing();
    FrameRenderer::new(f.mode, f.representation, f.out_size).with_fit(f.fit, f.scan_frames)
}

fn bench(c: &mut Criterion) {
    let model = evox_bench::shipped_model();
    let spec = model.manifest.model.input.clone();
    let mut frames_for_scan: Vec<EventFrame> = Vec::new();
    let mut g = c.benchmark_group(format!("sobel_frame_{}", spec.size));
    g.sample_size(20);
    g.throughput(Throughput::Elements(1));
    for s in &streams() {
        let mut ws = windows(s);
        // The window with the median event count: a typical one of this stream.
        ws.sort_by_key(|w| w.events);
        let w = &ws[ws.len() / 2];
        eprintln!("{}: median 5 ms window has {} events", s.name, w.events);
        let mut r = renderer(&spec);
        g.bench_with_input(BenchmarkId::new("render", format!("{}-{}ev", s.name, w.events)), w, |b, w| b.iter(|| black_box(r.render(w).data[0])));
        if frames_for_scan.is_empty() {
            // 100 consecutive frames of one stream, numbered as one scan.
            let t = |i: usize| i as u64 * WINDOW_NS;
            frames_for_scan = ws.iter().cycle().take(spec.frames).enumerate().map(|(i, w)| EventFrame { index: i as u64, start_ns: t(i), end_ns: t(i + 1), ..r.render(w) }).collect();
        }
    }
    g.finish();

    let mut g = c.benchmark_group("scan_assembly");
    g.throughput(Throughput::Elements(1));
    g.bench_function("frames -> scan", |b| {
        b.iter(|| {
            let mut a = ScanAssembler::new(spec.frames, WINDOW_NS, PartialScan::Drop);
            let mut out = Vec::new();
            for f in &frames_for_scan {
                a.push(f, &mut out);
            }
            black_box(out.len())
        })
    });
    g.finish();

    let mut a = ScanAssembler::new(spec.frames, WINDOW_NS, PartialScan::Drop);
    let mut scans = Vec::new();
    for f in &frames_for_scan {
        a.push(f, &mut scans);
    }
    let input = scan_input(&scans[0], &spec).unwrap();
    let mut g = c.benchmark_group("reconstruction");
    g.sample_size(10);
    g.throughput(Throughput::Elements(1));
    g.bench_function("one scan, shipped model, flex", |b| b.iter(|| black_box(model.probabilities(&input)[0])));
    g.finish();
}

fn mesh_render(c: &mut Criterion) {
    let mut g = c.benchmark_group("mesh render (one 256x256 view)");
    g.sample_size(10);
    for faces in [10_000, 100_000] {
        let lat = ((faces / 4) as f64).sqrt().round() as u32;
        let mesh = evox::sim::mesh::Indexed::uv_sphere(lat, 2 * lat, 0.4).to_mesh(0.8);
        let n = mesh.parts[0].triangles.len();
        let mut r = evox::sim::render::Renderer::new(256, 256, 40.0);
        let cam = evox::sim::render::Camera::orbit(0.3, 0.4, 2.2);
        let mut img = vec![0.0f32; 256 * 256];
        g.throughput(Throughput::Elements(n as u64));
        g.bench_function(BenchmarkId::new("faces", n), |b| b.iter(|| r.render_into(&mesh, &cam, &mut img, |v| v as f32)));
    }
    g.finish();
}

criterion_group!(benches, bench, mesh_render);
criterion_main!(benches);
