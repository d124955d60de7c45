//! event_camera_msgs "mono": one little-endian 64-bit word per event:
//! bit 63 polarity, bits 62..48 y, bits 47..32 x, bits 31..0 dt in ns; t = time_base + dt.

use super::{CodecError, DecodeStats, Event, EventSink, TimeTracker, checked_event, whole_words};

#[derive(Debug, Clone)]
pub struct MonoDecoder {
    sensor: (u32, u32),
    clock: TimeTracker,
    pub stats: DecodeStats,
}

impl MonoDecoder {
    pub fn new(width: u32, height: u32) -> Self {
        Self { sensor: (width, height), clock: TimeTracker::default(), stats: DecodeStats::default() }
    }

    pub fn decode<S: EventSink>(&mut self, bytes: &[u8], time_base_ns: u64, sink: &mut S) -> Result<(), CodecError> {
        let (words, _) = bytes.as_chunks::<8>();
        for b in words {
            let w = u64::from_le_bytes(*b);
            self.clock.at(time_base_ns + (w & 0xFFFF_FFFF), &mut self.stats, sink);
            checked_event(((w >> 32) & 0xFFFF) as u32, ((w >> 48) & 0x7FFF) as u32, w >> 63 != 0, self.sensor, &mut self.stats, sink);
        }
        whole_words("mono", bytes.len(), 8, &mut self.stats)
    }
}

/// Encodes events as "mono" words relative to `time_base_ns` (each event within 4.29 s of it).
/// y has 15 bits: a larger y saturates to 0x7FFF, which every sensor evox accepts (height < 32768)
/// then counts as out of range, instead of wrapping onto a valid row.
pub fn encode(events: &[Event], time_base_ns: u64, out: &mut Vec<u8>) {
    for e in events {
        let dt = (e.t - time_base_ns) & 0xFFFF_FFFF;
        let w = (u64::from(e.p) << 63) | (u64::from(e.y.min(0x7FFF)) << 48) | (u64::from(e.x) << 32) | dt;
        out.extend_from_slice(&w.to_le_bytes());
    }
}

/// Packs time-sorted events into `(time_base_ns, payload)` pieces of at most `per_piece` events,
/// each within the 32-bit ns offset (4.29 s) of its base; a step back in time starts a new piece.
pub fn pack(events: &[Event], per_piece: usize) -> Vec<(u64, Vec<u8>)> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < events.len() {
        let base = events[i].t;
        let mut j = i + 1;
        while j < events.len() && j - i < per_piece && events[j].t >= base && events[j].t - base <= u64::from(u32::MAX) {
            j += 1;
        }
        let mut payload = Vec::with_capacity(8 * (j - i));
        encode(&events[i..j], base, &mut payload);
        out.push((base, payload));
        i = j;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::EventVec;

    #[test]
    fn round_trip_and_bit_layout() {
        let evs = vec![Event { t: 1_000_010, x: 5, y: 7, p: true }, Event { t: 1_000_020, x: 639, y: 479, p: false }];
        let mut bytes = Vec::new();
        encode(&evs, 1_000_000, &mut bytes);
        let w0 = u64::from_le_bytes(bytes[..8].try_into().unwrap());
        assert_eq!(w0, (1 << 63) | (7 << 48) | (5 << 32) | 10);
        let mut d = MonoDecoder::new(640, 480);
        let mut s = EventVec::new();
        d.decode(&bytes, 1_000_000, &mut s).unwrap();
        assert_eq!(s.events, evs);
    }

    #[test]
    fn truncated_and_out_of_range_are_counted() {
        let mut bytes = Vec::new();
        encode(&[Event { t: 0, x: 700, y: 1, p: true }, Event { t: 1, x: 1, y: 1, p: true }], 0, &mut bytes);
        bytes.extend_from_slice(&[1, 2, 3]);
        let mut d = MonoDecoder::new(640, 480);
        let mut s = EventVec::new();
        assert!(d.decode(&bytes, 0, &mut s).is_err());
        assert_eq!(s.events.len(), 1);
        assert_eq!(d.stats.out_of_range, 1);
        assert_eq!(d.stats.truncated_bytes, 3);
    }
}
