//! What a recording holds, per topic: message counts and log-time span, and for event topics the
//! events decoded, sensor size and sensor-time span (`evox info`).

use super::{EventSchema, McapFile, Result, message_to_packets};
use crate::codec::{Encoding, EventSink, StreamDecoder};
use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

/// Per-topic facts of an MCAP file.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct TopicInfo {
    pub schema: String,
    pub encoding: String,
    pub messages: u64,
    pub first_ns: u64,
    pub last_ns: u64,
    /// Event topics only.
    pub events: u64,
    pub sensor: Option<(u32, u32)>,
    pub event_span_ns: Option<(u64, u64)>,
    pub undecodable: u64,
}

/// What `evox info` prints.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct McapInfo {
    pub path: String,
    pub topics: BTreeMap<String, TopicInfo>,
    pub metadata: Vec<(String, BTreeMap<String, String>)>,
    pub error: Option<String>,
}

/// Counts events and remembers the earliest and latest event time.
#[derive(Default)]
struct Span {
    now: u64,
    first: Option<u64>,
    last: u64,
    n: u64,
}

impl Span {
    fn seen(&mut self) {
        let f = self.first.get_or_insert(self.now);
        *f = (*f).min(self.now);
        self.last = self.last.max(self.now);
    }
}

impl EventSink for Span {
    fn time(&mut self, t: u64) {
        self.now = t;
    }
    fn event(&mut self, _x: u16, _y: u16, _p: bool) {
        self.seen();
        self.n += 1;
    }
    fn vector(&mut self, _x0: u16, _y: u16, _p: bool, _mask: u32, n: u32) {
        self.seen();
        self.n += u64::from(n);
    }
}

/// Reads the whole file. A file that breaks off part way is still inspected up to there, with the
/// reason in [`McapInfo::error`]; one that cannot be opened at all is an error.
pub fn inspect(path: &Path) -> Result<McapInfo> {
    let file = McapFile::open(path)?;
    let mut out = McapInfo { path: path.display().to_string(), ..Default::default() };
    let mut decoders: BTreeMap<String, (StreamDecoder, Span)> = BTreeMap::new();
    for m in file.messages()? {
        let m = match m {
            Ok(m) => m,
            Err(e) => {
                out.error = Some(e.to_string());
                break;
            }
        };
        let t = out.topics.entry(m.topic().to_string()).or_insert_with(|| TopicInfo { schema: m.schema().to_string(), first_ns: m.log_time, ..Default::default() });
        t.messages += 1;
        t.first_ns = t.first_ns.min(m.log_time);
        t.last_ns = t.last_ns.max(m.log_time);
        let Some(es) = EventSchema::from_name(m.schema()) else { continue };
        let Ok(packets) = message_to_packets(es, m.topic(), &m.data, m.log_time) else {
            t.undecodable += 1;
            continue;
        };
        for p in packets {
            let Ok(enc) = Encoding::parse(&p.encoding) else {
                t.undecodable += 1;
                continue;
            };
            t.encoding = p.encoding.clone();
            t.sensor = Some((p.width, p.height));
            let (d, span) = decoders.entry(m.topic().to_string()).or_insert_with(|| (StreamDecoder::new(enc, p.width, p.height), Span::default()));
            let _ = d.decode(&p.payload, p.time_base_ns, span);
            t.events = span.n;
            t.event_span_ns = span.first.map(|f| (f, span.last));
        }
    }
    out.metadata = file.metadata();
    Ok(out)
}

impl fmt::Display for McapInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "{}", self.path)?;
        let (first, last) = self.topics.values().fold((u64::MAX, 0), |(a, b), t| (a.min(t.first_ns), b.max(t.last_ns)));
        if first <= last {
            writeln!(f, "  duration  {:.3} s (log time)", (last - first) as f64 * 1e-9)?;
        }
        writeln!(f, "  {:<28} {:<36} {:>9} {:>12} {:>10}  details", "topic", "type", "messages", "events", "Mev/s")?;
        for (name, t) in &self.topics {
            let (events, rate, details) = match t.event_span_ns {
                Some((a, b)) => {
                    let secs = (b - a) as f64 * 1e-9;
                    let (w, h) = t.sensor.unwrap_or_default();
                    (
                        t.events.to_string(),
                        if secs > 0.0 { format!("{:.3}", t.events as f64 / secs / 1e6) } else { "-".into() },
                        format!("{} {w}x{h}, {:.3} s of sensor time{}", t.encoding, secs, if t.undecodable > 0 { format!(", {} undecodable", t.undecodable) } else { String::new() }),
                    )
                }
                None => ("-".into(), "-".into(), if t.undecodable > 0 { format!("{} undecodable", t.undecodable) } else { String::new() }),
            };
            writeln!(f, "  {name:<28} {:<36} {:>9} {events:>12} {rate:>10}  {details}", t.schema, t.messages)?;
        }
        for (name, kv) in &self.metadata {
            let kv: Vec<String> = kv.iter().map(|(k, v)| format!("{k}={v}")).collect();
            writeln!(f, "  metadata {name}: {}", kv.join(", "))?;
        }
        if let Some(e) = &self.error {
            writeln!(f, "  error: {e}")?;
        }
        Ok(())
    }
}
