//! Replays MCAP recordings and rosbag2 directories (MCAP or SQLite storage): one or more inputs in
//! order, event channels picked by schema name (`event_camera_msgs/msg/EventPacket`,
//! `dvs_msgs/msg/EventArray`) or by topic. As fast as possible by default, or at `rate` times
//! recorded time.

use crate::payload::SourcePacket;
use crate::source::{EventSource, SourceReport};
use crate::msgs::{DvsEventArray, EventPacket, RosMessage};
use crate::recording::bag::{Db3Message, for_each_db3_message};
use crate::recording::{Bag, BagStorage, EventSchema, McapFile, message_to_packets};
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
            if Bag::is_bag(path) {
                let bag = Bag::open(path).ok()?;
                let wanted = |t: &crate::recording::bag::BagTopic| self.topic.as_ref().map_or(EventSchema::from_name(&t.type_name).is_some(), |name| *name == t.name);
                total += bag.topics.iter().filter(|t| wanted(t)).map(|t| t.messages).sum::<u64>();
                continue;
            }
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
    /// Replay clock: (when, log time it maps to, last log time paced).
    clock: Option<(Instant, u64, u64)>,
    rep: SourceReport,
    warnings: crate::warnings::Warnings,
    stop: &'a AtomicBool,
    /// Messages read from the current file (names a bad one).
    seen: u64,
    event_topics_seen: bool,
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
        (self.seen, self.event_topics_seen) = (0, false);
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
            if let Replay::Ended = self.message(path, m.topic(), m.schema(), m.log_time, &m.data, out) {
                return Replay::Ended;
            }
        }
        self.warn_if_no_events(path);
        Replay::Continue
    }

    /// One input: an MCAP file, or each file of a rosbag2 directory.
    fn input(&mut self, path: &Path, out: &mut dyn FnMut(SourcePacket) -> ControlFlow<()>) -> Replay {
        if !Bag::is_bag(path) {
            return self.file(path, out);
        }
        let bag = match Bag::open(path) {
            Ok(bag) => bag,
            Err(e) => {
                self.error(e.to_string());
                return Replay::Continue;
            }
        };
        for file in &bag.files {
            let replay = match bag.storage {
                BagStorage::Mcap => self.file(file, out),
                BagStorage::Sqlite3 => self.db3(file, out),
            };
            if let Replay::Ended = replay {
                return Replay::Ended;
            }
        }
        Replay::Continue
    }

    /// A rosbag2 SQLite file: its messages in time order, through the same path as MCAP's.
    fn db3(&mut self, path: &Path, out: &mut dyn FnMut(SourcePacket) -> ControlFlow<()>) -> Replay {
        (self.seen, self.event_topics_seen) = (0, false);
        let mut replay = Replay::Continue;
        let read = for_each_db3_message(path, |m: Db3Message<'_>| {
            if self.stop.load(Ordering::Relaxed) {
                replay = Replay::Ended;
                return ControlFlow::Break(());
            }
            replay = self.message(path, m.topic, m.type_name, m.log_time, m.data, out);
            match replay {
                Replay::Ended => ControlFlow::Break(()),
                Replay::Continue => ControlFlow::Continue(()),
            }
        });
        if let Err(e) = read {
            self.error(e.to_string());
        }
        self.warn_if_no_events(path);
        replay
    }

    fn warn_if_no_events(&self, path: &Path) {
        if !self.event_topics_seen {
            tracing::warn!("{}: no event messages (looked for {} / {})", path.display(), EventPacket::NAME, DvsEventArray::NAME);
        }
    }

    /// One recorded message: counted, and delivered if it is on the replayed event topic.
    fn message(&mut self, path: &Path, topic: &str, schema: &str, log_time: u64, data: &[u8], out: &mut dyn FnMut(SourcePacket) -> ControlFlow<()>) -> Replay {
        self.rep.messages += 1;
        self.seen += 1;
        let Some(schema) = self.select(path, topic, schema) else {
            self.rep.skipped_messages += 1;
            return Replay::Continue;
        };
        self.event_topics_seen = true;
        if let Replay::Ended = self.pace(log_time) {
            return Replay::Ended;
        }
        self.deliver(path, schema, topic, log_time, data, out)
    }

    /// The message's event schema if it is on the replayed topic: the configured one, else the
    /// first channel with an event schema.
    fn select(&mut self, path: &Path, topic: &str, schema_name: &str) -> Option<EventSchema> {
        let schema = EventSchema::from_name(schema_name);
        match (&self.chosen, schema) {
            (Some(t), _) if t != topic => None,
            (Some(_), None) => {
                self.error(format!("{}: topic {topic} has schema {schema_name:?}, not an event type", path.display()));
                None
            }
            (None, None) => None,
            (None, Some(_)) => {
                tracing::info!("{}: reading events from {topic} ({schema_name})", path.display());
                self.chosen = Some(topic.to_string());
                schema
            }
            (Some(_), Some(_)) => schema,
        }
    }

    /// At `rate` > 0, sleeps until the message is due in recorded time, in short naps so that a
    /// stop request (Ctrl-C) ends even a wait across a jump in log time at once.
    fn pace(&mut self, log_time: u64) -> Replay {
        if self.rate > 0.0 {
            // A log time before the last one is a recording starting over (the next input is
            // another recording): it is paced from its own start, not found overdue at once.
            if self.clock.is_none_or(|(_, _, last)| log_time < last) {
                self.clock = Some((Instant::now(), log_time, log_time));
            }
            let (t0, l0, last) = self.clock.as_mut().expect("set above");
            *last = log_time;
            let (t0, l0) = (*t0, *l0);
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

    fn deliver(&mut self, path: &Path, schema: EventSchema, topic: &str, log_time: u64, data: &[u8], out: &mut dyn FnMut(SourcePacket) -> ControlFlow<()>) -> Replay {
        let packets = match message_to_packets(schema, topic, data, log_time) {
            Ok(p) => p,
            Err(e) => {
                self.rep.bad_messages += 1;
                let seen = self.seen;
                self.warnings.warn("undecodable messages", || format!("{}: {topic} message #{seen} of the file (log time {log_time}): {e}", path.display()));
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
        let mut replay = Replayer { rate: self.rate, chosen: self.topic.clone(), clock: None, rep: SourceReport::default(), warnings: Default::default(), stop, seen: 0, event_topics_seen: false };
        for path in &self.inputs {
            if let Replay::Ended = replay.input(path, out) {
                break;
            }
        }
        replay.warnings.flush();
        replay.rep
    }
}
