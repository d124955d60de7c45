//! Scans: `frames_per_scan` consecutive frames (100 x 5 ms = the paper's 0.5 s) in one tensor.
//!
//! Scan s holds windows [s*N, (s+1)*N). A complete scan goes downstream at once; what is left at the
//! end of the stream is reported and, by config, dropped or zero-padded.

use crate::payload::{Scan, ScanOutput};
use crate::payload::EventFrame;
use serde::{Deserialize, Serialize};

/// What to do with the frames left over at the end of the stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PartialScan {
    Drop,
    Pad,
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
}

impl ScanAssembler {
    pub fn new(frames_per_scan: usize, window_ns: u64, partial: PartialScan) -> Self {
        assert!(frames_per_scan > 0);
        Self { frames_per_scan, window_ns, partial, current: None, filled: 0 }
    }

    /// Adds the next frame (in window order, possibly with gaps where an overload policy dropped
    /// some): each frame goes to position `index % N` of scan `index / N`. Pushes each scan that
    /// completes into `out`; a scan whose later frames never came is pushed, zero-filled, as soon as
    /// a frame of a later scan arrives.
    pub fn push(&mut self, f: &EventFrame, out: &mut Vec<Scan>) {
        let per = self.frames_per_scan as u64;
        let (seq, pos) = (f.index / per, (f.index % per) as usize);
        if self.current.as_ref().is_some_and(|s| s.seq != seq) {
            out.extend(self.take());
        }
        let n = f.channels * f.height * f.width;
        let window_ns = self.window_ns;
        let scan = self.current.get_or_insert_with(|| {
            let start_ns = f.start_ns - pos as u64 * window_ns;
            Scan {
                seq,
                start_ns,
                end_ns: start_ns + window_ns * per,
                frames: per as usize,
                channels: f.channels,
                height: f.height,
                width: f.width,
                events: 0,
                padded: 0,
                data: vec![0.0; n * per as usize],
                stamp_ns: 0,
                crop: f.crop,
            }
        });
        // Frames of a found period are not `window_ns` long: the last frame's end is the scan's.
        if pos + 1 == per as usize {
            scan.end_ns = f.end_ns;
        }
        // The scan's end in ROS time, by the latest frame's sensor-to-ROS offset.
        scan.stamp_ns = scan.end_ns.wrapping_add(f.stamp_ns.wrapping_sub(f.end_ns));
        scan.crop = f.crop;
        scan.data[pos * n..(pos + 1) * n].copy_from_slice(&f.data);
        scan.events += f.events;
        self.filled += 1;
        if pos + 1 == per as usize {
            out.extend(self.take());
        }
    }

    /// Takes the open scan, counting the frames that never came as padding.
    fn take(&mut self) -> Option<Scan> {
        let filled = std::mem::take(&mut self.filled);
        self.current.take().map(|mut s| {
            s.padded = s.frames - filled;
            s
        })
    }

    /// End of stream: the padded last scan if configured, and what was left over.
    pub fn finish(&mut self) -> (Option<Scan>, Leftover) {
        let filled = self.filled;
        let Some(scan) = self.take() else {
            return (None, Leftover::default());
        };
        match self.partial {
            PartialScan::Drop => (None, Leftover { frames: filled, padded: false }),
            PartialScan::Pad => (Some(scan), Leftover { frames: filled, padded: true }),
        }
    }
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
        if f.restart {
            self.end_stream(out);
        }
        let mut done = Vec::new();
        self.assembler.push(&f, &mut done);
        if self.forward_frames {
            out.push(ScanOutput::Frame(f));
        }
        self.scans += done.len() as u64;
        out.extend(done.into_iter().map(ScanOutput::Scan));
    }
    fn finish(&mut self, out: &mut Vec<ScanOutput>) {
        self.end_stream(out);
    }
}

impl ScanStage {
    /// The open scan at the end of a stream (or before a restart), by `scan.partial`; what was
    /// left over adds up in `leftover`.
    fn end_stream(&mut self, out: &mut Vec<ScanOutput>) {
        let (scan, left) = self.assembler.finish();
        self.leftover.frames += left.frames;
        self.leftover.padded |= left.padded;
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
        EventFrame { index, start_ns: index * 10, end_ns: index * 10 + 10, events: 1, channels: 1, height: 1, width: 2, data: vec![index as f32; 2], restart: false, stamp_ns: index * 10 + 10, crop: Default::default() }
    }

    #[test]
    fn scans_are_consecutive_blocks_and_partial_is_dropped_or_padded() {
        for partial in [PartialScan::Drop, PartialScan::Pad] {
            let mut a = ScanAssembler::new(3, 10, partial);
            let mut scans = Vec::new();
            (0..8).for_each(|i| a.push(&frame(i), &mut scans));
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

    #[test]
    fn dropped_frames_leave_zero_frames_in_place_and_scans_never_mix() {
        let mut a = ScanAssembler::new(3, 10, PartialScan::Drop);
        let mut scans = Vec::new();
        // Frame 3 (first of scan 1) and frames 7, 8 (end of scan 2) were dropped upstream.
        for i in [0, 1, 2, 4, 5, 6, 9] {
            a.push(&frame(i), &mut scans);
        }
        assert_eq!(scans.iter().map(|s| (s.seq, s.padded, s.start_ns)).collect::<Vec<_>>(), vec![(0, 0, 0), (1, 1, 30), (2, 2, 60)]);
        assert_eq!(scans[1].data, vec![0., 0., 4., 4., 5., 5.]);
        assert_eq!(scans[2].data, vec![6., 6., 0., 0., 0., 0.]);
        assert_eq!(a.finish().1.frames, 1);
    }
}
