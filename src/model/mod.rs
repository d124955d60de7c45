//! Reconstruction: from a scan of event frames to a 32^3 voxel grid, as in the paper (ECA 3D ResNet
//! encoder + E2V voxel decoder, focal loss, the Optimal Binarization Threshold Selection Principle).
//!
//! `ModelConfig` describes a network; `paper` and `cpu` are the two named configs and share one
//! code path. A trained model is a directory ([`store`]): `model.toml` ([`Manifest`]: config + p*)
//! and `model.bpk` (burnpack weights). [`infer`] is the one way from inputs to probabilities, for
//! the node, evaluation, validation and the benchmarks alike. Training lives in
//! [`crate::training`], which this module does not know.

pub mod conv;
pub mod decoder;
pub mod eca;
pub mod infer;
pub mod metrics;
pub mod resnet;
pub mod store;
pub mod widen;

pub use infer::{Model, mirror_input, predict, probabilities, scan_input, turn_input};
pub use store::{MANIFEST, Manifest, Thresholds, WEIGHTS, load_weights, save_weights};

use crate::frame::{Fit, FrameMode, Representation};
use crate::framing::FramingConfig;
use crate::scan::PartialScan;
use burn::module::Module;
use burn::tensor::{Device, Tensor};
pub use decoder::RowMap;
use decoder::{Decoder, STAGE_GRIDS};
use resnet::{Encoder, EncoderSpec};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};


pub use crate::msgs::{GRID, VOXELS};

/// What the network reads: which frames, at what size, pooled how.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputSpec {
    pub mode: FrameMode,
    pub representation: Representation,
    /// Frame width and height after the node's area resize.
    pub size: usize,
    /// Frames per scan (the paper: 100 x 5 ms).
    pub frames: usize,
    /// Consecutive frames averaged into one network frame (1 = none).
    pub time_pool: usize,
    /// Window length, microseconds, when the turntable's period is not given (the paper: 5 ms;
    /// absent in older model.toml). Given a period, a window is the period over `frames`.
    #[serde(default = "paper_window_us")]
    pub window_us: u64,
    /// Which part of the sensor the frames show: `object` (each scan cut to its events) or
    /// `crop` (the centre; models from before object-centred input, which lack the key).
    #[serde(default = "centre_crop")]
    pub fit: Fit,
}

fn paper_window_us() -> u64 {
    5_000
}

fn centre_crop() -> Fit {
    Fit::Crop
}

impl InputSpec {
    /// How the node must frame events for this input: the one place the spec becomes framing
    /// settings (the sensor cut as in training).
    pub fn framing(&self) -> FramingConfig {
        FramingConfig {
            window_ns: self.window_us * 1000,
            mode: self.mode,
            representation: self.representation,
            out_size: Some((self.size, self.size)),
            fit: self.fit,
            scan_frames: self.frames,
            partial: PartialScan::Drop,
            find_revolution: false,
        }
    }

    pub fn channels(&self) -> usize {
        self.mode.channels()
    }
    /// Network frames (depth of the input tensor).
    pub fn depth(&self) -> usize {
        self.frames / self.time_pool
    }
    /// Whether a quarter turn is a whole number of network frames (then it is a whole number of
    /// frames too: the frames are a multiple of the time pool), so [`turn_input`] is exact.
    pub fn quarter_turns_divide(&self) -> bool {
        self.depth().is_multiple_of(4)
    }
    /// The input whose frames, each flipped left-right and in reverse order, are this input's
    /// frames of the mirrored object ([`mirror_input`]): played backwards an ON edge is an OFF edge,
    /// so Pos and Neg trade places, Sep's two channels swap and Any stays itself. None for Last,
    /// whose last event becomes the window's first.
    pub fn mirror_partner(&self) -> Option<InputSpec> {
        let mode = match self.mode {
            FrameMode::Pos => FrameMode::Neg,
            FrameMode::Neg => FrameMode::Pos,
            FrameMode::Any | FrameMode::Sep => self.mode,
            FrameMode::Last => return None,
        };
        Some(InputSpec { mode, ..self.clone() })
    }
    /// Values per sample: C x T' x H x W.
    pub fn len(&self) -> usize {
        self.channels() * self.depth() * self.size * self.size
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    pub fn dims(&self, batch: usize) -> [usize; 5] {
        [batch, self.channels(), self.depth(), self.size, self.size]
    }
}

/// A network: encoder depth and widths, ECA on or off (off = the E2V baseline), decoder widths.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    pub name: String,
    pub input: InputSpec,
    /// 10, 18, 34 (basic blocks), 50, 101, 152 (bottlenecks).
    pub depth: usize,
    pub stem_width: usize,
    pub stem_kernel: [usize; 3],
    /// Stage widths (bottleneck stages output 4x this).
    pub widths: [usize; 4],
    /// Stride of the first stage: 2 where ResNet has its stem max pool.
    pub first_stride: usize,
    /// Efficient Channel Attention in every residual block.
    pub eca: bool,
    /// Decoder channels at 32^3, 16^3, 8^3, 4^3.
    pub decoder: [usize; 4],
    pub dropout: f64,
    /// Image rows -> voxel y in the decoder's skips (absent in older model.toml: pooled).
    #[serde(default)]
    pub row_map: RowMap,
}

/// Why a config, a model directory or an input cannot be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ModelError {
    #[error("model config: {0}")]
    Config(String),
    #[error("{path}: {reason}")]
    File { path: PathBuf, reason: String },
    /// A manifest, training config or checkpoint state that is unreadable or over the text limits.
    #[error(transparent)]
    Text(#[from] crate::text::TextError),
    #[error("scan {seq}: {reason}")]
    Input { seq: u64, reason: String },
    #[error(transparent)]
    Dataset(#[from] crate::dataset::DatasetError),
    /// A sample whose recording has no complete scan (a few empty frames at its end aside).
    #[error("{path}: no complete {frames}-frame scan (at most 5% of its frames may be missing at its end)")]
    NoScan { path: PathBuf, frames: usize },
    /// Samples of a split that could not be read, each named with its reason.
    #[error("{} {split} samples could not be read:\n  {}", .errors.len(), .errors.join("\n  "))]
    Samples { split: &'static str, errors: Vec<String> },
    #[error("{data}: no {split} samples")]
    NoSamples { data: PathBuf, split: &'static str },
    /// The model's worker threads could not be started.
    #[error("{threads} model threads (model.threads): {reason}")]
    Threads { threads: usize, reason: String },
}

impl ModelError {
    /// A file that cannot be read or written, named with why.
    pub fn file(path: &Path, reason: impl ToString) -> Self {
        Self::File { path: path.into(), reason: reason.to_string() }
    }
}

/// What model operations return.
pub type Result<T, E = ModelError> = std::result::Result<T, E>;

impl ModelConfig {
    /// As published: ECA ResNet-152 on 100 frames of 256x256.
    pub fn paper() -> Self {
        Self {
            name: "paper".into(),
            input: InputSpec { mode: FrameMode::Pos, representation: Representation::Sobel, size: 256, frames: 100, time_pool: 1, window_us: 5_000, fit: Fit::Object },
            depth: 152,
            stem_width: 64,
            stem_kernel: [7, 7, 7],
            widths: [64, 128, 256, 512],
            first_stride: 2,
            eca: true,
            decoder: [32, 64, 128, 256],
            dropout: 0.25,
            row_map: RowMap::Learned,
        }
    }

    /// Sized to train on two CPU cores: ECA ResNet-10, 20 network frames (5 frames averaged, 25 ms
    /// each, 18 degrees of turn, so a quarter turn is 5 network frames) of 64x64.
    pub fn cpu() -> Self {
        Self {
            name: "cpu".into(),
            input: InputSpec { mode: FrameMode::Pos, representation: Representation::Sobel, size: 64, frames: 100, time_pool: 5, window_us: 5_000, fit: Fit::Object },
            depth: 10,
            stem_width: 12,
            stem_kernel: [3, 5, 5],
            widths: [12, 24, 48, 96],
            first_stride: 1,
            eca: true,
            decoder: [8, 16, 32, 64],
            dropout: 0.25,
            row_map: RowMap::Learned,
        }
    }

    pub fn named(name: &str) -> Option<Self> {
        match name {
            "paper" => Some(Self::paper()),
            "cpu" => Some(Self::cpu()),
            _ => None,
        }
    }

    pub fn encoder_spec(&self) -> EncoderSpec {
        EncoderSpec {
            in_channels: self.input.channels(),
            depth: self.depth,
            widths: self.widths,
            stem_width: self.stem_width,
            stem_kernel: self.stem_kernel,
            first_stride: self.first_stride,
            eca: self.eca,
        }
    }

    /// (channels, [t, h, w]) of the four encoder stage outputs.
    pub fn stage_shapes(&self) -> [(usize, [usize; 3]); 4] {
        let down = |n: usize, s: usize| (n.max(1) - 1) / s + 1;
        let (mut t, mut h, mut w) = (self.input.depth(), down(self.input.size, 2), down(self.input.size, 2));
        let e = resnet::expansion(self.depth);
        std::array::from_fn(|s| {
            let stride = if s == 0 { self.first_stride } else { 2 };
            (t, h, w) = (down(t, stride), down(h, stride), down(w, stride));
            (self.widths[s] * e, [t, h, w])
        })
    }

    pub fn validate(&self) -> Result<(), ModelError> {
        let bad = |m: String| Err(ModelError::Config(m));
        self.input.framing().validate().map_err(|e| ModelError::Config(format!("input: {e}")))?;
        if resnet::stage_blocks(self.depth).is_none() {
            return bad(format!("depth = {}: expected 10, 18, 34, 50, 101 or 152", self.depth));
        }
        let i = &self.input;
        if i.time_pool == 0 || i.frames == 0 || !i.frames.is_multiple_of(i.time_pool) {
            return bad(format!("input.frames = {} must be a positive multiple of input.time_pool = {}", i.frames, i.time_pool));
        }
        if self.stem_kernel.iter().any(|k| k % 2 == 0) || !(1..=2).contains(&self.first_stride) {
            return bad("stem_kernel must be odd and first_stride 1 or 2".into());
        }
        if self.widths.contains(&0) || self.decoder.contains(&0) || self.stem_width == 0 {
            return bad("widths, decoder and stem_width must be positive".into());
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return bad(format!("dropout = {} must be in [0, 1)", self.dropout));
        }
        for (s, (_, [_, h, _])) in self.stage_shapes().iter().enumerate() {
            let g = STAGE_GRIDS[s];
            if *h < g || h % g != 0 {
                return bad(format!(
                    "input.size = {}: stage {} has {h} rows, which must be a multiple of its {g}^3 skip grid",
                    i.size,
                    s + 1
                ));
            }
        }
        Ok(())
    }

    /// Whether a network of this config can start as a widened `narrow` ([`widen`]): the same
    /// network with a stem, stages and decoder at least as wide, no ECA, and a first stage that
    /// has a shortcut in both or in neither.
    pub fn check_widens(&self, narrow: &ModelConfig) -> Result<(), ModelError> {
        let bad = |m: String| Err(ModelError::Config(format!("widening {} into {}: {m}", narrow.describe_widths(), self.describe_widths())));
        let rest = ModelConfig { name: narrow.name.clone(), stem_width: narrow.stem_width, widths: narrow.widths, decoder: narrow.decoder, dropout: narrow.dropout, ..self.clone() };
        if rest != *narrow {
            return bad("the two networks differ in more than their widths (input, depth, kernels, strides, ECA or row map)".into());
        }
        let narrower = |a: &[usize], b: &[usize]| a.iter().zip(b).any(|(w, n)| w < n);
        if self.stem_width < narrow.stem_width || narrower(&self.widths, &narrow.widths) || narrower(&self.decoder, &narrow.decoder) {
            return bad("every width must be at least the narrow network's".into());
        }
        if self.eca {
            return bad("ECA's gates mix neighbouring channels, so new channels would change the old ones' gates".into());
        }
        let first_shortcut = |m: &ModelConfig| m.first_stride != 1 || m.stem_width != m.widths[0] * resnet::expansion(m.depth);
        if first_shortcut(self) != first_shortcut(narrow) {
            return bad("the first stage would gain or lose its shortcut (keep stem_width = widths[0] in both, or different in both)".into());
        }
        Ok(())
    }

    fn describe_widths(&self) -> String {
        format!("stem {} / stages {:?} / decoder {:?}", self.stem_width, self.widths, self.decoder)
    }

    /// A freshly initialised network.
    pub fn init(&self, device: &Device) -> Result<VoxelNet, ModelError> {
        self.validate()?;
        Ok(VoxelNet {
            encoder: Encoder::new(&self.encoder_spec(), device),
            decoder: Decoder::new(&self.stage_shapes(), self.decoder, self.dropout, self.row_map, device),
        })
    }
}

/// Encoder + decoder: [B, C, T, H, W] -> [B, 1, 32, 32, 32] logits.
#[derive(Module, Debug)]
pub struct VoxelNet {
    pub encoder: Encoder,
    pub decoder: Decoder,
}

impl VoxelNet {
    pub fn forward(&self, x: Tensor<5>) -> Tensor<5> {
        self.decoder.forward(self.encoder.forward(x))
    }

    /// This fresh network of a wider config carrying `narrow`'s weights, so that it computes what
    /// `narrow` computes; `ModelConfig::check_widens` must have passed for the two configs.
    pub fn widened(self, narrow: &VoxelNet) -> Self {
        Self { encoder: self.encoder.widened(&narrow.encoder), decoder: self.decoder.widened(&narrow.decoder) }
    }
}

/// Which burn backend runs the network (chosen at run time).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum BackendKind {
    /// burn-flex: burn's fast pure-Rust CPU backend (im2col + gemm, multi-threaded).
    #[default]
    Flex,
    /// burn-ndarray (deprecated in burn 0.22; much slower on 3D convolutions).
    Ndarray,
    /// A GPU through wgpu (Vulkan/Metal); needs the `gpu` cargo feature.
    #[cfg(feature = "gpu")]
    Wgpu,
    /// An NVIDIA GPU through CUDA; needs the `cuda` cargo feature.
    #[cfg(feature = "cuda")]
    Cuda,
}

impl BackendKind {
    pub fn device(self) -> Device {
        match self {
            Self::Flex => Device::flex(),
            #[allow(deprecated)]
            Self::Ndarray => Device::ndarray(),
            #[cfg(feature = "gpu")]
            Self::Wgpu => Device::wgpu(burn::tensor::DeviceKind::DefaultDevice),
            #[cfg(feature = "cuda")]
            Self::Cuda => Device::cuda(0),
        }
    }
}

#[cfg(test)]
pub(crate) mod tests;
