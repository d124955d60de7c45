//! The Sobel Event Frame: 3x3 Sobel gradient magnitude with a replicated border, min-max
//! normalised to [0, 1] per frame (an all-equal frame, e.g. one without events, stays zero).
//!
//! Event frames hold small integers (0/1, or -1/0/+1 for Last), so the gradients are exact in i16
//! and the magnitude is a table lookup of gx^2 + gy^2.

/// Largest |gx| or |gy| for inputs in [-1, 1]: 4 * 2.
const MAX_G: i32 = 8;
const TABLE: usize = (2 * MAX_G * MAX_G + 1) as usize;

/// Writes the normalised Sobel magnitude of `src` (`w` x `h`, values in -1..=1) into `dst`.
pub fn sobel_normalised(src: &[i8], w: usize, h: usize, dst: &mut [f32]) {
    assert_eq!(src.len(), w * h);
    assert_eq!(dst.len(), w * h);
    let sqrt: Vec<f32> = (0..TABLE).map(|v| (v as f32).sqrt()).collect();
    let mut sq = vec![0u8; w * h];
    let (mut lo, mut hi) = (u8::MAX, 0u8);
    // Per row: vertical smooth (a + 2b + c) and difference (c - a) of the clamped rows above/below.
    let mut smooth = vec![0i16; w];
    let mut diff = vec![0i16; w];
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
    let (mlo, mhi) = (sqrt[lo as usize], sqrt[hi as usize]);
    let scale = 1.0 / (mhi - mlo);
    let norm: Vec<f32> = sqrt.iter().map(|m| (m - mlo) * scale).collect();
    for (d, &v) in dst.iter_mut().zip(&sq) {
        *d = norm[v as usize];
    }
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
    fn uniform_frame_stays_zero() {
        let mut dst = vec![1.0; 12];
        sobel_normalised(&[1; 12], 4, 3, &mut dst);
        assert!(dst.iter().all(|&v| v == 0.0));
    }
}
