//! Prophesee EVT 3.0: 16-bit little-endian words, the word type in bits 15..12.
//!
//! | type | word         | payload                                           |
//! |------|--------------|---------------------------------------------------|
//! | 0x0  | ADDR_Y       | bits 10..0 y                                      |
//! | 0x2  | ADDR_X       | bit 11 polarity, bits 10..0 x: one event          |
//! | 0x3  | VECT_BASE_X  | bit 11 polarity, bits 10..0 base x                |
//! | 0x4  | VECT_12      | bits 11..0 mask: events at base+i; base += 12     |
//! | 0x5  | VECT_8       | bits 7..0 mask: events at base+i; base += 8       |
//! | 0x6  | TIME_LOW     | bits 11..0: low 12 bits of the 24-bit us time     |
//! | 0x7  | CONTINUED_4  | 4 bits of extra data for the previous word        |
//! | 0x8  | TIME_HIGH    | bits 11..0: high 12 bits; a new value restarts low |
//! | 0xA  | EXT_TRIGGER  | bits 11..8 channel id, bit 0 value                |
//! | 0xE  | OTHERS       | bits 11..0 subtype (monitoring etc.)              |
//! | 0xF  | CONTINUED_12 | 12 bits of extra data                             |
//!
//! The 24-bit microsecond clock wraps every 16.78 s; a TIME_HIGH that falls back by more than half
//! its range is a wrap and extends the time to 64 bits. Drivers split the stream at arbitrary word
//! boundaries, so all of this state lives in the decoder and carries across packets. Events before
//! the first TIME_HIGH have no known time and are counted as `before_time_sync` (as OpenEB does).

use super::{CodecError, DecodeStats, Event, EventSink};

const TYPE_ADDR_Y: u16 = 0x0;
const TYPE_ADDR_X: u16 = 0x2;
const TYPE_VECT_BASE_X: u16 = 0x3;
const TYPE_VECT_12: u16 = 0x4;
const TYPE_VECT_8: u16 = 0x5;
const TYPE_TIME_LOW: u16 = 0x6;
const TYPE_CONTINUED_4: u16 = 0x7;
const TYPE_TIME_HIGH: u16 = 0x8;
const TYPE_EXT_TRIGGER: u16 = 0xA;
const TYPE_OTHERS: u16 = 0xE;
const TYPE_CONTINUED_12: u16 = 0xF;

/// Set bits of every 12-bit mask: the baseline x86-64 target has no popcnt instruction.
static POPCOUNT12: [u8; 4096] = {
    let mut t = [0u8; 4096];
    let mut i = 0;
    while i < 4096 {
        t[i] = (i as u32).count_ones() as u8;
        i += 1;
    }
    t
};

#[inline(always)]
fn popcount12(m: u32) -> u32 {
    u32::from(POPCOUNT12[(m & 0xFFF) as usize])
}

/// Time-high ticks in one wrap of the 24-bit clock.
const TIME_HIGH_RANGE: u64 = 1 << 12;

/// The extended time-high tick of TIME_HIGH word `w` after tick `prev` (extended over wraps of the
/// 12-bit field), and whether it stepped back without wrapping.
pub(crate) fn extend_time_high(prev: u64, w: u16) -> (u64, bool) {
    super::extend_counter(prev, u64::from(w & 0xFFF), 12)
}

/// Stateful EVT 3.0 decoder for one stream.
#[derive(Debug, Clone)]
pub struct Evt3Decoder {
    width: u32,
    height: u32,
    y: u16,
    base_x: u16,
    polarity: bool,
    /// Time-high ticks, extended over wraps (units of 4096 us).
    time_high: u64,
    time_low: u64,
    synced: bool,
    /// Counts since construction.
    pub stats: DecodeStats,
}

impl Evt3Decoder {
    /// A decoder for a `width` x `height` sensor; events outside it are counted and dropped.
    pub fn new(width: u32, height: u32) -> Self {
        Self { width, height, y: 0, base_x: 0, polarity: false, time_high: 0, time_low: 0, synced: false, stats: DecodeStats::default() }
    }

    #[inline(always)]
    fn now_ns(&self) -> u64 {
        ((self.time_high << 12) | self.time_low) * 1000
    }

    /// Decodes a payload of whole words. An odd trailing byte is counted and reported as
    /// [`CodecError::Truncated`] after the whole words have been decoded.
    pub fn decode<S: EventSink>(&mut self, bytes: &[u8], sink: &mut S) -> Result<(), CodecError> {
        let (mut words, _) = bytes.as_chunks::<2>();
        if !self.synced {
            words = self.skip_to_sync(words, sink);
        }
        self.decode_synced(words, sink);
        super::whole_words("evt3", bytes.len(), 2, &mut self.stats)
    }

    /// Consumes words up to and including the first TIME_HIGH, counting the events before it.
    fn skip_to_sync<'a, S: EventSink>(&mut self, words: &'a [[u8; 2]], sink: &mut S) -> &'a [[u8; 2]] {
        for (i, b) in words.iter().enumerate() {
            let w = u16::from_le_bytes(*b);
            match w >> 12 {
                TYPE_TIME_HIGH => {
                    self.synced = true;
                    self.time_high = u64::from(w & 0xFFF);
                    self.time_low = 0;
                    sink.time(self.now_ns());
                    return &words[i + 1..];
                }
                TYPE_ADDR_X => self.stats.before_time_sync += 1,
                TYPE_VECT_12 => {
                    self.stats.before_time_sync += u64::from(popcount12(u32::from(w & 0xFFF)));
                    self.base_x = self.base_x.wrapping_add(12);
                }
                TYPE_VECT_8 => {
                    self.stats.before_time_sync += u64::from(popcount12(u32::from(w & 0xFF)));
                    self.base_x = self.base_x.wrapping_add(8);
                }
                // Row and base still matter: keep them so the first synced vector lands right.
                TYPE_ADDR_Y => self.y = w & 0x7FF,
                TYPE_VECT_BASE_X => {
                    self.base_x = w & 0x7FF;
                    self.polarity = w & 0x800 != 0;
                }
                _ => {}
            }
        }
        &[]
    }

    #[inline(always)]
    fn decode_synced<S: EventSink>(&mut self, words: &[[u8; 2]], sink: &mut S) {
        let (width, height) = (self.width, self.height);
        for b in words {
            let w = u16::from_le_bytes(*b);
            match w >> 12 {
                TYPE_ADDR_X => {
                    let x = w & 0x7FF;
                    if u32::from(x) < width && u32::from(self.y) < height {
                        self.stats.events += 1;
                        sink.event(x, self.y, w & 0x800 != 0);
                    } else {
                        self.stats.out_of_range += 1;
                    }
                }
                TYPE_VECT_12 => self.vector(u32::from(w & 0xFFF), 12, sink),
                TYPE_ADDR_Y => self.y = w & 0x7FF,
                TYPE_TIME_LOW => {
                    let low = u64::from(w & 0xFFF);
                    if low < self.time_low {
                        self.stats.time_backwards += 1;
                    }
                    self.time_low = low;
                    sink.time(self.now_ns());
                }
                TYPE_VECT_BASE_X => {
                    self.base_x = w & 0x7FF;
                    self.polarity = w & 0x800 != 0;
                }
                TYPE_VECT_8 => self.vector(u32::from(w & 0xFF), 8, sink),
                TYPE_TIME_HIGH => {
                    let (ext, back) = extend_time_high(self.time_high, w);
                    self.stats.time_backwards += u64::from(back);
                    // Sensors repeat TIME_HIGH as a keep-alive: the same tick keeps the low bits.
                    if ext != self.time_high {
                        self.time_high = ext;
                        self.time_low = 0;
                        sink.time(self.now_ns());
                    }
                }
                TYPE_EXT_TRIGGER => self.stats.triggers += 1,
                TYPE_OTHERS | TYPE_CONTINUED_4 | TYPE_CONTINUED_12 => self.stats.other_words += 1,
                // Reserved word types (0x1, 0x9, 0xB, 0xC, 0xD): skipped, counted with the others.
                _ => self.stats.other_words += 1,
            }
        }
    }

    #[inline(always)]
    fn vector<S: EventSink>(&mut self, mut mask: u32, span: u16, sink: &mut S) {
        let x0 = self.base_x;
        self.base_x = x0.wrapping_add(span);
        if mask == 0 {
            return;
        }
        let x0w = u32::from(x0);
        if u32::from(self.y) >= self.height || x0w >= self.width {
            self.stats.out_of_range += u64::from(popcount12(mask));
            return;
        }
        let room = self.width - x0w;
        if room < u32::from(span) {
            let keep = mask & ((1u32 << room) - 1);
            self.stats.out_of_range += u64::from(popcount12(mask ^ keep));
            mask = keep;
        }
        let n = popcount12(mask);
        self.stats.events += u64::from(n);
        sink.vector(x0, self.y, self.polarity, mask, n);
    }
}

/// Streaming EVT 3.0 encoder. Events sharing a microsecond, a row and a polarity within 12 pixels
/// become VECT_BASE_X + VECT_12 words, as sensors emit them; the rest become ADDR_X words.
/// Time is truncated to microseconds.
#[derive(Debug, Clone, Default)]
pub struct Evt3Encoder {
    /// Last emitted time-high tick, extended (None before the first).
    time_high: Option<u64>,
    time_low: u64,
    y: Option<u16>,
    /// Decoder's base x and polarity after our last vector word.
    base: Option<(u16, bool)>,
    scratch: Vec<(u16, bool, u16)>,
}

impl Evt3Encoder {
    pub fn new() -> Self {
        Self::default()
    }

    fn push(out: &mut Vec<u8>, w: u16) {
        out.extend_from_slice(&w.to_le_bytes());
    }

    fn set_time(&mut self, t_us: u64, out: &mut Vec<u8>) {
        let high = t_us >> 12;
        let low = t_us & 0xFFF;
        if self.time_high != Some(high) {
            // Keep wrap detection unambiguous across long silences: never step more than half a wrap.
            if let Some(mut h) = self.time_high {
                while high > h + TIME_HIGH_RANGE / 2 - 1 {
                    h += TIME_HIGH_RANGE / 2 - 1;
                    Self::push(out, (TYPE_TIME_HIGH << 12) | (h & 0xFFF) as u16);
                }
            }
            Self::push(out, (TYPE_TIME_HIGH << 12) | (high & 0xFFF) as u16);
            self.time_high = Some(high);
            self.time_low = 0;
            if low != 0 {
                Self::push(out, (TYPE_TIME_LOW << 12) | low as u16);
                self.time_low = low;
            }
        } else if self.time_low != low {
            Self::push(out, (TYPE_TIME_LOW << 12) | low as u16);
            self.time_low = low;
        }
    }

    /// Appends the words for `events` (sorted by time, x/y < 2048) to `out`.
    pub fn encode(&mut self, events: &[Event], out: &mut Vec<u8>) {
        let mut i = 0;
        while i < events.len() {
            let t_us = events[i].t / 1000;
            let mut j = i;
            while j < events.len() && events[j].t / 1000 == t_us {
                j += 1;
            }
            self.set_time(t_us, out);
            let mut group = std::mem::take(&mut self.scratch);
            group.clear();
            group.extend(events[i..j].iter().map(|e| (e.y, e.p, e.x)));
            group.sort_unstable();
            let mut k = 0;
            while k < group.len() {
                let (y, p, _) = group[k];
                let mut r = k;
                while r < group.len() && group[r].0 == y && group[r].1 == p {
                    r += 1;
                }
                self.encode_row(y, p, &group[k..r], out);
                k = r;
            }
            self.scratch = group;
            i = j;
        }
    }

    fn encode_row(&mut self, y: u16, p: bool, row: &[(u16, bool, u16)], out: &mut Vec<u8>) {
        if self.y != Some(y) {
            Self::push(out, (TYPE_ADDR_Y << 12) | (y & 0x7FF));
            self.y = Some(y);
        }
        let pbit = u16::from(p) << 11;
        let mut i = 0;
        while i < row.len() {
            let x = row[i].2;
            let mut mask = 1u16;
            let mut k = i + 1;
            while k < row.len() && row[k].2 < x + 12 && row[k].2 > row[k - 1].2 {
                mask |= 1 << (row[k].2 - x);
                k += 1;
            }
            if k - i >= 2 {
                if self.base != Some((x, p)) {
                    Self::push(out, (TYPE_VECT_BASE_X << 12) | pbit | (x & 0x7FF));
                }
                Self::push(out, (TYPE_VECT_12 << 12) | mask);
                self.base = Some((x + 12, p));
                i = k;
            } else {
                Self::push(out, (TYPE_ADDR_X << 12) | pbit | (x & 0x7FF));
                i += 1;
            }
        }
    }
}

/// Convenience for tests and tools: decodes a whole EVT3 byte stream into events.
pub fn decode_all(bytes: &[u8], width: u32, height: u32) -> (Vec<Event>, DecodeStats) {
    let mut dec = Evt3Decoder::new(width, height);
    let mut sink = super::EventVec::new();
    let _ = dec.decode(bytes, &mut sink);
    (sink.events, dec.stats)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ev(t_us: u64, x: u16, y: u16, p: bool) -> Event {
        Event { t: t_us * 1000, x, y, p }
    }

    fn words(ws: &[u16]) -> Vec<u8> {
        ws.iter().flat_map(|w| w.to_le_bytes()).collect()
    }

    #[test]
    fn every_word_type_decodes() {
        let bytes = words(&[
            0x2005, // ADDR_X before sync: counted, dropped
            0x8001, // TIME_HIGH 1 -> t = 4096 us
            0x6010, // TIME_LOW 0x10 -> t = 4112 us
            0x0007, // ADDR_Y 7
            0x2803, // ADDR_X x=3 ON
            0x3064, // VECT_BASE_X x=100 OFF
            0x4005, // VECT_12 mask 0b101 -> x 100, 102
            0x5081, // VECT_8 mask 0x81 -> x 112, 119
            0xA101, // EXT_TRIGGER
            0xE000, // OTHERS
            0x7003, // CONTINUED_4
            0xF123, // CONTINUED_12
            0x1000, // reserved
        ]);
        let mut d = Evt3Decoder::new(640, 480);
        let mut s = crate::codec::EventVec::new();
        d.decode(&bytes, &mut s).unwrap();
        assert_eq!(
            s.events,
            vec![ev(4112, 3, 7, true), ev(4112, 100, 7, false), ev(4112, 102, 7, false), ev(4112, 112, 7, false), ev(4112, 119, 7, false)]
        );
        assert_eq!(d.stats.before_time_sync, 1);
        assert_eq!(d.stats.triggers, 1);
        assert_eq!(d.stats.other_words, 4);
        assert_eq!(d.stats.events, 5);
    }

    #[test]
    fn time_high_wrap_extends_time() {
        let bytes = words(&[0x8FFF, 0x6FFF, 0x0001, 0x2001, 0x8000, 0x6001, 0x2002]);
        let (evs, st) = decode_all(&bytes, 10, 10);
        assert_eq!(evs[0].t, ((0xFFFu64 << 12) | 0xFFF) * 1000);
        assert_eq!(evs[1].t, ((1u64 << 24) | 1) * 1000);
        assert_eq!(st.time_backwards, 0);
    }

    #[test]
    fn small_time_high_step_back_is_counted_not_wrapped() {
        let bytes = words(&[0x8010, 0x2001, 0x800F, 0x2002]);
        let (evs, st) = decode_all(&bytes, 10, 10);
        assert_eq!(evs[1].t, (0xFu64 << 12) * 1000);
        assert_eq!(st.time_backwards, 1);
    }

    #[test]
    fn repeated_time_high_keeps_the_low_bits() {
        let bytes = words(&[0x8001, 0x6123, 0x8001, 0x0001, 0x2001]);
        let (evs, st) = decode_all(&bytes, 10, 10);
        assert_eq!(evs[0].t, ((1u64 << 12) | 0x123) * 1000);
        assert_eq!(st.time_backwards, 0);
    }

    #[test]
    fn out_of_range_events_are_counted() {
        // width 10: x = 12 out; vector base 8 keeps x 8, 9 and drops 10, 11; row 20 out.
        let bytes = words(&[0x8000, 0x0001, 0x200C, 0x3008, 0x400F, 0x0014, 0x2001]);
        let (evs, st) = decode_all(&bytes, 10, 10);
        assert_eq!(evs.iter().map(|e| e.x).collect::<Vec<_>>(), vec![8, 9]);
        assert_eq!(st.out_of_range, 1 + 2 + 1);
    }

    #[test]
    fn state_carries_across_arbitrary_word_splits() {
        let mut evs = Vec::new();
        for t in 0..300u64 {
            for k in 0..5u16 {
                evs.push(ev(t * 37, (t as u16 * 7 + k * 3) % 640, (t as u16 + k) % 480, (t + u64::from(k)) % 2 == 0));
            }
        }
        let mut bytes = Vec::new();
        Evt3Encoder::new().encode(&evs, &mut bytes);
        let (whole, _) = decode_all(&bytes, 640, 480);
        for split in [2usize, 6, 100, 1000] {
            let mut d = Evt3Decoder::new(640, 480);
            let mut s = crate::codec::EventVec::new();
            for chunk in bytes.chunks(split) {
                d.decode(chunk, &mut s).unwrap();
            }
            assert_eq!(s.events, whole, "split {split}");
        }
        let mut sorted = evs.clone();
        sorted.sort_by_key(|e| (e.t, e.y, e.p, e.x));
        let mut got = whole.clone();
        got.sort_by_key(|e| (e.t, e.y, e.p, e.x));
        assert_eq!(got, sorted);
    }

    #[test]
    fn encoder_uses_vectors_for_runs() {
        let evs: Vec<Event> = (0..12).map(|x| ev(5, 100 + x, 3, true)).collect();
        let mut bytes = Vec::new();
        Evt3Encoder::new().encode(&evs, &mut bytes);
        // TIME_HIGH, TIME_LOW, ADDR_Y, VECT_BASE_X, VECT_12
        assert_eq!(bytes.len(), 10);
        assert_eq!(decode_all(&bytes, 640, 480).0, evs);
    }

    #[test]
    fn odd_length_is_reported_after_decoding_whole_words() {
        let mut bytes = words(&[0x8000, 0x0001, 0x2001]);
        bytes.push(0x55);
        let mut d = Evt3Decoder::new(10, 10);
        let mut s = crate::codec::EventVec::new();
        let err = d.decode(&bytes, &mut s).unwrap_err();
        assert!(matches!(err, CodecError::Truncated { len: 7, .. }));
        assert_eq!(s.events.len(), 1);
        assert_eq!(d.stats.truncated_bytes, 1);
    }

    #[test]
    fn long_silence_survives_wrap_detection() {
        let evs = vec![ev(10, 1, 1, true), ev(10 + 40_000_000, 2, 2, false)];
        let mut bytes = Vec::new();
        Evt3Encoder::new().encode(&evs, &mut bytes);
        assert_eq!(decode_all(&bytes, 10, 10).0, evs);
    }
}
