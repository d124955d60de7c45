use super::{CommandError, progress_bar};
use crate::cli::ConvertArgs;
use crate::codec::aedat4::{Aedat4Decoder, Aedat4Error, Aedat4File};
use crate::codec::raw::{RawError, RawFile, RawFormat, split_by_time};
use crate::codec::{DecodeStats, Event, EventVec, Evt2Decoder, Evt2Version, mono};
use crate::msgs::EventPacket;
use crate::recording::McapWriter;
use anyhow::Context;
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::io::Read;

/// Bytes of RAW words decoded at a time (a multiple of every word size).
const RAW_CHUNK: usize = 1 << 20;

/// A recording file -> MCAP of event_camera_msgs/msg/EventPacket, <= `period_us` of sensor time
/// each. EVT 3.0 words are copied as they are (`evt3` packets, as metavision_driver sends); EVT
/// 2.0, 2.1 and AEDAT4 events are decoded and written as `mono` packets, which keep every event's
/// time to the nanosecond. The file type comes from its first bytes, never from its name.
pub fn convert(a: ConvertArgs) -> Result<(), CommandError> {
    if !(1..=10_000_000).contains(&a.period_us) {
        return Err(CommandError::Usage("--period-us must be in 1..=10000000 (10 s)".into()));
    }
    let mut head = [0u8; 14];
    let n = std::fs::File::open(&a.input).and_then(|mut f| f.read(&mut head)).with_context(|| format!("reading {}", a.input.display()))?;
    // A header whose sensor evox would refuse is bad usage, answered before anything is written.
    let too_large = |e: anyhow::Error| match e.chain().any(|c| matches!(c.downcast_ref(), Some(RawError::SensorTooLarge { .. })) || matches!(c.downcast_ref(), Some(Aedat4Error::SensorTooLarge { .. }))) {
        true => CommandError::Usage(format!("{e:#}")),
        false => CommandError::Runtime(e),
    };
    let losses = if head[..n].starts_with(b"#!AER-DAT4.0") {
        aedat4(&a).map_err(too_large)?
    } else if head[..n].starts_with(b"%") {
        let raw = RawFile::open(&a.input, a.size).context("reading RAW file").map_err(too_large)?;
        match raw.format {
            RawFormat::Evt3 => evt3(&a, &raw)?,
            RawFormat::Evt2(version) => raw_events(&a, &raw, version)?,
        }
    } else {
        return Err(CommandError::Usage(format!("{}: neither a Prophesee RAW file (`% ` header lines) nor AEDAT4 (`#!AER-DAT4.0`)", a.input.display())));
    };
    match losses {
        0 => Ok(()),
        n => Err(CommandError::Unclean(format!("{}: {n} packets or trailing bytes could not be read (named above); everything else was converted", a.input.display()))),
    }
}

fn create(a: &ConvertArgs, format: &str, (width, height): (u32, u32), extra: &[(&str, String)]) -> anyhow::Result<(McapWriter, u16)> {
    let mut w = McapWriter::create(&a.output).context("creating output")?;
    let ch = w.channel::<EventPacket>(&a.topic).context("adding channel")?;
    let mut meta: BTreeMap<String, String> = [("source", a.input.display().to_string()), ("format", format.to_string()), ("width", width.to_string()), ("height", height.to_string())].into_iter().map(|(k, v)| (k.to_string(), v)).collect();
    meta.extend(extra.iter().map(|(k, v)| (k.to_string(), v.clone())));
    w.metadata("evox.convert", meta).context("writing metadata")?;
    Ok((w, ch))
}

/// EVT 3.0: the words as they are, cut before the time word that starts each period.
fn evt3(a: &ConvertArgs, raw: &RawFile) -> anyhow::Result<u64> {
    let data = raw.data();
    if !data.len().is_multiple_of(2) {
        tracing::warn!("{}: payload has an odd byte count; the last byte is not a whole EVT3 word and is dropped", a.input.display());
    }
    let packets = split_by_time(&data[..data.len() & !1], a.period_us);
    let (mut w, ch) = create(a, "EVT 3.0", (raw.width, raw.height), &[("raw_header", raw.header.join("\n"))])?;
    let pb = progress_bar(Some(packets.len() as u64), "packets");
    for (seq, (start_us, range)) in packets.iter().enumerate() {
        let t_ns = start_us * 1000;
        let msg = EventPacket::evt3(t_ns, &a.frame_id, raw.width, raw.height, seq as u64 + 1, Cow::Borrowed(&data[range.clone()]));
        w.write(ch, t_ns, &msg).context("writing packet")?;
        pb.inc(1);
    }
    w.finish().context("finishing output")?;
    pb.finish_and_clear();
    eprintln!("{} -> {}: {} packets, {}x{}, {} bytes of EVT3", a.input.display(), a.output.display(), packets.len(), raw.width, raw.height, data.len());
    Ok(u64::from(!data.len().is_multiple_of(2)))
}

/// EVT 2.0 / 2.1: decoded a chunk at a time into `mono` packets.
fn raw_events(a: &ConvertArgs, raw: &RawFile, version: Evt2Version) -> anyhow::Result<u64> {
    let format = version.name();
    let mut decoder = Evt2Decoder::new(raw.width, raw.height, version);
    let (w, ch) = create(a, format, (raw.width, raw.height), &[("raw_header", raw.header.join("\n"))])?;
    let mut out = MonoPackets::new(a, w, ch, (raw.width, raw.height));
    let data = raw.data();
    let pb = progress_bar(Some(data.len() as u64), "bytes");
    let mut losses = 0;
    let mut events = EventVec::new();
    for chunk in data.chunks(RAW_CHUNK) {
        if let Err(e) = decoder.decode(chunk, &mut events) {
            tracing::error!("{}: {e}", a.input.display());
            losses += 1;
        }
        out.push(&events.events)?;
        events.events.clear();
        pb.inc(chunk.len() as u64);
    }
    pb.finish_and_clear();
    out.finish(format, &decoder.stats)?;
    Ok(losses)
}

/// AEDAT4: the first event stream's packets, decoded into `mono` packets; other streams (frames,
/// IMU, triggers) are counted and left out.
fn aedat4(a: &ConvertArgs) -> anyhow::Result<u64> {
    let file = Aedat4File::open(&a.input)?;
    let (stream, width, height) = file.event_stream()?;
    let streams = file.streams.iter().map(|s| format!("{}:{}", s.id, s.kind)).collect::<Vec<_>>().join(",");
    let (w, ch) = create(a, "AEDAT 4.0", (width, height), &[("aedat_streams", streams), ("aedat_event_stream", stream.to_string())])?;
    let mut out = MonoPackets::new(a, w, ch, (width, height));
    let mut decoder = Aedat4Decoder::new(width, height);
    let (mut losses, mut other) = (0, 0u64);
    let mut events = EventVec::new();
    let pb = progress_bar(None, "packets");
    for packet in file.packets() {
        pb.inc(1);
        let packet = match packet {
            Ok(p) => p,
            Err(e) => {
                tracing::error!("{e}");
                losses += 1;
                continue;
            }
        };
        if packet.stream != stream {
            other += 1;
            continue;
        }
        if let Err(reason) = decoder.decode(&packet.data, &mut events) {
            tracing::error!("{}: packet at byte {}: {reason}", a.input.display(), packet.offset);
            losses += 1;
        }
        out.push(&events.events)?;
        events.events.clear();
    }
    pb.finish_and_clear();
    if other > 0 {
        eprintln!("{}: {other} packets of other streams (frames, IMU, triggers) left out", a.input.display());
    }
    out.finish("AEDAT 4.0", &decoder.stats)?;
    Ok(losses)
}

/// Cuts decoded events into `mono` EventPackets of at most `period_us` of sensor time each; a step
/// back in time also starts a new packet.
struct MonoPackets<'a> {
    a: &'a ConvertArgs,
    w: McapWriter,
    ch: u16,
    sensor: (u32, u32),
    period_ns: u64,
    current: Vec<Event>,
    seq: u64,
}

impl<'a> MonoPackets<'a> {
    fn new(a: &'a ConvertArgs, w: McapWriter, ch: u16, sensor: (u32, u32)) -> Self {
        Self { a, w, ch, sensor, period_ns: a.period_us * 1000, current: Vec::new(), seq: 0 }
    }

    fn push(&mut self, events: &[Event]) -> anyhow::Result<()> {
        for e in events {
            if let (Some(first), Some(last)) = (self.current.first(), self.current.last())
                && (e.t < last.t || e.t - first.t >= self.period_ns)
            {
                self.flush()?;
            }
            self.current.push(*e);
        }
        Ok(())
    }

    fn flush(&mut self) -> anyhow::Result<()> {
        for (base, payload) in mono::pack(&self.current, usize::MAX) {
            self.seq += 1;
            let msg = EventPacket::encoded("mono", base, &self.a.frame_id, self.sensor.0, self.sensor.1, self.seq, Cow::Owned(payload));
            self.w.write(self.ch, base, &msg).context("writing packet")?;
        }
        self.current.clear();
        Ok(())
    }

    fn finish(mut self, format: &str, stats: &DecodeStats) -> anyhow::Result<()> {
        self.flush()?;
        self.w.finish().context("finishing output")?;
        let a = self.a;
        eprintln!(
            "{} -> {}: {format}, {}x{}, {} events in {} mono packets; dropped: {} out of range, {} before the first time word; {} trigger and {} other words skipped, {} times went back",
            a.input.display(),
            a.output.display(),
            self.sensor.0,
            self.sensor.1,
            stats.events,
            self.seq,
            stats.out_of_range,
            stats.before_time_sync,
            stats.triggers,
            stats.other_words,
            stats.time_backwards
        );
        Ok(())
    }
}
