//! The framing chain, windower (decode + windows) -> [the turntable's period, when it is to be found]
//! -> renderer (mode, Sobel, the object's crop, resize) -> scan assembly, built from one validated
//! [`FramingConfig`]. The node's threads, datasets, training,
//! evaluation and the benchmarks all build it here, so every path frames events the same way.

use crate::frame::revolution::{FINE_NS, RevolutionLock};
use crate::frame::{Fit, FrameMode, FrameRenderer, Windower, WindowerReport, Representation};
use crate::payload::{Scan, ScanOutput};
use crate::scan::{PartialScan, ScanAssembler, ScanStage};
use crate::payload::SourcePacket;
use crate::stage::{Chain, Stage};
use std::ops::ControlFlow;

/// Everything the three framing stages are built from.
#[derive(Debug, Clone, PartialEq)]
pub struct FramingConfig {
    /// Window length (the paper: 5 ms).
    pub window_ns: u64,
    pub mode: FrameMode,
    pub representation: Representation,
    /// Output (width, height); None keeps the sensor size.
    pub out_size: Option<(usize, usize)>,
    pub fit: Fit,
    /// Frames per scan (the paper: 100).
    pub scan_frames: usize,
    pub partial: PartialScan,
    /// Find the turntable's period in the events ([`crate::frame::revolution`]) and make each
    /// scan one revolution of it; `window_ns` is then not used.
    pub find_revolution: bool,
}

/// A framing setting out of range; each names the value and its bounds.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum FramingError {
    #[error("window of {0} ns: must be 1 µs ..= 10 s")]
    Window(u64),
    #[error("output size {0}x{1}: both must be in 1..=8192")]
    Size(usize, usize),
    #[error("{0} frames per scan: must be in 1..=10000")]
    ScanFrames(usize),
}

impl FramingConfig {
    /// Windows that make one scan of a turntable revolution of `revolution_ns` (None: as set).
    pub fn with_revolution(mut self, revolution_ns: Option<u64>) -> Self {
        if let Some(r) = revolution_ns {
            self.window_ns = r / self.scan_frames as u64;
        }
        self
    }

    pub fn validate(&self) -> Result<(), FramingError> {
        if !(1_000..=10_000_000_000).contains(&self.window_ns) {
            return Err(FramingError::Window(self.window_ns));
        }
        if let Some((w, h)) = self.out_size
            && (!(1..=8192).contains(&w) || !(1..=8192).contains(&h))
        {
            return Err(FramingError::Size(w, h));
        }
        if !(1..=10_000).contains(&self.scan_frames) {
            return Err(FramingError::ScanFrames(self.scan_frames));
        }
        Ok(())
    }
}

/// Windows -> frames: the period lock (when the period is to be found) and the renderer, on one
/// thread.
pub type Renderer = Chain<Option<RevolutionLock>, FrameRenderer>;

/// The framing stages of one event stream.
pub struct FramingChain {
    pub windower: Windower,
    pub renderer: Renderer,
    pub scans: ScanStage,
}

impl FramingChain {
    /// From a config that passed [`FramingConfig::validate`] (`Config::validate` and
    /// `ModelConfig::validate` both check it). `forward_frames`: also pass every frame downstream
    /// (for sinks that record frames).
    pub fn new(cfg: &FramingConfig, forward_frames: bool) -> Self {
        // Frames at the sensor's size grow with it: one scan of them must fit the budget.
        let per_pixel = cfg.scan_frames as u64 * cfg.mode.channels() as u64 * 4;
        let max_pixels = if cfg.out_size.is_none() { crate::frame::windower::SCAN_BUDGET_BYTES / per_pixel.max(1) } else { u64::MAX };
        let (window_ns, framer_scan) = if cfg.find_revolution { (FINE_NS, 1) } else { (cfg.window_ns, cfg.scan_frames as u64) };
        let lock = cfg.find_revolution.then(|| RevolutionLock::new(cfg.scan_frames));
        Self {
            windower: Windower::new(window_ns, framer_scan).with_max_pixels(max_pixels),
            renderer: Chain::new(lock, FrameRenderer::new(cfg.mode, cfg.representation, cfg.out_size).with_fit(cfg.fit, cfg.scan_frames)),
            scans: ScanStage::new(ScanAssembler::new(cfg.scan_frames, cfg.window_ns, cfg.partial), forward_frames),
        }
    }

    /// Runs the chain in the calling thread over `packets`: the same stages the threaded pipeline
    /// runs, for datasets, training and benchmarks. Hands each complete scan to `each` as soon as
    /// it is made, and stops when `each` says so.
    pub fn offline_each(&mut self, packets: impl IntoIterator<Item = SourcePacket>, mut each: impl FnMut(Scan) -> ControlFlow<()>) -> WindowerReport {
        let mut windows = Vec::new();
        let mut out = Handoff { frames: Vec::new(), outputs: Vec::new(), each: &mut each };
        for p in packets {
            self.windower.process(p, &mut windows);
            if out.windows(&mut self.renderer, &mut self.scans, &mut windows).is_break() {
                return self.windower.report();
            }
        }
        self.windower.finish(&mut windows);
        if out.windows(&mut self.renderer, &mut self.scans, &mut windows).is_continue() {
            // What the renderer still holds (a scan's windows, for the object's crop).
            self.renderer.finish(&mut out.frames);
            for f in out.frames.drain(..) {
                self.scans.process(f, &mut out.outputs);
            }
            self.scans.finish(&mut out.outputs);
            let _ = out.scans();
        }
        self.windower.report()
    }

    /// The first `limit` complete scans of [`Self::offline_each`].
    pub fn offline(mut self, packets: impl IntoIterator<Item = SourcePacket>, limit: usize) -> (Vec<Scan>, WindowerReport) {
        let mut scans = Vec::new();
        let report = self.offline_each(packets, |s| {
            if scans.len() < limit {
                scans.push(s);
            }
            if scans.len() < limit { ControlFlow::Continue(()) } else { ControlFlow::Break(()) }
        });
        (scans, report)
    }
}

/// Windows -> frames -> scans -> the caller, one window at a time. Why: a packet whose time jumps
/// ahead makes thousands of empty windows at once, and their frames and scans must not pile up
/// (a 3-message MCAP spanning 389 s of sensor time took 16 GB that way).
struct Handoff<'a, F> {
    frames: Vec<crate::payload::EventFrame>,
    outputs: Vec<ScanOutput>,
    each: &'a mut F,
}

impl<F: FnMut(Scan) -> ControlFlow<()>> Handoff<'_, F> {
    fn windows(&mut self, renderer: &mut Renderer, scans: &mut ScanStage, windows: &mut Vec<crate::payload::EventWindow>) -> ControlFlow<()> {
        for w in windows.drain(..) {
            renderer.process(w, &mut self.frames);
            for f in self.frames.drain(..) {
                scans.process(f, &mut self.outputs);
            }
            self.scans()?;
        }
        ControlFlow::Continue(())
    }

    fn scans(&mut self) -> ControlFlow<()> {
        for o in self.outputs.drain(..) {
            if let ScanOutput::Scan(s) = o {
                (self.each)(s)?;
            }
        }
        ControlFlow::Continue(())
    }
}

/// The first `limit` scans of [`FramingChain::offline`] for a config.
pub fn scans_offline(cfg: &FramingConfig, packets: impl IntoIterator<Item = SourcePacket>, limit: usize) -> (Vec<Scan>, WindowerReport) {
    FramingChain::new(cfg, false).offline(packets, limit)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn out_of_range_settings_are_refused_by_name() {
        let ok = FramingConfig {
            window_ns: 5_000_000,
            mode: FrameMode::Pos,
            representation: Representation::Sobel,
            out_size: Some((64, 64)),
            fit: Fit::Crop,
            scan_frames: 100,
            partial: PartialScan::Drop,
            find_revolution: false,
        };
        assert_eq!(ok.validate(), Ok(()));
        assert_eq!(FramingConfig { scan_frames: 0, ..ok.clone() }.validate(), Err(FramingError::ScanFrames(0)));
        assert_eq!(FramingConfig { out_size: Some((0, 64)), ..ok.clone() }.validate(), Err(FramingError::Size(0, 64)));
        assert_eq!(FramingConfig { window_ns: 10, ..ok }.validate(), Err(FramingError::Window(10)));
    }
}
