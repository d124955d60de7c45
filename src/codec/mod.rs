//! Event decoding: wire encodings of event-camera packets -> events pushed into an [`EventSink`].
//!
//! Decoders never allocate per event: they call the sink once per event (or once per EVT3 vector word
//! of up to 12 events), so a frame accumulator can sit directly behind them at > 1 Gev/s.
//! Sensor time is carried in nanoseconds everywhere in evox.

pub mod aedat4;
pub mod dvs;
pub mod evt2;
pub mod evt3;
pub mod libcaer;
pub mod mono;
pub mod raw;

pub use evt2::{Evt2Decoder, Evt2Version};
pub use evt3::{Evt3Decoder, Evt3Encoder};
pub use libcaer::{LibcaerCmpDecoder, LibcaerDecoder};
pub use mono::MonoDecoder;

/// One change-detection event, as collected by [`EventVec`] (tests, tools, the simulator).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct Event {
    /// Sensor time, ns.
    pub t: u64,
    pub x: u16,
    pub y: u16,
    /// true = ON (brightness increase).
    pub p: bool,
}

/// Receives decoded events. Time is announced with [`EventSink::time`] before the events that carry it,
/// which lets a window accumulator check window boundaries once per time change, not once per event.
/// A time may be announced again unchanged.
pub trait EventSink {
    /// The sensor time (ns) of the events that follow.
    fn time(&mut self, t_ns: u64);
    /// One event at the current time; coordinates already checked against the sensor size.
    fn event(&mut self, x: u16, y: u16, p: bool);
    /// A run of events inside the sensor at times that never go back, none before the time
    /// announced last, after which the time is `last_ns` (>= every time in the run). Items are
    /// (t_ns, x, y, p). The default announces each event's time; a sink whose state the run's
    /// times cannot change (every one falls in its open window) may skip them.
    #[inline]
    fn run(&mut self, events: impl Iterator<Item = (u64, u16, u16, bool)>, last_ns: u64) {
        for (t, x, y, p) in events {
            self.time(t);
            self.event(x, y, p);
        }
        self.time(last_ns);
    }
    /// Up to 32 events in one row at the current time: bit i of `mask` set = event at `x0 + i`.
    /// Bits beyond the sensor width are already cleared; `n` = the number of set bits.
    #[inline]
    fn vector(&mut self, x0: u16, y: u16, p: bool, mut mask: u32, _n: u32) {
        while mask != 0 {
            let i = mask.trailing_zeros() as u16;
            self.event(x0 + i, y, p);
            mask &= mask - 1;
        }
    }
}

/// An [`EventSink`] that collects events into a vector.
#[derive(Debug, Default, Clone)]
pub struct EventVec {
    pub events: Vec<Event>,
    t: u64,
}

impl EventVec {
    pub fn new() -> Self {
        Self::default()
    }
}

impl EventSink for EventVec {
    #[inline]
    fn time(&mut self, t_ns: u64) {
        self.t = t_ns;
    }
    #[inline]
    fn event(&mut self, x: u16, y: u16, p: bool) {
        self.events.push(Event { t: self.t, x, y, p });
    }
    #[inline]
    fn vector(&mut self, x0: u16, y: u16, p: bool, mut mask: u32, n: u32) {
        self.events.reserve(n as usize);
        while mask != 0 {
            let i = mask.trailing_zeros() as u16;
            self.events.push(Event { t: self.t, x: x0 + i, y, p });
            mask &= mask - 1;
        }
    }
}

/// What one decoder has seen so far; every dropped event is counted under its reason.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct DecodeStats {
    /// Events handed to the sink.
    pub events: u64,
    /// Events dropped because x >= width or y >= height.
    pub out_of_range: u64,
    /// EVT3 events dropped because they came before the stream's first TIME_HIGH (time unknown).
    pub before_time_sync: u64,
    /// Times that went backwards (EVT3: a TIME_HIGH step back that is no wrap; mono/dvs: an event
    /// older than the one before). The events are kept; the window stage decides what to do with them.
    pub time_backwards: u64,
    /// External trigger words (counted, not turned into CD events).
    pub triggers: u64,
    /// OTHERS / CONTINUED words and reserved word types, skipped.
    pub other_words: u64,
    /// Trailing bytes that did not make a whole word (malformed packet).
    pub truncated_bytes: u64,
}

impl DecodeStats {
    /// Adds another decoder's counts (a stream that ended).
    pub fn add(&mut self, o: &DecodeStats) {
        self.events += o.events;
        self.out_of_range += o.out_of_range;
        self.before_time_sync += o.before_time_sync;
        self.time_backwards += o.time_backwards;
        self.triggers += o.triggers;
        self.other_words += o.other_words;
        self.truncated_bytes += o.truncated_bytes;
    }
}

/// Announces each new event time to the sink once, counting steps back (`mono`, `libcaer*`: their
/// words carry absolute times, so time can go back between any two).
#[derive(Debug, Clone, Default)]
pub(crate) struct TimeTracker {
    last_t: Option<u64>,
}

impl TimeTracker {
    #[inline]
    pub(crate) fn at<S: EventSink>(&mut self, t: u64, stats: &mut DecodeStats, sink: &mut S) {
        if self.last_t != Some(t) {
            if self.last_t.is_some_and(|l| t < l) {
                stats.time_backwards += 1;
            }
            self.last_t = Some(t);
            sink.time(t);
        }
    }
}

/// Extends a `bits`-wide counter `value` that follows the extended count `prev`: a value that falls
/// back by more than half the range is a wrap. Also says whether it stepped back without wrapping.
pub(crate) fn extend_counter(prev: u64, value: u64, bits: u32) -> (u64, bool) {
    let range = 1u64 << bits;
    let ext = ((prev >> bits) << bits) | (value & (range - 1));
    match ext < prev {
        true if prev - ext > range / 2 => (ext + range, false),
        true => (ext, true),
        false => (ext, false),
    }
}

/// One event whose coordinates are checked against the sensor: handed on, or counted out of range.
#[inline]
pub(crate) fn checked_event<S: EventSink>(x: u32, y: u32, p: bool, (width, height): (u32, u32), stats: &mut DecodeStats, sink: &mut S) {
    if x < width && y < height {
        stats.events += 1;
        sink.event(x as u16, y as u16, p);
    } else {
        stats.out_of_range += 1;
    }
}

/// The end of a payload of `word`-byte words: the bytes left over are counted and reported.
pub(crate) fn whole_words(encoding: &'static str, len: usize, word: usize, stats: &mut DecodeStats) -> Result<(), CodecError> {
    match len % word {
        0 => Ok(()),
        rest => {
            stats.truncated_bytes += rest as u64;
            Err(CodecError::Truncated { encoding, len, word })
        }
    }
}

/// Why a packet could not be decoded (whole or in part).
#[derive(Debug, thiserror::Error, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum CodecError {
    /// The packet's `encoding` string names no decoder evox has.
    #[error("unknown event encoding {0:?} (evox decodes evt3, mono, libcaer, libcaer_cmp)")]
    UnknownEncoding(String),
    /// The payload length is not a whole number of words; the whole words were decoded.
    #[error("{encoding} payload of {len} bytes is not a multiple of {word} bytes; the last {} bytes were dropped", len % word)]
    Truncated { encoding: &'static str, len: usize, word: usize },
    /// The packet declares a sensor size of zero.
    #[error("packet declares an empty sensor ({width}x{height})")]
    EmptySensor { width: u32, height: u32 },
    /// The packet declares a sensor larger than evox takes (see [`MAX_SENSOR_PIXELS`]
    /// and the scan budget); refused before anything is allocated.
    #[error("packet declares a {width}x{height} sensor, over the limit of {max_pixels} pixels (16 Mpx; with frames at the sensor's size, one scan must fit in 1 GiB: set frame.size)")]
    SensorTooLarge { width: u32, height: u32, max_pixels: u64 },
    /// Big-endian payloads are not produced by any driver evox knows.
    #[error("big-endian {0} payloads are not supported")]
    BigEndian(String),
}

/// The largest sensor a stream may declare, in pixels (16 Mpx; today's largest event sensors have
/// about 1.2 Mpx), each side below 32768. A packet declaring more is refused before anything is
/// allocated for it, and `evox convert` refuses a file header that says more.
pub const MAX_SENSOR_PIXELS: u64 = 1 << 24;

/// Whether a `width` x `height` sensor is within [`MAX_SENSOR_PIXELS`] and 32767 a side.
pub fn sensor_within_limits(width: u32, height: u32) -> bool {
    width < 1 << 15 && height < 1 << 15 && u64::from(width) * u64::from(height) <= MAX_SENSOR_PIXELS
}

/// Supported packet encodings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Encoding {
    /// Prophesee EVT 3.0, 16-bit words.
    Evt3,
    /// event_camera_msgs "mono": 64-bit words, bit 63 polarity, 48..62 y, 32..47 x, 0..31 dt (ns).
    Mono,
    /// libcaer_driver's uncompressed polarity events, 8 bytes each.
    Libcaer,
    /// libcaer_driver's default, compressed 16-bit words.
    LibcaerCmp,
}

impl Encoding {
    pub fn parse(s: &str) -> Result<Self, CodecError> {
        match s {
            "evt3" => Ok(Self::Evt3),
            "mono" => Ok(Self::Mono),
            "libcaer" => Ok(Self::Libcaer),
            "libcaer_cmp" => Ok(Self::LibcaerCmp),
            other => Err(CodecError::UnknownEncoding(other.to_string())),
        }
    }
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Evt3 => "evt3",
            Self::Mono => "mono",
            Self::Libcaer => "libcaer",
            Self::LibcaerCmp => "libcaer_cmp",
        }
    }
}

/// Decoder state for one event stream whose packets may switch nothing but their payload:
/// state (EVT3 row, time high) carries across packets.
#[derive(Debug)]
pub enum StreamDecoder {
    Evt3(Evt3Decoder),
    Mono(MonoDecoder),
    Libcaer(LibcaerDecoder),
    LibcaerCmp(LibcaerCmpDecoder),
}

impl StreamDecoder {
    pub fn new(encoding: Encoding, width: u32, height: u32) -> Self {
        match encoding {
            Encoding::Evt3 => Self::Evt3(Evt3Decoder::new(width, height)),
            Encoding::Mono => Self::Mono(MonoDecoder::new(width, height)),
            Encoding::Libcaer => Self::Libcaer(LibcaerDecoder::new(width, height)),
            Encoding::LibcaerCmp => Self::LibcaerCmp(LibcaerCmpDecoder::new(width, height)),
        }
    }
    pub fn encoding(&self) -> Encoding {
        match self {
            Self::Evt3(_) => Encoding::Evt3,
            Self::Mono(_) => Encoding::Mono,
            Self::Libcaer(_) => Encoding::Libcaer,
            Self::LibcaerCmp(_) => Encoding::LibcaerCmp,
        }
    }
    /// Decodes one packet payload. `time_base` is the packet's field: ns for `mono` and
    /// `libcaer`, µs for `libcaer_cmp`, unused by `evt3` (its words carry the time).
    pub fn decode<S: EventSink>(&mut self, payload: &[u8], time_base: u64, sink: &mut S) -> Result<(), CodecError> {
        match self {
            Self::Evt3(d) => d.decode(payload, sink),
            Self::Mono(d) => d.decode(payload, time_base, sink),
            Self::Libcaer(d) => d.decode(payload, time_base, sink),
            Self::LibcaerCmp(d) => d.decode(payload, time_base, sink),
        }
    }
    pub fn stats(&self) -> DecodeStats {
        match self {
            Self::Evt3(d) => d.stats,
            Self::Mono(d) => d.stats,
            Self::Libcaer(d) => d.stats,
            Self::LibcaerCmp(d) => d.stats,
        }
    }
}
