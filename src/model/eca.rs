//! Efficient Channel Attention (Wang et al., ECA-Net, CVPR 2020), for 3D feature maps: a channel
//! descriptor from global average pooling, a 1-D convolution across neighbouring channels (no
//! dimensionality reduction), and a sigmoid gate that rescales every channel.

use burn::module::Module;
use burn::nn::PaddingConfig1d;
use burn::nn::conv::{Conv1d, Conv1dConfig};
use burn::tensor::{Device, Tensor, activation};

/// ECA-Net's adaptive kernel size: k = |(log2 C + b) / gamma| rounded down, made odd (b=1, gamma=2).
pub fn eca_kernel_size(channels: usize) -> usize {
    let t = (((channels as f64).log2() + 1.0) / 2.0).abs() as usize;
    if t % 2 == 1 { t } else { t + 1 }
}

#[derive(Module, Debug)]
pub struct Eca {
    conv: Conv1d,
}

impl Eca {
    pub fn new(channels: usize, device: &Device) -> Self {
        let k = eca_kernel_size(channels);
        let conv = Conv1dConfig::new(1, 1, k)
            .with_padding(PaddingConfig1d::Explicit(k / 2, k / 2))
            .with_bias(false)
            .init(device);
        Self { conv }
    }

    pub fn kernel_size(&self) -> usize {
        self.conv.kernel_size
    }

    /// x: [B, C, T, H, W] -> x scaled per channel.
    pub fn forward(&self, x: Tensor<5>) -> Tensor<5> {
        let [b, c, t, h, w] = x.dims();
        let pooled = x.clone().reshape([b, c, t * h * w]).mean_dim(2); // [B, C, 1]
        let gate = activation::sigmoid(self.conv.forward(pooled.reshape([b, 1, c])));
        x * gate.reshape([b, c, 1, 1, 1])
    }
}
