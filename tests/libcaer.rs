//! libcaer_driver's encodings (`libcaer`, `libcaer_cmp`) against an encoder written here from the
//! format description (event_camera_codecs' definitions), not evox's own code: decoded events equal
//! the encoded ones, across packet splits, rollovers and vectors, and the node frames them exactly
//! as it frames the same events in `mono`.

use evox::codec::{Encoding, Event, EventVec, StreamDecoder};
use evox::payload::SourcePacket;

/// Events in time order on a 346x260 DAVIS: a few per time, runs in one column (vector material),
/// some off the sensor (x >= 346).
fn davis_events(n: usize, t0_us: u64) -> Vec<Event> {
    let mut s = 12345u64;
    let mut next = || {
        s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        s >> 33
    };
    let mut out = Vec::new();
    let mut t = t0_us;
    while out.len() < n {
        t += next() % 40;
        let x = (next() % 350) as u16;
        let y0 = (next() % 250) as u16;
        let run = 1 + (next() % 12) as u16;
        let p = next() % 2 == 0;
        for dy in 0..run {
            out.push(Event { t: t * 1000, x, y: y0 + dy, p });
        }
    }
    out.truncate(n);
    out
}

/// libcaer polarity events: u32 (x << 17 | y << 2 | p << 1 | valid), i32 µs relative to the
/// packet's time base, which is in ns.
fn libcaer_packets(events: &[Event], per_packet: usize) -> Vec<(u64, Vec<u8>)> {
    events
        .chunks(per_packet)
        .map(|c| {
            let base_ns = c[0].t;
            let mut bytes = Vec::new();
            for e in c {
                let data = (u32::from(e.x) << 17) | (u32::from(e.y) << 2) | (u32::from(e.p) << 1) | 1;
                let ts = ((e.t - base_ns) / 1000) as i32;
                bytes.extend_from_slice(&data.to_le_bytes());
                bytes.extend_from_slice(&ts.to_le_bytes());
            }
            (base_ns, bytes)
        })
        .collect()
}

/// libcaer_cmp words: code << 12 | value. Per packet the time offset (µs from the time base, in µs)
/// starts at 0; a run of one column and polarity at one time becomes VECT_BASE_Y + VECT_8 words.
fn libcaer_cmp_packets(events: &[Event], per_packet: usize) -> Vec<(u64, Vec<u8>)> {
    let word = |code: u16, v: u16| (code << 12 | (v & 0x0FFF)).to_le_bytes();
    events
        .chunks(per_packet)
        .map(|c| {
            let base_us = c[0].t / 1000;
            let mut bytes = Vec::new();
            let mut i = 0;
            while i < c.len() {
                let e = c[i];
                let off = e.t / 1000 - base_us;
                bytes.extend_from_slice(&word(0, (off >> 12) as u16));
                bytes.extend_from_slice(&word(1, (off & 0xFFF) as u16));
                bytes.extend_from_slice(&word(2, e.x));
                let mut j = i + 1;
                while j < c.len() && j - i < 8 && c[j].t == e.t && c[j].x == e.x && c[j].p == e.p && c[j].y == e.y + (j - i) as u16 {
                    j += 1;
                }
                if j - i >= 2 {
                    bytes.extend_from_slice(&word(4, e.y | (u16::from(e.p) << 11)));
                    bytes.extend_from_slice(&word(5, (1u16 << (j - i)) - 1));
                } else {
                    bytes.extend_from_slice(&word(3, e.y | (u16::from(e.p) << 11)));
                }
                i = j;
            }
            (base_us, bytes)
        })
        .collect()
}

fn decode(encoding: &str, packets: &[(u64, Vec<u8>)]) -> (Vec<Event>, evox::codec::DecodeStats) {
    let mut d = StreamDecoder::new(Encoding::parse(encoding).unwrap(), 346, 260);
    let mut sink = EventVec::new();
    for (base, bytes) in packets {
        d.decode(bytes, *base, &mut sink).unwrap();
    }
    (sink.events, d.stats())
}

fn on_sensor(events: &[Event]) -> Vec<Event> {
    events.iter().copied().filter(|e| e.x < 346 && e.y < 260).collect()
}

#[test]
fn libcaer_decodes_what_was_encoded_across_packets() {
    let events = davis_events(20_000, 1_702_309_120_000_000);
    let (got, stats) = decode("libcaer", &libcaer_packets(&events, 977));
    assert_eq!(got, on_sensor(&events));
    assert_eq!(stats.out_of_range as usize, events.len() - got.len());
    assert!(stats.out_of_range > 0);
}

#[test]
fn libcaer_timestamps_that_roll_over_inside_a_packet_keep_counting() {
    // Two events 2^31 µs apart in sensor time, in one packet: the i32 field wraps to 0 and below.
    let base = 5_000_000_000u64;
    let mut bytes = Vec::new();
    for (ts, x) in [(i32::MAX - 9, 1u32), (6, 2)] {
        bytes.extend_from_slice(&((x << 17) | (3 << 2)).to_le_bytes());
        bytes.extend_from_slice(&ts.to_le_bytes());
    }
    let (got, _) = decode("libcaer", &[(base, bytes)]);
    let t0 = base + (i32::MAX as u64 - 9) * 1000;
    let t1 = base + ((1u64 << 31) + 6) * 1000;
    assert_eq!(got.iter().map(|e| (e.t, e.x)).collect::<Vec<_>>(), [(t0, 1), (t1, 2)]);
    // 2^31 - 10 µs, then 6 µs after the wrap: 16 µs apart.
    assert_eq!(got[1].t - got[0].t, 16_000);
}

#[test]
fn libcaer_cmp_decodes_single_and_vector_events_across_packets() {
    let events = davis_events(20_000, 1_702_309_120_000_000);
    let packets = libcaer_cmp_packets(&events, 1024);
    let vectors = packets.iter().flat_map(|(_, b)| b.chunks(2)).filter(|w| w[1] >> 4 == 5).count();
    assert!(vectors > 100, "the encoder made {vectors} VECT_8 words");
    let (got, stats) = decode("libcaer_cmp", &packets);
    assert_eq!(got, on_sensor(&events));
    assert_eq!(stats.out_of_range as usize, events.len() - got.len());
}

#[test]
fn malformed_libcaer_packets_are_counted_not_fatal() {
    let mut d = StreamDecoder::new(Encoding::LibcaerCmp, 346, 260);
    let mut sink = EventVec::new();
    // An odd byte count, and words of the unused codes 6..15.
    let e = d.decode(&[0x05, 0x30, 0x00, 0x60, 0xFF, 0xF0, 0x01], 0, &mut sink).unwrap_err();
    assert!(e.to_string().contains("libcaer_cmp payload of 7 bytes"), "{e}");
    assert_eq!((d.stats().events, d.stats().other_words, d.stats().truncated_bytes), (1, 2, 1));
    let mut d = StreamDecoder::new(Encoding::Libcaer, 346, 260);
    assert!(d.decode(&[0; 12], 0, &mut sink).is_err());
    assert_eq!(d.stats().truncated_bytes, 4);
}

#[test]
fn the_node_frames_libcaer_cmp_exactly_as_the_same_events_in_mono() {
    let events = on_sensor(&davis_events(400_000, 1_000_000));
    let packet = |(k, (base, payload)): (usize, (u64, Vec<u8>)), encoding: &str| SourcePacket {
        stream: "/event_camera/events".into(),
        encoding: encoding.into(),
        width: 346,
        height: 260,
        seq: k as u64 + 1,
        time_base_ns: base,
        log_time_ns: 0,
        stamp_ns: 0,
        big_endian: false,
        new_stream: false,
        payload,
    };
    let cmp: Vec<SourcePacket> = libcaer_cmp_packets(&events, 4096).into_iter().enumerate().map(|p| packet(p, "libcaer_cmp")).collect();
    let mono: Vec<SourcePacket> = evox::codec::mono::pack(&events, 4096).into_iter().enumerate().map(|p| packet(p, "mono")).collect();
    let cfg = evox::config::Config::default().framing();
    let (a, ra) = evox::framing::scans_offline(&cfg, cmp, usize::MAX);
    let (b, rb) = evox::framing::scans_offline(&cfg, mono, usize::MAX);
    assert!(!a.is_empty(), "{ra:?}");
    assert_eq!(ra.unknown_encoding, 0);
    assert_eq!(ra.decode.events, rb.decode.events);
    assert_eq!(a, b);
}
