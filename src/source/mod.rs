//! The source stage: where event packets come from. A source pushes [`SourcePacket`]s until its
//! input ends or it is told to stop; the transports' sources ([`crate::recording::McapSource`],
//! [`crate::ros2::Ros2Source`], [`crate::shm::ShmSource`]) implement [`EventSource`], and
//! [`crate::connect::source`] opens the configured one.

pub mod looping;

use crate::payload::SourcePacket;

use crate::transport::Transport;
use serde::{Deserialize, Serialize};
use std::ops::ControlFlow;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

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
    /// Packets of a second publisher on the topic, refused while the followed one was sending
    /// (see [`PublisherFollower`]).
    pub other_publisher: u64,
    /// Inputs that could not be read to their end, with the reason (named by file).
    pub input_errors: Vec<String>,
}

impl SourceReport {
    /// Adds another run's counters (input errors are left to the caller).
    pub fn add_counts(&mut self, o: &SourceReport) {
        self.messages += o.messages;
        self.packets += o.packets;
        self.bytes += o.bytes;
        self.bad_messages += o.bad_messages;
        self.skipped_messages += o.skipped_messages;
        self.other_publisher += o.other_publisher;
    }
}

/// Which publisher of a topic the node follows. Two cameras (or a camera and a replay) on one
/// topic interleave two streams that make no scan, so one publisher is followed at a time and the
/// packets of another are refused, counted, while it sends. The next publisher that sends is
/// followed, as a new stream, once the followed one is gone: no longer connected (a restarted
/// driver's iceoryx2 node removes the crashed one), or silent for [`PublisherFollower::HANDOVER`].
#[derive(Debug)]
pub struct PublisherFollower<Id> {
    followed: Option<(Id, std::time::Instant)>,
    /// Publishers refused so far, warned about once each.
    refused: Vec<Id>,
}

/// What to do with a packet, by its publisher.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Follow {
    /// The followed publisher (or the first one).
    Take,
    /// Another publisher took over: its packet begins a new stream.
    TakeOver,
    /// A second publisher while the followed one sends.
    Refuse,
}

impl<Id: PartialEq + Copy + std::fmt::Debug> PublisherFollower<Id> {
    /// Silence after which a publisher that is still connected counts as gone.
    pub const HANDOVER: std::time::Duration = std::time::Duration::from_secs(1);

    pub fn new() -> Self {
        Self { followed: None, refused: Vec::new() }
    }

    /// Decides for a packet from `id` received at `now`; `connected` tells whether a publisher is
    /// still on the topic (asked only when another one sends).
    pub fn admit(&mut self, id: Id, now: std::time::Instant, topic: &str, connected: impl FnOnce(Id) -> bool) -> Follow {
        let verdict = match self.followed {
            None => Follow::Take,
            Some((f, _)) if f == id => Follow::Take,
            Some((f, last)) if now.duration_since(last) < Self::HANDOVER && connected(f) => Follow::Refuse,
            Some(_) => Follow::TakeOver,
        };
        match verdict {
            Follow::Refuse => {
                if !self.refused.contains(&id) {
                    self.refused.push(id);
                    tracing::warn!("{topic}: a second publisher ({id:?}) sends while {:?} does; its packets are refused until that one stops", self.followed.map(|f| f.0));
                }
            }
            Follow::TakeOver => {
                tracing::info!("{topic}: publisher {id:?} takes over from {:?}; a new stream starts at the next scan", self.followed.map(|f| f.0));
                self.followed = Some((id, now));
            }
            Follow::Take => self.followed = Some((id, now)),
        }
        verdict
    }
}

impl<Id: PartialEq + Copy + std::fmt::Debug> Default for PublisherFollower<Id> {
    fn default() -> Self {
        Self::new()
    }
}

/// Something that produces event packets.
pub trait EventSource: Send {
    /// Pushes packets into `out` until the input ends, `out` breaks, or `stop` becomes true.
    fn run(&mut self, stop: &AtomicBool, out: &mut dyn FnMut(SourcePacket) -> ControlFlow<()>) -> SourceReport;
}

/// The recording `evox run` replays when given none.
pub const DEFAULT_RECORDING: &str = "recordings/default.mcap";

/// `[source]`: where event packets come from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SourceConfig {
    /// mcap, ros2 or shm.
    pub transport: Transport,
    /// Live sources (ros2, shm): end the stream after this many seconds without a packet, once
    /// one has come; 0 = run until stopped.
    pub idle_timeout_s: f64,
    /// MCAP recordings or rosbag2 directories to replay, in order.
    pub inputs: Vec<PathBuf>,
    /// Only this topic; empty = the first channel with an event schema.
    pub topic: String,
    /// Replay speed as a multiple of recorded time; 0 = as fast as possible.
    pub rate: f64,
}

impl Default for SourceConfig {
    fn default() -> Self {
        Self { transport: Transport::Mcap, idle_timeout_s: 0.0, inputs: vec![PathBuf::from(DEFAULT_RECORDING)], topic: String::new(), rate: 0.0 }
    }
}

#[cfg(test)]
mod tests {
    use super::{Follow, PublisherFollower};
    use std::time::{Duration, Instant};

    #[test]
    fn one_publisher_is_followed_until_it_leaves_or_goes_quiet() {
        let t0 = Instant::now();
        let at = |ms: u64| t0 + Duration::from_millis(ms);
        let mut f = PublisherFollower::new();
        assert_eq!(f.admit(1, at(0), "t", |_| true), Follow::Take);
        assert_eq!(f.admit(2, at(10), "t", |_| true), Follow::Refuse, "a second publisher while the first sends");
        assert_eq!(f.admit(1, at(900), "t", |_| true), Follow::Take);
        assert_eq!(f.admit(2, at(1800), "t", |_| true), Follow::Refuse, "900 ms of silence is not yet a handover");
        assert_eq!(f.admit(2, at(1950), "t", |id| id != 1), Follow::TakeOver, "the first one disconnected");
        assert_eq!(f.admit(2, at(1960), "t", |_| true), Follow::Take);
        assert_eq!(f.admit(1, at(1970), "t", |_| true), Follow::Refuse, "the old one is now the second");
        assert_eq!(f.admit(3, at(2960), "t", |_| true), Follow::TakeOver, "1 s of silence hands over even while connected");
    }
}
