//! Sources: where event packets come from (MCAP recordings now; ROS 2 and iceoryx2 are the same
//! trait). A source pushes [`SourcePacket`]s until its input ends or it is told to stop.

pub mod mcap;
pub mod ros2;
pub mod shm;

pub use self::mcap::McapSource;
pub use self::ros2::Ros2Source;
pub use self::shm::ShmSource;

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

impl SourcePacket {
    /// An event_camera_msgs/msg/EventPacket as a packet.
    pub fn from_event_packet(stream: &str, p: crate::msgs::EventPacket, log_time_ns: u64) -> Self {
        Self {
            stream: stream.to_string(),
            encoding: p.encoding,
            width: p.width,
            height: p.height,
            seq: p.seq,
            time_base_ns: p.time_base,
            log_time_ns,
            big_endian: p.is_bigendian,
            payload: p.events.into_owned(),
        }
    }

    /// A dvs_msgs/msg/EventArray as `mono` packets (it has no sequence number; stamps order it).
    pub fn from_dvs(stream: &str, a: &crate::msgs::DvsEventArray, log_time_ns: u64) -> Vec<Self> {
        let stamp = crate::msgs::time_to_ns(&a.header.stamp);
        crate::codec::dvs::to_mono(a)
            .into_iter()
            .map(|(base, payload)| Self {
                stream: stream.to_string(),
                encoding: "mono".into(),
                width: a.width,
                height: a.height,
                seq: 0,
                time_base_ns: base,
                log_time_ns: if stamp > 0 { stamp } else { log_time_ns },
                big_endian: false,
                payload,
            })
            .collect()
    }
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
