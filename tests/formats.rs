//! Recordings in the formats users have, against independent peers: Prophesee EVT 2.0 RAW (faery's
//! decoder), EVT 2.1 RAW (an encoder written in the tests from Prophesee's description, since no
//! package ships such a file and faery has no EVT 2.1 codec), AEDAT4 from a DAVIS346 and a
//! DVXplorer (faery's decoder), and rosbag2 directories written by the `rosbags` library.

use crate::common::*;
use evox::codec::{Encoding, Event, EventVec, StreamDecoder};
use evox::msgs::{EventPacket, VoxelGrid, from_cdr};
use evox::recording::McapFile;
use ndarray::Array2;
use std::path::{Path, PathBuf};

fn testdata(name: &str) -> PathBuf {
    let p = repo().join("target/testdata").join(name);
    assert!(p.exists(), "{} missing: run tests/setup.sh", p.display());
    p
}

/// faery's decode of a file: (N, 4) [t_us, x, y, p].
fn faery(input: &Path, extra: &[&str], dir: &Path) -> Array2<i64> {
    let npy = dir.join("faery.npy");
    let mut args: Vec<&dyn AsRef<std::ffi::OsStr>> = vec![&input, &npy];
    for a in extra {
        args.push(a);
    }
    py("faery_decode.py", &args);
    ndarray_npy::read_npy(&npy).unwrap()
}

/// Events, sensor size, and each packet's (log time, encoding).
type Replayed = (Vec<Event>, (u32, u32), Vec<(u64, String)>);

/// The events `evox run` reads from an MCAP: each EventPacket through the stream decoder.
fn replayed_events(mcap: &Path) -> Replayed {
    let file = McapFile::open(mcap).unwrap();
    let (mut events, mut sensor, mut packets) = (EventVec::new(), (0, 0), Vec::new());
    let mut decoder: Option<StreamDecoder> = None;
    for m in file.messages().unwrap() {
        let m = m.unwrap();
        let p: EventPacket = from_cdr(&m.data).unwrap();
        sensor = (p.width, p.height);
        let d = decoder.get_or_insert_with(|| StreamDecoder::new(Encoding::parse(&p.encoding).unwrap(), p.width, p.height));
        d.decode(&p.events, p.time_base, &mut events).unwrap();
        packets.push((m.log_time, p.encoding.clone()));
    }
    (events.events, sensor, packets)
}

fn assert_same_events(ours: &[Event], theirs: &Array2<i64>, what: &str) {
    assert_eq!(ours.len(), theirs.nrows(), "{what}: event count");
    for (i, (e, r)) in ours.iter().zip(theirs.rows()).enumerate() {
        let got = [(e.t / 1000) as i64, i64::from(e.x), i64::from(e.y), i64::from(e.p)];
        assert_eq!(got.as_slice(), r.as_slice().unwrap(), "{what}: event {i}");
        assert_eq!(e.t % 1000, 0, "{what}: event {i}");
    }
}

fn convert(input: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let mut args: Vec<&dyn AsRef<std::ffi::OsStr>> = vec![&"convert", &input, &out];
    for a in extra {
        args.push(a);
    }
    let o = evox(&args);
    assert!(!stderr(&o).contains("panicked"), "{}", stderr(&o));
    o
}

#[test]
fn evt2_raw_converts_to_the_events_faery_decodes() {
    let dir = tmp();
    let raw = testdata("evt2.raw");
    let out = dir.path().join("evt2.mcap");
    // This Gen3 file's header has no size: refused by name, with the way out.
    let o = convert(&raw, &out, &[]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("evt2.raw") && stderr(&o).contains("--size"), "{}", stderr(&o));
    let o = convert(&raw, &out, &["--size", "640x480"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let theirs = faery(&raw, &["--size", "640x480"], dir.path());
    assert_eq!(theirs.nrows(), 521_252);
    let (ours, sensor, packets) = replayed_events(&out);
    assert_eq!(sensor, (640, 480));
    assert_same_events(&ours, &theirs, "evt2.raw");
    // 96 ms of events in packets of at most 1 ms, written as mono.
    assert!((90..=100).contains(&packets.len()), "{} packets", packets.len());
    assert!(packets.iter().all(|(_, enc)| enc == "mono"));
}

#[test]
fn evt21_raw_in_both_word_orders_decodes_back_event_for_event() {
    let dir = tmp();
    let events = &crate::real_evk4::faery_events().1;
    let theirs: Array2<i64> = ndarray_npy::read_npy(events).unwrap();
    for legacy in [false, true] {
        let raw = dir.path().join(format!("evk4-{legacy}.raw"));
        let mut args: Vec<&dyn AsRef<std::ffi::OsStr>> = vec![events, &raw, &"--size", &"1280x720"];
        if legacy {
            args.push(&"--legacy");
        }
        py("evt21_encode.py", &args);
        let out = dir.path().join(format!("evk4-{legacy}.mcap"));
        let o = convert(&raw, &out, &[]);
        assert!(o.status.success(), "{}", stderr(&o));
        assert!(stderr(&o).contains("EVT 2.1"), "{}", stderr(&o));
        let (ours, sensor, _) = replayed_events(&out);
        assert_eq!(sensor, (1280, 720));
        assert_same_events(&ours, &theirs, &format!("EVT 2.1, legacy order {legacy}"));
    }
}

#[test]
fn aedat4_from_a_davis346_and_a_dvxplorer_matches_faery() {
    for (name, size, n) in [("davis346.aedat4", (346, 260), 78_830), ("dvxplorer.aedat4", (320, 240), 111_954)] {
        let dir = tmp();
        let input = testdata(name);
        let out = dir.path().join("out.mcap");
        let o = convert(&input, &out, &[]);
        assert!(o.status.success(), "{name}: {}", stderr(&o));
        let theirs = faery(&input, &["--type", "aedat"], dir.path());
        assert_eq!(theirs.nrows(), n, "{name}");
        let (ours, sensor, packets) = replayed_events(&out);
        assert_eq!(sensor, size, "{name}");
        assert_same_events(&ours, &theirs, name);
        // DV's times are host microseconds since 1970: log times and stamps are ROS time.
        assert!(packets[0].0 > 1_500_000_000_000_000_000, "{name}: log time {}", packets[0].0);
    }
    // The DAVIS346 file also holds frames and IMU samples: left out and said so.
    let dir = tmp();
    let o = convert(&testdata("davis346.aedat4"), &dir.path().join("o.mcap"), &[]);
    assert!(stderr(&o).contains("packets of other streams"), "{}", stderr(&o));
}

/// (offset, size) of each packet of stream 0 (the events) after the AEDAT4 header.
fn aedat4_event_packets(bytes: &[u8]) -> Vec<(usize, usize)> {
    let mut pos = 18 + u32::from_le_bytes(bytes[14..18].try_into().unwrap()) as usize;
    let mut out = Vec::new();
    while pos + 8 <= bytes.len() {
        let size = u32::from_le_bytes(bytes[pos + 4..pos + 8].try_into().unwrap()) as usize;
        if pos + 8 + size > bytes.len() {
            break;
        }
        if bytes[pos..pos + 4] == [0; 4] {
            out.push((pos, size));
        }
        pos += 8 + size;
    }
    out
}

#[test]
fn damaged_aedat4_packets_are_named_and_the_rest_converted() {
    let dir = tmp();
    let good = std::fs::read(testdata("dvxplorer.aedat4")).unwrap();
    let packets = aedat4_event_packets(&good);
    assert!(packets.len() > 10, "{} packets", packets.len());
    let full = replayed_events(&{
        let out = dir.path().join("full.mcap");
        assert!(convert(&testdata("dvxplorer.aedat4"), &out, &[]).status.success());
        out
    })
    .0;

    // One event packet's compressed bytes garbled: that packet is refused by file and offset.
    let (at, size) = packets[packets.len() / 2];
    let mut bad = good.clone();
    bad[at + 8..at + 8 + size].fill(0xA5);
    let input = dir.path().join("garbled.aedat4");
    std::fs::write(&input, &bad).unwrap();
    let out = dir.path().join("garbled.mcap");
    let o = convert(&input, &out, &[]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains(&format!("garbled.aedat4: packet at byte {at}")), "{}", stderr(&o));
    let (ours, _, _) = replayed_events(&out);
    assert!(ours.len() < full.len() && ours.len() > full.len() * 3 / 4, "{} of {}", ours.len(), full.len());
    assert!(full.iter().zip(&ours).take_while(|(a, b)| a == b).count() > full.len() / 3);

    // Cut in the middle of a packet: the packets before the cut are kept, the cut one is named.
    let (at, _) = packets[packets.len() * 2 / 3];
    let input = dir.path().join("cut.aedat4");
    std::fs::write(&input, &good[..at + 20]).unwrap();
    let out = dir.path().join("cut.mcap");
    let o = convert(&input, &out, &[]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("truncated file"), "{}", stderr(&o));
    let (ours, _, _) = replayed_events(&out);
    assert_eq!(ours[..], full[..ours.len()]);
    assert!(ours.len() > full.len() / 2, "{} of {}", ours.len(), full.len());

    // Neither RAW nor AEDAT4: a usage error that names the file.
    let input = dir.path().join("notes.txt");
    std::fs::write(&input, b"hello").unwrap();
    let o = convert(&input, &dir.path().join("x.mcap"), &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("notes.txt"), "{}", stderr(&o));
}

/// The VoxelGrids of a run's output MCAP: (scan_seq, occupancy).
/// The scans' grids of an output (not the fused ones).
fn grids(mcap: &Path) -> Vec<(u64, Vec<u8>)> {
    let file = McapFile::open(mcap).unwrap();
    file.messages().unwrap().map(Result::unwrap).filter(|m| m.topic() == "/evox/voxels").map(|m| from_cdr::<VoxelGrid>(&m.data).unwrap()).map(|g| (g.scan_seq, g.occupancy)).collect()
}

#[test]
fn rosbag2_directories_of_mcap_and_sqlite_replay_like_the_recording() {
    let dir = tmp();
    let recording = repo().join("recordings/default.mcap");
    let reference = dir.path().join("ref.mcap");
    let o = evox(&[&"run", &"--input", &recording, &"--output", &reference]);
    assert!(o.status.success(), "{}", stderr(&o));
    let want = grids(&reference);
    assert_eq!(want.len(), 2);
    for storage in ["mcap", "sqlite3"] {
        let bag = dir.path().join(format!("bag-{storage}"));
        let made = py("bag_write.py", &[&recording, &bag, &"--storage", &storage]);
        assert!(made.contains("\"messages\": 1003"), "{made}");
        let out = dir.path().join(format!("{storage}.mcap"));
        let o = evox(&[&"run", &"--input", &bag, &"--output", &out]);
        assert!(o.status.success(), "{storage}: {}", stderr(&o));
        assert_eq!(grids(&out), want, "{storage}: grids differ from the recording's");
    }
    // A .db3 cut short: the run ends unclean with SQLite's reason, naming the file.
    let bag = dir.path().join("bag-sqlite3");
    let db = bag.join("bag-sqlite3.db3");
    let bytes = std::fs::read(&db).unwrap();
    std::fs::write(&db, &bytes[..5000]).unwrap();
    let o = evox(&[&"run", &"--input", &bag, &"--output", &dir.path().join("cut.mcap")]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("bag-sqlite3.db3: rosbag2: SQLite"), "{}", stderr(&o));
    // A bag whose metadata names a file that is gone: refused before the run, by name.
    std::fs::remove_file(bag.join("bag-sqlite3.db3")).unwrap();
    let o = evox(&[&"run", &"--input", &bag, &"--output", &dir.path().join("x.mcap")]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("bag-sqlite3.db3") && stderr(&o).contains("missing"), "{}", stderr(&o));
}
