//! Sources: where event packets come from (MCAP recordings now; ROS 2 and iceoryx2 are the same
//! trait). A source pushes [`SourcePacket`]s until its input ends or it is told to stop.

pub mod mcap;

pub use self::mcap::McapSource;

use std::ops::ControlFlow;
use std::sync::atomic::AtomicBool;

/// One packet of encoded events, as any transport delivers it.
#[derive(Debug, Clone, PartialEq)]
pub struct SourcePacket {
    /// Where it came from (topic or service name), for messages.
    pub stream: String,
    /// `evt3`, `mono` (EventArrays arrive converted to `mono`).
    pub encoding: String,
    pub width: u32,
    pub height: u32,
    /// Transport sequence number; gaps mean lost packets.
    pub seq: u64,
    /// Sensor time base (ns) for `mono`.
    pub time_base_ns: u64,
    /// When the packet was recorded or received, ns.
    pub log_time_ns: u64,
    pub big_endian: bool,
    pub payload: Vec<u8>,
}

/// What a source saw; every message it could not turn into a packet is counted here.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct SourceReport {
    pub messages: u64,
    pub packets: u64,
    pub bytes: u64,
    /// Messages on event topics that failed to deserialise.
    pub bad_messages: u64,
    /// Messages on other topics (not events, or a second event stream), skipped.
    pub skipped_messages: u64,
    /// Inputs that could not be read to their end, with the reason (named by file).
    pub input_errors: Vec<String>,
}

/// Something that produces event packets.
pub trait EventSource: Send {
    /// Pushes packets into `out` until the input ends, `out` breaks, or `stop` becomes true.
    fn run(&mut self, stop: &AtomicBool, out: &mut dyn FnMut(SourcePacket) -> ControlFlow<()>) -> SourceReport;
}
