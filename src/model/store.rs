//! A trained model on disk: `model.toml` (the config and p*) beside `model.bpk` (the weights).

use super::{ModelConfig, ModelError, VoxelNet};
use burn::module::Module;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// p*, chosen by the threshold sweep, stored with the model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Thresholds {
    /// p* by mIoU: what the node binarises with.
    pub miou: f32,
    /// p* by F-Score.
    pub fscore: f32,
    /// Where they were chosen ("val split of DIR").
    pub chosen_on: String,
}

impl Default for Thresholds {
    fn default() -> Self {
        Self { miou: 0.3, fscore: 0.3, chosen_on: "not chosen (untrained default)".into() }
    }
}

/// `model.toml`: everything about a trained model except its weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    pub model: ModelConfig,
    pub threshold: Thresholds,
}

pub const MANIFEST: &str = "model.toml";
pub const WEIGHTS: &str = "model.bpk";

impl Manifest {
    pub fn load(dir: &Path) -> Result<Self, ModelError> {
        let path = dir.join(MANIFEST);
        let text = crate::text::read(&path, crate::text::Syntax::Brackets)?;
        let m: Self = toml::from_str(&text).map_err(|e| ModelError::file(&path, e.message()))?;
        m.model.validate().map_err(|e| ModelError::file(&path, e))?;
        Ok(m)
    }
    pub fn save(&self, dir: &Path) -> Result<(), ModelError> {
        let path = dir.join(MANIFEST);
        std::fs::create_dir_all(dir).map_err(|e| ModelError::file(dir, e))?;
        let text = toml::to_string_pretty(self).map_err(|e| ModelError::file(&path, e))?;
        std::fs::write(&path, text).map_err(|e| ModelError::file(&path, e))
    }
}

/// Writes a network's weights (burnpack).
pub fn save_weights(net: &VoxelNet, path: &Path) -> Result<(), ModelError> {
    net.clone().into_record().save(path).map_err(|e| ModelError::file(path, e))
}

/// Loads weights into a network built from the same config.
pub fn load_weights(net: VoxelNet, path: &Path) -> Result<VoxelNet, ModelError> {
    let record = burn::store::ModuleRecord::load(path).map_err(|e| ModelError::file(path, e))?;
    net.try_load_record(record).map_err(|e| ModelError::file(path, e))
}

