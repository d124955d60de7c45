//! The 3D ResNet encoder (Hara et al.'s 3D ResNets, He et al.'s blocks) with an ECA gate in every
//! residual block, applied to the residual branch before the addition as in the ECA-Net reference.
//! Frames are the depth axis: input [B, C, T, H, W].

use super::conv::conv3d_bn;
use super::eca::Eca;
use super::widen;
use burn::module::Module;
use burn::nn::conv::{Conv3d, Conv3dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, PaddingConfig3d};
use burn::tensor::{Device, Tensor, activation::relu};

/// Blocks per stage for the depths of the ResNet family (basic blocks below 50, bottlenecks from 50).
pub fn stage_blocks(depth: usize) -> Option<[usize; 4]> {
    Some(match depth {
        10 => [1, 1, 1, 1],
        18 => [2, 2, 2, 2],
        34 | 50 => [3, 4, 6, 3],
        101 => [3, 4, 23, 3],
        152 => [3, 8, 36, 3],
        _ => return None,
    })
}

/// Channel expansion of a stage's output over its width: 1 for basic blocks, 4 for bottlenecks.
pub fn expansion(depth: usize) -> usize {
    if depth >= 50 { 4 } else { 1 }
}

fn conv(cin: usize, cout: usize, k: usize, stride: usize, device: &Device) -> Conv3d {
    Conv3dConfig::new([cin, cout], [k; 3])
        .with_stride([stride; 3])
        .with_padding(PaddingConfig3d::Explicit(k / 2, k / 2, k / 2))
        .with_bias(false)
        .init(device)
}

fn bn(c: usize, device: &Device) -> BatchNorm {
    BatchNormConfig::new(c).init(device)
}

/// 1x1x1 strided projection when a block changes shape.
#[derive(Module, Debug)]
pub struct Shortcut {
    conv: Conv3d,
    bn: BatchNorm,
}

impl Shortcut {
    fn forward(&self, x: Tensor<5>) -> Tensor<5> {
        conv3d_bn(&self.conv, &self.bn, x, false)
    }

    fn widened(self, narrow: &Self) -> Self {
        Self { conv: widen::conv3d(self.conv, &narrow.conv), bn: widen::batch_norm(self.bn, &narrow.bn) }
    }
}

/// One residual block: basic (two 3x3x3) or bottleneck (1x1x1, 3x3x3, 1x1x1), then the ECA gate.
#[derive(Module, Debug)]
pub struct Block {
    convs: Vec<Conv3d>,
    bns: Vec<BatchNorm>,
    eca: Option<Eca>,
    shortcut: Option<Shortcut>,
}

impl Block {
    fn new(cin: usize, width: usize, stride: usize, bottleneck: bool, eca: bool, device: &Device) -> Self {
        let cout = if bottleneck { width * 4 } else { width };
        let convs = if bottleneck {
            vec![conv(cin, width, 1, 1, device), conv(width, width, 3, stride, device), conv(width, cout, 1, 1, device)]
        } else {
            vec![conv(cin, width, 3, stride, device), conv(width, cout, 3, 1, device)]
        };
        let bns = convs.iter().map(|c| bn(c.weight.dims()[0], device)).collect();
        let shortcut = (stride != 1 || cin != cout).then(|| Shortcut { conv: conv(cin, cout, 1, stride, device), bn: bn(cout, device) });
        Self { convs, bns, eca: eca.then(|| Eca::new(cout, device)), shortcut }
    }

    fn forward(&self, x: Tensor<5>) -> Tensor<5> {
        let identity = match &self.shortcut {
            Some(s) => s.forward(x.clone()),
            None => x.clone(),
        };
        let last = self.convs.len() - 1;
        let mut y = x;
        for (i, (c, b)) in self.convs.iter().zip(&self.bns).enumerate() {
            y = conv3d_bn(c, b, y, i < last);
        }
        if let Some(eca) = &self.eca {
            y = eca.forward(y);
        }
        relu(y + identity)
    }

    /// ECA is not widened ([`super::ModelConfig::check_widens`] refuses it): its gate mixes
    /// neighbouring channels, so new ones would change the old ones' gates.
    fn widened(self, narrow: &Self) -> Self {
        Self {
            convs: self.convs.into_iter().zip(&narrow.convs).map(|(c, n)| widen::conv3d(c, n)).collect(),
            bns: self.bns.into_iter().zip(&narrow.bns).map(|(b, n)| widen::batch_norm(b, n)).collect(),
            eca: self.eca,
            shortcut: match (self.shortcut, &narrow.shortcut) {
                (Some(s), Some(n)) => Some(s.widened(n)),
                (s, _) => s,
            },
        }
    }
}

/// The encoder: stem (strided 3D conv; no MaxPool3d exists in burn, so the first stage's stride
/// stands in for it), then four stages. Returns every stage's output for the decoder's skips.
#[derive(Module, Debug)]
pub struct Encoder {
    stem: Conv3d,
    stem_bn: BatchNorm,
    stages: Vec<Vec<Block>>,
}

/// What the encoder is built from (part of [`super::ModelConfig`]).
#[derive(Debug, Clone, Copy)]
pub struct EncoderSpec {
    pub in_channels: usize,
    pub depth: usize,
    pub widths: [usize; 4],
    pub stem_width: usize,
    /// Stem kernel [t, h, w]; stride is [1, 2, 2] (frames keep their resolution).
    pub stem_kernel: [usize; 3],
    /// Stride of the first stage (2 where the reference has its max pool).
    pub first_stride: usize,
    pub eca: bool,
}

impl Encoder {
    pub fn new(spec: &EncoderSpec, device: &Device) -> Self {
        let blocks = stage_blocks(spec.depth).expect("depth validated by ModelConfig");
        let bottleneck = spec.depth >= 50;
        let k = spec.stem_kernel;
        let stem = Conv3dConfig::new([spec.in_channels, spec.stem_width], k)
            .with_stride([1, 2, 2])
            .with_padding(PaddingConfig3d::Explicit(k[0] / 2, k[1] / 2, k[2] / 2))
            .with_bias(false)
            .init(device);
        let mut cin = spec.stem_width;
        let mut stages = Vec::new();
        for (s, (&n, &width)) in blocks.iter().zip(&spec.widths).enumerate() {
            let stride = if s == 0 { spec.first_stride } else { 2 };
            let mut stage = Vec::new();
            for b in 0..n {
                let blk = Block::new(cin, width, if b == 0 { stride } else { 1 }, bottleneck, spec.eca, device);
                cin = width * expansion(spec.depth);
                stage.push(blk);
            }
            stages.push(stage);
        }
        Self { stem, stem_bn: bn(spec.stem_width, device), stages }
    }

    pub fn forward(&self, x: Tensor<5>) -> Vec<Tensor<5>> {
        let mut y = conv3d_bn(&self.stem, &self.stem_bn, x, true);
        let mut outs = Vec::with_capacity(4);
        for stage in &self.stages {
            for b in stage {
                y = b.forward(y);
            }
            outs.push(y.clone());
        }
        outs
    }

    /// This fresh encoder of a wider config carrying `narrow`'s weights ([`super::widen`]).
    pub fn widened(self, narrow: &Self) -> Self {
        Self {
            stem: widen::conv3d(self.stem, &narrow.stem),
            stem_bn: widen::batch_norm(self.stem_bn, &narrow.stem_bn),
            stages: self.stages.into_iter().zip(&narrow.stages).map(|(s, n)| s.into_iter().zip(n).map(|(b, n)| b.widened(n)).collect()).collect(),
        }
    }

    /// ECA kernel sizes of every block, in order (empty for the E2V baseline).
    pub fn eca_kernels(&self) -> Vec<usize> {
        self.stages.iter().flatten().filter_map(|b| b.eca.as_ref().map(Eca::kernel_size)).collect()
    }
}
