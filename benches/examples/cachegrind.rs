//! One pass of one decoder over the real EVK4 recording, for cachegrind's instruction, cache and
//! branch counts (criterion's repeated timing hides them):
//!   valgrind --tool=cachegrind --cache-sim=yes --branch-sim=yes \
//!     target/release/examples/cachegrind {read-only|evox-portable|evox-avx2|evt3-crate|accumulate-portable|accumulate-avx2}
//! The setup only reads the file: subtract the `read-only` run's totals.

use evox::codec::evt3::DecodePath;
use evox::codec::{EventVec, Evt3Decoder};
use evox::frame::WindowAccumulator;
use evox_bench::WINDOW_NS;
use std::hint::black_box;

fn main() {
    let what = std::env::args().nth(1).unwrap_or_default();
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
        _ => panic!("usage: cachegrind read-only|evox-portable|evox-avx2|evt3-crate|accumulate-portable|accumulate-avx2"),
    };
    println!("{what}: {}", black_box(n));
}
