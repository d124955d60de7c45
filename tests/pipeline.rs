//! The whole node on synthetic streams: scans, encodings, overload policies, outputs, signals.

use crate::common::*;
use evox::codec::Event;
use evox::config::{Config, OverloadPolicy};
use evox::msgs::{DvsEvent, DvsEventArray, EventPacket, Header, ns_to_time};
use evox::pipeline::{self, RunReport};
use evox::recording::sink::EventPacketRecorder;
use evox::publish::{Sink, SinkError};
use evox::recording::McapWriter;
use evox::payload::Scan;
use evox::scan::PartialScan;
use evox::recording::McapSource;
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};

/// A bar sweeping right across a `w` x `h` sensor, ON at its leading edge and OFF at its trailing
/// edge, for `ms` milliseconds starting at sensor time `t0_ns`.
pub fn sweeping_bar(w: u16, h: u16, ms: u64, t0_ns: u64) -> Vec<Event> {
    let mut out = Vec::new();
    for t_us in (0..ms * 1000).step_by(50) {
        let x = ((t_us / 50) % u64::from(w)) as u16;
        for y in (0..h).step_by(3) {
            out.push(Event { t: t0_ns + t_us * 1000, x, y, p: true });
            out.push(Event { t: t0_ns + t_us * 1000 + 10_000, x: (x + w - 8) % w, y, p: false });
        }
    }
    out
}

pub fn write_evt3(path: &Path, events: &[Event], w: u32, h: u32) {
    let mut mw = McapWriter::create(path).unwrap();
    let mut rec = EventPacketRecorder::new(&mut mw, "/event_camera/events", w, h, 1_000_000, "cam").unwrap();
    rec.push(&mut mw, events).unwrap();
    rec.flush(&mut mw).unwrap();
    mw.finish().unwrap();
}

/// Keeps every scan (and counts frames) for inspection.
#[derive(Clone, Default)]
pub struct Collect {
    pub scans: Arc<Mutex<Vec<Scan>>>,
    pub delay: Option<std::time::Duration>,
}

impl Sink for Collect {
    fn scan(&mut self, s: &Scan) -> Result<(), SinkError> {
        if let Some(d) = self.delay {
            std::thread::sleep(d);
        }
        self.scans.lock().unwrap().push(s.clone());
        Ok(())
    }
    fn finish(&mut self) -> Result<(), SinkError> {
        Ok(())
    }
}

pub fn run_file(cfg: &Config, path: &Path, sink: Collect) -> RunReport {
    let src = McapSource::new(vec![path.to_path_buf()], None, 0.0);
    pipeline::run(cfg, Box::new(src), None, sink, &AtomicBool::new(false), &|| {})
}

fn small_cfg() -> Config {
    let mut cfg = Config::default();
    cfg.frame.size = [64, 48];
    cfg
}

#[test]
fn complete_scans_flow_and_the_partial_one_is_dropped_or_padded() {
    let dir = tmp();
    let f = dir.path().join("bar.mcap");
    let events = sweeping_bar(320, 240, 1240, 3_000_000_000);
    write_evt3(&f, &events, 320, 240);
    for partial in [PartialScan::Drop, PartialScan::Pad] {
        let mut cfg = small_cfg();
        cfg.scan.partial = partial;
        let sink = Collect::default();
        let rep = run_file(&cfg, &f, sink.clone());
        let scans = sink.scans.lock().unwrap();
        assert_eq!(rep.windower.decode.events, events.len() as u64);
        // Last event at 1239.96 ms -> windows 0..=247: 2 full scans + 48 frames.
        assert_eq!(rep.frames, 248);
        assert_eq!(rep.leftover.frames, 48);
        match partial {
            PartialScan::Drop => assert_eq!(scans.len(), 2),
            PartialScan::Pad => {
                assert_eq!(scans.len(), 3);
                assert_eq!(scans[2].padded, 52);
            }
        }
        for (i, s) in scans.iter().enumerate() {
            assert_eq!(s.seq, i as u64);
            assert_eq!((s.frames, s.channels, s.height, s.width), (100, 1, 48, 64));
            assert_eq!(s.start_ns, 3_000_000_000 + i as u64 * 500_000_000);
            assert!(s.data.iter().all(|v| (0.0..=1.0).contains(v)));
        }
        // Edges normalised to 1 at sensor size survive the 5x area downscale as clear peaks.
        let peak = scans[0].frame(10).iter().cloned().fold(0.0f32, f32::max);
        assert!(peak > 0.2, "{peak}");
    }
}

#[test]
fn a_restarted_publisher_begins_a_new_scan_and_reproduces_the_first_stream() {
    let dir = tmp();
    let f = dir.path().join("bar.mcap");
    write_evt3(&f, &sweeping_bar(320, 240, 1240, 3_000_000_000), 320, 240);
    // The same stream twice: seq and sensor time start over, as when a driver restarts.
    for (partial, n) in [(PartialScan::Drop, 4), (PartialScan::Pad, 6)] {
        let mut cfg = small_cfg();
        cfg.scan.partial = partial;
        let sink = Collect::default();
        let src = McapSource::new(vec![f.clone(), f.clone()], None, 0.0);
        let rep = pipeline::run(&cfg, Box::new(src), None, sink.clone(), &AtomicBool::new(false), &|| {});
        assert!(rep.clean(), "{rep}");
        assert_eq!((rep.windower.stream_restarts, rep.windower.late_events, rep.windower.lost_packets), (1, 0, 0), "{rep}");
        assert_eq!(rep.leftover.frames, 96, "each stream leaves 48 frames");
        let scans = sink.scans.lock().unwrap();
        assert_eq!(scans.len(), n);
        let h = n / 2;
        for i in 0..h {
            let (a, b) = (&scans[i], &scans[h + i]);
            assert_eq!(b.seq, a.seq + 3, "the new stream starts at the scan after the partial one");
            assert_eq!((b.start_ns, b.padded, b.events), (a.start_ns, a.padded, a.events));
            assert!(a.data == b.data, "scan {i} of the restarted stream differs");
        }
    }
}

#[test]
fn mono_and_dvs_streams_give_the_same_scans_as_evt3() {
    let dir = tmp();
    let events = sweeping_bar(200, 100, 520, 1_000_000_000);
    let evt3 = dir.path().join("evt3.mcap");
    write_evt3(&evt3, &events, 200, 100);
    let mono = dir.path().join("mono.mcap");
    let dvs = dir.path().join("dvs.mcap");
    {
        let mut mw = McapWriter::create(&mono).unwrap();
        let ch = mw.channel::<EventPacket>("/cam/events").unwrap();
        let mut dw = McapWriter::create(&dvs).unwrap();
        let dch = dw.channel::<DvsEventArray>("/dvs/events").unwrap();
        for (seq, chunk) in events.chunk_by(|a, b| a.t / 1_000_000 == b.t / 1_000_000).enumerate() {
            let base = chunk[0].t;
            let mut bytes = Vec::new();
            evox::codec::mono::encode(chunk, base, &mut bytes);
            let p = EventPacket { height: 100, width: 200, seq: seq as u64 + 1, time_base: base, encoding: "mono".into(), events: bytes.into(), ..Default::default() };
            mw.write(ch, base, &p).unwrap();
            let a = DvsEventArray {
                header: Header { stamp: ns_to_time(base), frame_id: "dvs".into() },
                height: 100,
                width: 200,
                events: chunk.iter().map(|e| DvsEvent { x: e.x, y: e.y, ts: ns_to_time(e.t), polarity: e.p }).collect(),
            };
            dw.write(dch, base, &a).unwrap();
        }
        mw.finish().unwrap();
        dw.finish().unwrap();
    }
    let cfg = small_cfg();
    let get = |f: &Path| {
        let sink = Collect::default();
        let rep = run_file(&cfg, f, sink.clone());
        assert_eq!(rep.windower.decode.events, events.len() as u64, "{}", f.display());
        // The three files stamp their packets differently (none, the array's stamp, the packet
        // start), so only the scans' ROS-time stamps may differ.
        sink.scans.lock().unwrap().iter().map(|s| Scan { stamp_ns: 0, ..s.clone() }).collect::<Vec<_>>()
    };
    let a = get(&evt3);
    assert_eq!(a.len(), 1);
    assert_eq!(a, get(&mono));
    assert_eq!(a, get(&dvs));
}

#[test]
fn drop_oldest_counts_what_a_slow_sink_loses_and_block_loses_nothing() {
    let dir = tmp();
    let f = dir.path().join("long.mcap");
    write_evt3(&f, &sweeping_bar(64, 48, 3100, 0), 64, 48);
    let mut cfg = small_cfg();
    cfg.scan.frames = 10;
    cfg.pipeline.capacity = 1;
    cfg.pipeline.overload = OverloadPolicy::DropOldest;
    let slow = Collect { delay: Some(std::time::Duration::from_millis(20)), ..Default::default() };
    let rep = run_file(&cfg, &f, slow.clone());
    let d = rep.edge_drops;
    assert!(d.iter().sum::<u64>() > 0, "{rep}");
    // Nothing vanishes silently: every item was either passed on or counted as dropped.
    assert_eq!(rep.source.packets, 3100);
    assert_eq!(rep.source.packets, rep.windower.packets + d[0], "{rep}");
    assert_eq!(rep.frames, rep.windower.windows - d[1] - d[2], "{rep}");
    cfg.pipeline.overload = OverloadPolicy::Block;
    let rep = run_file(&cfg, &f, Collect { delay: Some(std::time::Duration::from_millis(1)), ..Default::default() });
    assert_eq!(rep.edge_drops, [0; 4]);
    assert_eq!((rep.frames, rep.scans), (620, 62));
}

#[test]
fn a_stop_ends_a_run_stalled_on_a_slow_sink_under_block_within_a_second() {
    let dir = tmp();
    let f = dir.path().join("long.mcap");
    write_evt3(&f, &sweeping_bar(64, 48, 3100, 0), 64, 48);
    let mut cfg = small_cfg();
    cfg.scan.frames = 1;
    cfg.pipeline.overload = OverloadPolicy::Block;
    // 620 scans at 200 ms each would take two minutes; every edge is full within a second.
    let stalled = Collect { delay: Some(std::time::Duration::from_millis(200)), ..Default::default() };
    let stop = AtomicBool::new(false);
    let (rep, (stopped, taken)) = std::thread::scope(|s| {
        let stopper = s.spawn(|| {
            // Once the sink has taken its first scan, every edge behind it fills within a second.
            wait_until(std::time::Duration::from_secs(60), std::time::Duration::from_millis(10), || !stalled.scans.lock().unwrap().is_empty(), || "no scan reached the sink".into());
            std::thread::sleep(std::time::Duration::from_secs(1));
            stop.store(true, std::sync::atomic::Ordering::Relaxed);
            (std::time::Instant::now(), stalled.scans.lock().unwrap().len())
        });
        let src = McapSource::new(vec![f.clone()], None, 0.0);
        let rep = pipeline::run(&cfg, Box::new(src), None, stalled.clone(), &stop, &|| {});
        (rep, stopper.join().unwrap())
    });
    // Without the stop the run would take two minutes; with it, the sink's one item in hand and
    // the stages' exits (a generous bound: a loaded host is slow, not two minutes slow).
    assert!(stopped.elapsed() < std::time::Duration::from_secs(20), "{:?} after the stop\n{rep}", stopped.elapsed());
    assert!(rep.dropped_on_stop > 0 && rep.source.packets < 3100, "{rep}");
    assert!(format!("{rep}").contains("dropped on stop"), "{rep}");
    let after = stalled.scans.lock().unwrap().len() - taken;
    assert!(after <= 1, "the sink took {after} scans after the stop, more than the one in its hands");
}

#[test]
fn run_writes_frames_that_python_mcap_ros2_decodes() {
    let dir = tmp();
    let input = dir.path().join("in.mcap");
    let output = dir.path().join("out.mcap");
    write_evt3(&input, &sweeping_bar(320, 240, 600, 0), 320, 240);
    let o = evox(&[&"run", &"--input", &input, &"--output", &output, &"--frames", &"--mode", &"sep", &"--no-model"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(err.contains("scans             1"), "{err}");
    let out = py("read_mcap.py", &[&output]);
    assert!(out.contains("\"/evox/frames\": {\"schema\": \"sensor_msgs/msg/Image\", \"count\": 120}"), "{out}");
    assert!(out.contains("\"encoding\": \"32FC2\""), "{out}");
    assert_eq!(json_number(&out, "width"), Some(256.0));
    assert_eq!(json_number(&out, "step"), Some(256.0 * 8.0));
}

#[test]
fn sigint_stops_cleanly_with_final_counters() {
    let dir = tmp();
    let input = dir.path().join("in.mcap");
    write_evt3(&input, &sweeping_bar(64, 48, 5000, 0), 64, 48);
    let node = crate::transport::spawn_evox(&[&"run", &"--rate", &"1.0", &"--input", &input]);
    // Signalled once the first scan (100 of the 1000 windows) is out, however long start-up took.
    let log = || std::fs::read_to_string(node.err.path()).unwrap_or_default();
    wait_until(std::time::Duration::from_secs(60), std::time::Duration::from_millis(20), || log().contains("scan 0:"), || format!("no scan 0: {}", log()));
    let st = std::process::Command::new("kill").args(["-INT", &node.child.id().to_string()]).status().unwrap();
    assert!(st.success());
    let (ok, _, err) = crate::transport::finish(node, std::time::Duration::from_secs(60));
    assert!(ok, "did not stop cleanly: {err}");
    assert!(err.contains("evox run:") && err.contains("frames"), "{err}");
    // Stopped early: fewer than the 1000 windows of the whole recording were framed.
    let frames: u64 = err.lines().find(|l| l.trim_start().starts_with("frames")).unwrap().split_whitespace().nth(1).unwrap().parse().unwrap();
    assert!(frames > 100 && frames < 900, "{err}");
}

/// A sink that takes everything but says it dropped some (as a ROS 2 sink whose reliable reader
/// stayed behind does).
struct Lossy(u64);

impl Sink for Lossy {
    fn finish(&mut self) -> Result<(), SinkError> {
        Ok(())
    }
    fn dropped(&self) -> u64 {
        self.0
    }
}

#[test]
fn results_a_sink_dropped_are_in_the_report_and_make_the_run_unclean() {
    let dir = tmp();
    let f = dir.path().join("bar.mcap");
    write_evt3(&f, &sweeping_bar(64, 48, 600, 0), 64, 48);
    let run = |sink: Box<dyn Sink>| pipeline::run(&small_cfg(), Box::new(McapSource::new(vec![f.clone()], None, 0.0)), None, evox::publish::Sinks::queued(sink), &AtomicBool::new(false), &|| {});
    let rep = run(Box::new(evox::publish::Fanout::new(vec![Box::new(Lossy(2)), Box::new(Lossy(3)), Box::new(Collect::default())])));
    assert_eq!(rep.sink_drops, 5);
    assert!(!rep.clean());
    assert!(format!("{rep}").contains("sink drops        5 results not delivered"), "{rep}");
    assert!(run(Box::new(Lossy(0))).clean());
}

/// A sink that fails on the first scan, as a sink on a full disk would.
struct Failing;

impl Sink for Failing {
    fn scan(&mut self, _s: &Scan) -> Result<(), SinkError> {
        Err(SinkError::Io { path: "/full/out.mcap".into(), source: std::io::Error::other("No space left on device") })
    }
    fn finish(&mut self) -> Result<(), SinkError> {
        Ok(())
    }
}

#[test]
fn one_failing_sink_does_not_stop_the_others() {
    let dir = tmp();
    let f = dir.path().join("bar.mcap");
    write_evt3(&f, &sweeping_bar(64, 48, 3100, 0), 64, 48);
    let mut cfg = small_cfg();
    cfg.scan.frames = 10;
    let kept = Collect::default();
    let src = McapSource::new(vec![f.clone()], None, 0.0);
    let rep = pipeline::run(&cfg, Box::new(src), None, evox::publish::Fanout::new(vec![Box::new(Failing), Box::new(kept.clone())]), &AtomicBool::new(false), &|| {});
    assert_eq!((kept.scans.lock().unwrap().len() as u64, rep.scans), (62, 62), "the working sink got every scan");
    assert!(!rep.clean());
    assert!(rep.sink_error.as_deref().is_some_and(|e| e.contains("/full/out.mcap") && e.contains("No space left")), "{rep}");
    // With no working sink left, the run stops at the first error.
    let rep = run_file(&cfg, &f, Collect::default());
    assert!(rep.clean());
    let src = McapSource::new(vec![f.clone()], None, 0.0);
    let rep = pipeline::run(&cfg, Box::new(src), None, evox::publish::Fanout::new(vec![Box::new(Failing)]), &AtomicBool::new(false), &|| {});
    assert!(rep.sink_error.is_some() && !rep.clean());
}

#[test]
fn outputs_are_stamped_in_ros_time_from_the_packets_header_stamps() {
    use evox::codec::Evt3Encoder;
    // A driver whose host clock is 1.7e18 ns (2023) ahead of the sensor clock: every packet's
    // header stamp is its first event's sensor time plus that.
    const HOST: u64 = 1_700_000_000_000_000_000;
    let dir = tmp();
    let f = dir.path().join("stamped.mcap");
    let events = sweeping_bar(64, 48, 1200, 0);
    {
        let mut w = McapWriter::create(&f).unwrap();
        let ch = w.channel::<EventPacket>("/event_camera/events").unwrap();
        let mut enc = Evt3Encoder::new();
        let mut seq = 0;
        for chunk in events.chunk_by(|a, b| a.t / 1_000_000 == b.t / 1_000_000) {
            seq += 1;
            let mut bytes = Vec::new();
            enc.encode(chunk, &mut bytes);
            let mut p = EventPacket::evt3(chunk[0].t, "cam", 64, 48, seq, bytes.into());
            p.header.stamp = ns_to_time(HOST + chunk[0].t);
            w.write(ch, HOST + chunk[0].t, &p).unwrap();
        }
        w.finish().unwrap();
    }
    let mut cfg = small_cfg();
    cfg.scan.frames = 20;
    let got = Collect::default();
    let rep = run_file(&cfg, &f, got.clone());
    let scans = got.scans.lock().unwrap();
    assert!(scans.len() >= 10, "{rep}");
    for s in scans.iter() {
        // Sensor time stays in start/end; the stamp is the end in host time, to within the gap
        // between two packets' events (50 µs here).
        let err = s.stamp_ns as i128 - (HOST + s.end_ns) as i128;
        assert!(err.abs() <= 50_000, "scan {}: end {} stamp {} (off by {err} ns)", s.seq, s.end_ns, s.stamp_ns);
        assert!(s.end_ns < 2_000_000_000);
    }
    // A recording without header stamps keeps sensor time.
    let plain = dir.path().join("plain.mcap");
    write_evt3(&plain, &events, 64, 48);
    let got = Collect::default();
    run_file(&cfg, &plain, got.clone());
    let plain_scans = got.scans.lock().unwrap();
    assert_eq!(plain_scans.len(), scans.len(), "the same events make the same scans");
    assert!(plain_scans.iter().all(|s| s.stamp_ns.abs_diff(s.end_ns) <= 1_000_000));
}

/// At a rate, each of several recordings whose log time starts over is paced from its own start,
/// not found overdue and replayed at once.
#[test]
fn paced_replay_paces_each_recording_that_starts_over() {
    use evox::source::EventSource;
    let inputs = vec![repo().join("recordings/car.mcap"), repo().join("recordings/airplane.mcap")];
    let span_s = |p: &Path| {
        let file = evox::recording::McapFile::open(p).unwrap();
        let times: Vec<u64> = file.messages().unwrap().map(|m| m.unwrap().log_time).collect();
        (times.iter().max().unwrap() - times.iter().min().unwrap()) as f64 * 1e-9
    };
    let rate = 2.0;
    let want = inputs.iter().map(|p| span_s(p)).sum::<f64>() / rate;
    let t = std::time::Instant::now();
    let rep = McapSource::new(inputs, None, rate).run(&AtomicBool::new(false), &mut |_| std::ops::ControlFlow::Continue(()));
    let took = t.elapsed().as_secs_f64();
    assert!(rep.packets > 0 && rep.input_errors.is_empty(), "{rep:?}");
    assert!(took >= 0.95 * want, "replayed in {took:.3} s, the recordings span {want:.3} s at {rate}x");
}

/// `evox run --revolution-s`: a recording of a turntable at 1 s per revolution makes one scan per
/// revolution when the period is given, and `auto` finds it in the events and says so.
#[test]
fn run_frames_one_scan_per_revolution_given_or_found() {
    let dir = tmp();
    let rec = dir.path().join("slow.mcap");
    let o = evox(&[&"simulate", &"--category", &"chair", &"--size", &"96", &"--revolution-s", &"1", &"--revolutions", &"4", &"--out", &rec]);
    assert!(o.status.success(), "{}", stderr(&o));
    let line = |log: &str, key: &str| log.lines().find(|l| l.trim_start().starts_with(key)).unwrap_or_else(|| panic!("no {key} in {log}")).to_string();
    let given = evox(&[&"run", &"--no-model", &"--input", &rec, &"--revolution-s", &"1"]);
    let log = stderr(&given);
    assert!(given.status.success(), "{log}");
    assert!(line(&log, "scans").trim_end().ends_with(" 4") || line(&log, "scans").contains(" 4,"), "{log}");
    assert!(log.contains("10000 us windows"), "{log}");
    let found = evox(&[&"run", &"--no-model", &"--input", &rec, &"--revolution-s", &"auto"]);
    let log = stderr(&found);
    assert!(found.status.success(), "{log}");
    let period: f64 = line(&log, "turntable period").split_whitespace().nth(2).unwrap().parse().unwrap();
    assert!((period - 1.0).abs() < 0.02, "{log}");
    let bad = evox(&[&"run", &"--no-model", &"--input", &rec, &"--revolution-s", &"fast"]);
    assert_eq!(bad.status.code(), Some(2), "{}", stderr(&bad));
}
