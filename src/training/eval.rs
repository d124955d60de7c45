//! Evaluation as in the paper: sigmoid, p* chosen on the validation split by mIoU and separately
//! by F-Score (or the model's stored p* when the data has no validation split), then mIoU and voxel
//! F-Score on the test split, overall and per category.

use super::data::{Sample, SplitLoad};
use super::sweep_samples;
use crate::model::infer::predict_looks;
use crate::model::Model;
use crate::model::metrics::{Confusion, SweepPoint, best};
use crate::dataset::{Dataset, Split};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CategoryScore {
    pub miou: f64,
    pub fscore: f64,
    pub samples: usize,
}

/// One sample's scores, so they can be set against how it was made (its recording's metadata).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampleScore {
    /// `synset/model_id`.
    pub sample: String,
    pub category: String,
    pub iou: f64,
    pub fscore: f64,
}

/// `R.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    pub model: String,
    pub data: String,
    pub split: String,
    pub samples: usize,
    /// Mean over the split's samples of IoU at `threshold`.
    pub miou: f64,
    /// Mean over the split's samples of F-Score at `threshold_fscore`.
    pub fscore: f64,
    /// p* by mIoU.
    pub threshold: f32,
    /// p* by F-Score.
    pub threshold_fscore: f32,
    /// Where p* came from: "val" or "model".
    pub threshold_source: String,
    pub per_category: BTreeMap<String, CategoryScore>,
    /// Every sample's IoU at `threshold` and F-Score at `threshold_fscore`, in split order.
    #[serde(default)]
    pub per_sample: Vec<SampleScore>,
    /// The sweep that chose p* (empty when p* came from the model).
    pub thresholds: Vec<SweepPoint>,
    /// The same sweep on the reported split, for the plot only (never used to choose).
    pub split_thresholds: Vec<SweepPoint>,
}

/// What `evaluate` is asked to do.
pub struct EvalRequest<'a> {
    pub data: &'a Dataset,
    pub split: Split,
    pub workers: usize,
    pub limit: Option<usize>,
    pub batch: usize,
    /// Every sample as its mirror image ([`super::data::mirror_sample`]).
    pub mirror: bool,
    /// Quarter-turn looks per sample ([`crate::model::infer::predict_looks`]), val and test alike.
    pub looks: usize,
    pub tick: &'a (dyn Fn() + Sync),
}

fn load(model: &Model, req: &EvalRequest, split: Split) -> crate::model::Result<Vec<Sample>> {
    let spec = &model.manifest.model.input;
    if !req.mirror {
        return SplitLoad { ds: req.data, split, spec, limit: req.limit, workers: req.workers }.all(req.tick);
    }
    let partner = spec.mirror_partner().ok_or_else(|| crate::model::ModelError::Config(format!("--mirror: {:?} frames have no mirror partner", spec.mode)))?;
    let samples = SplitLoad { ds: req.data, split, spec: &partner, limit: req.limit, workers: req.workers }.all(req.tick)?;
    Ok(samples
        .into_iter()
        .map(|s| {
            let (input, target) = super::data::mirror_sample(&s.input, &s.target, spec);
            Sample { input, target, ..s }
        })
        .collect())
}

fn predict(model: &Model, req: &EvalRequest, samples: &[Sample]) -> Vec<Vec<f32>> {
    let inputs: Vec<&[f32]> = samples.iter().map(|s| s.input.as_slice()).collect();
    predict_looks(&model.net, &model.manifest.model.input, &inputs, req.looks, req.batch, &model.device)
}

pub fn evaluate(model: &Model, req: &EvalRequest) -> crate::model::Result<EvalReport> {
    let has_val = req.split != Split::Val && req.data.split(Split::Val).next().is_some();
    let val = if has_val {
        load(model, req, Split::Val)
            .inspect_err(|e| tracing::warn!("{}: the val split cannot be read, so p* is the model's stored one: {e}", req.data.root.display()))
            .ok()
    } else {
        None
    };
    let (thresholds, (t_iou, t_f), source) = match val {
        Some(val) if !val.is_empty() => {
            let points = sweep_samples(&val, &predict(model, req, &val));
            let (a, b) = best(&points);
            (points, (a.threshold, b.threshold), "val")
        }
        _ => (Vec::new(), (model.manifest.threshold.miou, model.manifest.threshold.fscore), "model"),
    };
    let samples = load(model, req, req.split)?;
    let probs = predict(model, req, &samples);
    let mut per: BTreeMap<String, (f64, f64, usize)> = BTreeMap::new();
    let (mut iou, mut f) = (0.0, 0.0);
    let mut per_sample = Vec::with_capacity(samples.len());
    for (s, p) in samples.iter().zip(&probs) {
        let (a, b) = (Confusion::of(p, &s.target, t_iou).iou(), Confusion::of(p, &s.target, t_f).fscore());
        iou += a;
        f += b;
        let e = per.entry(s.category()).or_default();
        *e = (e.0 + a, e.1 + b, e.2 + 1);
        per_sample.push(SampleScore { sample: format!("{}/{}", s.entry.synset, s.entry.model_id), category: s.category(), iou: a, fscore: b });
    }
    let n = samples.len() as f64;
    Ok(EvalReport {
        model: model.label(),
        data: req.data.root.display().to_string(),
        split: req.split.as_str().into(),
        samples: samples.len(),
        miou: iou / n,
        fscore: f / n,
        threshold: t_iou,
        threshold_fscore: t_f,
        threshold_source: source.into(),
        per_category: per.into_iter().map(|(k, (a, b, c))| (k, CategoryScore { miou: a / c as f64, fscore: b / c as f64, samples: c })).collect(),
        per_sample,
        thresholds,
        split_thresholds: sweep_samples(&samples, &probs),
    })
}

impl EvalReport {
    /// The paper's table layout: one row per category, then the mean.
    pub fn markdown(&self) -> String {
        let mut s = format!(
            "| category | samples | mIoU (p*={:.2}) | F-Score (p*={:.2}) |\n|---|---:|---:|---:|\n",
            self.threshold, self.threshold_fscore
        );
        for (name, c) in &self.per_category {
            s.push_str(&format!("| {name} | {} | {:.4} | {:.4} |\n", c.samples, c.miou, c.fscore));
        }
        s.push_str(&format!("| **mean** | {} | **{:.4}** | **{:.4}** |\n", self.samples, self.miou, self.fscore));
        s
    }
}
