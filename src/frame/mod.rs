//! Event frames: [`EventWindow`]s (per-pixel state of one 5 ms window) -> [`EventFrame`]s in one of
//! the paper's five modes, plain or as Sobel Event Frames, resized to the model input.
//!
//! Consumes one window per 5 ms of sensor time; emits one frame per window, in order. With
//! object-centred input ([`Fit::Object`]) a scan's windows are held until the scan is complete,
//! since its crop depends on all of them, and then emitted at once.

pub mod windower;
pub mod object;
pub mod resize;
pub mod revolution;
pub mod sobel;
pub mod window;

pub use windower::{Windower, WindowerReport};
pub use resize::{AreaResizer, Fit};
pub use object::ObjectBounds;
use crate::payload::{CropBox, EventFrame, EventWindow, WindowState};
pub use window::WindowAccumulator;

use serde::{Deserialize, Serialize};
use window::{ANY_OFF, ANY_ON, LAST_OFF, LAST_ON};

/// The paper's five event frame modes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum FrameMode {
    /// 1 where the last event in the window was ON, else 0.
    Pos,
    /// 1 where the last event was OFF, else 0.
    Neg,
    /// Polarity of the last event: +1 ON, -1 OFF, 0 none.
    Last,
    /// 1 where any event occurred.
    Any,
    /// Two channels: any ON, any OFF.
    Sep,
}

impl FrameMode {
    pub fn channels(self) -> usize {
        if self == Self::Sep { 2 } else { 1 }
    }

    /// Writes channel `c` of this mode, from window state bits, into `dst` (one value per pixel).
    fn fill(self, c: usize, state: &[u8], dst: &mut [i8]) {
        // One loop per mode, each inlined and vectorised (a function pointer per pixel is not).
        fn each(state: &[u8], dst: &mut [i8], f: impl Fn(u8) -> i8) {
            for (d, &s) in dst.iter_mut().zip(state) {
                *d = f(s);
            }
        }
        match (self, c) {
            (Self::Pos, _) => each(state, dst, |s| (s & LAST_ON != 0) as i8),
            (Self::Neg, _) => each(state, dst, |s| (s & LAST_OFF != 0) as i8),
            (Self::Last, _) => each(state, dst, |s| (s & LAST_ON != 0) as i8 - (s & LAST_OFF != 0) as i8),
            (Self::Any, _) => each(state, dst, |s| (s & (ANY_ON | ANY_OFF) != 0) as i8),
            (Self::Sep, 0) => each(state, dst, |s| (s & ANY_ON != 0) as i8),
            (Self::Sep, _) => each(state, dst, |s| (s & ANY_OFF != 0) as i8),
        }
    }

    /// The largest squared Sobel magnitude this mode's frames can have.
    fn sobel_ceiling(self) -> u8 {
        if self == Self::Last { sobel::CEILING_SIGNED } else { sobel::CEILING_BINARY }
    }
}

/// Plain event frames (the paper's baseline) or Sobel Event Frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Representation {
    Plain,
    Sobel,
}

/// Turns windows into frames: mode, then Sobel (optional), then area resize. Sparse windows are
/// rendered in O(events) (sparse Sobel, scattered resize), dense ones plane by plane.
#[derive(Debug, Clone)]
pub struct FrameRenderer {
    mode: FrameMode,
    representation: Representation,
    out_size: Option<(usize, usize)>,
    fit: Fit,
    resizer: Option<AreaResizer>,
    plane: Vec<i8>,
    native: Vec<f32>,
    /// A dense Sobel frame's squared magnitudes over the part the resize reads.
    squares: Vec<u8>,
    sobel: sobel::SobelScratch,
    /// Sparse-path scratch, kept all zero / false between frames.
    zero_plane: Vec<i8>,
    mark: Vec<bool>,
    values: Vec<(u32, i8)>,
    magnitudes: Vec<(u32, f32)>,
    /// With [`Fit::Object`]: the open scan's windows and their bounds.
    held: HeldScan,
}

/// The windows of one scan, held for object-centred framing.
#[derive(Debug, Clone, Default)]
struct HeldScan {
    frames_per_scan: u64,
    windows: Vec<EventWindow>,
    bounds: ObjectBounds,
}

impl crate::stage::Stage for FrameRenderer {
    type In = EventWindow;
    type Out = EventFrame;
    fn process(&mut self, win: EventWindow, out: &mut Vec<EventFrame>) {
        if self.fit != Fit::Object {
            out.push(self.render(&win));
            return;
        }
        let per = self.held.frames_per_scan.max(1);
        if win.restart || self.held.windows.last().is_some_and(|w| w.index / per != win.index / per) {
            self.release(out);
        }
        let last = win.index % per == per - 1;
        self.held.bounds.add(&win);
        self.held.windows.push(win);
        if last {
            self.release(out);
        }
    }
    fn finish(&mut self, out: &mut Vec<EventFrame>) {
        self.release(out);
    }
}

impl FrameRenderer {
    /// `out_size` = (width, height) of the model input, or None to keep the sensor size.
    pub fn new(mode: FrameMode, representation: Representation, out_size: Option<(usize, usize)>) -> Self {
        Self {
            mode,
            representation,
            out_size,
            fit: Fit::Stretch,
            resizer: None,
            plane: Vec::new(),
            native: Vec::new(),
            squares: Vec::new(),
            sobel: Default::default(),
            zero_plane: Vec::new(),
            mark: Vec::new(),
            values: Vec::new(),
            magnitudes: Vec::new(),
            held: HeldScan::default(),
        }
    }

    /// How a sensor of another aspect ratio fills the output. With [`Fit::Object`],
    /// `frames_per_scan` says which windows make one scan.
    pub fn with_fit(mut self, fit: Fit, frames_per_scan: usize) -> Self {
        self.fit = fit;
        self.held.frames_per_scan = frames_per_scan as u64;
        self
    }

    /// The held scan's frames, all cut to its events' crop.
    fn release(&mut self, out: &mut Vec<EventFrame>) {
        let Some(first) = self.held.windows.first() else { return };
        let (sw, sh) = (first.width as usize, first.height as usize);
        let (ow, oh) = self.output_size(sw, sh);
        let crop = self.held.bounds.crop(ow, oh).unwrap_or_else(|| resize::centre_crop(sw, sh, ow, oh, Fit::Object));
        let mut windows = std::mem::take(&mut self.held.windows);
        for w in windows.drain(..) {
            // A sensor change inside a scan comes with a restart, which released the scan before.
            let crop = if (w.width as usize, w.height as usize) == (sw, sh) { crop } else { resize::centre_crop(w.width as usize, w.height as usize, ow, oh, Fit::Object) };
            out.push(self.render_crop(&w, crop));
        }
        // Back, empty, with its capacity.
        self.held.windows = windows;
        self.held.bounds.reset();
    }

    /// Output (width, height) for a sensor of the given size.
    pub fn output_size(&self, sensor_w: usize, sensor_h: usize) -> (usize, usize) {
        self.out_size.unwrap_or((sensor_w, sensor_h))
    }

    /// One window's frame, by the renderer's fit alone (`Fit::Object`: the centre crop; the stage
    /// holds a scan's windows to find their crop).
    pub fn render(&mut self, win: &EventWindow) -> EventFrame {
        let (sw, sh) = (win.width as usize, win.height as usize);
        let (ow, oh) = self.output_size(sw, sh);
        self.render_crop(win, resize::centre_crop(sw, sh, ow, oh, self.fit))
    }

    /// One window's frame showing `crop` of the sensor.
    pub fn render_crop(&mut self, win: &EventWindow, crop: CropBox) -> EventFrame {
        let (sw, sh) = (win.width as usize, win.height as usize);
        let (ow, oh) = self.output_size(sw, sh);
        let ch = self.mode.channels();
        let mut data = vec![0.0f32; ch * ow * oh];
        if self.resizer.as_ref().map(AreaResizer::sizes) != Some((sw, sh, ow, oh, crop)) {
            self.resizer = Some(AreaResizer::with_crop(sw, sh, ow, oh, crop));
        }
        match &win.state {
            WindowState::Empty => {}
            WindowState::Dense(state) => self.render_dense(state, sw, sh, ow * oh, &mut data),
            WindowState::Sparse(entries) => self.render_sparse(entries, sw, sh, ow * oh, &mut data),
        }
        EventFrame { index: win.index, start_ns: win.start_ns, end_ns: win.end_ns, events: win.events, channels: ch, height: oh, width: ow, data, restart: win.restart, stamp_ns: win.stamp_ns, crop }
    }

    fn render_dense(&mut self, state: &[u8], sw: usize, sh: usize, plane_out: usize, data: &mut [f32]) {
        self.plane.resize(sw * sh, 0);
        let resizer = self.resizer.as_ref().expect("set by render");
        for (c, out) in data.chunks_exact_mut(plane_out).enumerate() {
            self.mode.fill(c, state, &mut self.plane);
            match self.representation {
                // Magnitudes only where the resize reads, normalised as it reads them.
                Representation::Sobel => {
                    let (lo, hi) = sobel::squares(&self.plane, sw, sh, resizer.source_rect(), self.mode.sobel_ceiling(), &mut self.squares, &mut self.sobel);
                    match sobel::normaliser(lo, hi) {
                        Some(norm) => resizer.resize_table(&self.squares, &norm, out),
                        None => out.fill(0.0),
                    }
                }
                Representation::Plain => {
                    self.native.resize(sw * sh, 0.0);
                    for (n, &p) in self.native.iter_mut().zip(&self.plane) {
                        *n = f32::from(p);
                    }
                    resizer.resize(&self.native, out);
                }
            }
        }
    }

    fn render_sparse(&mut self, entries: &[u32], sw: usize, sh: usize, plane_out: usize, data: &mut [f32]) {
        if self.representation == Representation::Sobel {
            self.zero_plane.resize(sw * sh, 0);
            self.mark.resize(sw * sh, false);
        }
        let resizer = self.resizer.as_ref().expect("set by render");
        let mut one = [0i8];
        for (c, out) in data.chunks_exact_mut(plane_out).enumerate() {
            self.values.clear();
            for &e in entries {
                let (p, s) = WindowState::unpack(e);
                self.mode.fill(c, &[s], &mut one);
                if one[0] != 0 {
                    self.values.push((p, one[0]));
                }
            }
            self.magnitudes.clear();
            match self.representation {
                Representation::Sobel => sobel::sobel_sparse(&self.values, sw, sh, &mut self.zero_plane, &mut self.mark, &mut self.magnitudes),
                Representation::Plain => self.magnitudes.extend(self.values.iter().map(|&(p, v)| (p, f32::from(v)))),
            }
            if resizer.is_identity() {
                for &(p, v) in &self.magnitudes {
                    out[p as usize] = v;
                }
            } else {
                for &(p, v) in &self.magnitudes {
                    resizer.scatter(p as usize, v, out);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::EventSink;

    /// Window over a 3x2 sensor: (0,0) ON then OFF, (1,0) ON, (2,1) OFF, (0,1) OFF then ON.
    fn window() -> EventWindow {
        let mut acc = WindowAccumulator::new(3, 2, 1000);
        acc.time(0);
        acc.event(0, 0, true);
        acc.event(0, 0, false);
        acc.event(1, 0, true);
        acc.event(2, 1, false);
        acc.event(0, 1, false);
        acc.event(0, 1, true);
        acc.finish();
        acc.out.remove(0)
    }

    fn plain(mode: FrameMode) -> Vec<f32> {
        FrameRenderer::new(mode, Representation::Plain, None).render(&window()).data
    }

    #[test]
    fn every_mode_matches_hand_computed_frames() {
        assert_eq!(plain(FrameMode::Pos), vec![0., 1., 0., 1., 0., 0.]);
        assert_eq!(plain(FrameMode::Neg), vec![1., 0., 0., 0., 0., 1.]);
        assert_eq!(plain(FrameMode::Last), vec![-1., 1., 0., 1., 0., -1.]);
        assert_eq!(plain(FrameMode::Any), vec![1., 1., 0., 1., 0., 1.]);
        // Sep: ON plane then OFF plane.
        assert_eq!(plain(FrameMode::Sep), vec![1., 1., 0., 1., 0., 0., 1., 0., 0., 1., 0., 1.]);
    }

    #[test]
    fn sparse_and_dense_windows_render_the_same() {
        let (w, h) = (50u32, 30u32);
        let mut seed = 5u64;
        let mut acc = WindowAccumulator::new(w, h, 1000);
        acc.time(0);
        for _ in 0..60 {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            acc.event((seed >> 33) as u16 % 50, (seed >> 45) as u16 % 30, seed >> 20 & 1 == 1);
        }
        acc.finish();
        let sparse = acc.out.remove(0);
        assert!(matches!(sparse.state, WindowState::Sparse(_)));
        let dense = EventWindow { state: WindowState::Dense(sparse.state.to_dense(1500)), ..sparse.clone() };
        for mode in [FrameMode::Pos, FrameMode::Neg, FrameMode::Last, FrameMode::Any, FrameMode::Sep] {
            for repr in [Representation::Plain, Representation::Sobel] {
                // Crops inside the sensor (the frame's range then comes partly from outside them)
                // and past its edges.
                let crops = [None, Some(CropBox { x: 10, y: 4, width: 20, height: 20 }), Some(CropBox { x: -6, y: 20, width: 24, height: 24 }), Some(CropBox { x: 40, y: -3, width: 16, height: 16 })];
                for (size, crop) in [None, Some((16, 12)), Some((64, 64))].into_iter().flat_map(|s| crops.map(|c| (s, c))) {
                    let mut r = FrameRenderer::new(mode, repr, size);
                    let mut draw = |w: &EventWindow| match crop {
                        Some(c) => r.render_crop(w, c),
                        None => r.render(w),
                    };
                    let (a, b) = (draw(&sparse), draw(&dense));
                    assert_eq!((a.width, a.height, a.channels), (b.width, b.height, b.channels));
                    for (x, y) in a.data.iter().zip(&b.data) {
                        assert!((x - y).abs() < 1e-5, "{mode:?} {repr:?} {size:?} {crop:?}: {x} vs {y}");
                    }
                    assert!(crop.is_some() || a.data.iter().any(|&v| v != 0.0), "{mode:?} {repr:?} {size:?}");
                }
            }
        }
    }

    #[test]
    fn sobel_frames_are_normalised_and_empty_windows_are_zero() {
        let f = FrameRenderer::new(FrameMode::Any, Representation::Sobel, Some((2, 2))).render(&window());
        assert_eq!((f.width, f.height, f.data.len()), (2, 2, 4));
        assert!(f.data.iter().all(|v| (0.0..=1.0).contains(v)));
        assert!(f.data.iter().any(|&v| v > 0.0), "a window with events has an edge: {:?}", f.data);
        let empty = EventWindow { index: 3, start_ns: 0, end_ns: 1, width: 3, height: 2, events: 0, state: WindowState::Empty, restart: false, stamp_ns: 1 };
        let f = FrameRenderer::new(FrameMode::Sep, Representation::Sobel, Some((2, 2))).render(&empty);
        assert_eq!(f.data, vec![0.0; 8]);
    }
}
