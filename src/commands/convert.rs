use super::{CommandError, progress_bar};
use crate::cli::ConvertArgs;
use crate::codec::raw::{RawFile, split_by_time};
use crate::msgs::EventPacket;
use crate::publish::McapWriter;
use anyhow::Context;
use std::borrow::Cow;
use std::collections::BTreeMap;

/// RAW (EVT 3.0) -> MCAP of event_camera_msgs/msg/EventPacket, <= `period_us` of sensor time each.
pub fn convert(a: ConvertArgs) -> Result<(), CommandError> {
    if !(1..=10_000_000).contains(&a.period_us) {
        return Err(CommandError::Usage("--period-us must be in 1..=10000000 (10 s)".into()));
    }
    let raw = RawFile::open(&a.input).context("reading RAW file")?;
    let data = raw.data();
    if data.len() % 2 != 0 {
        tracing::warn!("{}: payload has an odd byte count; the last byte is not a whole EVT3 word and is dropped", a.input.display());
    }
    let packets = split_by_time(&data[..data.len() & !1], a.period_us);
    let mut w = McapWriter::create(&a.output).context("creating output")?;
    let ch = w.channel::<EventPacket>(&a.topic).context("adding channel")?;
    let mut meta = BTreeMap::new();
    meta.insert("source".to_string(), a.input.display().to_string());
    meta.insert("width".to_string(), raw.width.to_string());
    meta.insert("height".to_string(), raw.height.to_string());
    meta.insert("raw_header".to_string(), raw.header.join("\n"));
    w.metadata("evox.convert", meta).context("writing metadata")?;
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
    Ok(())
}
