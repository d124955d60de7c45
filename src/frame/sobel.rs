//! The Sobel Event Frame: 3x3 Sobel gradient magnitude with a replicated border, min-max
//! normalised to [0, 1] per frame (an all-equal frame, e.g. one without events, stays zero).
//!
//! Event frames hold small integers (0/1, or -1/0/+1 for Last), so the gradients are exact in i16
//! and the magnitude is a table lookup of gx^2 + gy^2. The node only resizes the part of the frame
//! its crop shows, so [`squares`] computes magnitudes there and visits the rest of the frame only
//! for the normalisation's range, and only until that range is the widest the frame can have.

use std::ops::Range;

/// Largest |gx| or |gy| for inputs in [-1, 1]: 4 * 2.
const MAX_G: i32 = 8;
const TABLE: usize = (2 * MAX_G * MAX_G + 1) as usize;
/// The largest gx^2 + gy^2 of any 3x3 patch of 0s and 1s, and of -1s, 0s and 1s (the two
/// gradients cannot both reach their extremes: the corners are shared).
pub const CEILING_BINARY: u8 = 20;
pub const CEILING_SIGNED: u8 = 80;

/// Normalisation table: value of each possible squared magnitude once the frame's range is known;
/// None for a frame whose magnitudes are all equal (it stays zero).
pub fn normaliser(lo: u8, hi: u8) -> Option<[f32; TABLE]> {
    if hi == lo {
        return None;
    }
    let (mlo, mhi) = (f32::from(lo).sqrt(), f32::from(hi).sqrt());
    let scale = 1.0 / (mhi - mlo);
    Some(std::array::from_fn(|v| ((v as f32).sqrt() - mlo) * scale))
}

/// Reusable row buffers for [`squares`].
#[derive(Debug, Default, Clone)]
pub struct SobelScratch {
    smooth: Vec<i16>,
    diff: Vec<i16>,
    row: Vec<u8>,
}

/// Writes the squared Sobel magnitudes of the part `(xs, ys)` (columns, rows) of `src` (`w` x `h`, values in
/// -1..=1) into `dst` (row-major, `xs.len()` a row) and returns the (min, max) squared magnitude of
/// the whole frame. Pixels outside the part are visited only while the range may still widen:
/// once it is 0..`ceiling` (the most the frame's values allow, [`CEILING_BINARY`] or
/// [`CEILING_SIGNED`]) nothing can change it.
pub fn squares(src: &[i8], w: usize, h: usize, (xs, ys): (Range<usize>, Range<usize>), ceiling: u8, dst: &mut Vec<u8>, scratch: &mut SobelScratch) -> (u8, u8) {
    assert_eq!(src.len(), w * h);
    assert!(xs.end <= w && ys.end <= h);
    dst.resize(xs.len() * ys.len(), 0);
    let mut range = (u8::MAX, 0u8);
    let mut rows = |xs: Range<usize>, ys: Range<usize>, mut out: Option<&mut [u8]>, range: &mut (u8, u8)| {
        for (i, y) in ys.enumerate() {
            if out.is_none() && *range == (0, ceiling) {
                return;
            }
            let row = row_squares(src, w, h, y, xs.clone(), scratch);
            let (lo, hi) = row.iter().fold(*range, |(lo, hi), &v| (lo.min(v), hi.max(v)));
            *range = (lo, hi);
            if let Some(out) = out.as_deref_mut() {
                out[i * xs.len()..][..xs.len()].copy_from_slice(row);
            }
        }
    };
    rows(xs.clone(), ys.clone(), Some(dst), &mut range);
    // The rest of the frame, for the range only: the bands above and below, then beside.
    rows(0..w, 0..ys.start, None, &mut range);
    rows(0..w, ys.end..h, None, &mut range);
    rows(0..xs.start, ys.clone(), None, &mut range);
    rows(xs.end..w, ys, None, &mut range);
    if range.0 > range.1 { (0, 0) } else { range }
}

/// Squared magnitudes of row `y`, columns `xs`, in the scratch's row buffer.
fn row_squares<'a>(src: &[i8], w: usize, h: usize, y: usize, xs: Range<usize>, scratch: &'a mut SobelScratch) -> &'a [u8] {
    let SobelScratch { smooth, diff, row } = scratch;
    let n = xs.len();
    row.resize(n, 0);
    if n == 0 {
        return row;
    }
    // Columns xs.start - 1 ..= xs.end, the border replicated: vertical smooth (a + 2b + c) and
    // difference (c - a) of the clamped rows above and below.
    let (first, last) = (xs.start.saturating_sub(1), (xs.end + 1).min(w));
    let pad = usize::from(xs.start == 0);
    smooth.resize(n + 2, 0);
    diff.resize(n + 2, 0);
    let cols = first..last;
    let a = &src[y.saturating_sub(1) * w..][cols.clone()];
    let b = &src[y * w..][cols.clone()];
    let c = &src[(y + 1).min(h - 1) * w..][cols];
    let (s, d) = (&mut smooth[pad..][..a.len()], &mut diff[pad..][..a.len()]);
    for ((((s, d), &a), &b), &c) in s.iter_mut().zip(d.iter_mut()).zip(a).zip(b).zip(c) {
        *s = i16::from(a) + 2 * i16::from(b) + i16::from(c);
        *d = i16::from(c) - i16::from(a);
    }
    if pad == 1 {
        (smooth[0], diff[0]) = (smooth[1], diff[1]);
    }
    if xs.end == w {
        (smooth[n + 1], diff[n + 1]) = (smooth[n], diff[n]);
    }
    let (sl, sr) = (&smooth[..n], &smooth[2..n + 2]);
    let (dl, dm, dr) = (&diff[..n], &diff[1..n + 1], &diff[2..n + 2]);
    for (((((v, &sl), &sr), &dl), &dm), &dr) in row.iter_mut().zip(sl).zip(sr).zip(dl).zip(dm).zip(dr) {
        let (gx, gy) = (sr - sl, dl + 2 * dm + dr);
        *v = (gx * gx + gy * gy) as u8;
    }
    row
}

/// Writes the normalised Sobel magnitude of `src` (`w` x `h`, values in -1..=1) into `dst` (one
/// value per pixel).
pub fn sobel_normalised(src: &[i8], w: usize, h: usize, dst: &mut [f32]) {
    assert_eq!(dst.len(), w * h);
    let mut sq = Vec::new();
    let (lo, hi) = squares(src, w, h, (0..w, 0..h), CEILING_SIGNED, &mut sq, &mut SobelScratch::default());
    match normaliser(lo, hi) {
        Some(norm) => dst.iter_mut().zip(&sq).for_each(|(d, &v)| *d = norm[v as usize]),
        None => dst.fill(0.0),
    }
}

/// Sobel of a sparse frame: `pixels` are its non-zero pixels (row-major index, value). Pushes
/// `(index, normalised magnitude)` for every pixel whose magnitude is non-zero into `out`; all
/// other pixels are 0. Same result as [`sobel_normalised`], in O(pixels given).
/// `plane` and `mark` are scratch of w*h entries that must be all zero / false, and are left so.
pub fn sobel_sparse(pixels: &[(u32, i8)], w: usize, h: usize, plane: &mut [i8], mark: &mut [bool], out: &mut Vec<(u32, f32)>) {
    assert!(plane.len() == w * h && mark.len() == w * h);
    for &(p, v) in pixels {
        plane[p as usize] = v;
    }
    // A pixel's gradient reads only its (clamped) 3x3 neighbourhood, so only pixels next to a
    // non-zero one can have a non-zero gradient.
    let mut cand: Vec<(u32, u8)> = Vec::with_capacity(pixels.len() * 4);
    let at = |x: usize, y: usize| i32::from(plane[y * w + x]);
    for &(p, _) in pixels {
        let (px, py) = (p as usize % w, p as usize / w);
        for y in py.saturating_sub(1)..(py + 2).min(h) {
            for x in px.saturating_sub(1)..(px + 2).min(w) {
                let q = y * w + x;
                if mark[q] {
                    continue;
                }
                mark[q] = true;
                let (l, r) = (x.saturating_sub(1), (x + 1).min(w - 1));
                let (u, d) = (y.saturating_sub(1), (y + 1).min(h - 1));
                let gx = (at(r, u) + 2 * at(r, y) + at(r, d)) - (at(l, u) + 2 * at(l, y) + at(l, d));
                let gy = (at(l, d) + 2 * at(x, d) + at(r, d)) - (at(l, u) + 2 * at(x, u) + at(r, u));
                cand.push((q as u32, (gx * gx + gy * gy) as u8));
            }
        }
    }
    for &(p, _) in pixels {
        plane[p as usize] = 0;
    }
    for &(q, _) in &cand {
        mark[q as usize] = false;
    }
    let hi = cand.iter().map(|c| c.1).max().unwrap_or(0);
    // Pixels not among the candidates have magnitude 0.
    let lo = if cand.len() < w * h { 0 } else { cand.iter().map(|c| c.1).min().unwrap_or(0) };
    let Some(norm) = normaliser(lo, hi) else { return };
    out.extend(cand.iter().filter(|c| norm[c.1 as usize] != 0.0).map(|&(q, v)| (q, norm[v as usize])));
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Straightforward reference: explicit 3x3 kernels, clamped indices, f64.
    fn reference(src: &[i8], w: usize, h: usize) -> Vec<f32> {
        let kx = [[-1.0, 0.0, 1.0], [-2.0, 0.0, 2.0], [-1.0, 0.0, 1.0]];
        let ky = [[-1.0, -2.0, -1.0], [0.0, 0.0, 0.0], [1.0, 2.0, 1.0]];
        let at = |x: i64, y: i64| f64::from(src[(y.clamp(0, h as i64 - 1) as usize) * w + x.clamp(0, w as i64 - 1) as usize]);
        let mut m = vec![0.0f64; w * h];
        for y in 0..h as i64 {
            for x in 0..w as i64 {
                let (mut gx, mut gy) = (0.0, 0.0);
                for j in 0..3 {
                    for i in 0..3 {
                        let v = at(x + i as i64 - 1, y + j as i64 - 1);
                        gx += kx[j][i] * v;
                        gy += ky[j][i] * v;
                    }
                }
                m[y as usize * w + x as usize] = (gx * gx + gy * gy).sqrt();
            }
        }
        let lo = m.iter().cloned().fold(f64::INFINITY, f64::min);
        let hi = m.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        m.iter().map(|v| if hi > lo { ((v - lo) / (hi - lo)) as f32 } else { 0.0 }).collect()
    }

    #[test]
    fn hand_computed_single_pixel() {
        // A single 1 in the middle of 3x3: gx = [[-1,0,1],[-2,0,2],[-1,0,1]] mirrored around it.
        let src = [0, 0, 0, 0, 1, 0, 0, 0, 0];
        let mut dst = [0.0; 9];
        sobel_normalised(&src, 3, 3, &mut dst);
        // Corners: |g| = sqrt(1+1); edges: sqrt(4); centre: 0. Max 2 -> edges 1, corners 0.7071.
        let c = 2f32.sqrt() / 2.0;
        let want = [c, 1.0, c, 1.0, 0.0, 1.0, c, 1.0, c];
        for (a, b) in dst.iter().zip(want) {
            assert!((a - b).abs() < 1e-6, "{dst:?}");
        }
    }

    #[test]
    fn matches_reference_on_random_frames_and_borders() {
        let mut seed = 12345u64;
        for (w, h) in [(1, 1), (1, 5), (7, 1), (13, 9), (64, 48)] {
            for signed in [false, true] {
                let src: Vec<i8> = (0..w * h)
                    .map(|_| {
                        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                        let r = (seed >> 33) % 3;
                        if signed { r as i8 - 1 } else { (r == 0) as i8 }
                    })
                    .collect();
                let mut dst = vec![0.0; w * h];
                sobel_normalised(&src, w, h, &mut dst);
                let want = reference(&src, w, h);
                for (a, b) in dst.iter().zip(&want) {
                    assert!((a - b).abs() < 1e-6, "{w}x{h}");
                }
            }
        }
    }

    #[test]
    fn sparse_equals_dense() {
        let mut seed = 99u64;
        for (w, h, n) in [(1, 1, 1), (5, 1, 2), (1, 6, 3), (9, 7, 5), (9, 7, 63), (40, 30, 50)] {
            let mut src = vec![0i8; w * h];
            for _ in 0..n {
                seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                src[(seed >> 33) as usize % (w * h)] = if seed >> 20 & 1 == 1 { 1 } else { -1 };
            }
            let mut dense = vec![0.0; w * h];
            sobel_normalised(&src, w, h, &mut dense);
            let pixels: Vec<(u32, i8)> = src.iter().enumerate().filter(|p| *p.1 != 0).map(|(i, &v)| (i as u32, v)).collect();
            let (mut plane, mut mark, mut out) = (vec![0i8; w * h], vec![false; w * h], Vec::new());
            sobel_sparse(&pixels, w, h, &mut plane, &mut mark, &mut out);
            let mut sparse = vec![0.0; w * h];
            for (q, v) in out {
                sparse[q as usize] = v;
            }
            assert_eq!(sparse, dense, "{w}x{h} n={n}");
            assert!(plane.iter().all(|&v| v == 0) && mark.iter().all(|&m| !m));
        }
    }

    #[test]
    fn uniform_frame_stays_zero() {
        let mut dst = vec![1.0; 12];
        sobel_normalised(&[1; 12], 4, 3, &mut dst);
        assert!(dst.iter().all(|&v| v == 0.0));
    }

    #[test]
    fn the_ceilings_are_the_largest_squares_of_any_patch() {
        // The centre of a 3x3 frame sees exactly its patch; every patch of 0/1 and of -1/0/1.
        let mut scratch = SobelScratch::default();
        let mut sq = Vec::new();
        for (values, ceiling) in [(&[0i8, 1][..], CEILING_BINARY), (&[-1, 0, 1][..], CEILING_SIGNED)] {
            let n = values.len().pow(9);
            let best = (0..n)
                .map(|mut k| {
                    let patch: Vec<i8> = (0..9).map(|_| (values[k % values.len()], k /= values.len()).0).collect();
                    squares(&patch, 3, 3, (1..2, 1..2), CEILING_SIGNED, &mut sq, &mut scratch);
                    sq[0]
                })
                .max();
            assert_eq!(best, Some(ceiling));
        }
    }

    #[test]
    fn a_part_has_the_whole_frames_squares_there_and_its_range() {
        let mut seed = 7u64;
        let mut scratch = SobelScratch::default();
        for (w, h) in [(1, 1), (6, 1), (1, 7), (31, 17), (64, 48)] {
            for density in [1, 3, 40] {
                let src: Vec<i8> = (0..w * h)
                    .map(|_| {
                        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                        (seed >> 33).is_multiple_of(density) as i8
                    })
                    .collect();
                let mut whole = Vec::new();
                let range = squares(&src, w, h, (0..w, 0..h), CEILING_BINARY, &mut whole, &mut scratch);
                assert_eq!(range, (*whole.iter().min().unwrap(), *whole.iter().max().unwrap()));
                for (xs, ys) in [(0..w, 0..h), (w / 3..w, 0..h / 2), (0..w / 2 + 1, h / 4..h), (w / 2..w / 2, 0..h), (w / 2..w / 2 + 1, h / 2..h / 2 + 1)] {
                    let mut part = Vec::new();
                    assert_eq!(squares(&src, w, h, (xs.clone(), ys.clone()), CEILING_BINARY, &mut part, &mut scratch), range, "{w}x{h} {xs:?} {ys:?}");
                    let want: Vec<u8> = ys.clone().flat_map(|y| xs.clone().map(move |x| (x, y))).map(|(x, y)| whole[y * w + x]).collect();
                    assert_eq!(part, want, "{w}x{h} {xs:?} {ys:?}");
                }
            }
        }
    }
}
