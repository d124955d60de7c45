//! Object-centred input ([`super::Fit::Object`]): every frame of a scan is cut to where that scan's
//! events lie, so the network sees the object at one size and place whatever the camera's distance,
//! lens or aim. The bounds are robust to sensor noise, which is spread evenly over the sensor while
//! the object's events crowd where it is:
//! - each window counts only the pixels that fired beside another that fired in the same window
//!   (most lone noise drops out), into cells of a coarse grid over the sensor;
//! - over the whole scan, a cell belongs to the object when its count is well above the noise
//!   floor (a low quantile of all cells' counts);
//! - the 1st to 99th percentile of the object cells' columns and rows (by count), widened by a
//!   margin and made the output's shape, is the crop. It may reach past the sensor's edges (the
//!   frame sees nothing there): an object near an edge, or one that fills the frame, keeps its
//!   place and size in the input.

use crate::payload::CropBox;
use crate::payload::{EventWindow, WindowState};

/// Share of the robust extent added on each side.
pub const MARGIN: f64 = 0.12;
/// The tails left out on each side, per axis.
pub const TAIL: f64 = 0.01;
/// A scan with fewer supported pixels than this is framed whole (centre crop): too little to
/// locate an object.
pub const MIN_SUPPORT: u64 = 256;
/// The smallest crop side, pixels: a speck is not zoomed to fill the input.
pub const MIN_SIDE: u32 = 16;
/// The noise floor is this quantile of the cells' counts (the object covers fewer cells than
/// this share leaves), and a cell is the object's above [`FLOOR_TIMES`] the floor.
const FLOOR_QUANTILE: f64 = 0.1;
const FLOOR_TIMES: f64 = 4.0;
/// Cells per side of the sensor's shorter side (cells are square, at least 2 pixels).
const CELLS_SHORT_SIDE: usize = 64;

/// Robust bounds of one scan's events.
#[derive(Debug, Clone, Default)]
pub struct ObjectBounds {
    width: usize,
    height: usize,
    /// Cell side in pixels, and cells per row.
    cell: usize,
    cols: usize,
    /// Supported pixels per cell, summed over the scan's windows.
    counts: Vec<u64>,
    /// Scratch for sparse windows: the window's pixels, cleared after each.
    mark: Vec<bool>,
    touched: Vec<u32>,
}

impl ObjectBounds {
    /// Counts one window's supported pixels.
    pub fn add(&mut self, win: &EventWindow) {
        let (w, h) = (win.width as usize, win.height as usize);
        if (w, h) != (self.width, self.height) {
            let cell = (w.min(h) / CELLS_SHORT_SIDE).max(2);
            let (cols, rows) = (w.div_ceil(cell), h.div_ceil(cell));
            *self = Self { width: w, height: h, cell, cols, counts: vec![0; cols * rows], mark: vec![false; w * h], touched: Vec::new() };
        }
        match &win.state {
            WindowState::Empty => {}
            WindowState::Dense(state) => {
                for (i, s) in state.iter().enumerate() {
                    self.mark[i] = *s != 0;
                }
                for i in 0..w * h {
                    if self.mark[i] {
                        self.count(i);
                    }
                }
                self.mark.fill(false);
            }
            WindowState::Sparse(entries) => {
                self.touched.clear();
                self.touched.extend(entries.iter().map(|&e| WindowState::unpack(e).0));
                for &p in &self.touched {
                    self.mark[p as usize] = true;
                }
                for k in 0..self.touched.len() {
                    self.count(self.touched[k] as usize);
                }
                for &p in &self.touched {
                    self.mark[p as usize] = false;
                }
            }
        }
    }

    /// Counts pixel `i` (marked) when one of its 8 neighbours is marked too.
    fn count(&mut self, i: usize) {
        let (w, h) = (self.width, self.height);
        let (x, y) = (i % w, i / w);
        let supported = (y.saturating_sub(1)..(y + 2).min(h)).any(|ny| (x.saturating_sub(1)..(x + 2).min(w)).any(|nx| (nx, ny) != (x, y) && self.mark[ny * w + nx]));
        if supported {
            self.counts[(y / self.cell) * self.cols + x / self.cell] += 1;
        }
    }

    /// Supported pixels counted since the last reset.
    pub fn support(&self) -> u64 {
        self.counts.iter().sum()
    }

    /// Column and row histograms (in pixels) of the cells above the noise floor.
    fn object_histograms(&self) -> (Vec<u64>, Vec<u64>) {
        let mut sorted = self.counts.clone();
        sorted.sort_unstable();
        let floor = sorted[((sorted.len() - 1) as f64 * FLOOR_QUANTILE) as usize] as f64;
        let threshold = FLOOR_TIMES * floor + 2.0;
        let (mut cols, mut rows) = (vec![0u64; self.width], vec![0u64; self.height]);
        for (i, &n) in self.counts.iter().enumerate() {
            if (n as f64) <= threshold {
                continue;
            }
            // A cell's count goes to its middle column and row.
            let (cx, cy) = (i % self.cols, i / self.cols);
            cols[(cx * self.cell + self.cell / 2).min(self.width - 1)] += n;
            rows[(cy * self.cell + self.cell / 2).min(self.height - 1)] += n;
        }
        (cols, rows)
    }

    /// The crop for an output of `out_w` x `out_h`, or None when too little was seen (the caller
    /// falls back to the centre crop).
    pub fn crop(&self, out_w: usize, out_h: usize) -> Option<CropBox> {
        if self.support() < MIN_SUPPORT {
            return None;
        }
        let (cols, rows) = self.object_histograms();
        let total: u64 = cols.iter().sum();
        if total == 0 {
            return None;
        }
        // Cells reach half a cell either side of their middle.
        let half = self.cell as f64 / 2.0;
        let ((x0, x1), (y0, y1)) = (robust_span(&cols, total), robust_span(&rows, total));
        let (x0, x1, y0, y1) = ((x0 - half).max(0.0), (x1 + half - 1.0).min(self.width as f64), (y0 - half).max(0.0), (y1 + half - 1.0).min(self.height as f64));
        let aspect = out_w as f64 / out_h as f64;
        let (bw, bh) = ((x1 - x0) * (1.0 + 2.0 * MARGIN), (y1 - y0) * (1.0 + 2.0 * MARGIN));
        // The output's shape around the robust box.
        let cw = bw.max(bh * aspect).max(f64::from(MIN_SIDE));
        let ch = cw / aspect;
        let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        let (w, h) = (cw.round().max(1.0) as u32, ch.round().max(1.0) as u32);
        Some(CropBox { x: (cx - cw / 2.0).round() as i32, y: (cy - ch / 2.0).round() as i32, width: w, height: h })
    }

    /// Forgets the scan (keeps the buffers).
    pub fn reset(&mut self) {
        self.counts.fill(0);
    }
}

/// The span from the `TAIL` to the `1 - TAIL` quantile of a histogram, as pixel edges.
fn robust_span(hist: &[u64], total: u64) -> (f64, f64) {
    let (lo, hi) = (((total as f64) * TAIL) as u64, ((total as f64) * (1.0 - TAIL)).ceil() as u64);
    let (mut acc, mut first, mut last) = (0u64, None, 0usize);
    for (i, &n) in hist.iter().enumerate() {
        acc += n;
        if first.is_none() && acc > lo {
            first = Some(i);
        }
        if acc >= hi {
            last = i;
            break;
        }
    }
    (first.unwrap_or(0) as f64, last as f64 + 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::EventSink;
    use crate::frame::WindowAccumulator;

    /// A window with a filled w x h block at (x, y) on a 200x100 sensor, and `noise` lone pixels.
    fn block(x: u16, y: u16, w: u16, h: u16, noise: &[(u16, u16)]) -> EventWindow {
        let mut acc = WindowAccumulator::new(200, 100, 1000);
        acc.time(0);
        for yy in y..y + h {
            for xx in x..x + w {
                acc.event(xx, yy, true);
            }
        }
        for &(nx, ny) in noise {
            acc.event(nx, ny, false);
        }
        acc.finish();
        acc.out.remove(0)
    }

    #[test]
    fn the_crop_frames_the_block_and_ignores_lone_noise_pixels() {
        let mut b = ObjectBounds::default();
        let noise: Vec<(u16, u16)> = (0..40).map(|k| ((k * 37 % 200) as u16, if k % 2 == 0 { 1 } else { 98 })).filter(|&(x, _)| x % 2 == 0).collect();
        for _ in 0..5 {
            b.add(&block(120, 40, 30, 20, &noise));
        }
        let c = b.crop(64, 64).unwrap();
        // 30 wide (the larger side), plus the margin on each side, square, centred on the block.
        let side = (30.0 * (1.0 + 2.0 * MARGIN)).round() as u32;
        assert_eq!((c.width, c.height), (side, side));
        assert!((i64::from(c.x) + i64::from(side) / 2 - 135).abs() <= 1 && (i64::from(c.y) + i64::from(side) / 2 - 50).abs() <= 1, "{c:?}");
        // Dense and sparse windows count the same.
        let mut d = ObjectBounds::default();
        for _ in 0..5 {
            let w = block(120, 40, 30, 20, &noise);
            let dense = EventWindow { state: WindowState::Dense(w.state.to_dense(200 * 100)), ..w };
            d.add(&dense);
        }
        assert_eq!(d.crop(64, 64), Some(c));
    }

    #[test]
    fn a_crop_reaches_past_the_sensor_for_an_object_at_its_edge_and_too_little_support_gives_none() {
        let mut b = ObjectBounds::default();
        b.add(&block(0, 0, 90, 100, &[]));
        let c = b.crop(64, 64).unwrap();
        // 100 rows plus the margins, centred on the block: past the top, left and bottom edges.
        let side = (100.0 * (1.0 + 2.0 * MARGIN)).round() as i32;
        assert_eq!((c.x, c.y, c.width, c.height), (45 - side / 2, 50 - side / 2, side as u32, side as u32));
        let mut few = ObjectBounds::default();
        few.add(&block(10, 10, 4, 4, &[]));
        assert_eq!(few.crop(64, 64), None);
        few.reset();
        assert_eq!(few.support(), 0);
    }
}
