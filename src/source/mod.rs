//! Sources: where event packets come from (MCAP recordings now; ROS 2 and iceoryx2 are the same
//! trait). A source pushes [`SourcePacket`]s until its input ends or it is told to stop.

pub mod mcap;
pub mod ros2;
pub mod shm;

pub use self::mcap::McapSource;
pub use self::ros2::Ros2Source;
pub use self::shm::ShmSource;

pub use crate::payload::SourcePacket;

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
    /// Inputs that could not be read to their end, with the reason (named by file).
    pub input_errors: Vec<String>,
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

/// Why the configured source could not be opened.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SourceError {
    #[error("input {} does not exist (source.inputs)", path.display())]
    MissingInput { path: PathBuf },
    /// A rosbag2 directory that cannot be replayed (its metadata, or a file it names).
    #[error(transparent)]
    Bag(#[from] crate::recording::RecordingError),
    #[error(transparent)]
    Ros2(#[from] crate::ros2::Ros2Error),
    #[error(transparent)]
    Shm(#[from] crate::shm::ShmError),
}

pub type Result<T, E = SourceError> = std::result::Result<T, E>;

/// The configured source, and how many event messages it will deliver when that is known
/// (recordings with statistics), for progress.
pub fn open(cfg: &SourceConfig, ros2: &crate::ros2::Participant, shm: &crate::shm::ShmConfig) -> Result<(Box<dyn EventSource>, Option<u64>)> {
    let idle = (cfg.idle_timeout_s > 0.0).then(|| std::time::Duration::from_secs_f64(cfg.idle_timeout_s));
    Ok(match cfg.transport {
        Transport::Mcap => {
            if let Some(path) = cfg.inputs.iter().find(|p| !p.exists()) {
                return Err(SourceError::MissingInput { path: path.clone() });
            }
            for dir in cfg.inputs.iter().filter(|p| p.is_dir()) {
                crate::recording::Bag::open(dir)?;
            }
            let topic = (!cfg.topic.is_empty()).then(|| cfg.topic.clone());
            let s = McapSource::new(cfg.inputs.clone(), topic, cfg.rate);
            let n = s.expected_messages();
            (Box::new(s), n)
        }
        Transport::Ros2 => (Box::new(Ros2Source::new(ros2, idle)?), None),
        Transport::Shm => (Box::new(ShmSource::new(&shm.events_service, idle)?), None),
    })
}
