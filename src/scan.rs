//! Scans: `frames_per_scan` consecutive frames (100 x 5 ms = the paper's 0.5 s) in one tensor.
//!
//! Scan s holds windows [s*N, (s+1)*N). A complete scan goes downstream at once; what is left at the
//! end of the stream is reported and, by config, dropped or zero-padded.

use crate::frame::EventFrame;
use serde::{Deserialize, Serialize};

/// What to do with the frames left over at the end of the stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PartialScan {
    Drop,
    Pad,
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
    /// Zero frames appended at the end of the stream (0 for a complete scan).
    pub padded: usize,
    pub data: Vec<f32>,
}

impl Scan {
    /// Frame `t` as C x H x W values.
    pub fn frame(&self, t: usize) -> &[f32] {
        let n = self.channels * self.height * self.width;
        &self.data[t * n..(t + 1) * n]
    }
}

/// What the assembler did with the leftover frames at the end of the stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Leftover {
    pub frames: usize,
    pub padded: bool,
}

/// Collects frames into scans.
#[derive(Debug)]
pub struct ScanAssembler {
    frames_per_scan: usize,
    window_ns: u64,
    partial: PartialScan,
    current: Option<Scan>,
    filled: usize,
    next_seq: u64,
}

impl ScanAssembler {
    pub fn new(frames_per_scan: usize, window_ns: u64, partial: PartialScan) -> Self {
        assert!(frames_per_scan > 0);
        Self { frames_per_scan, window_ns, partial, current: None, filled: 0, next_seq: 0 }
    }

    /// Adds the next frame (frames arrive in window order); returns a scan when one completes.
    pub fn push(&mut self, f: &EventFrame) -> Option<Scan> {
        let n = f.channels * f.height * f.width;
        let scan = self.current.get_or_insert_with(|| Scan {
            seq: f.index / self.frames_per_scan as u64,
            start_ns: f.start_ns,
            end_ns: f.start_ns + self.window_ns * self.frames_per_scan as u64,
            frames: self.frames_per_scan,
            channels: f.channels,
            height: f.height,
            width: f.width,
            events: 0,
            padded: 0,
            data: Vec::with_capacity(n * self.frames_per_scan),
        });
        scan.data.extend_from_slice(&f.data);
        scan.events += f.events;
        self.filled += 1;
        if self.filled == self.frames_per_scan {
            self.filled = 0;
            self.next_seq = scan.seq + 1;
            self.current.take()
        } else {
            None
        }
    }

    /// End of stream: the padded last scan if configured, and what was left over.
    pub fn finish(&mut self) -> (Option<Scan>, Leftover) {
        let filled = std::mem::take(&mut self.filled);
        let Some(mut scan) = self.current.take() else {
            return (None, Leftover::default());
        };
        match self.partial {
            PartialScan::Drop => (None, Leftover { frames: filled, padded: false }),
            PartialScan::Pad => {
                scan.padded = self.frames_per_scan - filled;
                scan.data.resize(scan.channels * scan.height * scan.width * self.frames_per_scan, 0.0);
                (Some(scan), Leftover { frames: filled, padded: true })
            }
        }
    }
}

/// What leaves the scan stage: frames (when a sink wants them) and scans, in stream order.
#[derive(Debug, Clone, PartialEq)]
pub enum ScanOutput {
    Frame(EventFrame),
    Scan(Scan),
}

/// The scan stage: an assembler that optionally forwards frames too.
pub struct ScanStage {
    pub assembler: ScanAssembler,
    pub forward_frames: bool,
    pub scans: u64,
    pub frames: u64,
    pub leftover: Leftover,
}

impl ScanStage {
    pub fn new(assembler: ScanAssembler, forward_frames: bool) -> Self {
        Self { assembler, forward_frames, scans: 0, frames: 0, leftover: Leftover::default() }
    }
}

impl crate::stage::Stage for ScanStage {
    type In = EventFrame;
    type Out = ScanOutput;
    fn process(&mut self, f: EventFrame, out: &mut Vec<ScanOutput>) {
        self.frames += 1;
        let scan = self.assembler.push(&f);
        if self.forward_frames {
            out.push(ScanOutput::Frame(f));
        }
        if let Some(s) = scan {
            self.scans += 1;
            out.push(ScanOutput::Scan(s));
        }
    }
    fn finish(&mut self, out: &mut Vec<ScanOutput>) {
        let (scan, left) = self.assembler.finish();
        self.leftover = left;
        if left.frames > 0 {
            if left.padded {
                tracing::info!("end of stream: last scan has {} of its frames; padded with zero frames", left.frames);
            } else {
                tracing::info!("end of stream: {} frames did not complete a scan; dropped (scan.partial = \"pad\" keeps them)", left.frames);
            }
        }
        if let Some(s) = scan {
            self.scans += 1;
            out.push(ScanOutput::Scan(s));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(index: u64) -> EventFrame {
        EventFrame { index, start_ns: index * 10, end_ns: index * 10 + 10, events: 1, channels: 1, height: 1, width: 2, data: vec![index as f32; 2] }
    }

    #[test]
    fn scans_are_consecutive_blocks_and_partial_is_dropped_or_padded() {
        for partial in [PartialScan::Drop, PartialScan::Pad] {
            let mut a = ScanAssembler::new(3, 10, partial);
            let scans: Vec<Scan> = (0..8).filter_map(|i| a.push(&frame(i))).collect();
            assert_eq!(scans.len(), 2);
            assert_eq!((scans[1].seq, scans[1].start_ns, scans[1].end_ns), (1, 30, 60));
            assert_eq!(scans[1].data, vec![3., 3., 4., 4., 5., 5.]);
            let (last, left) = a.finish();
            assert_eq!(left.frames, 2);
            match partial {
                PartialScan::Drop => assert!(last.is_none()),
                PartialScan::Pad => {
                    let s = last.unwrap();
                    assert_eq!((s.seq, s.padded), (2, 1));
                    assert_eq!(s.data, vec![6., 6., 7., 7., 0., 0.]);
                }
            }
        }
    }
}
