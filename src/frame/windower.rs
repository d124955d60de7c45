//! The framing stage: event packets -> decoded events -> windows. Decoding and accumulation share a
//! thread on purpose: events never cross a channel, which is what lets one core keep up with the
//! fastest sensors (> 1 Gev/s on dense EVT3).

use super::WindowAccumulator;
use crate::payload::EventWindow;
use crate::codec::{CodecError, DecodeStats, Encoding, StreamDecoder};
use crate::payload::SourcePacket;
use crate::stage::Stage;

/// Packets this stage could not use, by reason. Each is also logged with the packet's identity.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct WindowerReport {
    pub packets: u64,
    pub bytes: u64,
    pub decode: DecodeStats,
    /// Events dropped because their time fell before the open window (time jumped back).
    pub late_events: u64,
    /// Forward jumps so large that the window grid restarted (see `frame::window::MAX_GAP_WINDOWS`).
    pub time_jumps: u64,
    /// Events dropped because their time was past `frame::window::MAX_TIME_NS` (a corrupt time base).
    pub bad_time_events: u64,
    pub unknown_encoding: u64,
    pub truncated_packets: u64,
    pub bad_sensor_size: u64,
    pub big_endian: u64,
    /// Packets missing according to `seq` gaps.
    pub lost_packets: u64,
    /// Times `seq` went back: the publisher restarted, and a new stream began at the next scan.
    pub stream_restarts: u64,
    /// Times the sensor size or encoding changed: a new stream, with its own size, began at the
    /// next scan.
    pub sensor_changes: u64,
    pub windows: u64,
}

pub use crate::codec::MAX_SENSOR_PIXELS;

/// What one scan of frames may take in memory (f32 values); frames kept at the sensor's size
/// (`frame.size = [0, 0]`) must fit, or the packet is refused before anything is allocated.
pub const SCAN_BUDGET_BYTES: u64 = 1 << 30;

/// Decoder + window accumulator for one event stream.
pub struct Windower {
    window_ns: u64,
    /// Sensor pixels a stream may declare (see [`Windower::with_max_pixels`]).
    max_pixels: u64,
    /// Windows per scan: a restarted stream begins on a scan boundary.
    scan_windows: u64,
    decoder: Option<(StreamDecoder, WindowAccumulator)>,
    /// What the decoders of streams that ended (a size or encoding change) counted.
    retired: DecodeStats,
    /// ROS time minus sensor time (wrapping), from the latest stamped packet; None until one came
    /// (windows are then stamped with sensor time) and again after a restart.
    ros_offset: Option<u64>,
    last_seq: Option<u64>,
    report: WindowerReport,
    warnings: crate::warnings::Warnings,
}

impl Windower {
    pub fn new(window_ns: u64, scan_windows: u64) -> Self {
        Self { window_ns, scan_windows, max_pixels: MAX_SENSOR_PIXELS, decoder: None, retired: DecodeStats::default(), ros_offset: None, last_seq: None, report: WindowerReport::default(), warnings: Default::default() }
    }

    /// At most `pixels` per sensor (never more than [`MAX_SENSOR_PIXELS`]): what the scan budget
    /// allows when frames keep the sensor's size.
    pub fn with_max_pixels(mut self, pixels: u64) -> Self {
        self.max_pixels = pixels.min(MAX_SENSOR_PIXELS);
        self
    }

    pub fn report(&self) -> WindowerReport {
        let mut r = self.report.clone();
        r.decode = self.retired;
        if let Some((d, acc)) = &self.decoder {
            r.decode.add(&d.stats());
            r.late_events = acc.late_events;
            r.time_jumps = acc.time_jumps;
            r.bad_time_events = acc.bad_time_events;
        }
        r
    }

    /// Sensor (width, height), once known.
    pub fn sensor(&self) -> Option<(u32, u32)> {
        self.decoder.as_ref().map(|(_, a)| (a.width(), a.height()))
    }

    /// Moves the windows the accumulator closed downstream, counted, with their ROS time: their
    /// end through the current sensor-to-ROS offset.
    fn hand_on(acc: &mut WindowAccumulator, offset: Option<u64>, windows: &mut u64, out: &mut Vec<EventWindow>) {
        *windows += acc.out.len() as u64;
        if let Some(o) = offset {
            acc.out.iter_mut().for_each(|w| w.stamp_ns = w.end_ns.wrapping_add(o));
        }
        out.append(&mut acc.out);
    }

    /// The stream starts over (its publisher restarted or another one took over): the partial
    /// scan is closed off and the ROS time offset forgotten.
    fn restart(&mut self, out: &mut Vec<EventWindow>) {
        self.report.stream_restarts += 1;
        if let Some((_, acc)) = &mut self.decoder {
            acc.restart(self.scan_windows);
            Self::hand_on(acc, self.ros_offset, &mut self.report.windows, out);
        }
        self.ros_offset = None;
    }

    /// Logs a refused packet, the first few of each reason (see [`crate::warnings`]).
    fn refuse(warnings: &mut crate::warnings::Warnings, reason: &'static str, p: &SourcePacket, e: &CodecError) {
        warnings.warn(reason, || format!("{} packet seq {} ({} bytes): {e}", p.stream, p.seq, p.payload.len()));
    }
}

impl Stage for Windower {
    type In = SourcePacket;
    type Out = EventWindow;

    fn process(&mut self, p: SourcePacket, out: &mut Vec<EventWindow>) {
        self.report.packets += 1;
        self.report.bytes += p.payload.len() as u64;
        // seq 0 on every packet means "not numbered"; numbering that goes back means a restart.
        // A packet that begins another publisher's stream restarts the same way.
        if p.new_stream {
            self.last_seq = None;
            self.restart(out);
        }
        if p.seq != 0 || self.last_seq.is_some() {
            match self.last_seq {
                Some(last) if p.seq < last => {
                    tracing::info!("{}: seq went back from {last} to {}; a new stream starts at the next scan", p.stream, p.seq);
                    self.restart(out);
                }
                Some(last) if p.seq > last + 1 => self.report.lost_packets += p.seq - last - 1,
                _ => {}
            }
            self.last_seq = Some(p.seq);
        }
        let enc = match Encoding::parse(&p.encoding) {
            Ok(e) => e,
            Err(e) => {
                self.report.unknown_encoding += 1;
                return Self::refuse(&mut self.warnings, "packets refused: unknown encoding", &p, &e);
            }
        };
        if p.big_endian {
            self.report.big_endian += 1;
            return Self::refuse(&mut self.warnings, "packets refused: big-endian", &p, &CodecError::BigEndian(p.encoding.clone()));
        }
        if p.width == 0 || p.height == 0 {
            self.report.bad_sensor_size += 1;
            return Self::refuse(&mut self.warnings, "packets refused: bad sensor size", &p, &CodecError::EmptySensor { width: p.width, height: p.height });
        }
        if !crate::codec::sensor_within_limits(p.width, p.height) || u64::from(p.width) * u64::from(p.height) > self.max_pixels {
            self.report.bad_sensor_size += 1;
            return Self::refuse(&mut self.warnings, "packets refused: bad sensor size", &p, &CodecError::SensorTooLarge { width: p.width, height: p.height, max_pixels: self.max_pixels });
        }
        if let Some((dec, acc)) = &mut self.decoder
            && ((acc.width(), acc.height()) != (p.width, p.height) || dec.encoding() != enc)
        {
            self.report.sensor_changes += 1;
            tracing::info!(
                "{} packet seq {}: the stream changed to {} {}x{} from {} {}x{}; a new stream starts at the next scan",
                p.stream, p.seq, enc.as_str(), p.width, p.height, dec.encoding().as_str(), acc.width(), acc.height()
            );
            let stats = dec.stats();
            self.retired.add(&stats);
            let next = acc.resized(p.width, p.height, self.scan_windows);
            *acc = next;
            *dec = StreamDecoder::new(enc, p.width, p.height);
            Self::hand_on(acc, self.ros_offset, &mut self.report.windows, out);
            self.ros_offset = None;
        }
        let (dec, acc) = self.decoder.get_or_insert_with(|| (StreamDecoder::new(enc, p.width, p.height), WindowAccumulator::new(p.width, p.height, self.window_ns)));
        let before = acc.last_time();
        if let Err(e) = dec.decode(&p.payload, p.time_base_ns, acc) {
            self.report.truncated_packets += 1;
            Self::refuse(&mut self.warnings, "packets truncated", &p, &e);
        }
        // The header stamp is the ROS time of about the packet's first event; the previous
        // packet's last event is the closest sensor time to that (this packet's last, at first).
        if p.stamp_ns > 0
            && let Some(first) = before.or(acc.last_time())
        {
            self.ros_offset = Some(p.stamp_ns.wrapping_sub(first));
        }
        Self::hand_on(acc, self.ros_offset, &mut self.report.windows, out);
    }

    fn finish(&mut self, out: &mut Vec<EventWindow>) {
        self.warnings.flush();
        if let Some((_, acc)) = &mut self.decoder {
            acc.finish();
            Self::hand_on(acc, self.ros_offset, &mut self.report.windows, out);
        }
    }
}
