//! The Sobel Event Frame: 3x3 Sobel gradient magnitude with a replicated border, min-max
//! normalised to [0, 1] per frame (an all-equal frame, e.g. one without events, stays zero).
//!
//! Event frames hold small integers (0/1, or -1/0/+1 for Last), so the gradients are exact in i16
//! and the magnitude is a table lookup of gx^2 + gy^2.

/// Largest |gx| or |gy| for inputs in [-1, 1]: 4 * 2.
const MAX_G: i32 = 8;
const TABLE: usize = (2 * MAX_G * MAX_G + 1) as usize;

/// Normalisation table: value of each possible squared magnitude once the frame's range is known.
fn normaliser(lo: u8, hi: u8) -> [f32; TABLE] {
    let (mlo, mhi) = (f32::from(lo).sqrt(), f32::from(hi).sqrt());
    let scale = 1.0 / (mhi - mlo);
    std::array::from_fn(|v| ((v as f32).sqrt() - mlo) * scale)
}

/// Reusable buffers for [`sobel_normalised`].
#[derive(Debug, Default, Clone)]
pub struct SobelScratch {
    sq: Vec<u8>,
    smooth: Vec<i16>,
    diff: Vec<i16>,
}

/// Writes the normalised Sobel magnitude of `src` (`w` x `h`, values in -1..=1) into `dst`.
pub fn sobel_normalised(src: &[i8], w: usize, h: usize, dst: &mut [f32]) {
    sobel_normalised_with(src, w, h, dst, &mut SobelScratch::default());
}

/// [`sobel_normalised`] with caller-owned scratch buffers (no allocation per frame).
pub fn sobel_normalised_with(src: &[i8], w: usize, h: usize, dst: &mut [f32], scratch: &mut SobelScratch) {
    assert_eq!(src.len(), w * h);
    assert_eq!(dst.len(), w * h);
    let SobelScratch { sq, smooth, diff } = scratch;
    sq.resize(w * h, 0);
    smooth.resize(w, 0);
    diff.resize(w, 0);
    let (mut lo, mut hi) = (u8::MAX, 0u8);
    // Per row: vertical smooth (a + 2b + c) and difference (c - a) of the clamped rows above/below.
    for y in 0..h {
        let a = &src[y.saturating_sub(1) * w..][..w];
        let b = &src[y * w..][..w];
        let c = &src[(y + 1).min(h - 1) * w..][..w];
        for x in 0..w {
            smooth[x] = i16::from(a[x]) + 2 * i16::from(b[x]) + i16::from(c[x]);
            diff[x] = i16::from(c[x]) - i16::from(a[x]);
        }
        let row = &mut sq[y * w..][..w];
        for x in 0..w {
            let (l, r) = (x.saturating_sub(1), (x + 1).min(w - 1));
            let gx = i32::from(smooth[r] - smooth[l]);
            let gy = i32::from(diff[l] + 2 * diff[x] + diff[r]);
            let v = (gx * gx + gy * gy) as u8;
            row[x] = v;
            lo = lo.min(v);
            hi = hi.max(v);
        }
    }
    if hi == lo {
        dst.fill(0.0);
        return;
    }
    let norm = normaliser(lo, hi);
    for (d, &v) in dst.iter_mut().zip(sq.iter()) {
        *d = norm[v as usize];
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
    if hi == lo {
        return;
    }
    let norm = normaliser(lo, hi);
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
}
