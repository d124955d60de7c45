//! Prophesee EVT 2.0 and EVT 2.1, the RAW formats of older and high-rate Metavision setups
//! (`evox convert` reads them; no ROS driver publishes them).
//!
//! EVT 2.0: 32-bit little-endian words, type in bits 31..28.
//!
//! | type | word          | payload                                             |
//! |------|---------------|-----------------------------------------------------|
//! | 0x0  | CD_OFF        | bits 27..22 time low (6 bits), 21..11 x, 10..0 y     |
//! | 0x1  | CD_ON         | as CD_OFF                                           |
//! | 0x8  | EVT_TIME_HIGH | bits 27..0: time >> 6 (µs)                          |
//! | 0xA  | EXT_TRIGGER   | counted                                             |
//! | 0xE  | OTHERS        | counted                                             |
//! | 0xF  | CONTINUED     | counted                                             |
//!
//! EVT 2.1: 64-bit words, type in bits 63..60. EVT_NEG (0x0) / EVT_POS (0x1) carry bits 59..54
//! time low, 53..43 x (a multiple of 32), 42..32 y and in bits 31..0 a mask: bit i = an event at
//! x + i. EVT_TIME_HIGH (0x8) has time >> 6 in bits 59..32. Words are little-endian, except that
//! the IMX636 sends the upper 32-bit half first (`endianness=legacy` in the RAW header).
//!
//! Both have a 34-bit µs clock (4.77 h): a TIME_HIGH that falls back by more than half its range is
//! a wrap. Events before the first TIME_HIGH have no known time and are counted as
//! `before_time_sync`, as in EVT 3.0.

use super::{DecodeStats, EventSink, TimeTracker, checked_event, extend_counter, whole_words};

const CD_OFF: u64 = 0x0;
const CD_ON: u64 = 0x1;
const TIME_HIGH: u64 = 0x8;
const EXT_TRIGGER: u64 = 0xA;

/// The time state the two versions share: the extended TIME_HIGH and its announcement.
#[derive(Debug, Clone, Default)]
struct Clock {
    /// TIME_HIGH (units of 64 µs), extended over wraps; None before the first one.
    high: Option<u64>,
    tracker: TimeTracker,
}

impl Clock {
    fn set_high(&mut self, value: u64, stats: &mut DecodeStats) {
        let ext = match self.high {
            Some(prev) => {
                let (ext, back) = extend_counter(prev, value, 28);
                stats.time_backwards += u64::from(back);
                ext
            }
            None => value,
        };
        self.high = Some(ext);
    }

    /// Announces the time of an event with these low bits; false before the first TIME_HIGH.
    #[inline]
    fn at<S: EventSink>(&mut self, low: u64, stats: &mut DecodeStats, sink: &mut S) -> bool {
        match self.high {
            Some(high) => {
                self.tracker.at(((high << 6) | low) * 1000, stats, sink);
                true
            }
            None => false,
        }
    }
}

/// Which of the two word formats a stream has.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Evt2Version {
    /// EVT 2.0: 32-bit words.
    V20,
    /// EVT 2.1: 64-bit words; `halves_swapped`: the upper 32-bit half comes first (IMX636,
    /// `endianness=legacy`).
    V21 { halves_swapped: bool },
}

impl Evt2Version {
    pub fn name(self) -> &'static str {
        match self {
            Self::V20 => "EVT 2.0",
            Self::V21 { .. } => "EVT 2.1",
        }
    }
}

/// Stateful EVT 2.0 / 2.1 decoder for one stream.
#[derive(Debug, Clone)]
pub struct Evt2Decoder {
    sensor: (u32, u32),
    version: Evt2Version,
    clock: Clock,
    pub stats: DecodeStats,
}

impl Evt2Decoder {
    pub fn new(width: u32, height: u32, version: Evt2Version) -> Self {
        Self { sensor: (width, height), version, clock: Clock::default(), stats: DecodeStats::default() }
    }

    /// Decodes whole words (4 bytes for EVT 2.0, 8 for 2.1); trailing bytes are counted and reported.
    pub fn decode<S: EventSink>(&mut self, bytes: &[u8], sink: &mut S) -> Result<(), super::CodecError> {
        match self.version {
            Evt2Version::V20 => self.decode_20(bytes, sink),
            Evt2Version::V21 { halves_swapped } => self.decode_21(bytes, halves_swapped, sink),
        }
    }

    fn decode_20<S: EventSink>(&mut self, bytes: &[u8], sink: &mut S) -> Result<(), super::CodecError> {
        for b in bytes.as_chunks::<4>().0 {
            let w = u64::from(u32::from_le_bytes(*b));
            match w >> 28 {
                t @ (CD_OFF | CD_ON) => {
                    if self.clock.at((w >> 22) & 0x3F, &mut self.stats, sink) {
                        checked_event(((w >> 11) & 0x7FF) as u32, (w & 0x7FF) as u32, t == CD_ON, self.sensor, &mut self.stats, sink);
                    } else {
                        self.stats.before_time_sync += 1;
                    }
                }
                TIME_HIGH => self.clock.set_high(w & 0xFFF_FFFF, &mut self.stats),
                EXT_TRIGGER => self.stats.triggers += 1,
                _ => self.stats.other_words += 1,
            }
        }
        whole_words("evt2", bytes.len(), 4, &mut self.stats)
    }

    fn decode_21<S: EventSink>(&mut self, bytes: &[u8], halves_swapped: bool, sink: &mut S) -> Result<(), super::CodecError> {
        for b in bytes.as_chunks::<8>().0 {
            let (first, second) = (u64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])), u64::from(u32::from_le_bytes([b[4], b[5], b[6], b[7]])));
            let w = if halves_swapped { (first << 32) | second } else { (second << 32) | first };
            match w >> 60 {
                t @ (CD_OFF | CD_ON) => self.vector(w, t == CD_ON, sink),
                TIME_HIGH => self.clock.set_high((w >> 32) & 0xFFF_FFFF, &mut self.stats),
                EXT_TRIGGER => self.stats.triggers += 1,
                _ => self.stats.other_words += 1,
            }
        }
        whole_words("evt2.1", bytes.len(), 8, &mut self.stats)
    }

    #[inline]
    fn vector<S: EventSink>(&mut self, w: u64, p: bool, sink: &mut S) {
        let mut mask = w as u32;
        if mask == 0 {
            return;
        }
        if !self.clock.at((w >> 54) & 0x3F, &mut self.stats, sink) {
            self.stats.before_time_sync += u64::from(mask.count_ones());
            return;
        }
        let (x0, y) = (((w >> 43) & 0x7FF) as u32, ((w >> 32) & 0x7FF) as u32);
        let (width, height) = self.sensor;
        if y >= height || x0 >= width {
            self.stats.out_of_range += u64::from(mask.count_ones());
            return;
        }
        if width - x0 < 32 {
            let keep = mask & ((1u32 << (width - x0)) - 1);
            self.stats.out_of_range += u64::from((mask & !keep).count_ones());
            mask = keep;
        }
        let n = mask.count_ones();
        self.stats.events += u64::from(n);
        sink.vector(x0 as u16, y as u16, p, mask, n);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::{CodecError, Event, EventVec};

    fn evt2_cd(p: bool, low: u32, x: u32, y: u32) -> u32 {
        (u32::from(p) << 28) | (low << 22) | (x << 11) | y
    }
    fn evt2_high(t_us: u64) -> u32 {
        (0x8 << 28) | ((t_us >> 6) as u32 & 0xFFF_FFFF)
    }

    #[test]
    fn evt2_times_coordinates_and_counts() {
        let words = [evt2_cd(true, 1, 5, 6), evt2_high(640), evt2_cd(true, 3, 10, 20), evt2_cd(false, 3, 11, 21), (0xA << 28), (0xE << 28), evt2_cd(true, 4, 700, 2), evt2_high(1280), evt2_cd(false, 0, 1, 1)];
        let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
        let mut d = Evt2Decoder::new(640, 480, Evt2Version::V20);
        let mut v = EventVec::new();
        // Split mid-word: the tail of the first call is reported, the decoder state carries.
        assert!(matches!(d.decode(&bytes[..10], &mut v), Err(CodecError::Truncated { .. })));
        d.decode(&bytes[8..], &mut v).unwrap();
        let e = |t: u64, x, y, p| Event { t: t * 1000, x, y, p };
        assert_eq!(v.events, vec![e(643, 10, 20, true), e(643, 11, 21, false), e(1280, 1, 1, false)]);
        assert_eq!((d.stats.before_time_sync, d.stats.out_of_range, d.stats.triggers, d.stats.other_words), (1, 1, 1, 1));
    }

    #[test]
    fn evt2_wraps_the_34_bit_clock() {
        let late = (1u64 << 34) - 64;
        let words = [evt2_high(late), evt2_cd(true, 0, 1, 1), evt2_high(0), evt2_cd(true, 0, 2, 2)];
        let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
        let mut d = Evt2Decoder::new(64, 64, Evt2Version::V20);
        let mut v = EventVec::new();
        d.decode(&bytes, &mut v).unwrap();
        assert_eq!(v.events[1].t - v.events[0].t, 64_000);
        assert_eq!(d.stats.time_backwards, 0);
    }

    fn evt21_vec(p: bool, low: u64, x: u64, y: u64, mask: u32) -> u64 {
        (u64::from(p) << 60) | (low << 54) | (x << 43) | (y << 32) | u64::from(mask)
    }

    #[test]
    fn evt21_vectors_in_both_word_orders() {
        let words = [(0x8u64 << 60) | ((100u64 >> 6) << 32), evt21_vec(true, 36, 32, 7, 0b1011), evt21_vec(false, 36, 64, 8, 0xFFFF_FFFF)];
        for swapped in [false, true] {
            let bytes: Vec<u8> = words.iter().flat_map(|w| if swapped { [((w >> 32) as u32).to_le_bytes(), (*w as u32).to_le_bytes()].concat() } else { w.to_le_bytes().to_vec() }).collect();
            // 80 px wide: the second vector's last 16 pixels are outside.
            let mut d = Evt2Decoder::new(80, 10, Evt2Version::V21 { halves_swapped: swapped });
            let mut v = EventVec::new();
            d.decode(&bytes, &mut v).unwrap();
            let xs: Vec<u16> = v.events.iter().map(|e| e.x).collect();
            assert_eq!(&xs[..3], &[32, 33, 35]);
            assert_eq!(xs[3..], (64..80).collect::<Vec<u16>>()[..]);
            assert!(v.events.iter().all(|e| e.t == 100_000));
            assert_eq!((v.events[0].p, v.events[3].p, v.events[3].y), (true, false, 8));
            assert_eq!((d.stats.events, d.stats.out_of_range), (19, 16));
        }
    }
}
