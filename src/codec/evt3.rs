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
//!
//! A real sensor's stream is mostly ADDR_Y, ADDR_X, TIME_LOW and repeated TIME_HIGH words in no
//! fixed order, so a word-by-word `match` mispredicts about once an event. Where the CPU has AVX2
//! ([`DecodePath::Avx2`], chosen at run time) blocks of 16 such words are decoded at once: the row
//! and time low of every word come from a prefix scan, and only the events are visited one by one.
//! A block with anything else in it (vectors, a new TIME_HIGH, time going back, an event outside the
//! sensor) takes the word-by-word path, so both paths give the same events, times and counts.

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

/// How an [`Evt3Decoder`] walks the words.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DecodePath {
    /// Word by word; every CPU.
    Portable,
    /// 16-word blocks with AVX2 where they hold only single events, rows and times (x86-64 with
    /// AVX2, POPCNT and BMI1: every CPU with AVX2 has the other two).
    Avx2,
}

impl DecodePath {
    pub fn name(self) -> &'static str {
        match self {
            Self::Portable => "portable",
            Self::Avx2 => "avx2",
        }
    }

    /// The fastest path this CPU has.
    pub fn detect() -> Self {
        Self::available().pop().expect("the portable path is always there")
    }

    /// Every path this CPU can run, portable first.
    pub fn available() -> Vec<Self> {
        let mut v = vec![Self::Portable];
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("popcnt") && std::arch::is_x86_feature_detected!("bmi1") {
            v.push(Self::Avx2);
        }
        v
    }
}

/// Stateful EVT 3.0 decoder for one stream.
#[derive(Debug, Clone)]
pub struct Evt3Decoder {
    path: DecodePath,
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
        Self::with_path(width, height, DecodePath::detect())
    }

    /// A decoder on the given path (one of [`DecodePath::available`]: benchmarks and tests compare them).
    pub fn with_path(width: u32, height: u32, path: DecodePath) -> Self {
        assert!(DecodePath::available().contains(&path), "{path:?} is not available on this CPU");
        Self { path, width, height, y: 0, base_x: 0, polarity: false, time_high: 0, time_low: 0, synced: false, stats: DecodeStats::default() }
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

    fn decode_synced<S: EventSink>(&mut self, words: &[[u8; 2]], sink: &mut S) {
        match self.path {
            DecodePath::Portable => self.decode_words(words, sink),
            // SAFETY: `with_path` admits Avx2 only where the CPU has it.
            #[cfg(target_arch = "x86_64")]
            DecodePath::Avx2 => unsafe { self.decode_avx2(words, sink) },
            #[cfg(not(target_arch = "x86_64"))]
            DecodePath::Avx2 => unreachable!("with_path admits Avx2 only on x86-64"),
        }
    }

    /// Blocks of 16 words that [`avx2::Block`] takes, word by word the others and the tail.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,popcnt,bmi1")]
    fn decode_avx2<S: EventSink>(&mut self, words: &[[u8; 2]], sink: &mut S) {
        let (blocks, tail) = words.as_chunks::<16>();
        let size = avx2::Size::new(self.width, self.height);
        let vectors = |b: &[[u8; 2]; 16]| b[0][1] >> 4 == TYPE_VECT_12 as u8 && b[15][1] >> 4 == TYPE_VECT_12 as u8;
        let mut k = 0;
        while let Some(block) = blocks.get(k) {
            // A busy row's run of vectors goes word by word in one piece.
            if vectors(block) {
                let start = k;
                while blocks.get(k).is_some_and(vectors) {
                    k += 1;
                }
                self.decode_portable(blocks[start..k].as_flattened(), sink);
                continue;
            }
            k += 1;
            let Some(b) = avx2::Block::decode(block, self.y, self.time_low as u16, (self.time_high & 0xFFF) as u16, size) else {
                self.decode_portable(block, sink);
                continue;
            };
            self.emit(&b, sink);
            self.stats.events += u64::from(b.events.count_ones());
            self.stats.other_words += u64::from(b.others.count_ones());
            self.stats.triggers += u64::from(b.triggers.count_ones());
            self.y = b.y[15];
            if b.any_low {
                self.time_low = u64::from(b.low[15]);
            }
        }
        self.decode_portable(tail, sink);
    }

    /// A decoded block's events and its last time, to the sink. Blocks never change the time high.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    fn emit<S: EventSink>(&self, b: &avx2::Block, sink: &mut S) {
        let high = self.time_high << 12;
        let mut lanes = b.events;
        let events = std::iter::from_fn(|| {
            (lanes != 0).then(|| {
                let i = (lanes.trailing_zeros() / 2) as usize;
                lanes &= lanes - 1;
                ((high | u64::from(b.low[i])) * 1000, b.x[i] & 0x7FF, b.y[i], b.x[i] & 0x800 != 0)
            })
        });
        sink.run(events, (high | u64::from(b.low[15])) * 1000);
    }

    /// [`Self::decode_words`] for the AVX2 path: not inlined there, so compiled without AVX2 (its
    /// vector runs were ~15% slower compiled inside that path).
    #[inline(never)]
    fn decode_portable<S: EventSink>(&mut self, words: &[[u8; 2]], sink: &mut S) {
        self.decode_words(words, sink);
    }

    #[inline(always)]
    fn decode_words<S: EventSink>(&mut self, words: &[[u8; 2]], sink: &mut S) {
        let (width, height) = (self.width, self.height);
        let mut k = 0;
        while let Some(b) = words.get(k) {
            k += 1;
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
                TYPE_VECT_12 => {
                    self.vector(u32::from(w & 0xFFF), 12, sink);
                    // A busy row is a long run of VECT_12 words: take it without the dispatch.
                    while let Some(b) = words.get(k)
                        && b[1] >> 4 == TYPE_VECT_12 as u8
                    {
                        k += 1;
                        self.vector(u32::from(u16::from_le_bytes(*b) & 0xFFF), 12, sink);
                    }
                }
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

/// The AVX2 block decoder behind [`DecodePath::Avx2`].
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    /// Sensor bounds as 16-bit lanes (coordinates are 11 bits, so 2048 bounds them all).
    #[derive(Clone, Copy)]
    pub(super) struct Size {
        width: i16,
        height: i16,
    }

    impl Size {
        pub(super) fn new(width: u32, height: u32) -> Self {
            Self { width: width.min(2048) as i16, height: height.min(2048) as i16 }
        }
    }

    /// 16 words that hold only ADDR_Y, ADDR_X (inside the sensor), TIME_LOW (not going back),
    /// TIME_HIGH repeating the current tick, triggers and skipped words; per word its row and
    /// time low as the word-by-word decoder would have them after it.
    pub(super) struct Block {
        /// Payload (polarity bit 11, x bits 10..0) of each word.
        pub x: [u16; 16],
        pub y: [u16; 16],
        pub low: [u16; 16],
        /// Bit 2i set: word i is an event (the byte mask of the 16-bit lanes, one bit per lane kept).
        pub events: u32,
        pub others: u32,
        pub triggers: u32,
        pub any_low: bool,
    }

    /// Inclusive prefix maximum over the 16 lanes: three steps within each 128-bit half, then the
    /// low half's last lane into the high half.
    #[inline]
    #[target_feature(enable = "avx2,popcnt,bmi1")]
    fn prefix_max(v: __m256i) -> __m256i {
        let v = _mm256_max_epu16(v, _mm256_slli_si256::<2>(v));
        let v = _mm256_max_epu16(v, _mm256_slli_si256::<4>(v));
        let v = _mm256_max_epu16(v, _mm256_slli_si256::<8>(v));
        let low_half_up = _mm256_permute2x128_si256::<0x08>(v, v);
        _mm256_max_epu16(v, _mm256_shuffle_epi8(low_half_up, _mm256_set1_epi16(0x0F0E)))
    }

    impl Block {
        /// The block of `words` after row `y`, time low `low` and time-high tick `high` (12 bits),
        /// or None when it needs the word-by-word decoder.
        #[inline]
        #[target_feature(enable = "avx2,popcnt,bmi1")]
        pub(super) fn decode(words: &[[u8; 2]; 16], y: u16, low: u16, high: u16, size: Size) -> Option<Self> {
            // SAFETY: `words` is 32 readable bytes; loadu has no alignment requirement.
            let v = unsafe { _mm256_loadu_si256(words.as_ptr().cast()) };
            let k = |c: u16| _mm256_set1_epi16(c as i16);
            let ty = _mm256_srli_epi16::<12>(v);
            let pay = _mm256_and_si256(v, k(0xFFF));
            let is = |t: u16| _mm256_cmpeq_epi16(ty, k(t));
            let (is_y, is_x, is_low, is_high, is_trig) = (is(0), is(2), is(6), is(8), is(0xA));
            let is_vector = _mm256_and_si256(_mm256_cmpgt_epi16(ty, k(2)), _mm256_cmpgt_epi16(k(6), ty));
            let new_high = _mm256_andnot_si256(_mm256_cmpeq_epi16(pay, k(high)), is_high);

            // Row of each word: the last ADDR_Y at or before it, tagged with its position so that
            // the maximum is the latest; words before any ADDR_Y keep the row carried in.
            let lane = _mm256_setr_epi16(1 << 11, 2 << 11, 3 << 11, 4 << 11, 5 << 11, 6 << 11, 7 << 11, 8 << 11, 9 << 11, 10 << 11, 11 << 11, 12 << 11, 13 << 11, 14 << 11, 15 << 11, (16u16 << 11) as i16);
            let tag = prefix_max(_mm256_and_si256(is_y, _mm256_or_si256(lane, _mm256_and_si256(pay, k(0x7FF)))));
            let rows = _mm256_blendv_epi8(_mm256_and_si256(tag, k(0x7FF)), k(y), _mm256_cmpeq_epi16(tag, _mm256_setzero_si256()));

            // Time low: while it never goes back, the latest is the largest so far.
            let lows = _mm256_max_epu16(prefix_max(_mm256_and_si256(is_low, pay)), k(low));
            let back = _mm256_andnot_si256(_mm256_cmpeq_epi16(lows, pay), is_low);

            let x = _mm256_and_si256(pay, k(0x7FF));
            let inside = _mm256_and_si256(_mm256_cmpgt_epi16(k(size.width as u16), x), _mm256_cmpgt_epi16(k(size.height as u16), rows));
            let outside = _mm256_andnot_si256(inside, is_x);

            let slow = _mm256_or_si256(_mm256_or_si256(is_vector, new_high), _mm256_or_si256(back, outside));
            if _mm256_movemask_epi8(slow) != 0 {
                return None;
            }
            let known = _mm256_or_si256(_mm256_or_si256(is_y, is_x), _mm256_or_si256(_mm256_or_si256(is_low, is_high), is_trig));
            let lanes = |m: __m256i| _mm256_movemask_epi8(m) as u32 & 0x5555_5555;
            let mut b = Self { x: [0; 16], y: [0; 16], low: [0; 16], events: lanes(is_x), others: !lanes(known) & 0x5555_5555, triggers: lanes(is_trig), any_low: lanes(is_low) != 0 };
            // SAFETY: each array is 32 writable bytes; storeu has no alignment requirement.
            unsafe {
                _mm256_storeu_si256(b.x.as_mut_ptr().cast(), pay);
                _mm256_storeu_si256(b.y.as_mut_ptr().cast(), rows);
                _mm256_storeu_si256(b.low.as_mut_ptr().cast(), lows);
            }
            Some(b)
        }
    }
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
    /// A word soup in the proportions of a real sensor's stream, with every irregular word in it:
    /// vectors, new and stepped-back TIME_HIGHs, TIME_LOWs going back, rows and columns outside a
    /// 640x480 sensor, triggers, skipped and reserved words.
    fn soup(n: usize, seed: u64) -> Vec<u8> {
        let mut r = seed;
        let mut next = move || {
            r ^= r << 13;
            r ^= r >> 7;
            r ^= r << 17;
            r
        };
        let (mut high, mut low) = (5u16, 0u16);
        let mut ws = vec![0x8000 | high];
        for _ in 0..n {
            let v = next();
            let w = match v % 1000 {
                0..=259 => ((v >> 16) % 500) as u16,                                 // ADDR_Y, some outside
                260..=519 => 0x2000 | ((v >> 16) as u16 & 0x800) | ((v >> 28) % 660) as u16, // ADDR_X
                520..=759 => {
                    low = if v % 97 == 0 { low.saturating_sub(3) } else { (low + ((v >> 20) % 4) as u16).min(0xFFF) };
                    0x6000 | low
                }
                760..=899 => {
                    if v % 53 == 0 {
                        high = if v % 2 == 0 { high + 1 } else { high.saturating_sub(1) };
                        low = 0;
                    }
                    0x8000 | high
                }
                900..=929 => 0x3000 | ((v >> 16) as u16 & 0x800) | ((v >> 28) % 650) as u16,
                930..=949 => 0x4000 | ((v >> 16) as u16 & 0xFFF),
                950..=959 => 0x5000 | ((v >> 16) as u16 & 0xFF),
                960..=969 => 0xA000 | ((v >> 16) as u16 & 0xF01),
                _ => [0x1000, 0x7000, 0x9000, 0xB000, 0xC000, 0xD000, 0xE000, 0xF000][(v >> 16) as usize % 8] | ((v >> 24) as u16 & 0xFFF),
            };
            ws.push(w);
        }
        words(&ws)
    }

    #[test]
    fn every_path_gives_the_same_events_times_counts_and_windows() {
        use crate::frame::WindowAccumulator;
        for seed in 1..=8u64 {
            let bytes = soup(20_000, seed * 0x9E37_79B9);
            let mut first = None;
            for path in DecodePath::available() {
                for split in [bytes.len(), 2, 34, 1000] {
                    let mut d = Evt3Decoder::with_path(640, 480, path);
                    let mut events = crate::codec::EventVec::new();
                    let mut acc = WindowAccumulator::new(640, 480, 3_000);
                    for chunk in bytes.chunks(split) {
                        d.decode(chunk, &mut events).unwrap();
                    }
                    let mut d2 = Evt3Decoder::with_path(640, 480, path);
                    for chunk in bytes.chunks(split) {
                        d2.decode(chunk, &mut acc).unwrap();
                    }
                    acc.finish();
                    assert_eq!(d.stats, d2.stats);
                    let got = (events.events, d.stats, acc.out, acc.late_events, acc.time_jumps);
                    match &first {
                        None => first = Some(got),
                        Some(f) => assert!(f == &got, "seed {seed}, {path:?}, split {split}"),
                    }
                }
            }
            // The soup reaches every counter, so the comparison covers each of them.
            let (events, stats, windows, late, _) = first.unwrap();
            assert!(events.len() > 3_000 && windows.len() > 10 && late > 0, "{} events, {} windows, {late} late", events.len(), windows.len());
            assert!(stats.out_of_range > 0 && stats.time_backwards > 0 && stats.triggers > 0 && stats.other_words > 0, "{stats:?}");
        }
    }
}
