//! iniVation cameras as libcaer_driver publishes them (event_camera_codecs' definitions):
//!
//! - `libcaer`: libcaer's polarity events, 8 bytes each, little-endian: a u32 with x in bits
//!   17..31, y in bits 2..16 and polarity in bit 1, then an i32 timestamp in µs. Sensor time is
//!   `time_base` (ns) + timestamp x 1000; a timestamp that goes back within a packet is a 31-bit
//!   rollover and adds 2^31 µs.
//! - `libcaer_cmp`: 16-bit little-endian words, a 4-bit code in bits 12..15. TIME_HIGH (0) sets
//!   bits 12..23 of the time offset, TIME_LOW (1) bits 0..11; ADDR_X (2) sets x (11 bits);
//!   ADDR_Y (3) is one event at (x, y) with the polarity in bit 11; VECT_BASE_Y (4) sets a base y
//!   and polarity, and VECT_8 (5) is up to 8 events at (x, base y + i) for each set bit i, then
//!   moves the base y on by 8. Sensor time is (`time_base` in µs + offset) x 1000 ns. The time
//!   offset starts at 0 in every packet; x, base y and polarity carry over.

use super::{CodecError, DecodeStats, EventSink, TimeTracker, checked_event, whole_words};

#[derive(Debug, Clone)]
pub struct LibcaerDecoder {
    sensor: (u32, u32),
    clock: TimeTracker,
    pub stats: DecodeStats,
}

impl LibcaerDecoder {
    pub fn new(width: u32, height: u32) -> Self {
        Self { sensor: (width, height), clock: TimeTracker::default(), stats: DecodeStats::default() }
    }

    pub fn decode<S: EventSink>(&mut self, bytes: &[u8], time_base_ns: u64, sink: &mut S) -> Result<(), CodecError> {
        let (words, _) = bytes.as_chunks::<8>();
        let mut high = time_base_ns;
        let mut last_low = 0u64;
        for w in words {
            let data = u32::from_le_bytes([w[0], w[1], w[2], w[3]]);
            // Sign-extended as libcaer's int32 timestamp is; a negative one wraps like the codec's.
            let low = i64::from(i32::from_le_bytes([w[4], w[5], w[6], w[7]])) as u64;
            if low < last_low {
                high = high.wrapping_add((1u64 << 31) * 1000);
            }
            last_low = low;
            self.clock.at(high.wrapping_add(low.wrapping_mul(1000)), &mut self.stats, sink);
            checked_event((data >> 17) & 0x7FFF, (data >> 2) & 0x7FFF, (data >> 1) & 1 != 0, self.sensor, &mut self.stats, sink);
        }
        whole_words("libcaer", bytes.len(), 8, &mut self.stats)
    }
}

const TIME_HIGH: u16 = 0;
const TIME_LOW: u16 = 1;
const ADDR_X: u16 = 2;
const ADDR_Y: u16 = 3;
const VECT_BASE_Y: u16 = 4;
const VECT_8: u16 = 5;

#[derive(Debug, Clone)]
pub struct LibcaerCmpDecoder {
    sensor: (u32, u32),
    x: u32,
    base_y: u32,
    polarity: bool,
    clock: TimeTracker,
    pub stats: DecodeStats,
}

impl LibcaerCmpDecoder {
    pub fn new(width: u32, height: u32) -> Self {
        Self { sensor: (width, height), x: 0, base_y: 0, polarity: false, clock: TimeTracker::default(), stats: DecodeStats::default() }
    }

    fn event<S: EventSink>(&mut self, t: u64, y: u32, p: bool, sink: &mut S) {
        self.clock.at(t, &mut self.stats, sink);
        checked_event(self.x, y, p, self.sensor, &mut self.stats, sink);
    }

    /// `time_base_us`: the packet's `time_base`, which this encoding counts in µs.
    pub fn decode<S: EventSink>(&mut self, bytes: &[u8], time_base_us: u64, sink: &mut S) -> Result<(), CodecError> {
        let (words, _) = bytes.as_chunks::<2>();
        let (mut high, mut low) = (0u64, 0u64);
        for w in words {
            let w = u16::from_le_bytes(*w);
            let (code, v) = (w >> 12, w & 0x0FFF);
            let t = time_base_us.wrapping_add(high | low).wrapping_mul(1000);
            match code {
                TIME_HIGH => high = u64::from(v) << 12,
                TIME_LOW => low = u64::from(v),
                ADDR_X => self.x = u32::from(v & 0x07FF),
                ADDR_Y => self.event(t, u32::from(v & 0x07FF), v & 0x0800 != 0, sink),
                VECT_BASE_Y => {
                    self.base_y = u32::from(v & 0x07FF);
                    self.polarity = v & 0x0800 != 0;
                }
                VECT_8 => {
                    for i in 0..8 {
                        if v & (1 << i) != 0 {
                            self.event(t, self.base_y + i, self.polarity, sink);
                        }
                    }
                    self.base_y += 8;
                }
                _ => self.stats.other_words += 1,
            }
        }
        whole_words("libcaer_cmp", bytes.len(), 2, &mut self.stats)
    }
}
