//! The E2V-style voxel decoder: transposed 3D convolutions from 4^3 up to 32^3, with a skip from
//! every encoder stage. Encoder features live on (frames, rows, columns), not on voxels, so each
//! skip passes an output reshaping module, [`ViewToVoxel`], first: a learned linear map from image
//! rows to voxel y (the turntable axis is vertical in the image, but the object covers only part
//! of the rows and is seen from above, so the relation is learned, starting from an even pooling),
//! then a learned linear map from (frames x columns) to (x, z), both shared by every channel.
//! Nothing about the camera's path is assumed; the maps are learned.

use super::conv::{conv3d, conv3d_bn, conv_transpose3d_bn_relu};
use super::widen;
use burn::module::{Module, Param};
use burn::nn::conv::{Conv3d, Conv3dConfig, ConvTranspose3d, ConvTranspose3dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, Dropout, DropoutConfig, Linear, LinearConfig, PaddingConfig3d};
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

/// How [`ViewToVoxel`] maps image rows to voxel y.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RowMap {
    /// Rows averaged in even groups, one group per y (models trained before the learned map).
    #[default]
    Pool,
    /// A learned linear map from rows to y, initialised to the even pooling.
    Learned,
}

/// Encoder stage features [B, C, T, H, W] -> voxel features [B, D, G, G, G] (x, y, z).
#[derive(Module, Debug)]
pub struct ViewToVoxel {
    project: Conv3d,
    bn: BatchNorm,
    /// Rows -> y, when learned.
    rows: Option<Linear>,
    map: Linear,
    grid: usize,
    row_pool: usize,
}

impl ViewToVoxel {
    /// For features of `t` frames, `h` rows (a multiple of `grid`), `w` columns.
    pub fn new(channels: usize, out: usize, [t, h, w]: [usize; 3], grid: usize, row_map: RowMap, device: &Device) -> Self {
        let row_pool = h / grid;
        let rows = (row_map == RowMap::Learned).then(|| {
            // [h, grid], starting as the even pooling.
            let pool: Vec<f32> = (0..h * grid).map(|k| if (k / grid) / row_pool == k % grid { 1.0 / row_pool as f32 } else { 0.0 }).collect();
            let mut rows = LinearConfig::new(h, grid).with_bias(false).init(device);
            rows.weight = Param::from_tensor(Tensor::from_data(TensorData::new(pool, [h, grid]), device));
            rows
        });
        Self {
            project: Conv3dConfig::new([channels, out], [1, 1, 1]).with_bias(false).init(device),
            bn: BatchNormConfig::new(out).init(device),
            rows,
            map: LinearConfig::new(t * w, grid * grid).init(device),
            grid,
            row_pool,
        }
    }

    pub fn forward(&self, x: Tensor<5>) -> Tensor<5> {
        let x = conv3d_bn(&self.project, &self.bn, x, true);
        let [b, d, t, _, w] = x.dims();
        let g = self.grid;
        let x = match &self.rows {
            // rows -> y, learned: [B, D, T, W, H] -> [B, D, T, W, y] -> [B, D, T, y, W]
            Some(rows) => rows.forward(x.permute([0, 1, 2, 4, 3])).permute([0, 1, 2, 4, 3]),
            // rows -> y: average groups of `row_pool` rows
            None if self.row_pool > 1 => x.reshape([b * d * t, g, self.row_pool, w]).mean_dim(2).reshape([b, d, t, g, w]),
            None => x,
        };
        // [B, D, y, T*W] -> [B, D, y, x*z], as one [B*D*y, T*W] matrix: burn-flex runs a batched
        // input as one gemm per batch entry, each packing the whole map again.
        let x = x.permute([0, 1, 3, 2, 4]).reshape([b * d * g, t * w]);
        let x = self.map.forward(x).reshape([b, d, g, g, g]); // [B, D, y, x, z]
        x.permute([0, 1, 3, 2, 4]) // [B, D, x, y, z]
    }

    fn widened(self, narrow: &Self) -> Self {
        Self {
            project: widen::conv3d(self.project, &narrow.project),
            bn: widen::batch_norm(self.bn, &narrow.bn),
            rows: self.rows.zip(narrow.rows.as_ref()).map(|(r, n)| widen::linear(r, n)),
            map: widen::linear(self.map, &narrow.map),
            ..self
        }
    }
}

/// Upsample x2 (transposed conv), join the stage's skip, fuse with a 3x3x3 conv.
#[derive(Module, Debug)]
pub struct UpBlock {
    up: ConvTranspose3d,
    up_bn: BatchNorm,
    fuse: Conv3d,
    fuse_bn: BatchNorm,
}

impl UpBlock {
    fn new(cin: usize, cout: usize, device: &Device) -> Self {
        Self {
            up: ConvTranspose3dConfig::new([cin, cout], [2, 2, 2]).with_stride([2, 2, 2]).with_bias(false).init(device),
            up_bn: BatchNormConfig::new(cout).init(device),
            fuse: Conv3dConfig::new([2 * cout, cout], [3, 3, 3])
                .with_padding(PaddingConfig3d::Explicit(1, 1, 1))
                .with_bias(false)
                .init(device),
            fuse_bn: BatchNormConfig::new(cout).init(device),
        }
    }

    fn forward(&self, x: Tensor<5>, skip: Tensor<5>) -> Tensor<5> {
        let x = conv_transpose3d_bn_relu(&self.up, &self.up_bn, x);
        conv3d_bn(&self.fuse, &self.fuse_bn, Tensor::cat(vec![x, skip], 1), true)
    }

    /// The fuse reads [upsampled | skip]: each half of its inputs is widened on its own.
    fn widened(self, narrow: &Self) -> Self {
        let (wide_fuse, narrow_fuse) = (self.fuse.weight.val().chunk(2, 1), narrow.fuse.weight.val().chunk(2, 1));
        let halves = wide_fuse.into_iter().zip(narrow_fuse).map(|(w, n)| widen::embed(w, n, Some(1))).collect();
        let mut fuse = self.fuse;
        fuse.weight = fuse.weight.map(|_| Tensor::cat(halves, 1));
        Self {
            up: widen::conv_transpose3d(self.up, &narrow.up),
            up_bn: widen::batch_norm(self.up_bn, &narrow.up_bn),
            fuse,
            fuse_bn: widen::batch_norm(self.fuse_bn, &narrow.fuse_bn),
        }
    }
}

/// Stage features (deepest last) -> [B, 1, 32, 32, 32] logits.
#[derive(Module, Debug)]
pub struct Decoder {
    skips: Vec<ViewToVoxel>,
    ups: Vec<UpBlock>,
    dropout: Dropout,
    head: Conv3d,
}

/// Voxel grid edge at each encoder stage's skip: 32, 16, 8, 4.
pub const STAGE_GRIDS: [usize; 4] = [32, 16, 8, 4];

impl Decoder {
    /// `stages`: (channels, [t, h, w]) of the four encoder outputs; `widths`: decoder channels at
    /// 32^3, 16^3, 8^3, 4^3.
    pub fn new(stages: &[(usize, [usize; 3]); 4], widths: [usize; 4], dropout: f64, row_map: RowMap, device: &Device) -> Self {
        let skips = (0..4).map(|s| ViewToVoxel::new(stages[s].0, widths[s], stages[s].1, STAGE_GRIDS[s], row_map, device)).collect();
        let ups = (0..3).rev().map(|s| UpBlock::new(widths[s + 1], widths[s], device)).collect();
        Self {
            skips,
            ups,
            dropout: DropoutConfig::new(dropout).init(),
            head: Conv3dConfig::new([widths[0], 1], [1, 1, 1]).init(device),
        }
    }

    pub fn forward(&self, features: Vec<Tensor<5>>) -> Tensor<5> {
        let mut skips: Vec<Tensor<5>> = features.into_iter().zip(&self.skips).map(|(f, m)| m.forward(f)).collect();
        let mut x = self.dropout.forward(skips.pop().expect("four stages"));
        for up in &self.ups {
            x = up.forward(x, skips.pop().expect("four stages"));
        }
        conv3d(&self.head, self.dropout.forward(x))
    }

    /// This fresh decoder of a wider config carrying `narrow`'s weights ([`super::widen`]).
    pub fn widened(self, narrow: &Self) -> Self {
        Self {
            skips: self.skips.into_iter().zip(&narrow.skips).map(|(s, n)| s.widened(n)).collect(),
            ups: self.ups.into_iter().zip(&narrow.ups).map(|(u, n)| u.widened(n)).collect(),
            head: widen::conv3d(self.head, &narrow.head),
            ..self
        }
    }
}
