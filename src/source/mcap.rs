//! Replays MCAP recordings: memory-mapped, one or more files in order, event channels picked by
//! schema name (`event_camera_msgs/msg/EventPacket`, `dvs_msgs/msg/EventArray`) or by topic.
//! As fast as possible by default, or at `rate` times recorded time.

use super::{EventSource, SourcePacket, SourceReport};
use crate::msgs::{DvsEventArray, EventPacket, RosMessage, from_cdr};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Which event message type a channel carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EventSchema {
    Packet,
    DvsArray,
}

impl EventSchema {
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            n if n == EventPacket::NAME => Some(Self::Packet),
            n if n == DvsEventArray::NAME => Some(Self::DvsArray),
            _ => None,
        }
    }
}

/// Memory-maps an MCAP file.
pub fn map_file(path: &Path) -> std::io::Result<memmap2::Mmap> {
    let f = std::fs::File::open(path)?;
    // SAFETY: read-only map; we never hand out references that outlive it, and a concurrent
    // writer can only make the parser see bad bytes, which it reports as errors.
    unsafe { memmap2::Mmap::map(&f) }
}

/// Decodes one event message into packets (one for EventPacket, one or more for EventArray).
pub fn message_to_packets(schema: EventSchema, topic: &str, data: &[u8], log_time_ns: u64) -> Result<Vec<SourcePacket>, crate::msgs::CdrError> {
    Ok(match schema {
        EventSchema::Packet => vec![SourcePacket::from_event_packet(topic, from_cdr(data)?, log_time_ns)],
        EventSchema::DvsArray => SourcePacket::from_dvs(topic, &from_cdr(data)?, log_time_ns),
    })
}

/// Replays MCAP files.
#[derive(Debug, Clone)]
pub struct McapSource {
    inputs: Vec<PathBuf>,
    topic: Option<String>,
    rate: f64,
}

impl McapSource {
    /// `topic` = None picks the first channel with an event schema; `rate` 0 = as fast as possible.
    pub fn new(inputs: Vec<PathBuf>, topic: Option<String>, rate: f64) -> Self {
        Self { inputs, topic, rate }
    }

    /// Number of event messages in the inputs' summaries, if they all have statistics (for progress).
    pub fn expected_messages(&self) -> Option<u64> {
        let mut total = 0;
        for path in &self.inputs {
            let map = map_file(path).ok()?;
            let summary = mcap::Summary::read(&map).ok()??;
            let stats = summary.stats.as_ref()?;
            for (id, ch) in &summary.channels {
                let is_event = ch.schema.as_ref().and_then(|s| EventSchema::from_name(&s.name)).is_some();
                let wanted = self.topic.as_ref().map_or(is_event, |t| *t == ch.topic);
                if wanted {
                    total += stats.channel_message_counts.get(id).copied().unwrap_or(0);
                }
            }
        }
        Some(total)
    }
}

impl EventSource for McapSource {
    fn run(&mut self, stop: &AtomicBool, out: &mut dyn FnMut(SourcePacket) -> ControlFlow<()>) -> SourceReport {
        let mut rep = SourceReport::default();
        let mut chosen: Option<String> = self.topic.clone();
        let mut clock: Option<(Instant, u64)> = None;
        for path in &self.inputs {
            let map = match map_file(path) {
                Ok(m) => m,
                Err(e) => {
                    tracing::error!("{}: {e}", path.display());
                    rep.input_errors.push(format!("{}: {e}", path.display()));
                    continue;
                }
            };
            let stream = match mcap::MessageStream::new(&map) {
                Ok(s) => s,
                Err(e) => {
                    tracing::error!("{}: not a readable MCAP file: {e}", path.display());
                    rep.input_errors.push(format!("{}: not a readable MCAP file: {e}", path.display()));
                    continue;
                }
            };
            let mut event_topics_seen = false;
            for msg in stream {
                if stop.load(Ordering::Relaxed) {
                    return rep;
                }
                let msg = match msg {
                    Ok(m) => m,
                    Err(e) => {
                        tracing::error!("{}: stopped reading after {} messages: {e}", path.display(), rep.messages);
                        rep.input_errors.push(format!("{}: {e}", path.display()));
                        break;
                    }
                };
                rep.messages += 1;
                let schema_name = msg.channel.schema.as_ref().map_or("", |s| s.name.as_str());
                let topic = msg.channel.topic.as_str();
                let schema = EventSchema::from_name(schema_name);
                match (&chosen, schema) {
                    (Some(t), _) if t != topic => {
                        rep.skipped_messages += 1;
                        continue;
                    }
                    (Some(_), None) => {
                        tracing::error!("{}: topic {topic} has schema {schema_name:?}, not an event type", path.display());
                        rep.input_errors.push(format!("{}: topic {topic} has schema {schema_name:?}, not an event type", path.display()));
                        rep.skipped_messages += 1;
                        continue;
                    }
                    (_, None) => {
                        rep.skipped_messages += 1;
                        continue;
                    }
                    (None, Some(_)) => {
                        tracing::info!("{}: reading events from {topic} ({schema_name})", path.display());
                        chosen = Some(topic.to_string());
                    }
                    (Some(_), Some(_)) => {}
                }
                event_topics_seen = true;
                if self.rate > 0.0 {
                    let (t0, l0) = *clock.get_or_insert((Instant::now(), msg.log_time));
                    let due = Duration::from_secs_f64(msg.log_time.saturating_sub(l0) as f64 * 1e-9 / self.rate);
                    if let Some(wait) = due.checked_sub(t0.elapsed()) {
                        std::thread::sleep(wait);
                    }
                }
                let packets = match message_to_packets(schema.expect("matched above"), topic, &msg.data, msg.log_time) {
                    Ok(p) => p,
                    Err(e) => {
                        rep.bad_messages += 1;
                        tracing::warn!("{}: {topic} message #{} (log time {}): {e}", path.display(), msg.sequence, msg.log_time);
                        continue;
                    }
                };
                for p in packets {
                    rep.packets += 1;
                    rep.bytes += p.payload.len() as u64;
                    if out(p).is_break() {
                        return rep;
                    }
                }
            }
            if !event_topics_seen {
                tracing::warn!("{}: no event messages (looked for {} / {})", path.display(), EventPacket::NAME, DvsEventArray::NAME);
            }
        }
        rep
    }
}
