//! One pass of one decoder over the real EVK4 recording, for cachegrind's instruction, cache and
//! branch counts (criterion's repeated timing hides them):
//!   valgrind --tool=cachegrind --cache-sim=yes --branch-sim=yes \
//!     target/release/examples/cachegrind {read-only|evox-portable|evox-avx2|evt3-crate|accumulate-portable|accumulate-avx2}
//! The setup only reads the file: subtract the `read-only` run's totals.
//!
//! `reconstruct N [OUT]` runs the shipped model N times on one scan-sized input and prints each
//! pass's wall time: with `perf stat -e cycles:u` its cycles per scan, which the host's noise
//! (steal, the neighbours' bursts) moves less than criterion's wall-clock figure. OUT, if given,
//! receives the probabilities (32^3 little-endian f32), to compare two builds of a kernel.
//!
//! `cdr N` times N round trips of a full VoxelGrid through ROS 2 CDR and the PointCloud2 and
//! MarkerArray the ROS 2 sink makes from it (the parts of the ROS 2 hop that are evox's own).

use evox::codec::evt3::DecodePath;
use evox::codec::{EventVec, Evt3Decoder};
use evox::frame::WindowAccumulator;
use evox_bench::WINDOW_NS;
use std::hint::black_box;

fn main() {
    let what = std::env::args().nth(1).unwrap_or_default();
    if what == "cdr" {
        return cdr(std::env::args().nth(2).map_or(100, |n| n.parse().expect("cdr N: N round trips")));
    }
    if what == "reconstruct" {
        return reconstruct(std::env::args().nth(2).map_or(1, |n| n.parse().expect("reconstruct N: N passes")), std::env::args().nth(3));
    }
    let (width, height, bytes) = evox_bench::real_words().expect("target/testdata/evt3.raw missing: run tests/setup.sh");
    let path = |name: &str| DecodePath::available().into_iter().find(|p| p.name() == name).unwrap_or_else(|| panic!("no {name} path on this CPU"));
    let n = match what.split_once('-') {
        // The baseline: reading the file only.
        Some(("read", "only")) => bytes.len(),
        Some(("evox", p)) => {
            let mut sink = EventVec::new();
            Evt3Decoder::with_path(width, height, path(p)).decode(&bytes, &mut sink).unwrap();
            sink.events.len()
        }
        Some(("evt3", "crate")) => {
            let (mut cd, mut trig) = (Vec::new(), Vec::new());
            evt3::Evt3Decoder::new().decode_bytes(&bytes, &mut cd, &mut trig).unwrap();
            cd.len()
        }
        Some(("accumulate", p)) => {
            let mut d = Evt3Decoder::with_path(width, height, path(p));
            let mut acc = WindowAccumulator::new(width, height, WINDOW_NS);
            let mut windows = 0;
            for chunk in bytes.chunks(1 << 16) {
                d.decode(chunk, &mut acc).unwrap();
                windows += acc.out.len();
                acc.out.clear();
            }
            acc.finish();
            windows + acc.out.len()
        }
        _ => panic!("usage: cachegrind read-only|evox-portable|evox-avx2|evt3-crate|accumulate-portable|accumulate-avx2|reconstruct N [OUT]|cdr N"),
    };
    println!("{what}: {}", black_box(n));
}

/// N passes of models/evox-tiny over one input (a fixed pattern in [0, 1]: the convolutions are
/// dense, so their cost does not depend on the values); prints each pass's milliseconds and the
/// median.
fn reconstruct(passes: usize, out: Option<String>) {
    let model = evox_bench::shipped_model();
    let input: Vec<f32> = (0..model.manifest.model.input.len()).map(|i| (i * 7919 % 1000) as f32 / 1000.0).collect();
    let mut probabilities = Vec::new();
    let mut ms: Vec<f64> = (0..passes.max(1))
        .map(|_| {
            let t = std::time::Instant::now();
            probabilities = black_box(model.probabilities(&input));
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    if let Some(out) = out {
        std::fs::write(&out, probabilities.iter().flat_map(|p| p.to_le_bytes()).collect::<Vec<u8>>()).unwrap_or_else(|e| panic!("{out}: {e}"));
    }
    println!("passes (ms): {}", ms.iter().map(|m| format!("{m:.1}")).collect::<Vec<_>>().join(" "));
    ms.sort_by(f64::total_cmp);
    println!("reconstruct: {} passes, median {:.2} ms, min {:.2} ms", ms.len(), ms[ms.len() / 2], ms[0]);
}

/// N round trips of a full VoxelGrid (32^3 occupancy and probabilities) through ROS 2 CDR, as the
/// ROS 2 sink writes it and a subscriber reads it; prints the median microseconds of each way.
fn cdr(n: usize) {
    use evox::msgs::{VOXELS, VoxelGrid, from_cdr, to_cdr};
    let occupancy = (0..VOXELS).map(|i| (i % 7 == 0) as u8).collect();
    let probability = (0..VOXELS).map(|i| (i % 1000) as f32 / 1000.0).collect();
    let grid = VoxelGrid::cube("evox_grid", 0, (0, 500_000_000), evox::msgs::GRID, 0.36, occupancy, probability, "evox/evox-tiny");
    let (mut write, mut read, mut derived) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..n.max(1) {
        let t = std::time::Instant::now();
        black_box((grid.points(), grid.markers()));
        derived.push(t.elapsed().as_secs_f64() * 1e6);
        let t = std::time::Instant::now();
        let bytes = black_box(to_cdr(&grid));
        write.push(t.elapsed().as_secs_f64() * 1e6);
        let t = std::time::Instant::now();
        let back: VoxelGrid = black_box(from_cdr(&bytes).expect("own CDR reads back"));
        read.push(t.elapsed().as_secs_f64() * 1e6);
        assert_eq!(back.probability.len(), VOXELS);
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    println!(
        "cdr: {} bytes, {} round trips; serialise median {:.1} us, deserialise median {:.1} us; PointCloud2 + MarkerArray median {:.1} us",
        to_cdr(&grid).len(),
        write.len(),
        median(&mut write),
        median(&mut read),
        median(&mut derived)
    );
}
