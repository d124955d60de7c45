//! The inference convolution straight from a zero-padded copy of the input, eight output
//! columns in each AVX2 register and the weights broadcast: no im2col matrix.
//!
//! Why: this model's convolutions have few channels (1-96), so their im2col matrix is ci x the
//! kernel's taps times the output (56 MB for the decoder's 32^3 one), and writing it, then the gemm
//! packing it, cost more than the multiply-adds; here each output row reads its input rows from
//! L1. Each output is one FMA chain over (ci, kd, kh, kw) in the weight's order; the gemm blocks
//! that sum differently, so the two agree to rounding, not bit for bit (docs/benchmarks.md, "A
//! direct convolution").

use super::{Epilogue, Geometry, Shared};
use rayon::prelude::*;

/// `forward`'s result on CPUs with AVX2 and FMA but not AVX-512, for kernels larger than 1x1x1 and
/// rows of 8 outputs or more; `None` elsewhere, where the caller's im2col + gemm runs: a 1x1x1
/// kernel's im2col is a plain copy (none at all at stride 1), shorter rows would waste most of a
/// register, and where AVX-512 is there, gemm's 16-lane kernels (the only ones measured on such a
/// host, docs/benchmarks.md) stay.
pub(super) fn forward(x: &[f32], weight: &[f32], epilogue: Epilogue, g: &Geometry) -> Option<Vec<f32>> {
    #[cfg(target_arch = "x86_64")]
    if g.ow >= LANES && g.kd * g.kh * g.kw > 1 && avx2::usable() {
        return Some(avx2::forward(x, weight, epilogue, g));
    }
    let _ = (x, weight, epilogue, g);
    None
}

/// Output columns per register.
const LANES: usize = 8;
/// Output channels per register block: 6 channels x 2 registers of columns = 12 accumulators,
/// plus 2 input registers and the broadcast weight, within AVX2's 16.
const GROUP: usize = 6;

/// The input of one batch item with its padding made real (zeros), [ci][d + 2 pd][h + 2 ph][row].
/// A row holds the padded input row split by the column stride into phases (column c in phase
/// c % sw at c / sw), so that every tap reads consecutive columns; each phase is long enough for
/// whole register blocks.
struct Padded {
    data: Vec<f32>,
    /// Floats per phase, per row, per plane and per channel.
    phase: usize,
    row: usize,
    plane: usize,
    volume: usize,
}

impl Padded {
    fn new(x: &[f32], g: &Geometry, cols: usize) -> Self {
        let [pd, ph, pw] = g.pad;
        let sw = g.stride[2];
        let (dp, hp) = (g.d + 2 * pd, g.h + 2 * ph);
        // Output column j at tap kx reads phase kx % sw at j + kx / sw; the last block's last
        // column is cols - 1.
        let phase = (g.w + 2 * pw).div_ceil(sw).max(cols + (g.kw - 1) / sw);
        let row = sw * phase;
        let (plane, volume) = (hp * row, dp * hp * row);
        let len = g.ci * volume;
        let mut data = Vec::with_capacity(len);
        // Plane by plane on every worker, each zeroed and filled while it sits in L1: zeroing the
        // whole copy first was a pass over memory, on one thread.
        data.spare_capacity_mut()[..len].par_chunks_mut(plane).enumerate().for_each(|(k, dst)| {
            dst.fill(std::mem::MaybeUninit::new(0.0));
            // SAFETY: every entry of the plane was written just above.
            let dst = unsafe { &mut *(std::ptr::from_mut(dst) as *mut [f32]) };
            let (ci, d) = (k / dp, k % dp);
            let Some(d) = d.checked_sub(pd).filter(|&d| d < g.d) else { return };
            for h in 0..g.h {
                let src = &x[((ci * g.d + d) * g.h + h) * g.w..][..g.w];
                let dst = &mut dst[(h + ph) * row..][..row];
                if sw == 1 {
                    dst[pw..pw + g.w].copy_from_slice(src);
                } else {
                    // Phase q holds padded columns q, q + sw, ...: no division per column.
                    for q in 0..sw {
                        let first = (pw.saturating_sub(q)).div_ceil(sw);
                        for (j, pc) in (first..).map(|j| (j, j * sw + q)).take_while(|&(_, pc)| pc < pw + g.w) {
                            dst[q * phase + j] = src[pc - pw];
                        }
                    }
                }
            }
        });
        // SAFETY: the planes cover all `len` entries, and each was written.
        unsafe { data.set_len(len) };
        Self { data, phase, row, plane, volume }
    }

    /// Where tap kx of output column 0 lies in a row.
    fn column(&self, kx: usize, sw: usize) -> usize {
        (kx % sw) * self.phase + kx / sw
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::*;
    use std::arch::x86_64::*;

    pub(super) fn usable() -> bool {
        is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") && !is_x86_feature_detected!("avx512f")
    }

    pub(super) fn forward(x: &[f32], weight: &[f32], epilogue: Epilogue, g: &Geometry) -> Vec<f32> {
        // Two registers of columns where the row has 16 or more, else one.
        let vectors = if g.ow >= 2 * LANES { 2 } else { 1 };
        let block = vectors * LANES;
        let blocks = g.ow.div_ceil(block);
        let taps = g.k();
        // Channel groups of at most GROUP, balanced (8 channels are 4 + 4, not 6 + 2).
        let groups = g.co.div_ceil(GROUP);
        let bounds: Vec<usize> = (0..=groups).map(|i| i * g.co / groups).collect();
        // Per group, [ci][kd][kh][kw][its channels]: what one register block reads, contiguous.
        let mut w = Vec::with_capacity(taps * g.co);
        for pair in bounds.windows(2) {
            for t in 0..taps {
                w.extend((pair[0]..pair[1]).map(|co| weight[co * taps + t]));
            }
        }
        // Not zeroed: the tasks write every output once.
        let len = g.b * g.co * g.outputs();
        let mut y = Vec::<f32>::with_capacity(len);
        let out = Shared(y.as_mut_ptr());
        let rows_out = g.od * g.oh;
        for b in 0..g.b {
            let p = Padded::new(&x[b * g.input_len()..][..g.input_len()], g, blocks * block);
            let columns: Vec<usize> = (0..g.kw).map(|kx| p.column(kx, g.stride[2])).collect();
            // The start of every (ci, kd, kh) input row, from an output row's corner.
            let rows: Vec<usize> = (0..g.ci).flat_map(|ci| (0..g.kd).flat_map(move |kd| (0..g.kh).map(move |kh| (ci, kd, kh)))).map(|(ci, kd, kh)| ci * p.volume + kd * p.plane + kh * p.row).collect();
            let first = b * g.co * g.outputs();
            // Group-major, so that consecutive tasks share a group's weights in cache.
            (0..groups * rows_out).into_par_iter().with_min_len(4).for_each(|i| {
                let (grp, r) = (i / rows_out, i % rows_out);
                let (od, oh) = (r / g.oh, r % g.oh);
                let (c0, c1) = (bounds[grp], bounds[grp + 1]);
                let corner = od * g.stride[0] * p.plane + oh * g.stride[1] * p.row;
                for blk in 0..blocks {
                    let w0 = blk * block;
                    let task = Task { x: &p.data[corner + w0..], rows: &rows, columns: &columns, weight: &w[c0 * taps..], channels: c1 - c0 };
                    let mut acc = [[0.0f32; 2 * LANES]; GROUP];
                    // SAFETY: forward() runs this module only where AVX2 and FMA were detected;
                    // the padded rows hold every column a block reads (Padded::new).
                    unsafe {
                        match vectors {
                            2 => task.run::<2>(&mut acc),
                            _ => task.run::<1>(&mut acc),
                        }
                    }
                    let n = block.min(g.ow - w0);
                    for (c, acc) in acc.iter().enumerate().take(c1 - c0) {
                        let co = c0 + c;
                        // SAFETY: output row (od, oh) of channel co, columns w0..w0 + n: this
                        // task's own, written by the copy before the slice is made.
                        let dst = unsafe {
                            let at = out.at(first + (co * g.od + od) * g.plane() + oh * g.ow + w0);
                            std::ptr::copy_nonoverlapping(acc.as_ptr(), at, n);
                            std::slice::from_raw_parts_mut(at, n)
                        };
                        epilogue.apply(co, dst);
                    }
                }
            });
        }
        // SAFETY: the tasks wrote all `len` outputs: every (batch item, channel group, output
        // row, block of columns) once, and the blocks cover each row.
        unsafe { y.set_len(len) };
        y
    }

    /// One register block: up to [`GROUP`] channels x `V` registers of output columns.
    struct Task<'a> {
        /// The padded input from this block's first column, at the output row's corner.
        x: &'a [f32],
        rows: &'a [usize],
        /// Where each kw tap starts in a row ([`Padded::column`]).
        columns: &'a [usize],
        /// The repacked weight of this block's channel group: `channels` entries per tap.
        weight: &'a [f32],
        channels: usize,
    }

    impl Task<'_> {
        #[target_feature(enable = "avx2,fma")]
        unsafe fn run<const V: usize>(&self, out: &mut [[f32; 2 * LANES]; GROUP]) {
            match self.channels {
                1 => unsafe { self.sum::<1, V>(out) },
                2 => unsafe { self.sum::<2, V>(out) },
                3 => unsafe { self.sum::<3, V>(out) },
                4 => unsafe { self.sum::<4, V>(out) },
                5 => unsafe { self.sum::<5, V>(out) },
                6 => unsafe { self.sum::<GROUP, V>(out) },
                n => unreachable!("channel groups have 1 to {GROUP} channels, not {n}"),
            }
        }

        #[target_feature(enable = "avx2,fma")]
        unsafe fn sum<const C: usize, const V: usize>(&self, out: &mut [[f32; 2 * LANES]; GROUP]) {
            let mut acc = [[_mm256_setzero_ps(); V]; C];
            let (x, mut w) = (self.x.as_ptr(), self.weight.as_ptr());
            for &row in self.rows {
                for &col in self.columns {
                    // SAFETY: the padded row holds every column read (Padded::new); the weight
                    // holds ci * taps * co entries and the rows are visited in its order.
                    unsafe {
                        let mut xs = [_mm256_setzero_ps(); V];
                        for (v, xs) in xs.iter_mut().enumerate() {
                            *xs = _mm256_loadu_ps(x.add(row + col + v * LANES));
                        }
                        for (c, acc) in acc.iter_mut().enumerate() {
                            let wc = _mm256_broadcast_ss(&*w.add(c));
                            for (a, &xv) in acc.iter_mut().zip(&xs) {
                                *a = _mm256_fmadd_ps(xv, wc, *a);
                            }
                        }
                        w = w.add(C);
                    }
                }
            }
            for (o, acc) in out.iter_mut().zip(&acc) {
                for (v, &a) in acc.iter().enumerate() {
                    // SAFETY: `o` has 2 * LANES entries and v < V <= 2.
                    unsafe { _mm256_storeu_ps(o.as_mut_ptr().add(v * LANES), a) };
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::{Epilogue, Geometry, forward as im2col_forward};

    /// Values in [-1, 1) from a fixed seed (a 64-bit LCG), so a failure repeats.
    fn values(n: usize, seed: u64) -> Vec<f32> {
        let mut s = seed;
        (0..n)
            .map(|_| {
                s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                (s >> 40) as f32 / (1u64 << 23) as f32 - 1.0
            })
            .collect()
    }

    /// Input dims, output channels, kernel, stride, padding.
    type Case = ([usize; 5], usize, [usize; 3], [usize; 3], [usize; 3]);

    /// Against the im2col + gemm path, for row lengths with and without a partial last block,
    /// one and two registers of columns, channel counts that split into uneven groups, strides 1,
    /// 2 and 3 (the stem's [1, 2, 2] among them) and padding on some axes only.
    #[test]
    fn the_direct_convolution_matches_im2col_and_gemm() {
        let cases: [Case; 11] = [
            ([2, 3, 4, 5, 8], 8, [3, 3, 3], [1, 1, 1], [1, 1, 1]),
            ([1, 2, 3, 6, 11], 13, [3, 3, 3], [1, 1, 1], [1, 1, 1]),
            ([1, 4, 5, 4, 16], 12, [3, 3, 3], [1, 1, 1], [1, 1, 1]),
            ([1, 3, 3, 5, 23], 5, [3, 3, 3], [1, 1, 1], [0, 1, 1]),
            ([1, 1, 4, 9, 34], 12, [3, 5, 5], [1, 2, 2], [1, 2, 2]),
            ([2, 5, 6, 7, 33], 7, [3, 3, 3], [2, 2, 2], [1, 1, 1]),
            ([1, 2, 3, 4, 27], 3, [2, 3, 1], [1, 2, 3], [1, 0, 1]),
            // Groups of one and two channels; every phase of stride 3; stride 2 with whole blocks.
            ([1, 3, 3, 4, 9], 1, [3, 3, 3], [1, 1, 1], [1, 1, 1]),
            ([1, 2, 3, 4, 16], 2, [3, 3, 3], [1, 1, 1], [1, 1, 1]),
            ([1, 2, 3, 5, 30], 4, [1, 3, 5], [1, 1, 3], [0, 1, 2]),
            ([1, 2, 3, 6, 32], 6, [3, 3, 3], [1, 2, 2], [1, 1, 1]),
        ];
        for (i, (dims, co, [kd, kh, kw], stride, pad)) in cases.into_iter().enumerate() {
            let g = Geometry::new(dims, [co, dims[1], kd, kh, kw], stride, pad);
            assert!(g.ow >= super::LANES, "case {i}: rows of {} outputs take the im2col path", g.ow);
            let x = values(g.b * g.input_len(), 1 + i as u64);
            let weight = values(co * g.k(), 100 + i as u64);
            let shift = values(co, 200 + i as u64);
            let epilogue = Epilogue { shift: &shift, relu: i % 2 == 0 };
            let expected = im2col_forward(&x, &weight, Some(epilogue), &g);
            #[cfg(target_arch = "x86_64")]
            if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
                // The kernel itself, also where AVX-512 keeps `forward` on the gemm.
                let ours = super::avx2::forward(&x, &weight, epilogue, &g);
                assert_eq!(ours.len(), expected.len());
                let worst = ours.iter().zip(&expected).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
                assert!(worst < 1e-4, "case {i} {dims:?} co {co} k{:?} s{stride:?}: differs by {worst}", [kd, kh, kw]);
                assert!(i % 2 == 1 || ours.contains(&0.0), "case {i}: the ReLU must clamp some outputs");
                assert_eq!(super::forward(&x, &weight, epilogue, &g).is_some(), super::avx2::usable());
                continue;
            }
            assert!(super::forward(&x, &weight, epilogue, &g).is_none(), "no AVX2: the im2col path must run");
        }
    }
}
