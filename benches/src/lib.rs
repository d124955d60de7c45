//! What the criterion benches and the example share: the two event streams they measure on, and
//! the shipped model.

/// The benches run on the allocator the `evox` binary installs, so their figures are the node's.
#[global_allocator]
static ALLOCATOR: evox::memory::Jemalloc = evox::memory::Jemalloc;

use evox::codec::raw::RawFile;
use evox::codec::{Event, Evt3Encoder};
use std::path::PathBuf;

pub const WINDOW_NS: u64 = 5_000_000;

/// The shipped model (`models/evox-tiny`) on burn-flex, the node's default.
pub fn shipped_model() -> evox::model::Model {
    let dir = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/..")).join(evox::config::DEFAULT_MODEL);
    evox::model::Model::load(&dir, evox::model::BackendKind::Flex).unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
}

pub struct Stream {
    pub name: &'static str,
    pub width: u32,
    pub height: u32,
    pub bytes: Vec<u8>,
    pub events: u64,
}

/// 1280x720, 20 ms at ~1 Gev/s: each microsecond one row, ~80% of its pixels, like a bright edge
/// sweeping the IMX636 at its peak rate. The encoder packs it into VECT_12 words as sensors do.
pub fn dense() -> Stream {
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

/// The EVK4 recording's sensor size and whole EVT3 words, not yet decoded.
pub fn real_words() -> Option<(u32, u32, Vec<u8>)> {
    let path = std::env::var_os("EVOX_TESTDATA").map(PathBuf::from).unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../target/testdata/evt3.raw")));
    let raw = RawFile::open(&path, None).ok()?;
    Some((raw.width, raw.height, raw.data()[..raw.data().len() & !1].to_vec()))
}

pub fn real() -> Option<Stream> {
    let (width, height, bytes) = real_words()?;
    let (evs, _) = evox::codec::evt3::decode_all(&bytes, width, height);
    Some(Stream { name: "evk4-real", width, height, bytes, events: evs.len() as u64 })
}

/// The real EVK4 recording (when tests/setup.sh fetched it) and the dense synthetic stream.
pub fn streams() -> Vec<Stream> {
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

