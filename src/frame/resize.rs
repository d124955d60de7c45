//! Resizing by area averaging: each output pixel is the mean of the input area it covers,
//! partial pixels weighted by their overlap (OpenCV's INTER_AREA for downscaling). With
//! [`Fit::Crop`] the input is first cut to the output's aspect ratio about its centre, so a
//! 1280x720 sensor gives a square model input without squashing the object; with [`Fit::Object`]
//! it is cut to where each scan's events lie ([`super::object`]).

use crate::payload::CropBox;

/// How a sensor of one aspect ratio fills a model input of another.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Fit {
    /// The whole sensor, scaled per axis.
    #[default]
    Stretch,
    /// The largest centred part of the sensor with the output's aspect ratio; pixels outside it
    /// are not used.
    Crop,
    /// Per scan, the part of the sensor where that scan's events lie, with the output's aspect
    /// ratio ([`super::object::ObjectBounds`]); the centre crop when a scan shows too little.
    Object,
}

/// The whole input (`Stretch`), or the largest centred part with the output's aspect ratio: the
/// full extent of the axis that limits, the other centred.
pub fn centre_crop(src_w: usize, src_h: usize, dst_w: usize, dst_h: usize, fit: Fit) -> CropBox {
    let (cw, ch) = match fit {
        Fit::Stretch => (src_w, src_h),
        Fit::Crop | Fit::Object if src_w * dst_h > src_h * dst_w => ((src_h * dst_w).div_ceil(dst_h).min(src_w), src_h),
        Fit::Crop | Fit::Object => (src_w, (src_w * dst_h).div_ceil(dst_w).min(src_h)),
    };
    CropBox { x: ((src_w - cw) / 2) as i32, y: ((src_h - ch) / 2) as i32, width: cw as u32, height: ch as u32 }
}

/// For one axis: per output index, the first input index and the overlap weights from there.
#[derive(Debug, Clone)]
struct Axis {
    taps: Vec<(usize, Vec<f32>)>,
    /// The same weights by input index: (output index, weight).
    inverse: Vec<Vec<(u32, f32)>>,
}

impl Axis {
    /// Input indices `offset..offset + len` onto `dst` outputs; the indices outside `0..src` (a
    /// crop past the edge) are not read, as if they were zero.
    fn new(src: usize, offset: i64, len: usize, dst: usize) -> Self {
        let scale = len as f64 / dst as f64;
        let taps = (0..dst)
            .map(|o| {
                let (a, b) = (offset as f64 + o as f64 * scale, offset as f64 + (o + 1) as f64 * scale);
                let first = (a.floor() as i64).max(0);
                let last = (b.ceil() as i64).min(offset + len as i64).min(src as i64);
                let w: Vec<f32> = (first..last).map(|i| ((b.min(i as f64 + 1.0) - a.max(i as f64)) / scale) as f32).collect();
                (first.min(src as i64) as usize, w)
            })
            .collect::<Vec<(usize, Vec<f32>)>>();
        let mut inverse = vec![Vec::new(); src];
        for (o, (first, w)) in taps.iter().enumerate() {
            for (k, &wk) in w.iter().enumerate() {
                inverse[first + k].push((o as u32, wk));
            }
        }
        Self { taps, inverse }
    }

    /// The input indices some output reads.
    fn reads(&self) -> std::ops::Range<usize> {
        let start = self.taps.iter().filter(|t| !t.1.is_empty()).map(|t| t.0).min();
        let end = self.taps.iter().map(|t| t.0 + t.1.len()).max();
        match (start, end) {
            (Some(s), Some(e)) if s < e => s..e,
            _ => 0..0,
        }
    }
}

/// A precomputed area resize from one size to another.
#[derive(Debug, Clone)]
pub struct AreaResizer {
    src_w: usize,
    src_h: usize,
    dst_w: usize,
    dst_h: usize,
    crop: CropBox,
    x: Axis,
    y: Axis,
}

impl AreaResizer {
    /// The whole input onto the output (`Fit::Stretch`).
    pub fn new(src_w: usize, src_h: usize, dst_w: usize, dst_h: usize) -> Self {
        Self::with_fit(src_w, src_h, dst_w, dst_h, Fit::Stretch)
    }

    /// `Fit::Object` without a scan to locate the object in is the centre crop.
    pub fn with_fit(src_w: usize, src_h: usize, dst_w: usize, dst_h: usize, fit: Fit) -> Self {
        Self::with_crop(src_w, src_h, dst_w, dst_h, centre_crop(src_w, src_h, dst_w, dst_h, fit))
    }

    /// The part `crop` of the input onto the whole output; where it reaches past the input's
    /// edges, the output sees zeros.
    pub fn with_crop(src_w: usize, src_h: usize, dst_w: usize, dst_h: usize, crop: CropBox) -> Self {
        assert!(crop.width > 0 && crop.height > 0, "{crop:?} is empty");
        let (x, y) = (Axis::new(src_w, i64::from(crop.x), crop.width as usize, dst_w), Axis::new(src_h, i64::from(crop.y), crop.height as usize, dst_h));
        Self { src_w, src_h, dst_w, dst_h, crop, x, y }
    }

    /// (src_w, src_h, dst_w, dst_h, crop)
    pub fn sizes(&self) -> (usize, usize, usize, usize, CropBox) {
        (self.src_w, self.src_h, self.dst_w, self.dst_h, self.crop)
    }

    pub fn is_identity(&self) -> bool {
        (self.src_w, self.src_h) == (self.dst_w, self.dst_h) && self.crop == CropBox { x: 0, y: 0, width: self.src_w as u32, height: self.src_h as u32 }
    }

    /// Resizes one plane `src` (src_w x src_h) into `dst` (dst_w x dst_h).
    pub fn resize(&self, src: &[f32], dst: &mut [f32]) {
        assert_eq!(src.len(), self.src_w * self.src_h);
        assert_eq!(dst.len(), self.dst_w * self.dst_h);
        if self.is_identity() {
            dst.copy_from_slice(src);
            return;
        }
        self.resize_part(src, (0..self.src_w, 0..self.src_h), |v| v, dst);
    }
}

impl AreaResizer {
    /// The input columns and rows the output reads: the crop inside the input.
    pub fn source_rect(&self) -> (std::ops::Range<usize>, std::ops::Range<usize>) {
        (self.x.reads(), self.y.reads())
    }

    /// [`Self::resize`] of the image whose pixel is `table[v]` for each `v` of `src`, which holds
    /// only [`Self::source_rect`] (row-major, the rect's width a row): what a Sobel frame needs,
    /// its magnitudes stored as u8 and normalised by table, without an f32 copy of the sensor.
    pub fn resize_table(&self, src: &[u8], table: &[f32], dst: &mut [f32]) {
        let (xs, ys) = self.source_rect();
        assert_eq!(src.len(), xs.len() * ys.len());
        assert_eq!(dst.len(), self.dst_w * self.dst_h);
        if xs.is_empty() || ys.is_empty() {
            dst.fill(0.0);
            return;
        }
        self.resize_part(src, (xs, ys), |v| table[usize::from(v)], dst);
    }

    /// The resize of `src`, which holds the input's part `(xs, ys)` (row-major) holding every
    /// pixel the output reads, each pixel's value being `value(v)`: a horizontal pass into
    /// `ys.len()` x dst_w, then a vertical one.
    fn resize_part<T: Copy>(&self, src: &[T], (xs, ys): (std::ops::Range<usize>, std::ops::Range<usize>), value: impl Fn(T) -> f32, dst: &mut [f32]) {
        let mut tmp = vec![0.0f32; ys.len() * self.dst_w];
        for (srow, trow) in src.chunks_exact(xs.len()).zip(tmp.chunks_exact_mut(self.dst_w)) {
            for (t, (first, w)) in trow.iter_mut().zip(&self.x.taps) {
                *t = srow[first - xs.start..].iter().zip(w).map(|(&s, w)| value(s) * w).sum();
            }
        }
        for (drow, (first, w)) in dst.chunks_exact_mut(self.dst_w).zip(&self.y.taps) {
            drow.fill(0.0);
            for (k, wk) in w.iter().enumerate() {
                let trow = &tmp[(first + k - ys.start) * self.dst_w..][..self.dst_w];
                for (d, t) in drow.iter_mut().zip(trow) {
                    *d += wk * t;
                }
            }
        }
    }

    /// Adds one input pixel's contribution (`value` at row-major `index`) to the resized `dst`:
    /// resizing a sparse image costs O(its non-zero pixels).
    #[inline]
    pub fn scatter(&self, index: usize, value: f32, dst: &mut [f32]) {
        let (x, y) = (index % self.src_w, index / self.src_w);
        for &(oy, wy) in &self.y.inverse[y] {
            let row = &mut dst[oy as usize * self.dst_w..][..self.dst_w];
            for &(ox, wx) in &self.x.inverse[x] {
                row[ox as usize] += value * wy * wx;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scatter_of_every_pixel_equals_resize() {
        let src: Vec<f32> = (0..37 * 23).map(|i| ((i * 31) % 7) as f32).collect();
        for (dw, dh) in [(10, 10), (37, 23), (50, 40), (8, 5)] {
            let r = AreaResizer::new(37, 23, dw, dh);
            let mut a = vec![0.0; dw * dh];
            r.resize(&src, &mut a);
            let mut b = vec![0.0; dw * dh];
            for (i, &v) in src.iter().enumerate() {
                r.scatter(i, v, &mut b);
            }
            for (x, y) in a.iter().zip(&b) {
                assert!((x - y).abs() < 1e-4, "{dw}x{dh}: {x} vs {y}");
            }
        }
    }

    #[test]
    fn crop_keeps_the_centre_square_of_a_wide_sensor() {
        // 8x4 -> 2x2: columns 2..6 only, as 2x2 blocks.
        let src: Vec<f32> = (0..32).map(|v| v as f32).collect();
        let r = AreaResizer::with_fit(8, 4, 2, 2, Fit::Crop);
        let mut dst = vec![0.0; 4];
        r.resize(&src, &mut dst);
        let block = |x0: usize, y0: usize| [0, 1, 8, 9].iter().map(|&d| src[y0 * 8 + x0 + d]).sum::<f32>() / 4.0;
        assert_eq!(dst, vec![block(2, 0), block(4, 0), block(2, 2), block(4, 2)]);
        let mut b = vec![0.0; 4];
        for (i, &v) in src.iter().enumerate() {
            r.scatter(i, v, &mut b);
        }
        assert_eq!(b, dst, "pixels outside the crop scatter nowhere");
        // A tall sensor crops rows; a matching aspect ratio crops nothing.
        let tall = AreaResizer::with_fit(4, 8, 2, 2, Fit::Crop);
        let mut t = vec![0.0; 4];
        tall.resize(&(0..32).map(|v| v as f32).collect::<Vec<_>>(), &mut t);
        assert_eq!(t[0], [8.0, 9.0, 12.0, 13.0].iter().sum::<f32>() / 4.0);
        let mut a = vec![0.0; 4];
        let mut c = vec![0.0; 4];
        AreaResizer::new(4, 4, 2, 2).resize(&src[..16], &mut a);
        AreaResizer::with_fit(4, 4, 2, 2, Fit::Crop).resize(&src[..16], &mut c);
        assert_eq!(a, c);
    }

    #[test]
    fn integer_factor_is_block_mean() {
        let src: Vec<f32> = (0..16).map(|v| v as f32).collect();
        let mut dst = vec![0.0; 4];
        AreaResizer::new(4, 4, 2, 2).resize(&src, &mut dst);
        assert_eq!(dst, vec![2.5, 4.5, 10.5, 12.5]);
    }

    #[test]
    fn fractional_factor_weights_overlap_and_keeps_mean() {
        // 3 -> 2: out0 = (a + b/2) / 1.5, out1 = (b/2 + c) / 1.5
        let mut dst = vec![0.0; 2];
        AreaResizer::new(3, 1, 2, 1).resize(&[3.0, 6.0, 9.0], &mut dst);
        assert!((dst[0] - 4.0).abs() < 1e-6 && (dst[1] - 8.0).abs() < 1e-6, "{dst:?}");
        let src: Vec<f32> = (0..1280 * 720).map(|i| ((i * 7919) % 13) as f32).collect();
        let mut out = vec![0.0; 256 * 256];
        AreaResizer::new(1280, 720, 256, 256).resize(&src, &mut out);
        let mean = |v: &[f32]| v.iter().map(|&x| f64::from(x)).sum::<f64>() / v.len() as f64;
        assert!((mean(&src) - mean(&out)).abs() < 1e-3);
    }
}
