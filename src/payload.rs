//! The data's way, as types: what each stage takes and gives. A [`SourcePacket`] of encoded
//! events is decoded into 5 ms [`EventWindow`]s, each rendered as an [`EventFrame`]; 100 frames
//! make a [`Scan`], and the model turns a scan into a [`Reconstruction`] on the [`GRID`]^3 grid.
//! The stages that make them live in `source`, `frame`, `scan` and `model`; these are only the
//! values that travel between them.

pub use crate::msgs::{GRID, VOXELS};
use std::time::{Duration, Instant};

/// One packet of encoded events, as any transport delivers it.
#[derive(Debug, Clone, PartialEq)]
pub struct SourcePacket {
    /// Where it came from (topic or service name), for messages.
    pub stream: String,
    /// `evt3`, `mono`, `libcaer`, `libcaer_cmp` (EventArrays arrive converted to `mono`).
    pub encoding: String,
    pub width: u32,
    pub height: u32,
    /// Transport sequence number; gaps mean lost packets.
    pub seq: u64,
    /// The packet's `time_base` as sent: sensor time in ns for `mono` and `libcaer`, in µs for
    /// `libcaer_cmp` (as event_camera_codecs reads it); `evt3` carries time in its words.
    pub time_base_ns: u64,
    /// When the packet was recorded or received, ns.
    pub log_time_ns: u64,
    /// The message header's stamp: ROS time (host time at the driver) of about the packet's
    /// first event; 0 where the transport has no header (shared memory, datasets).
    pub stamp_ns: u64,
    pub big_endian: bool,
    /// The first packet of another publisher's stream: what came before it is another stream.
    pub new_stream: bool,
    pub payload: Vec<u8>,
}

impl SourcePacket {
    /// An event_camera_msgs/msg/EventPacket as a packet.
    pub fn from_event_packet(stream: &str, p: crate::msgs::EventPacket, log_time_ns: u64) -> Self {
        Self {
            stream: stream.to_string(),
            encoding: p.encoding,
            width: p.width,
            height: p.height,
            seq: p.seq,
            time_base_ns: p.time_base,
            log_time_ns,
            stamp_ns: crate::msgs::time_to_ns(&p.header.stamp),
            big_endian: p.is_bigendian,
            new_stream: false,
            payload: p.events.into_owned(),
        }
    }

    /// A dvs_msgs/msg/EventArray as `mono` packets (it has no sequence number; stamps order it).
    pub fn from_dvs(stream: &str, a: &crate::msgs::DvsEventArray, log_time_ns: u64) -> Vec<Self> {
        let stamp = crate::msgs::time_to_ns(&a.header.stamp);
        crate::codec::dvs::to_mono(a)
            .into_iter()
            .map(|(base, payload)| Self {
                stream: stream.to_string(),
                encoding: "mono".into(),
                width: a.width,
                height: a.height,
                seq: 0,
                time_base_ns: base,
                log_time_ns: if stamp > 0 { stamp } else { log_time_ns },
                stamp_ns: stamp,
                big_endian: false,
                new_stream: false,
                payload,
            })
            .collect()
    }
}

/// One closed window of the stream.
#[derive(Debug, Clone, PartialEq)]
pub struct EventWindow {
    /// k, counted from the stream's first event.
    pub index: u64,
    pub start_ns: u64,
    pub end_ns: u64,
    pub width: u32,
    pub height: u32,
    /// Events accumulated into it.
    pub events: u64,
    pub state: WindowState,
    /// The first window of a restarted stream (its publisher came back): the scan before it ends
    /// as at the end of a stream.
    pub restart: bool,
    /// ROS time of the window's end: `end_ns` mapped through the packets' header stamps (equal to
    /// `end_ns` until a stamped packet has come).
    pub stamp_ns: u64,
}

/// The per-pixel state bits of a window.
#[derive(Debug, Clone, PartialEq)]
pub enum WindowState {
    /// No events.
    Empty,
    /// The touched pixels in first-touch order, each its row-major index above its 8 state bits
    /// ([`WindowState::pack`]; a sensor has at most 2^24 pixels). One vector rather than two: a
    /// window then closes with one allocation and one pass.
    Sparse(Vec<u32>),
    /// Every pixel's state bits, row-major.
    Dense(Vec<u8>),
}

impl WindowState {
    /// A [`Self::Sparse`] entry.
    pub const fn pack(pixel: u32, state: u8) -> u32 {
        pixel << 8 | state as u32
    }

    /// (pixel, state) of a [`Self::Sparse`] entry.
    pub const fn unpack(entry: u32) -> (u32, u8) {
        (entry >> 8, entry as u8)
    }

    /// The state as a dense buffer of `n` pixels.
    pub fn to_dense(&self, n: usize) -> Vec<u8> {
        match self {
            Self::Empty => vec![0; n],
            Self::Dense(d) => d.clone(),
            Self::Sparse(entries) => {
                let mut d = vec![0; n];
                for &e in entries {
                    let (p, s) = Self::unpack(e);
                    d[p as usize] = s;
                }
                d
            }
        }
    }
}

/// The part of the sensor a frame shows, pixels: columns `x .. x + width`, rows `y .. y + height`.
/// With object-centred input it moves from scan to scan, and may reach past the sensor's edges
/// (nothing fires there), so that an object near an edge still sits in the middle of the input. A
/// consumer maps a frame's pixel (u, v) back to the sensor as
/// (x + (u + 0.5) * width / frame_width, y + (v + 0.5) * height / frame_height).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct CropBox {
    pub x: i32,
    pub y: i32,
    pub width: u32,
    pub height: u32,
}

/// One frame, `channels` planes of `height` x `width` f32, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct EventFrame {
    pub index: u64,
    pub start_ns: u64,
    pub end_ns: u64,
    pub events: u64,
    pub channels: usize,
    pub height: usize,
    pub width: usize,
    pub data: Vec<f32>,
    /// See [`EventWindow::restart`].
    pub restart: bool,
    /// ROS time of the frame's end (see [`EventWindow::stamp_ns`]).
    pub stamp_ns: u64,
    /// The part of the sensor this frame shows.
    pub crop: CropBox,
}

/// One scan: frames stacked as [T, C, H, W], row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Scan {
    /// 0, 1, 2 ... per input stream.
    pub seq: u64,
    pub start_ns: u64,
    pub end_ns: u64,
    pub frames: usize,
    pub channels: usize,
    pub height: usize,
    pub width: usize,
    pub events: u64,
    /// Zero frames standing in for frames that never came: the end of the stream, or frames an
    /// overload policy dropped (0 for a complete scan).
    pub padded: usize,
    pub data: Vec<f32>,
    /// ROS time of the scan's end: `end_ns` mapped as its latest frame was (header stamps of outputs).
    pub stamp_ns: u64,
    /// The part of the sensor the scan's frames show (its latest frame's).
    pub crop: CropBox,
}

impl Scan {
    /// Frame `t` as C x H x W values.
    pub fn frame(&self, t: usize) -> &[f32] {
        let n = self.channels * self.height * self.width;
        &self.data[t * n..(t + 1) * n]
    }
}

/// What leaves the scan stage: frames (when a sink wants them) and scans, in stream order.
#[derive(Debug, Clone, PartialEq)]
pub enum ScanOutput {
    Frame(EventFrame),
    Scan(Scan),
}

/// One scan's voxels.
#[derive(Debug, Clone, PartialEq)]
pub struct Reconstruction {
    pub scan_seq: u64,
    pub start_ns: u64,
    pub end_ns: u64,
    /// ROS time of the scan's end: the header stamp and MCAP log time of what is published.
    pub stamp_ns: u64,
    pub threshold: f32,
    /// 0/1, 32^3, index (x*32 + y)*32 + z.
    pub occupancy: Vec<u8>,
    pub probability: Vec<f32>,
    pub model: String,
    /// IoU against the recording's ground truth, when it has one.
    pub iou: Option<f64>,
    /// The part of the sensor the scan's frames showed.
    pub crop: CropBox,
    /// When the complete scan reached this stage (latency measurements start here).
    pub scan_complete: Instant,
    pub inference: Duration,
}

/// What leaves the reconstruction stage, in stream order.
#[derive(Debug, Clone)]
pub enum NodeOutput {
    Frame(EventFrame),
    Scan(Scan),
    Voxels(Reconstruction),
    /// The fused grid over the last revolutions, right after its newest scan's grid.
    Fused(Reconstruction),
}

impl From<ScanOutput> for NodeOutput {
    fn from(o: ScanOutput) -> Self {
        match o {
            ScanOutput::Frame(f) => Self::Frame(f),
            ScanOutput::Scan(s) => Self::Scan(s),
        }
    }
}
