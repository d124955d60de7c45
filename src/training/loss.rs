//! Binary focal loss (Lin et al., 2017) on logits: -alpha_t (1 - p_t)^gamma log p_t, averaged over
//! voxels. Computed through log-sigmoid so large logits stay finite.

use burn::tensor::{Tensor, activation::log_sigmoid};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FocalLoss {
    /// Weight of the occupied class (free voxels get 1 - alpha).
    pub alpha: f32,
    pub gamma: f32,
}

impl Default for FocalLoss {
    fn default() -> Self {
        Self { alpha: 0.25, gamma: 2.0 }
    }
}

impl FocalLoss {
    /// `logits` and `targets` (0/1) of the same shape -> scalar mean loss.
    pub fn forward<const D: usize>(&self, logits: Tensor<D>, targets: Tensor<D>) -> Tensor<1> {
        let sign = targets.clone() * 2.0 - 1.0; // +1 occupied, -1 free
        let log_pt = log_sigmoid(logits * sign);
        let pt = log_pt.clone().exp();
        let alpha_t = targets * (2.0 * self.alpha - 1.0) + (1.0 - self.alpha);
        let modulating = (pt.neg() + 1.0).powf_scalar(self.gamma);
        (alpha_t * modulating * log_pt).neg().mean()
    }
}
