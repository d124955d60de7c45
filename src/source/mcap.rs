//! Replays MCAP recordings: one or more files in order, event channels picked by schema name
//! (`event_camera_msgs/msg/EventPacket`, `dvs_msgs/msg/EventArray`) or by topic. As fast as
//! possible by default, or at `rate` times recorded time.

use super::{EventSource, SourcePacket, SourceReport};
use crate::msgs::{DvsEventArray, EventPacket, RosMessage};
use crate::recording::{EventSchema, McapFile, Message, message_to_packets};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// How often a paced replay looks at its stop flag while it waits.
const STOP_POLL: Duration = Duration::from_millis(50);

/// Replays MCAP files.
#[derive(Debug, Clone)]
pub struct McapSource {
    inputs: Vec<PathBuf>,
    topic: Option<String>,
    rate: f64,
}

/// Whether a replay goes on after a file or a message.
enum Replay {
    Continue,
    /// `stop` was set or the consumer hung up.
    Ended,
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
            let summary = McapFile::open(path).ok()?.summary()?;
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

/// One replay across its files: the chosen event topic, the replay clock and the counts.
struct Replayer<'a> {
    rate: f64,
    chosen: Option<String>,
    clock: Option<(Instant, u64)>,
    rep: SourceReport,
    stop: &'a AtomicBool,
}

impl Replayer<'_> {
    fn error(&mut self, message: String) {
        tracing::error!("{message}");
        self.rep.input_errors.push(message);
    }

    fn file(&mut self, path: &Path, out: &mut dyn FnMut(SourcePacket) -> ControlFlow<()>) -> Replay {
        let file = match McapFile::open(path) {
            Ok(file) => file,
            Err(e) => {
                self.error(e.to_string());
                return Replay::Continue;
            }
        };
        let messages = match file.messages() {
            Ok(m) => m,
            Err(e) => {
                self.error(e.to_string());
                return Replay::Continue;
            }
        };
        let mut event_topics_seen = false;
        for m in messages {
            if self.stop.load(Ordering::Relaxed) {
                return Replay::Ended;
            }
            let m = match m {
                Ok(m) => m,
                Err(e) => {
                    self.error(e.to_string());
                    break;
                }
            };
            self.rep.messages += 1;
            let Some(schema) = self.select(path, &m) else {
                self.rep.skipped_messages += 1;
                continue;
            };
            event_topics_seen = true;
            if let Replay::Ended = self.pace(m.log_time) {
                return Replay::Ended;
            }
            if let Replay::Ended = self.deliver(path, schema, &m, out) {
                return Replay::Ended;
            }
        }
        if !event_topics_seen {
            tracing::warn!("{}: no event messages (looked for {} / {})", path.display(), EventPacket::NAME, DvsEventArray::NAME);
        }
        Replay::Continue
    }

    /// The message's event schema if it is on the replayed topic: the configured one, else the
    /// first channel with an event schema.
    fn select(&mut self, path: &Path, m: &Message<'_>) -> Option<EventSchema> {
        let schema = EventSchema::from_name(m.schema());
        match (&self.chosen, schema) {
            (Some(t), _) if t != m.topic() => None,
            (Some(_), None) => {
                self.error(format!("{}: topic {} has schema {:?}, not an event type", path.display(), m.topic(), m.schema()));
                None
            }
            (None, None) => None,
            (None, Some(_)) => {
                tracing::info!("{}: reading events from {} ({})", path.display(), m.topic(), m.schema());
                self.chosen = Some(m.topic().to_string());
                schema
            }
            (Some(_), Some(_)) => schema,
        }
    }

    /// At `rate` > 0, sleeps until the message is due in recorded time, in short naps so that a
    /// stop request (Ctrl-C) ends even a wait across a jump in log time at once.
    fn pace(&mut self, log_time: u64) -> Replay {
        if self.rate > 0.0 {
            let (t0, l0) = *self.clock.get_or_insert((Instant::now(), log_time));
            let due = Duration::from_secs_f64(log_time.saturating_sub(l0) as f64 * 1e-9 / self.rate);
            while let Some(wait) = due.checked_sub(t0.elapsed()) {
                if self.stop.load(Ordering::Relaxed) {
                    return Replay::Ended;
                }
                std::thread::sleep(wait.min(STOP_POLL));
            }
        }
        Replay::Continue
    }

    fn deliver(&mut self, path: &Path, schema: EventSchema, m: &Message<'_>, out: &mut dyn FnMut(SourcePacket) -> ControlFlow<()>) -> Replay {
        let packets = match message_to_packets(schema, m.topic(), &m.data, m.log_time) {
            Ok(p) => p,
            Err(e) => {
                self.rep.bad_messages += 1;
                tracing::warn!("{}: {} message #{} (log time {}): {e}", path.display(), m.topic(), m.sequence, m.log_time);
                return Replay::Continue;
            }
        };
        for p in packets {
            self.rep.packets += 1;
            self.rep.bytes += p.payload.len() as u64;
            if out(p).is_break() {
                return Replay::Ended;
            }
        }
        Replay::Continue
    }
}

impl EventSource for McapSource {
    fn run(&mut self, stop: &AtomicBool, out: &mut dyn FnMut(SourcePacket) -> ControlFlow<()>) -> SourceReport {
        let mut replay = Replayer { rate: self.rate, chosen: self.topic.clone(), clock: None, rep: SourceReport::default(), stop };
        for path in &self.inputs {
            if let Replay::Ended = replay.file(path, out) {
                break;
            }
        }
        replay.rep
    }
}
