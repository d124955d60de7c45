//! Opens the configured transports by kind: the source of `[source]`, the sinks of `[output]`,
//! the packet publisher `evox replay` plays into. The one place that knows every transport; each
//! transport's home (`recording` for MCAP, `ros2`, `shm`) holds its shared parts beside its source
//! and sink halves.

use crate::publish::{OutputConfig, PacketSink, Sink, SinkError, Sinks, joined};
use crate::recording::{McapSink, McapSource};
use crate::ros2::{Participant, Ros2Config, Ros2PacketSink, Ros2Sink, Ros2Source};
use crate::shm::{ShmConfig, ShmPacketSink, ShmSink, ShmSource};
use crate::source::{EventSource, SourceConfig};
use crate::transport::Transport;
use std::path::PathBuf;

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

/// The configured source, and how many event messages it will deliver when that is known
/// (recordings with statistics), for progress.
pub fn source(cfg: &SourceConfig, ros2: &Participant, shm: &ShmConfig) -> Result<(Box<dyn EventSource>, Option<u64>), SourceError> {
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

/// The configured sinks, and a line per sink saying where its output goes. An `mcap` sink without
/// `output.path` is none. `fused`: the live sinks publish fused grids too.
pub fn sinks(out: &OutputConfig, ros2: &Participant, shm: &ShmConfig, fused: bool) -> Result<(Sinks, Vec<String>), SinkError> {
    let mut sinks: Vec<Box<dyn Sink>> = Vec::new();
    let mut immediate: Vec<Box<dyn Sink>> = Vec::new();
    let mut places = Vec::new();
    for kind in &out.sinks {
        match kind {
            Transport::Mcap if out.path.as_os_str().is_empty() => continue,
            Transport::Mcap => {
                sinks.push(Box::new(McapSink::create(&out.path, out)?));
                places.push(format!("MCAP {}", out.path.display()));
            }
            Transport::Ros2 => {
                sinks.push(Box::new(Ros2Sink::new(ros2, out, fused)?));
                let c = ros2.config();
                let mut topics = vec![&c.voxels_topic, &c.points_topic, &c.markers_topic];
                if fused {
                    topics.push(&c.fused_topic);
                }
                let topics = topics.into_iter().map(|t| c.resolve(t)).collect::<Vec<_>>().join(", ");
                places.push(format!("ROS 2 {topics} (domain {})", c.domain()?));
            }
            Transport::Shm => {
                let fused_service = fused.then(|| shm.fused_service());
                immediate.push(Box::new(ShmSink::new(&shm.voxels_service, fused_service.as_deref())?));
                places.push(format!("iceoryx2 service {}{}", shm.voxels_service, fused_service.map_or(String::new(), |f| format!(" and {f}"))));
            }
        }
    }
    let immediate = (!immediate.is_empty()).then(|| joined(immediate));
    Ok((Sinks { queued: joined(sinks), immediate }, places))
}

/// A publisher of event packets on `to` (`ros2.events_topic` or `shm.events_service`): what
/// `evox replay` plays a recording into.
pub fn packet_sink(to: Transport, out: &OutputConfig, ros2: &Ros2Config, shm: &ShmConfig) -> Result<Box<dyn PacketSink>, SinkError> {
    Ok(match to {
        Transport::Ros2 => Box::new(Ros2PacketSink::new(ros2, &out.frame_id)?),
        Transport::Shm => Box::new(ShmPacketSink::new(&shm.events_service)?),
        Transport::Mcap => return Err(SinkError::NotLive(to)),
    })
}
