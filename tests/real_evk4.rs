//! The real Prophesee EVK4 recording (1280x720, 10.77 s, 1,218,618 events) against independent
//! peers: faery's own EVT3 decoder, and numpy + OpenCV (BORDER_REPLICATE) for the frames.

use crate::common::*;
use evox::codec::raw::RawFile;
use ndarray::{Array2, ArrayD};
use std::sync::OnceLock;

/// faery's decode of the file, (N, 4) int64 [t_us, x, y, p], written once per test run.
pub fn faery_events() -> &'static (tempfile::TempDir, std::path::PathBuf) {
    static E: OnceLock<(tempfile::TempDir, std::path::PathBuf)> = OnceLock::new();
    E.get_or_init(|| {
        let dir = tmp();
        let npy = dir.path().join("faery.npy");
        py("faery_decode.py", &[&evk4_raw(), &npy]);
        (dir, npy)
    })
}

/// The recording converted to MCAP by `evox convert`, once per test run.
fn converted() -> &'static (tempfile::TempDir, std::path::PathBuf) {
    static M: OnceLock<(tempfile::TempDir, std::path::PathBuf)> = OnceLock::new();
    M.get_or_init(|| {
        let dir = tmp();
        let mcap = dir.path().join("evk4.mcap");
        let o = evox(&[&"convert", &evk4_raw(), &mcap]);
        assert!(o.status.success(), "{}", stderr(&o));
        (dir, mcap)
    })
}

#[test]
fn decoder_matches_faery_event_for_event() {
    let raw = RawFile::open(&evk4_raw(), None).unwrap();
    assert_eq!((raw.width, raw.height), (1280, 720));
    let (ours, stats) = evox::codec::evt3::decode_all(raw.data(), raw.width, raw.height);
    let theirs: Array2<i64> = ndarray_npy::read_npy(&faery_events().1).unwrap();
    assert_eq!(theirs.nrows(), 1_218_618);
    assert_eq!(ours.len(), theirs.nrows());
    for (i, (e, r)) in ours.iter().zip(theirs.rows()).enumerate() {
        let got = [(e.t / 1000) as i64, i64::from(e.x), i64::from(e.y), i64::from(e.p)];
        assert_eq!(got.as_slice(), r.as_slice().unwrap(), "event {i}");
        assert_eq!(e.t % 1000, 0);
    }
    assert_eq!((stats.out_of_range, stats.before_time_sync, stats.time_backwards), (0, 0, 0));
    // The file crosses the 24-bit microsecond wrap (16.78 s): times must keep increasing across it.
    assert!(ours.last().unwrap().t > 16_777_216_000);
}

/// Every decode path this CPU has gives the same events, counts and 5 ms windows on the real file,
/// whole and cut into packets at word boundaries (even byte counts, some mid-block).
#[test]
fn every_decode_path_gives_the_same_windows_on_the_real_file() {
    use evox::codec::evt3::{DecodePath, Evt3Decoder};
    use evox::frame::WindowAccumulator;
    let raw = RawFile::open(&evk4_raw(), None).unwrap();
    let bytes = &raw.data()[..raw.data().len() & !1];
    let paths = DecodePath::available();
    eprintln!("decode paths on this CPU: {paths:?}");
    let mut reference = None;
    for &path in &paths {
        for packet in [bytes.len(), 1_000_000, 4_098, 34] {
            let mut d = Evt3Decoder::with_path(raw.width, raw.height, path);
            let mut acc = WindowAccumulator::new(raw.width, raw.height, 5_000_000);
            let mut windows = Vec::new();
            for chunk in bytes.chunks(packet) {
                d.decode(chunk, &mut acc).unwrap();
                windows.append(&mut acc.out);
            }
            acc.finish();
            windows.append(&mut acc.out);
            let got = (windows, d.stats, acc.late_events);
            match &reference {
                None => reference = Some(got),
                Some(r) => assert!(r == &got, "{path:?} in packets of {packet} bytes differs from {:?} whole", paths[0]),
            }
        }
    }
    let (windows, stats, _) = reference.unwrap();
    assert_eq!(stats.events, 1_218_618);
    assert_eq!(windows.iter().map(|w| w.events).sum::<u64>(), 1_218_618);
    assert!(windows.len() > 2_000, "{} windows", windows.len());
}

#[test]
fn decoder_state_survives_the_converted_packets() {
    let (_, mcap) = converted();
    let info = evox::commands::info(evox::cli::InfoArgs { input: mcap.clone() }).unwrap();
    let t = &info.topics["/event_camera/events"];
    assert_eq!(t.schema, "event_camera_msgs/msg/EventPacket");
    assert_eq!(t.events, 1_218_618);
    assert_eq!(t.sensor, Some((1280, 720)));
    let (a, b) = t.event_span_ns.unwrap();
    assert!((b - a) as f64 * 1e-9 > 10.7);
    // Packets of at most 1 ms of sensor time: ~10,770 of them.
    assert!(t.messages > 10_000 && t.messages < 11_000, "{}", t.messages);
    // Event for event, across every packet boundary: the recording's events are the RAW file's
    // decoded whole (a decoder that lost its time base at a boundary would shift what follows).
    let raw = RawFile::open(&evk4_raw(), None).unwrap();
    let (whole, _) = evox::codec::evt3::decode_all(raw.data(), raw.width, raw.height);
    let packets = evox::recording::read_events(mcap, None, None).unwrap().events;
    assert_eq!(packets.len(), whole.len());
    if let Some(k) = packets.iter().zip(&whole).position(|(a, b)| a != b) {
        panic!("event {k} differs: {:?} in packets, {:?} whole", packets[k], whole[k]);
    }
}

#[test]
fn converted_mcap_reads_with_python_mcap_ros2() {
    let (_, mcap) = converted();
    let out = py("read_mcap.py", &[mcap]);
    assert!(out.contains("\"/event_camera/events\""), "{out}");
    assert!(out.contains("event_camera_msgs/msg/EventPacket"), "{out}");
    assert!(out.contains("\"encoding\": \"evt3\""), "{out}");
    assert_eq!(json_number(&out, "width"), Some(1280.0));
}

/// Frames of scan 1 in one mode: evox (`evox frames`) vs numpy + OpenCV.
fn frames_match(mode: &str, plain: bool) {
    let (_, mcap) = converted();
    let dir = tmp();
    let ours = dir.path().join("ours.npy");
    let theirs = dir.path().join("ref.npy");
    let mut args: Vec<&dyn AsRef<std::ffi::OsStr>> = vec![&"frames", mcap, &"--mode", &mode, &"--scan", &"1", &"--out", &ours];
    if plain {
        args.push(&"--plain");
    }
    let o = evox(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let mut args: Vec<&dyn AsRef<std::ffi::OsStr>> =
        vec![&faery_events().1, &theirs, &"--mode", &mode, &"--scan", &"1", &"--width", &"1280", &"--height", &"720"];
    if plain {
        args.push(&"--plain");
    }
    py("ref_frames.py", &args);
    let a: ArrayD<f32> = ndarray_npy::read_npy(&ours).unwrap();
    let b: ArrayD<f32> = ndarray_npy::read_npy(&theirs).unwrap();
    assert_eq!(a.shape(), b.shape(), "{mode}");
    let want_shape: &[usize] = if mode == "sep" { &[100, 2, 720, 1280] } else { &[100, 720, 1280] };
    assert_eq!(a.shape(), want_shape);
    let max_diff = a.iter().zip(b.iter()).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
    assert!(max_diff < 1e-5, "{mode} plain={plain}: max |evox - reference| = {max_diff}");
    let nonzero = a.iter().filter(|v| **v != 0.0).count();
    assert!(nonzero > 10_000, "{mode}: only {nonzero} non-zero values");
}

#[test]
fn sobel_pos_frames_match_opencv() {
    frames_match("pos", false);
}
#[test]
fn sobel_neg_frames_match_opencv() {
    frames_match("neg", false);
}
#[test]
fn sobel_last_frames_match_opencv() {
    frames_match("last", false);
}
#[test]
fn sobel_any_frames_match_opencv() {
    frames_match("any", false);
}
#[test]
fn sobel_sep_frames_match_opencv() {
    frames_match("sep", false);
}
#[test]
fn plain_last_and_sep_frames_match_numpy() {
    frames_match("last", true);
    frames_match("sep", true);
}

/// Dense windows at the shipped model's input size (64x64) equal the whole sensor's Sobel frame
/// area-resized, exactly: the renderer computes magnitudes only where the crop reads and the rest
/// of the sensor only for the normalisation's range. The real file's busiest windows and a
/// synthetic one with 80% of the 1280x720 pixels touched, through the centre crop and a crop past
/// the sensor's edge, in a binary mode, the signed one and the two-channel one.
#[test]
fn dense_frames_equal_the_whole_sensor_sobel_then_the_resize() {
    use evox::codec::{EventSink, evt3::Evt3Decoder};
    use evox::frame::{AreaResizer, FrameMode, FrameRenderer, Representation, WindowAccumulator, sobel};
    use evox::payload::{CropBox, EventWindow, WindowState};
    let raw = RawFile::open(&evk4_raw(), None).unwrap();
    let (w, h) = (raw.width as usize, raw.height as usize);
    let mut acc = WindowAccumulator::new(raw.width, raw.height, 5_000_000);
    Evt3Decoder::new(raw.width, raw.height).decode(&raw.data()[..raw.data().len() & !1], &mut acc).unwrap();
    acc.finish();
    let mut windows = std::mem::take(&mut acc.out);
    windows.sort_by_key(|win| std::cmp::Reverse(win.events));
    windows.truncate(4);
    let mut synthetic = WindowAccumulator::new(raw.width, raw.height, 5_000_000);
    let mut seed = 17u64;
    synthetic.time(0);
    for i in 0..w * h {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        if (seed >> 33) % 10 < 8 {
            synthetic.event((i % w) as u16, (i / w) as u16, seed >> 20 & 1 == 1);
        }
    }
    synthetic.finish();
    windows.append(&mut synthetic.out);
    let (ow, oh) = (64, 64);
    let crops = [CropBox { x: 280, y: 0, width: 720, height: 720 }, CropBox { x: 1000, y: 500, width: 400, height: 400 }];
    for win in &windows {
        let dense = EventWindow { state: WindowState::Dense(win.state.to_dense(w * h)), ..win.clone() };
        for mode in [FrameMode::Pos, FrameMode::Last, FrameMode::Sep] {
            let plane = FrameRenderer::new(mode, Representation::Plain, None).render(&dense).data;
            for crop in crops {
                let got = FrameRenderer::new(mode, Representation::Sobel, Some((ow, oh))).render_crop(&dense, crop).data;
                let resizer = AreaResizer::with_crop(w, h, ow, oh, crop);
                let mut want = vec![0.0f32; got.len()];
                for (values, out) in plane.chunks_exact(w * h).zip(want.chunks_exact_mut(ow * oh)) {
                    let values: Vec<i8> = values.iter().map(|&v| v as i8).collect();
                    let mut magnitudes = vec![0.0f32; w * h];
                    sobel::sobel_normalised(&values, w, h, &mut magnitudes);
                    resizer.resize(&magnitudes, out);
                }
                assert!(got == want, "{mode:?} {crop:?}, window of {} events", win.events);
                assert!(crop != crops[0] || got.iter().any(|&v| v > 0.0), "{mode:?}: an empty centre");
            }
        }
    }
    assert!(windows.last().unwrap().events > 700_000);
}
