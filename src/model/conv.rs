//! 3D convolution on burn-flex through evox's own kernels: the forward pass and both gradients, as a
//! burn backend extension with its own backward step.
//!
//! Why: burn-flex builds its im2col a few floats at a time, and computes a 3D convolution's weight
//! gradient as another convolution whose kernel is the whole output gradient (so its im2col copies
//! `batch` floats per step). In training those two took about a third of an epoch. Here each pass
//! is an im2col (or its adjoint, col2im) of contiguous rows in NCDHW layout plus one gemm per block
//! of output depth planes, the blocks spread over rayon's pool. Other backends, and convolutions
//! this does not cover (groups, dilation), keep burn's own convolution.
//!
//! At inference a convolution and the batch norm after it are one step, [`conv3d_bn`]: the norm's
//! scale folded into the weight, its shift (and the ReLU that follows) applied to each block of
//! outputs as it is computed, instead of passes of their own over the whole tensor. There, on AVX2
//! CPUs without AVX-512, `direct` computes most convolutions without an im2col matrix. The
//! decoder's x2 upsampling, its norm and ReLU are one step too, [`conv_transpose3d_bn_relu`].

use burn::backend::autodiff::Autodiff;
use burn::backend::autodiff::checkpoint::{base::Checkpointer, strategy::CheckpointStrategy};
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::ops::FloatTensorOps;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Dispatch, Flex, backend_extension};
use burn::module::Param;
use burn::nn::conv::{Conv3d, ConvTranspose3d};
use burn::nn::{BatchNorm, PaddingConfig3d};
use burn::tensor::{DType, Device, Tensor, TensorData, activation::relu};
use gemm::{Parallelism, gemm};
use rayon::prelude::*;
use std::ops::Range;

mod direct;

/// `conv.forward(x)`, on evox's kernels where they apply (burn-flex, f32, no groups or dilation).
pub fn conv3d(conv: &Conv3d, x: Tensor<5>) -> Tensor<5> {
    let Some(padding) = evox_padding(conv, &x) else {
        return conv.forward(x);
    };
    let y = Tensor::from_dispatch(<Dispatch as EvoxConv>::evox_conv3d(x.into_dispatch(), conv.weight.val().into_dispatch(), conv.stride, padding));
    match &conv.bias {
        Some(bias) => {
            let c = bias.dims()[0];
            y + bias.val().reshape([1, c, 1, 1, 1])
        }
        None => y,
    }
}

/// `bn.forward(conv.forward(x))`, then the ReLU where `relu_after`. At inference on evox's kernels in one
/// pass: the weight scaled by the norm's gamma / sqrt(var + eps), the shift and the ReLU applied
/// to each block of outputs as it is computed (`direct` where it applies, else im2col + gemm).
/// In training (the norm then uses the batch's statistics) and on other backends, the three steps
/// as written.
pub fn conv3d_bn(conv: &Conv3d, bn: &BatchNorm, x: Tensor<5>, relu_after: bool) -> Tensor<5> {
    let Some(padding) = evox_padding(conv, &x).filter(|_| !x.device().is_autodiff()) else {
        let y = bn.forward(conv3d(conv, x));
        return if relu_after { relu(y) } else { y };
    };
    let co = conv.weight.dims()[0];
    let (scale, shift) = folded(bn, conv.bias.as_ref());
    let weight = conv.weight.val() * scale.reshape([co, 1, 1, 1, 1]);
    Tensor::from_dispatch(<Dispatch as EvoxConvBn>::evox_conv3d_bn(x.into_dispatch(), weight.into_dispatch(), shift.into_dispatch(), relu_after, conv.stride, padding))
}

/// `relu(bn.forward(up.forward(x)))` for a transposed convolution whose kernel is its stride (the
/// decoder's x2 upsampling, where every output takes exactly one tap). At inference on burn-flex
/// one gemm per block of input planes, the norm's scale folded into the weight and its shift and
/// the ReLU applied as the products are scattered to the output: burn-flex's transposed
/// convolution and the two passes after it took about 1.7 ms a scan (docs/benchmarks.md).
/// Elsewhere, and in training, the three steps as written.
pub fn conv_transpose3d_bn_relu(up: &ConvTranspose3d, bn: &BatchNorm, x: Tensor<5>) -> Tensor<5> {
    if !evox_upsampling(up, &x) {
        return relu(bn.forward(up.forward(x)));
    }
    let co = up.weight.dims()[1];
    let (scale, shift) = folded(bn, up.bias.as_ref());
    let weight = up.weight.val() * scale.reshape([1, co, 1, 1, 1]);
    Tensor::from_dispatch(<Dispatch as EvoxConvTransposeBn>::evox_conv_transpose3d_bn_relu(x.into_dispatch(), weight.into_dispatch(), shift.into_dispatch()))
}

/// A batch norm at inference as `y * scale + shift` per channel, with the bias of the convolution
/// before it (if any) taken into the shift.
fn folded(bn: &BatchNorm, bias: Option<&Param<Tensor<1>>>) -> (Tensor<1>, Tensor<1>) {
    let scale = bn.gamma.val() / (bn.running_var.value() + bn.epsilon).sqrt();
    let mut shift = bn.beta.val() - bn.running_mean.value() * scale.clone();
    if let Some(bias) = bias {
        shift = shift + bias.val() * scale.clone();
    }
    (scale, shift)
}

/// Whether [`conv_transpose3d_bn_relu`] runs `up` on `x` in one step: burn-flex off autodiff, f32,
/// kernel = stride, no padding, dilation or groups.
fn evox_upsampling(up: &ConvTranspose3d, x: &Tensor<5>) -> bool {
    let on_flex = x.device().without_autodiff() == Device::flex() && !x.device().is_autodiff();
    let plain = up.kernel_size == up.stride && up.padding == [0; 3] && up.padding_out == [0; 3] && up.dilation == [1; 3] && up.groups == 1;
    on_flex && plain && x.dtype() == DType::F32
}

/// The padding to run `conv` on `x` with evox's kernels, or `None` where burn's own must run.
fn evox_padding(conv: &Conv3d, x: &Tensor<5>) -> Option<[usize; 3]> {
    let padding = match conv.padding {
        PaddingConfig3d::Explicit(d, h, w) => [d, h, w],
        PaddingConfig3d::Valid => [0; 3],
        PaddingConfig3d::Same => return None,
    };
    let on_flex = x.device().without_autodiff() == Device::flex();
    (on_flex && conv.groups == 1 && conv.dilation == [1; 3] && x.dtype() == DType::F32).then_some(padding)
}

/// The extension: a 3D convolution (no bias, groups 1, dilation 1) with explicit symmetric padding.
#[backend_extension(Flex, Autodiff)]
pub trait EvoxConv: burn::backend::Backend {
    fn evox_conv3d(x: FloatTensor<Self>, weight: FloatTensor<Self>, stride: [usize; 3], padding: [usize; 3]) -> FloatTensor<Self>;
}

impl EvoxConv for Flex {
    fn evox_conv3d(x: FloatTensor<Self>, weight: FloatTensor<Self>, stride: [usize; 3], padding: [usize; 3]) -> FloatTensor<Self> {
        let (x, weight, g) = Geometry::of(x, weight, stride, padding);
        flex_tensor(forward(x.storage(), weight.storage(), None, &g), g.output_dims())
    }
}

/// The inference-only extension: [`EvoxConv`]'s convolution plus a per-channel shift and an
/// optional ReLU on its output. No gradient: [`conv3d_bn`] calls it off autodiff devices only.
#[backend_extension(Flex)]
pub trait EvoxConvBn: burn::backend::Backend {
    fn evox_conv3d_bn(x: FloatTensor<Self>, weight: FloatTensor<Self>, shift: FloatTensor<Self>, relu: bool, stride: [usize; 3], padding: [usize; 3]) -> FloatTensor<Self>;
}

impl EvoxConvBn for Flex {
    fn evox_conv3d_bn(x: FloatTensor<Self>, weight: FloatTensor<Self>, shift: FloatTensor<Self>, relu: bool, stride: [usize; 3], padding: [usize; 3]) -> FloatTensor<Self> {
        let (x, weight, g) = Geometry::of(x, weight, stride, padding);
        let shift = shift.to_contiguous();
        let epilogue = Epilogue { shift: shift.storage(), relu };
        let y = direct::forward(x.storage(), weight.storage(), epilogue, &g).unwrap_or_else(|| forward(x.storage(), weight.storage(), Some(epilogue), &g));
        flex_tensor(y, g.output_dims())
    }
}

/// The inference-only extension behind [`conv_transpose3d_bn_relu`]: weight [ci, co, kd, kh, kw]
/// with the norm's scale folded in, stride = kernel, no padding; then `+ shift[co]` and the ReLU.
#[backend_extension(Flex)]
pub trait EvoxConvTransposeBn: burn::backend::Backend {
    fn evox_conv_transpose3d_bn_relu(x: FloatTensor<Self>, weight: FloatTensor<Self>, shift: FloatTensor<Self>) -> FloatTensor<Self>;
}

impl EvoxConvTransposeBn for Flex {
    fn evox_conv_transpose3d_bn_relu(x: FloatTensor<Self>, weight: FloatTensor<Self>, shift: FloatTensor<Self>) -> FloatTensor<Self> {
        let (x, weight, shift) = (x.to_contiguous(), weight.to_contiguous(), shift.to_contiguous());
        let [b, ci, d, h, w] = x.layout().shape().dims();
        let [wci, co, kd, kh, kw] = weight.layout().shape().dims();
        assert_eq!(ci, wci, "evox_conv_transpose3d: input has {ci} channels, the weight expects {wci}");
        let dims = [b, co, d * kd, h * kh, w * kw];
        flex_tensor(upsample(x.storage(), weight.storage(), shift.storage(), [b, ci, d, h, w], [co, kd, kh, kw]), dims)
    }
}

/// y[b, co, d*kd + i, h*kh + j, w*kw + l] = relu(sum over ci of x[b, ci, d, h, w] * weight[ci, co,
/// i, j, l] + shift[co]): per block of input depth planes, one gemm [co*kd*kh*kw x ci] x [ci x
/// planes], its products then scattered to their output positions.
fn upsample(x: &[f32], weight: &[f32], shift: &[f32], [b, ci, d, h, w]: [usize; 5], [co, kd, kh, kw]: [usize; 4]) -> Vec<f32> {
    let (rows, plane) = (co * kd * kh * kw, h * w);
    let (od, oh, ow) = (d * kd, h * kh, w * kw);
    let mut y = vec![0.0f32; b * co * od * oh * ow];
    let out = Shared(y.as_mut_ptr());
    // About BLOCK_FLOATS of products per task, whole input planes.
    let planes = (BLOCK_FLOATS / (rows * plane).max(1)).max(1);
    let tasks: Vec<(usize, usize)> = (0..b).flat_map(|bi| (0..d).step_by(planes).map(move |d0| (bi, d0))).collect();
    tasks.into_par_iter().for_each_init(Vec::new, |z: &mut Vec<f32>, (bi, d0)| {
        let nd = planes.min(d - d0);
        let n = nd * plane;
        z.resize(rows * n, 0.0);
        let rhs = x[(bi * ci * d + d0) * plane..].as_ptr();
        // SAFETY: z holds `rows` rows of n; the weight read as [rows x ci] (column stride rows);
        // x[bi] from plane d0 as [ci x n] (row stride d * plane), n within each channel's planes.
        unsafe { matmul(rows, n, ci, z.as_mut_ptr(), n, false, weight.as_ptr(), [1, rows], rhs, [d * plane, 1]) };
        for c in 0..co {
            for (t, products) in z[c * kd * kh * kw * n..][..kd * kh * kw * n].chunks_exact(n).enumerate() {
                let (i, j, l) = (t / (kh * kw), t / kw % kh, t % kw);
                for (s, row) in products.chunks_exact(w).enumerate() {
                    let (dd, hh) = (d0 + s / h, s % h);
                    let first = (((bi * co + c) * od + dd * kd + i) * oh + hh * kh + j) * ow + l;
                    for (ww, &v) in row.iter().enumerate() {
                        // SAFETY: output planes of input planes d0..d0 + nd: this task's own.
                        unsafe { *out.at(first + ww * kw) = (v + shift[c]).max(0.0) };
                    }
                }
            }
        }
    });
    y
}

/// What [`forward`] (after each block's gemm) and `direct` apply to the outputs: `y + shift[co]`,
/// then the ReLU where `relu`.
#[derive(Clone, Copy)]
struct Epilogue<'a> {
    shift: &'a [f32],
    relu: bool,
}

impl Epilogue<'_> {
    /// Applies the epilogue to outputs of channel `c`.
    fn apply(&self, c: usize, outputs: &mut [f32]) {
        let shift = self.shift[c];
        if self.relu {
            outputs.iter_mut().for_each(|v| *v = (*v + shift).max(0.0));
        } else {
            outputs.iter_mut().for_each(|v| *v += shift);
        }
    }
}

impl<C: CheckpointStrategy> EvoxConv for Autodiff<Flex, C> {
    fn evox_conv3d(x: FloatTensor<Self>, weight: FloatTensor<Self>, stride: [usize; 3], padding: [usize; 3]) -> FloatTensor<Self> {
        #[derive(Debug)]
        struct ConvBackward;

        impl Backward<Flex, 2> for ConvBackward {
            type State = (FloatTensor<Flex>, FloatTensor<Flex>, [usize; 3], [usize; 3]);

            fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
                let [node_x, node_w] = ops.parents;
                let dy = grads.consume::<Flex>(&ops.node).to_contiguous();
                let (x, weight, stride, padding) = ops.state;
                let (x, weight, g) = Geometry::of(x, weight, stride, padding);
                if let Some(node) = node_x {
                    grads.register::<Flex>(node.id, flex_tensor(grad_x(weight.storage(), dy.storage(), &g), [g.b, g.ci, g.d, g.h, g.w]));
                }
                if let Some(node) = node_w {
                    grads.register::<Flex>(node.id, flex_tensor(grad_w(x.storage(), dy.storage(), &g), [g.co, g.ci, g.kd, g.kh, g.kw]));
                }
            }
        }

        match ConvBackward.prepare::<C>([x.node(), weight.node()]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => {
                let y = Flex::evox_conv3d(x.primitive().clone(), weight.primitive().clone(), stride, padding);
                prep.finish((x.into_primitive(), weight.into_primitive(), stride, padding), y)
            }
            OpsKind::UnTracked(prep) => prep.finish(Flex::evox_conv3d(x.into_primitive(), weight.into_primitive(), stride, padding)),
        }
    }
}

fn flex_tensor(data: Vec<f32>, dims: [usize; 5]) -> FloatTensor<Flex> {
    Flex::float_from_data(TensorData::new(data, dims), &Default::default())
}

/// Input, kernel and output sizes of one convolution; rows of the im2col matrix are
/// (input channel, kd, kh, kw), the weight's own order, so the weight is the gemm's left side as is.
#[derive(Debug, Clone, Copy)]
struct Geometry {
    b: usize,
    ci: usize,
    d: usize,
    h: usize,
    w: usize,
    co: usize,
    kd: usize,
    kh: usize,
    kw: usize,
    stride: [usize; 3],
    pad: [usize; 3],
    od: usize,
    oh: usize,
    ow: usize,
}

/// Output depth planes per im2col block: about 512 KB of f32 (at least one plane), half a core's
/// L2 here; 2 MB blocks were 3-5% slower a scan (docs/benchmarks.md).
const BLOCK_FLOATS: usize = 1 << 17;

impl Geometry {
    fn new([b, ci, d, h, w]: [usize; 5], [co, wci, kd, kh, kw]: [usize; 5], stride: [usize; 3], pad: [usize; 3]) -> Self {
        assert_eq!(ci, wci, "evox_conv3d: input has {ci} channels, the weight expects {wci}");
        let out = |n: usize, k: usize, s: usize, p: usize| {
            assert!(n + 2 * p >= k, "evox_conv3d: kernel {k} larger than padded input {}", n + 2 * p);
            (n + 2 * p - k) / s + 1
        };
        let (od, oh, ow) = (out(d, kd, stride[0], pad[0]), out(h, kh, stride[1], pad[1]), out(w, kw, stride[2], pad[2]));
        Self { b, ci, d, h, w, co, kd, kh, kw, stride, pad, od, oh, ow }
    }

    /// The geometry of `x` convolved with `weight`, and both made contiguous for their raw storage.
    fn of(x: FloatTensor<Flex>, weight: FloatTensor<Flex>, stride: [usize; 3], pad: [usize; 3]) -> (FloatTensor<Flex>, FloatTensor<Flex>, Self) {
        let (x, weight) = (x.to_contiguous(), weight.to_contiguous());
        let g = Self::new(x.layout().shape().dims(), weight.layout().shape().dims(), stride, pad);
        (x, weight, g)
    }

    fn output_dims(&self) -> [usize; 5] {
        [self.b, self.co, self.od, self.oh, self.ow]
    }

    /// Rows of the im2col matrix (the gemm's inner dimension).
    fn k(&self) -> usize {
        self.ci * self.kd * self.kh * self.kw
    }

    fn plane(&self) -> usize {
        self.oh * self.ow
    }

    fn outputs(&self) -> usize {
        self.od * self.plane()
    }

    fn input_len(&self) -> usize {
        self.ci * self.d * self.h * self.w
    }

    /// A 1x1x1 kernel, stride 1, no padding: the input already is its im2col matrix.
    fn pointwise(&self) -> bool {
        self.kd * self.kh * self.kw == 1 && self.stride == [1; 3] && self.pad == [0; 3]
    }

    fn blocks(&self) -> impl Iterator<Item = Range<usize>> + '_ {
        let planes = (BLOCK_FLOATS / (self.k() * self.plane()).max(1)).max(1);
        (0..self.od).step_by(planes).map(move |s| s..(s + planes).min(self.od))
    }

    /// Every (batch item, block of depth planes).
    fn tasks(&self) -> Vec<(usize, Range<usize>)> {
        (0..self.b).flat_map(|b| self.blocks().map(move |r| (b, r))).collect()
    }

    /// Calls `f(col, x, n, step)` for every run the im2col matrix of output planes `ods` takes from
    /// the input: `n` entries at `col` in the matrix (row length `ods.len() * plane`) come from
    /// `x, x + step, ...` in one batch item's input. Entries no run covers are padding (zero).
    fn runs(&self, ods: Range<usize>, mut f: impl FnMut(usize, usize, usize, usize)) {
        let [sd, sh, sw] = self.stride;
        let [pd, ph, pw] = self.pad;
        let n = ods.len() * self.plane();
        for ci in 0..self.ci {
            for kd in 0..self.kd {
                for kh in 0..self.kh {
                    for kw in 0..self.kw {
                        let row = (((ci * self.kd + kd) * self.kh + kh) * self.kw + kw) * n;
                        let (lo, hi) = valid(self.ow, sw, kw, pw, self.w);
                        if lo == hi {
                            continue;
                        }
                        for (j, od) in ods.clone().enumerate() {
                            let Some(id) = (od * sd + kd).checked_sub(pd).filter(|&i| i < self.d) else { continue };
                            for oh in 0..self.oh {
                                let Some(ih) = (oh * sh + kh).checked_sub(ph).filter(|&i| i < self.h) else { continue };
                                let col = row + (j * self.oh + oh) * self.ow + lo;
                                let x = ((ci * self.d + id) * self.h + ih) * self.w + lo * sw + kw - pw;
                                f(col, x, hi - lo, sw);
                            }
                        }
                    }
                }
            }
        }
    }

    /// The im2col matrix [k, n] of output planes `ods` of one batch item `x`.
    fn im2col(&self, x: &[f32], ods: Range<usize>, col: &mut Vec<f32>) {
        col.clear();
        col.resize(self.k() * ods.len() * self.plane(), 0.0);
        self.runs(ods, |c, i, n, step| {
            if step == 1 {
                col[c..c + n].copy_from_slice(&x[i..i + n]);
            } else {
                col[c..c + n].iter_mut().zip(x[i..].iter().step_by(step)).for_each(|(d, s)| *d = *s);
            }
        });
    }

    /// The im2col matrix of planes `ods` of batch item `b` of `x`, as its first entry and row
    /// stride: a pointwise kernel reads the input itself, any other fills `col`.
    fn columns(&self, x: &[f32], b: usize, ods: Range<usize>, col: &mut Vec<f32>) -> (*const f32, usize) {
        let xb = &x[b * self.input_len()..][..self.input_len()];
        if self.pointwise() {
            (xb[ods.start * self.plane()..].as_ptr(), self.outputs())
        } else {
            let n = ods.len() * self.plane();
            self.im2col(xb, ods, col);
            (col.as_ptr(), n)
        }
    }

    /// The adjoint of `im2col`: adds the matrix `col` of planes `ods` into one batch item's `dx`.
    fn col2im(&self, col: &[f32], ods: Range<usize>, dx: &mut [f32]) {
        self.runs(ods, |c, i, n, step| {
            if step == 1 {
                dx[i..i + n].iter_mut().zip(&col[c..c + n]).for_each(|(d, s)| *d += *s);
            } else {
                dx[i..].iter_mut().step_by(step).zip(&col[c..c + n]).for_each(|(d, s)| *d += *s);
            }
        });
    }
}

/// Output positions `lo..hi` along one axis whose input index `o * stride + k - pad` lies in `0..size`.
fn valid(out: usize, stride: usize, k: usize, pad: usize, size: usize) -> (usize, usize) {
    let lo = pad.saturating_sub(k).div_ceil(stride);
    let hi = (size + pad).saturating_sub(k).div_ceil(stride).min(out);
    (lo.min(hi), hi)
}

/// A raw pointer that rayon tasks may share: every task writes its own disjoint part.
#[derive(Clone, Copy)]
struct Shared(*mut f32);
unsafe impl Send for Shared {}
unsafe impl Sync for Shared {}

impl Shared {
    /// Through a method, so that closures capture the whole `Shared` (Send), not its field.
    fn at(self, offset: usize) -> *mut f32 {
        // SAFETY: callers stay inside the vector the pointer came from.
        unsafe { self.0.add(offset) }
    }
}

/// `dst[m x n] (row stride dst_rs) = lhs[m x k] * rhs[k x n]`, strides in elements, one thread.
/// With `accumulate`, adds to `dst` instead.
#[allow(clippy::too_many_arguments)]
unsafe fn matmul(m: usize, n: usize, k: usize, dst: *mut f32, dst_rs: usize, accumulate: bool, lhs: *const f32, [lhs_rs, lhs_cs]: [usize; 2], rhs: *const f32, [rhs_rs, rhs_cs]: [usize; 2]) {
    // SAFETY: the caller's pointers cover the strided ranges described.
    unsafe {
        gemm(
            m,
            n,
            k,
            dst,
            1,
            dst_rs as isize,
            accumulate,
            lhs,
            lhs_cs as isize,
            lhs_rs as isize,
            rhs,
            rhs_cs as isize,
            rhs_rs as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            Parallelism::None,
        )
    }
}

/// y[b, co, s] = sum over k of weight[co, k] * im2col(x[b])[k, s], then the epilogue if any.
fn forward(x: &[f32], weight: &[f32], epilogue: Option<Epilogue>, g: &Geometry) -> Vec<f32> {
    let (k, s, plane) = (g.k(), g.outputs(), g.plane());
    let mut y = vec![0.0f32; g.b * g.co * s];
    let out = Shared(y.as_mut_ptr());
    g.tasks().into_par_iter().for_each_init(Vec::new, |col, (b, ods)| {
        let n = ods.len() * plane;
        let (rhs, rhs_rs) = g.columns(x, b, ods.clone(), col);
        let first = b * g.co * s + ods.start * plane;
        // SAFETY: task (b, ods) writes columns ods of batch item b only; `rhs` holds k rows of n.
        unsafe { matmul(g.co, n, k, out.at(first), s, false, weight.as_ptr(), [k, 1], rhs, [rhs_rs, 1]) };
        if let Some(epilogue) = epilogue {
            for c in 0..g.co {
                // SAFETY: the same columns of output channel c, which this task has just written.
                epilogue.apply(c, unsafe { std::slice::from_raw_parts_mut(out.at(first + c * s), n) });
            }
        }
    });
    y
}

/// dx[b] = col2im(weight^T * dy[b]).
fn grad_x(weight: &[f32], dy: &[f32], g: &Geometry) -> Vec<f32> {
    let (k, s, plane) = (g.k(), g.outputs(), g.plane());
    let mut dx = vec![0.0f32; g.b * g.input_len()];
    dx.par_chunks_mut(g.input_len()).enumerate().for_each(|(b, dxb)| {
        let mut col = Vec::new();
        for ods in g.blocks() {
            let n = ods.len() * plane;
            let dyb = dy[b * g.co * s + ods.start * plane..].as_ptr();
            if g.pointwise() {
                // SAFETY: planes ods of dxb, k = ci rows of stride s.
                unsafe { matmul(k, n, g.co, dxb[ods.start * plane..].as_mut_ptr(), s, false, weight.as_ptr(), [1, k], dyb, [s, 1]) };
            } else {
                // Every entry is written by the product (no accumulation), so stale values are fine.
                col.resize(k * n, 0.0);
                // SAFETY: col holds k rows of n; weight^T is weight read with swapped strides.
                unsafe { matmul(k, n, g.co, col.as_mut_ptr(), n, false, weight.as_ptr(), [1, k], dyb, [s, 1]) };
                g.col2im(&col, ods, dxb);
            }
        }
    });
    dx
}

/// dweight = sum over b of dy[b] * im2col(x[b])^T.
fn grad_w(x: &[f32], dy: &[f32], g: &Geometry) -> Vec<f32> {
    let (k, s, plane) = (g.k(), g.outputs(), g.plane());
    g.tasks()
        .into_par_iter()
        .map_init(Vec::new, |col, (b, ods)| {
            let n = ods.len() * plane;
            let (rhs, rhs_cs) = g.columns(x, b, ods.clone(), col);
            let mut dw = vec![0.0f32; g.co * k];
            // SAFETY: dy[b] columns ods (co rows of stride s) times the transposed [k x n] matrix.
            unsafe { matmul(g.co, k, n, dw.as_mut_ptr(), k, false, dy[b * g.co * s + ods.start * plane..].as_ptr(), [s, 1], rhs, [1, rhs_cs]) };
            dw
        })
        .reduce(
            || vec![0.0f32; g.co * k],
            |mut a, b| {
                a.iter_mut().zip(&b).for_each(|(a, b)| *a += b);
                a
            },
        )
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::conv::Conv3dConfig;
    use burn::tensor::Distribution;

    /// Input dims, output channels, kernel, stride, padding, bias.
    type Case = ([usize; 5], usize, [usize; 3], [usize; 3], PaddingConfig3d, bool);
    /// A [`Case`] and whether a ReLU follows.
    type FusedCase = ([usize; 5], usize, [usize; 3], [usize; 3], PaddingConfig3d, bool, bool);

    /// Forward, input gradient and weight gradient against burn's own convolution, for the shapes
    /// the networks use: 3x3x3 stride 1 and 2, the stem's 3x5x5 with stride [1, 2, 2], 1x1x1 with
    /// stride 1 and 2, no padding, and a bias.
    #[test]
    fn matches_burns_convolution_and_its_gradients() {
        let device = Device::flex().autodiff();
        let cases: [Case; 7] = [
            ([2, 3, 5, 7, 6], 4, [3, 3, 3], [1, 1, 1], PaddingConfig3d::Explicit(1, 1, 1), false),
            ([2, 3, 5, 7, 6], 4, [3, 3, 3], [2, 2, 2], PaddingConfig3d::Explicit(1, 1, 1), false),
            ([2, 1, 4, 9, 9], 3, [3, 5, 5], [1, 2, 2], PaddingConfig3d::Explicit(1, 2, 2), false),
            ([2, 3, 5, 7, 6], 5, [1, 1, 1], [1, 1, 1], PaddingConfig3d::Valid, false),
            ([2, 3, 5, 7, 6], 5, [1, 1, 1], [2, 2, 2], PaddingConfig3d::Valid, false),
            ([1, 2, 4, 5, 6], 3, [3, 3, 3], [1, 1, 1], PaddingConfig3d::Valid, true),
            ([3, 4, 3, 4, 5], 2, [2, 3, 1], [1, 2, 1], PaddingConfig3d::Explicit(1, 0, 1), true),
        ];
        for (x_dims, co, kernel, stride, padding, bias) in cases {
            let conv = Conv3dConfig::new([x_dims[1], co], kernel).with_stride(stride).with_padding(padding).with_bias(bias).init(&device);
            let x = Tensor::<5>::random(x_dims, Distribution::Uniform(-1.0, 1.0), &device).require_grad();
            assert!(evox_padding(&conv, &x).is_some(), "evox's kernels must run on burn-flex");
            let ours = conv3d(&conv, x.clone());
            let theirs = conv.forward(x.clone());
            // A weighted sum, so that each output's gradient differs.
            let w = Tensor::<5>::random(ours.dims(), Distribution::Uniform(-1.0, 1.0), &device);
            let close = |a: Tensor<5>, b: Tensor<5>, what: &str| {
                let (a, b) = (a.into_data().try_to_vec::<f32>().unwrap(), b.into_data().try_to_vec::<f32>().unwrap());
                assert_eq!(a.len(), b.len(), "{what}: sizes differ");
                let worst = a.iter().zip(&b).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
                assert!(worst < 1e-4, "{what} for {x_dims:?} k{kernel:?} s{stride:?}: differs by {worst}");
            };
            close(ours.clone(), theirs.clone(), "forward");
            let g_ours = (ours * w.clone()).sum().backward();
            let g_theirs = (theirs * w).sum().backward();
            close(x.grad(&g_ours).unwrap(), x.grad(&g_theirs).unwrap(), "input gradient");
            close(conv.weight.val().grad(&g_ours).unwrap(), conv.weight.val().grad(&g_theirs).unwrap(), "weight gradient");
        }
    }

    /// A batch norm with random running statistics and affine parameters, except that channel 0
    /// is fixed at y = x - 1, so that a ReLU after it clamps some outputs whatever the draw.
    fn random_batch_norm(co: usize, device: &Device) -> BatchNorm {
        use burn::module::RunningState;
        use burn::nn::BatchNormConfig;
        let random = |lo: f64, hi: f64, first: f32| {
            let mut v = Tensor::<1>::random([co], Distribution::Uniform(lo, hi), device).into_data().try_to_vec::<f32>().unwrap();
            v[0] = first;
            Tensor::<1>::from_data(TensorData::new(v, [co]), device)
        };
        let mut bn = BatchNormConfig::new(co).init(device);
        bn.gamma = Param::from_tensor(random(0.5, 2.0, 1.0));
        bn.beta = Param::from_tensor(random(-1.0, 1.0, -1.0));
        bn.running_mean = RunningState::new(random(-0.5, 0.5, 0.0));
        bn.running_var = RunningState::new(random(0.1, 3.0, 1.0));
        bn
    }

    /// The fused inference step against the batch norm (with its running statistics) and the ReLU
    /// after burn's convolution, with and without a convolution bias and a ReLU.
    #[test]
    fn conv_and_batch_norm_in_one_step_match_the_three_steps() {
        let device = Device::flex();
        let cases: [FusedCase; 5] = [
            ([2, 3, 5, 7, 6], 4, [3, 3, 3], [1, 1, 1], PaddingConfig3d::Explicit(1, 1, 1), false, true),
            // Rows of 17: the direct kernel where the CPU has it.
            ([1, 3, 4, 5, 17], 7, [3, 3, 3], [1, 1, 1], PaddingConfig3d::Explicit(1, 1, 1), true, true),
            ([2, 3, 5, 7, 6], 4, [3, 3, 3], [2, 2, 2], PaddingConfig3d::Explicit(1, 1, 1), false, false),
            ([2, 1, 4, 9, 9], 3, [3, 5, 5], [1, 2, 2], PaddingConfig3d::Explicit(1, 2, 2), true, true),
            ([2, 3, 5, 7, 6], 5, [1, 1, 1], [2, 2, 2], PaddingConfig3d::Valid, true, false),
        ];
        for (x_dims, co, kernel, stride, padding, bias, relu_after) in cases {
            let conv = Conv3dConfig::new([x_dims[1], co], kernel).with_stride(stride).with_padding(padding).with_bias(bias).init(&device);
            let bn = random_batch_norm(co, &device);
            let x = Tensor::<5>::random(x_dims, Distribution::Uniform(-1.0, 1.0), &device);
            let three = bn.forward(conv.forward(x.clone()));
            let three = if relu_after { relu(three) } else { three };
            let (ours, theirs) = (conv3d_bn(&conv, &bn, x, relu_after).into_data().try_to_vec::<f32>().unwrap(), three.into_data().try_to_vec::<f32>().unwrap());
            assert_eq!(ours.len(), theirs.len());
            let worst = ours.iter().zip(&theirs).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
            assert!(worst < 1e-4, "{x_dims:?} k{kernel:?} s{stride:?} bias {bias} relu {relu_after}: differs by {worst}");
            if relu_after {
                assert!(ours.contains(&0.0) && ours.iter().all(|&v| v >= 0.0), "the ReLU must clamp some outputs");
            }
        }
    }

    /// The fused upsampling against burn's transposed convolution, batch norm and ReLU: kernels of
    /// 2x2x2 and 1x2x3 (each its own stride), with and without a bias, one with its input in
    /// several blocks of planes (as the decoder's last upsampling), and a 3x3x3 kernel of stride 2,
    /// which takes burn's own path.
    #[test]
    fn upsampling_and_batch_norm_in_one_step_match_the_three_steps() {
        use burn::nn::conv::ConvTranspose3dConfig;
        let device = Device::flex();
        for (x_dims, co, kernel, stride, bias) in [
            ([2, 3, 3, 4, 5], 4, [2, 2, 2], [2, 2, 2], false),
            ([1, 2, 2, 3, 4], 3, [1, 2, 3], [1, 2, 3], true),
            ([2, 2, 3, 32, 32], 16, [2, 2, 2], [2, 2, 2], false),
            ([1, 2, 3, 3, 3], 2, [3, 3, 3], [2, 2, 2], false),
        ] {
            let up = ConvTranspose3dConfig::new([x_dims[1], co], kernel).with_stride(stride).with_bias(bias).init(&device);
            let bn = random_batch_norm(co, &device);
            let x = Tensor::<5>::random(x_dims, Distribution::Uniform(-1.0, 1.0), &device);
            assert_eq!(evox_upsampling(&up, &x), kernel == stride, "{x_dims:?} k{kernel:?}: which path runs");
            let three = relu(bn.forward(up.forward(x.clone())));
            let ours = conv_transpose3d_bn_relu(&up, &bn, x);
            assert_eq!(ours.dims(), three.dims(), "{x_dims:?} k{kernel:?}");
            let (ours, theirs) = (ours.into_data().try_to_vec::<f32>().unwrap(), three.into_data().try_to_vec::<f32>().unwrap());
            let worst = ours.iter().zip(&theirs).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
            assert!(worst < 1e-4, "{x_dims:?} k{kernel:?} s{stride:?} bias {bias}: differs by {worst}");
            assert!(ours.contains(&0.0) && ours.iter().all(|&v| v >= 0.0), "the ReLU must clamp some outputs");
        }
    }

    #[test]
    fn valid_range_keeps_only_positions_inside_the_input() {
        // out 4, stride 2, kernel tap 0, pad 1, size 7: inputs -1, 1, 3, 5 -> positions 1..4.
        assert_eq!(valid(4, 2, 0, 1, 7), (1, 4));
        // tap 2 of the same: inputs 1, 3, 5, 7 -> 0..3.
        assert_eq!(valid(4, 2, 2, 1, 7), (0, 3));
        assert_eq!(valid(3, 1, 0, 0, 3), (0, 3));
    }

    /// A buffer left over from another block (here NaN) gives the same matrix as a fresh one.
    #[test]
    fn im2col_is_the_same_whatever_the_buffer_held() {
        for (dims, kernel, stride, pad) in [([1, 2, 5, 6, 7], [3, 3, 3], [1, 1, 1], [1, 1, 1]), ([1, 3, 6, 9, 8], [3, 5, 5], [1, 2, 2], [1, 2, 2]), ([1, 2, 7, 7, 7], [3, 3, 3], [2, 2, 2], [1, 1, 1])] {
            let g = Geometry::new(dims, [4, dims[1], kernel[0], kernel[1], kernel[2]], stride, pad);
            let x: Vec<f32> = (0..g.input_len()).map(|i| 1.0 + i as f32).collect();
            for ods in [0..g.od, 1..g.od.min(3)] {
                let (mut zeroed, mut stale) = (Vec::new(), vec![f32::NAN; 3 * g.k() * g.outputs()]);
                g.im2col(&x, ods.clone(), &mut zeroed);
                g.im2col(&x, ods.clone(), &mut stale);
                assert_eq!(zeroed, stale, "{dims:?} {kernel:?} {stride:?} planes {ods:?}");
                // The cases have padding, and nothing of the stale buffer is left.
                assert!(zeroed.contains(&0.0) && !zeroed.iter().any(|v| v.is_nan()));
            }
        }
    }
}
