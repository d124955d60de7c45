//! Bad input gives a clear error naming the input, or a counted drop; never a panic or a hang.

use crate::common::*;
use crate::pipeline::{Collect, run_file, sweeping_bar, write_evt3};
use evox::codec::{Event, Evt3Encoder};
use evox::config::Config;
use evox::msgs::{EventPacket, Header, Image};
use evox::recording::McapWriter;

fn no_panic(o: &std::process::Output) {
    let e = stderr(o);
    assert!(!e.contains("panicked"), "{e}");
}

#[test]
fn bad_config_exits_2_and_names_the_key() {
    let dir = tmp();
    let cfg = dir.path().join("bad.toml");
    std::fs::write(&cfg, "[frame]\nwindow_ms = 5\n").unwrap();
    let o = evox(&[&"run", &"--config", &cfg]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("window_ms") && stderr(&o).contains("bad.toml"), "{}", stderr(&o));
    std::fs::write(&cfg, "[scan]\nframes = 0\n").unwrap();
    let o = evox(&[&"run", &"--config", &cfg]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("scan.frames"), "{}", stderr(&o));
    let o = evox(&[&"run", &"--config", &dir.path().join("missing.toml")]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("missing.toml"));
}

#[test]
fn corrupt_and_truncated_mcap_are_reported_by_name() {
    let dir = tmp();
    let good = dir.path().join("good.mcap");
    let events = sweeping_bar(64, 48, 1200, 0);
    write_evt3(&good, &events, 64, 48);
    let bytes = std::fs::read(&good).unwrap();

    let junk = dir.path().join("junk.mcap");
    std::fs::write(&junk, b"this is not an mcap file at all").unwrap();
    let o = evox(&[&"run", &"--input", &junk]);
    no_panic(&o);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("junk.mcap"), "{}", stderr(&o));
    let o = evox(&[&"info", &junk]);
    no_panic(&o);
    assert_ne!(o.status.code(), Some(0));

    // Cut in the middle: what was complete is processed, the cut is an error naming the file.
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10]).unwrap();
    let rep = run_file(&Config::default(), &cut, Collect::default());
    assert_eq!(rep.source.input_errors.len(), 1);
    assert!(rep.source.input_errors[0].contains("cut.mcap"), "{:?}", rep.source.input_errors);
    assert!(rep.windower.decode.events > events.len() as u64 / 4, "{rep}");
    assert!(rep.windower.decode.events < events.len() as u64);
    let o = evox(&[&"run", &"--input", &cut]);
    no_panic(&o);
    assert_eq!(o.status.code(), Some(1));

    // Flipped bytes inside a chunk.
    let mut flipped = bytes.clone();
    for b in &mut flipped[200..260] {
        *b ^= 0x5A;
    }
    let bad = dir.path().join("flipped.mcap");
    std::fs::write(&bad, &flipped).unwrap();
    let o = evox(&[&"run", &"--input", &bad]);
    no_panic(&o);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
}

fn packet(seq: u64, encoding: &str, w: u32, h: u32, events: Vec<u8>) -> EventPacket<'static> {
    EventPacket { header: Header::default(), height: h, width: w, seq, time_base: 0, encoding: encoding.into(), is_bigendian: false, events: events.into() }
}

fn evt3(events: &[Event], enc: &mut Evt3Encoder) -> Vec<u8> {
    let mut b = Vec::new();
    enc.encode(events, &mut b);
    b
}

#[test]
fn bad_packets_are_counted_by_reason_and_the_rest_is_kept() {
    let dir = tmp();
    let f = dir.path().join("bad.mcap");
    let ev = |t_ms: u64, x: u16, y: u16| Event { t: t_ms * 1_000_000, x, y, p: true };
    {
        let mut w = McapWriter::create(&f).unwrap();
        let ch = w.channel::<EventPacket>("/event_camera/events").unwrap();
        let other = w.channel::<Image>("/camera/image").unwrap();
        let mut enc = Evt3Encoder::new();
        w.write(ch, 1, &packet(1, "evt3", 64, 48, evt3(&[ev(1, 1, 1), ev(1, 2, 1)], &mut enc))).unwrap();
        w.write(ch, 2, &packet(2, "evt5", 64, 48, vec![0; 8])).unwrap(); // unknown encoding
        let mut odd = evt3(&[ev(2, 3, 3)], &mut enc);
        odd.push(0xAB);
        w.write(ch, 3, &packet(3, "evt3", 64, 48, odd)).unwrap(); // odd byte count: 1 event kept
        // x = 100 and y = 60 are outside 64x48 (EVT3 carries 11-bit coordinates).
        w.write(ch, 4, &packet(4, "evt3", 64, 48, evt3(&[ev(3, 100, 1), ev(3, 5, 60), ev(3, 6, 6)], &mut enc))).unwrap();
        w.write(ch, 6, &packet(6, "evt3", 64, 48, evt3(&[ev(20, 7, 7)], &mut enc))).unwrap(); // seq 5 lost
        // Time jumps back 18 ms, into a closed window: counted as late, dropped.
        w.write(ch, 7, &packet(7, "evt3", 64, 48, evt3(&[ev(2, 8, 8)], &mut enc))).unwrap();
        w.write(ch, 8, &packet(8, "evt3", 64, 48, evt3(&[ev(21, 9, 9)], &mut enc))).unwrap();
        w.write(ch, 9, &packet(9, "evt3", 0, 48, vec![0; 4])).unwrap(); // empty sensor
        // Another sensor (32x48) on the topic, its own EVT3 stream: a new stream with its own size
        // begins at the next scan.
        w.write(ch, 10, &packet(10, "evt3", 32, 48, evt3(&[ev(22, 1, 1)], &mut Evt3Encoder::new()))).unwrap();
        // A message whose CDR is cut short.
        let mut cdr = evox::msgs::to_cdr(&packet(11, "evt3", 64, 48, vec![1, 2, 3, 4]));
        cdr.truncate(cdr.len() - 6);
        w.write(other, 12, &Image::default()).unwrap(); // another topic, not events
        w.finish().unwrap();
        // The truncated-CDR message goes into a file of its own, written with the raw mcap writer.
        let mut raw = mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(dir.path().join("cdr.mcap")).unwrap())).unwrap();
        let text = evox::msgs::schema::ros2msg("event_camera_msgs/msg/EventPacket").unwrap();
        let sid = raw.add_schema("event_camera_msgs/msg/EventPacket", "ros2msg", text.as_bytes()).unwrap();
        let cid = raw.add_channel(sid, "/event_camera/events", "cdr", &Default::default()).unwrap();
        raw.write_to_known_channel(&mcap::records::MessageHeader { channel_id: cid, sequence: 1, log_time: 1, publish_time: 1 }, &cdr).unwrap();
        raw.finish().unwrap();
    }
    let mut cfg = Config::default();
    cfg.frame.size = [16, 12];
    cfg.scan.frames = 2;
    let rep = run_file(&cfg, &f, Collect::default());
    let (r, d) = (&rep.windower, &rep.windower.decode);
    assert_eq!(r.packets, 9);
    assert_eq!(r.unknown_encoding, 1);
    assert_eq!(r.truncated_packets, 1);
    assert_eq!(d.truncated_bytes, 1);
    assert_eq!(d.out_of_range, 2);
    assert_eq!(r.lost_packets, 1);
    assert_eq!(r.late_events, 1);
    assert_eq!(r.bad_sensor_size, 1);
    assert_eq!(r.sensor_changes, 1);
    assert_eq!(d.events, 8); // 2 + 1 + 1 + 1 + 1 late + 1, then 1 in the 32x48 stream
    assert_eq!(rep.source.skipped_messages, 1);
    assert!(rep.source.input_errors.is_empty());
    // Windows 0..=4 (1..21 ms from t0 = 1 ms), then the new stream's first window, numbered 6
    // (the next scan boundary): 6 frames; scans [0, 1] and [2, 3], the rest partial and dropped.
    assert_eq!(rep.frames, 6);
    assert_eq!(rep.scans, 2);

    let rep = run_file(&cfg, &dir.path().join("cdr.mcap"), Collect::default());
    assert_eq!(rep.source.bad_messages, 1);
    assert_eq!(rep.windower.packets, 0);
}

#[test]
fn raw_file_without_geometry_is_refused_by_name() {
    let dir = tmp();
    let raw = dir.path().join("nogeom.raw");
    std::fs::write(&raw, b"% evt 3.0\n% end\n\x00\x80").unwrap();
    let o = evox(&[&"convert", &raw, &dir.path().join("out.mcap")]);
    no_panic(&o);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("nogeom.raw"), "{}", stderr(&o));
}

#[test]
fn missing_input_is_a_usage_error() {
    let o = evox(&[&"run", &"--input", &"/nonexistent/x.mcap"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("/nonexistent/x.mcap"));
}

/// `evox` under a 512 MiB data limit (heap and anonymous maps): an allocation sized by hostile
/// input fails the child instead of swapping the machine, and the test sees it.
fn evox_in_512_mib(args: &[&dyn AsRef<std::ffi::OsStr>]) -> std::process::Output {
    use std::os::unix::process::CommandExt;
    let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_evox"));
    c.current_dir(repo());
    for a in args {
        c.arg(a);
    }
    // SAFETY: setrlimit is async-signal-safe; nothing else runs between fork and exec.
    unsafe {
        c.pre_exec(|| {
            let lim = libc::rlimit { rlim_cur: 512 << 20, rlim_max: 512 << 20 };
            if libc::setrlimit(libc::RLIMIT_DATA, &lim) == 0 { Ok(()) } else { Err(std::io::Error::last_os_error()) }
        });
    }
    c.output().expect("running evox")
}

#[test]
fn a_packet_declaring_a_huge_sensor_is_refused_before_allocation_and_the_good_ones_are_kept() {
    let dir = tmp();
    let f = dir.path().join("huge.mcap");
    {
        let mut w = McapWriter::create(&f).unwrap();
        let ch = w.channel::<EventPacket>("/event_camera/events").unwrap();
        // 30000 x 30000 = 900 Mpx: a window of it alone would be 900 MB, a native scan 360 GB.
        w.write(ch, 1, &packet(1, "evt3", 30_000, 30_000, evt3(&[Event { t: 1_000, x: 1, y: 1, p: true }], &mut Evt3Encoder::new()))).unwrap();
        let mut enc = Evt3Encoder::new();
        for (k, chunk) in sweeping_bar(64, 48, 1200, 0).chunks(500).enumerate() {
            w.write(ch, 2 + k as u64, &packet(2 + k as u64, "evt3", 64, 48, evt3(chunk, &mut enc))).unwrap();
        }
        w.finish().unwrap();
    }
    let o = evox_in_512_mib(&[&"run", &"--input", &f, &"--no-model"]);
    no_panic(&o);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(0), "{e}");
    assert!(e.contains("packet declares a 30000x30000 sensor, over the limit of 16777216 pixels"), "{e}");
    assert!(e.contains("sensor            64x48") && e.contains("1 bad sensor size"), "{e}");
    assert!(e.contains("scans             2"), "{e}");
    // Frames at the sensor's size: the scan budget sets the limit, and the good packets still frame.
    let npy = dir.path().join("scan.npy");
    let o = evox_in_512_mib(&[&"frames", &f, &"--size", &"native", &"--out", &npy]);
    no_panic(&o);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(stderr(&o).contains("over the limit of 2684354 pixels"), "{}", stderr(&o));
    assert!(npy.exists());
}

/// `evox info F` and `evox run --no-model --input F`, each through `evox` (or a variant of it) and
/// checked for no panic: (the command, its exit code, stderr then stdout).
fn info_and_run(f: &std::path::Path, evox: fn(&[&dyn AsRef<std::ffi::OsStr>]) -> std::process::Output) -> Vec<(&'static str, Option<i32>, String)> {
    [("info", vec![&"info" as &dyn AsRef<std::ffi::OsStr>]), ("run", vec![&"run", &"--no-model", &"--input"])]
        .into_iter()
        .map(|(name, mut args)| {
            args.push(&f);
            let o = evox(&args);
            no_panic(&o);
            (name, o.status.code(), stderr(&o) + &String::from_utf8_lossy(&o.stdout))
        })
        .collect()
}

/// A minimal MCAP: magic, a header, one chunk whose compressed records are `records` and whose
/// declared uncompressed size is `uncompressed`, then data end, footer and magic.
fn mcap_with_chunk(compression: &str, uncompressed: u64, records: &[u8]) -> Vec<u8> {
    fn record(op: u8, body: &[u8], out: &mut Vec<u8>) {
        out.push(op);
        out.extend_from_slice(&(body.len() as u64).to_le_bytes());
        out.extend_from_slice(body);
    }
    let string = |s: &str, out: &mut Vec<u8>| {
        out.extend_from_slice(&(s.len() as u32).to_le_bytes());
        out.extend_from_slice(s.as_bytes());
    };
    let mut out = b"\x89MCAP0\r\n".to_vec();
    let mut header = Vec::new();
    string("ros2", &mut header);
    string("hostile", &mut header);
    record(0x01, &header, &mut out);
    let mut chunk = Vec::new();
    chunk.extend_from_slice(&0u64.to_le_bytes());
    chunk.extend_from_slice(&1u64.to_le_bytes());
    chunk.extend_from_slice(&uncompressed.to_le_bytes());
    chunk.extend_from_slice(&0u32.to_le_bytes());
    string(compression, &mut chunk);
    chunk.extend_from_slice(&(records.len() as u64).to_le_bytes());
    chunk.extend_from_slice(records);
    record(0x06, &chunk, &mut out);
    record(0x0F, &0u32.to_le_bytes(), &mut out);
    record(0x02, &[0u8; 20], &mut out);
    out.extend_from_slice(b"\x89MCAP0\r\n");
    out
}

#[test]
fn an_mcap_declaring_huge_records_is_refused_by_name_within_512_mib() {
    let dir = tmp();
    // A chunk that claims 64 GiB once decompressed, an uncompressed chunk holding a message record
    // that claims 64 GiB, and the same record in a zstd chunk (found by the `mcap` fuzz target: the
    // crate's mapped stream set no limit inside compressed chunks); each file is under 200 bytes.
    let mut inner = vec![0x05u8];
    inner.extend_from_slice(&(1u64 << 36).to_le_bytes());
    inner.extend_from_slice(&[0; 16]);
    for (name, bytes) in [("zstd.mcap", mcap_with_chunk("zstd", 1 << 36, &[0x28, 0xB5, 0x2F, 0xFD, 0, 0, 0, 0])), ("lz4.mcap", mcap_with_chunk("lz4", 1 << 36, &[4, 0x22, 0x4D, 0x18, 0, 0, 0])), ("record.mcap", mcap_with_chunk("", inner.len() as u64, &inner)), ("record-zstd.mcap", mcap_with_chunk("zstd", inner.len() as u64, &zstd::bulk::compress(&inner, 1).unwrap()))] {
        let f = dir.path().join(name);
        std::fs::write(&f, &bytes).unwrap();
        assert!(bytes.len() < 200);
        for (args, code, e) in info_and_run(&f, evox_in_512_mib) {
            assert!(!e.contains("memory allocation"), "{name} {args:?}: {e}");
            assert_eq!(code, Some(1), "{name} {args:?}: {e}");
            assert!(e.contains(name), "{name} {args:?}: {e}");
        }
    }
}

/// An uncompressed chunk whose one record claims 40 bytes more than the chunk holds (the `mcap`
/// fuzz target's find, 2026-12-18). mcap 0.26.0 subtracts that length from the chunk's remaining
/// bytes unchecked: with overflow checks (cargo fuzz) it panics; evox's release build wraps, reads
/// on and must still refuse the file by name, exit 1, no panic.
#[test]
fn a_record_longer_than_its_chunk_is_refused_by_name() {
    let dir = tmp();
    let f = dir.path().join("overlong-record.mcap");
    let mut record = vec![0x05u8];
    record.extend_from_slice(&40u64.to_le_bytes());
    std::fs::write(&f, mcap_with_chunk("", record.len() as u64, &record)).unwrap();
    for (args, code, e) in info_and_run(&f, evox) {
        assert_eq!(code, Some(1), "{args:?}: {e}");
        assert!(e.contains("overlong-record.mcap: stopped reading after 0 messages"), "{args:?}: {e}");
    }
}

/// An attachment record too short for its own fields (the `mcap` fuzz target's find, 2026-12-18):
/// mcap 0.26.0's `parse_record` slices it by its declared lengths and panicked (`evox info` exited
/// 101), in the data section and in the summary. evox parses only the schema, channel and message
/// records, and uses no summary that holds anything but summary records.
#[test]
fn a_short_attachment_record_is_no_panic() {
    let dir = tmp();
    let f = dir.path().join("short-attachment.mcap");
    let record = |op: u8, body: &[u8], out: &mut Vec<u8>| {
        out.push(op);
        out.extend_from_slice(&(body.len() as u64).to_le_bytes());
        out.extend_from_slice(body);
    };
    let mut bytes = b"\x89MCAP0\r\n".to_vec();
    record(0x01, &[0; 8], &mut bytes); // header: empty profile and library
    record(0x09, &[0; 32], &mut bytes); // times, two empty strings, data_len 0 and no crc
    record(0x0F, &0u32.to_le_bytes(), &mut bytes);
    record(0x02, &[0u8; 20], &mut bytes);
    bytes.extend_from_slice(b"\x89MCAP0\r\n");
    std::fs::write(&f, bytes).unwrap();
    // The same record in the summary section, which the crate's `Summary::read` parses.
    let summary = dir.path().join("short-attachment-summary.mcap");
    let mut bytes = b"\x89MCAP0\r\n".to_vec();
    record(0x01, &[0; 8], &mut bytes);
    record(0x0F, &0u32.to_le_bytes(), &mut bytes);
    let start = bytes.len() as u64;
    record(0x09, &[0; 32], &mut bytes);
    let mut footer = start.to_le_bytes().to_vec();
    footer.extend_from_slice(&[0; 12]);
    record(0x02, &footer, &mut bytes);
    bytes.extend_from_slice(b"\x89MCAP0\r\n");
    std::fs::write(&summary, bytes).unwrap();
    for f in [&f, &summary] {
        for (args, code, e) in info_and_run(f, evox) {
            assert_ne!(code, Some(101), "{f:?} {args:?}: {e}");
            assert!(e.contains(&*f.file_name().unwrap().to_string_lossy()), "{f:?} {args:?}: {e}");
        }
    }
}

#[test]
fn a_reader_that_closes_stdout_early_ends_the_command_with_exit_0() {
    // `evox info F | head -c 0`: the pipe's read end is closed before evox starts, so its first
    // write meets a broken pipe whatever the timing.
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_evox"));
    c.current_dir(repo()).args(["info", "recordings/default.mcap"]).stdout(writer).stderr(std::process::Stdio::piped());
    let o = c.spawn().unwrap().wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    no_panic(&o);
    assert!(!stderr(&o).contains("Broken pipe"), "{}", stderr(&o));
}

#[test]
fn text_files_nested_or_sized_past_the_limits_are_refused_by_name_at_once() {
    let dir = tmp();
    // A legal 400 KB metadata.yaml of 200,000 nested flow sequences: a YAML parser took 140 s.
    let bag = dir.path().join("deep-bag");
    std::fs::create_dir(&bag).unwrap();
    let n = 200_000;
    std::fs::write(bag.join("metadata.yaml"), format!("rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: mcap\n  relative_file_paths: {}{}\n", "[".repeat(n), "]".repeat(n))).unwrap();
    let started = std::time::Instant::now();
    let o = evox(&[&"run", &"--input", &bag, &"--output", &dir.path().join("out.mcap")]);
    let (took, err) = (started.elapsed(), stderr(&o));
    no_panic(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("metadata.yaml") && err.contains("limit of 64 levels"), "{err}");
    // A hang guard, not a benchmark: the refusal comes before any parser runs.
    assert!(took < std::time::Duration::from_secs(10), "refused after {took:?}");
    // A config nested as deep, and one over the size limit: the same refusals, naming the file.
    let cfg = dir.path().join("deep.toml");
    std::fs::write(&cfg, format!("[frame]\nsize = {}{}\n", "[".repeat(n), "]".repeat(n))).unwrap();
    let o = evox(&[&"run", &"--config", &cfg]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("deep.toml: line 2 nests deeper than the limit of 64 levels"), "{}", stderr(&o));
    let big = dir.path().join("big.toml");
    std::fs::File::create(&big).unwrap().set_len(evox::text::MAX_TEXT_BYTES + 1).unwrap();
    let o = evox(&[&"run", &"--config", &big]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("big.toml") && stderr(&o).contains("over the limit of 16777216 bytes"), "{}", stderr(&o));
}

#[test]
fn a_stream_of_only_refused_packets_warns_a_few_times_and_is_not_clean() {
    let dir = tmp();
    let f = dir.path().join("all-huge.mcap");
    {
        let mut w = McapWriter::create(&f).unwrap();
        let ch = w.channel::<EventPacket>("/event_camera/events").unwrap();
        let mut enc = Evt3Encoder::new();
        for seq in 1..=157u64 {
            w.write(ch, seq, &packet(seq, "evt3", 100_000, 100_000, evt3(&[Event { t: seq * 1_000, x: 1, y: 1, p: true }], &mut enc))).unwrap();
        }
        w.finish().unwrap();
    }
    let o = evox(&[&"run", &"--input", &f, &"--no-model"]);
    no_panic(&o);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    // The first few refusals by name, then one line with the count (the run is shorter than the
    // 10 s between summary lines), where there were 157 lines.
    let warnings: Vec<&str> = e.lines().filter(|l| l.contains("WARN")).collect();
    assert_eq!(warnings.len(), evox::warnings::FIRST as usize + 1, "{e}");
    assert!(warnings.last().unwrap().contains("152 more: packets refused: bad sensor size (157 in all)"), "{e}");
    assert!(e.contains("157 bad sensor size"), "{e}");
    assert!(e.lines().last().unwrap().contains("no packet was usable: all 157 were refused"), "{e}");
}

#[test]
fn convert_refuses_a_header_sensor_over_the_limit_and_takes_the_size_given() {
    let dir = tmp();
    let raw = dir.path().join("huge.raw");
    let mut bytes = b"% format EVT3;width=100000;height=100000\n% end\n".to_vec();
    Evt3Encoder::new().encode(&sweeping_bar(64, 48, 2_000, 0), &mut bytes);
    std::fs::write(&raw, bytes).unwrap();
    let out = dir.path().join("out.mcap");
    let o = evox(&[&"convert", &raw, &out]);
    no_panic(&o);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("100000x100000 sensor, over evox's limit of 16777216 pixels") && stderr(&o).contains("--size WxH"), "{}", stderr(&o));
    assert!(!out.exists());
    let o = evox(&[&"convert", &raw, &out, &"--size", &"64x48"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = evox(&[&"run", &"--input", &out, &"--no-model"]);
    assert!(o.status.success() && stderr(&o).contains("sensor            64x48"), "{}", stderr(&o));
}

#[test]
fn a_mesh_of_one_face_repeated_three_million_times_scans_in_bounded_memory() {
    // A legal 24 MB OBJ: 3 vertices and one face 3,000,000 times (12 GB resident before).
    let dir = tmp();
    let obj = dir.path().join("repeated.obj");
    let mut text = String::from("v 0 0 0\nv 1 0 0\nv 0 1 0\n");
    text.push_str(&"f 1 2 3\n".repeat(3_000_000));
    std::fs::write(&obj, text).unwrap();
    let out = dir.path().join("repeated.mcap");
    let o = evox_in_512_mib(&[&"simulate", &"--mesh", &obj, &"--size", &"64", &"--out", &out]);
    no_panic(&o);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("repeated.obj: 3000000 faces, 0 degenerate and 2999999 duplicate dropped"), "{}", stderr(&o));
    assert!(out.exists());
    // Over the file limit: refused by name before reading.
    let big = dir.path().join("big.obj");
    std::fs::File::create(&big).unwrap().set_len(evox::sim::mesh::MAX_MESH_BYTES + 1).unwrap();
    let o = evox(&[&"simulate", &"--mesh", &big, &"--out", &out]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("big.obj") && stderr(&o).contains("over the limit of 268435456 bytes"), "{}", stderr(&o));
}
