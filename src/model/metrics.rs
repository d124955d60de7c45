//! Voxel IoU and F-Score, and the paper's Optimal Binarization Threshold Selection Principle: sweep
//! p over 0.15..0.50 in steps of 0.01 and keep the p that maximises the metric on validation data.

use serde::{Deserialize, Serialize};

/// Thresholds of the sweep: 0.15, 0.16, ... 0.50.
pub fn sweep_thresholds() -> Vec<f32> {
    (15..=50).map(|i| i as f32 / 100.0).collect()
}

/// Confusion counts of one binarised grid against ground truth.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Confusion {
    pub tp: u64,
    pub fp: u64,
    pub fn_: u64,
}

impl Confusion {
    pub fn of(prob: &[f32], truth: &[u8], threshold: f32) -> Self {
        let mut c = Self::default();
        for (&p, &t) in prob.iter().zip(truth) {
            match (p >= threshold, t != 0) {
                (true, true) => c.tp += 1,
                (true, false) => c.fp += 1,
                (false, true) => c.fn_ += 1,
                (false, false) => {}
            }
        }
        c
    }
    /// |P ∩ G| / |P ∪ G|; 1 when both are empty.
    pub fn iou(&self) -> f64 {
        let union = self.tp + self.fp + self.fn_;
        if union == 0 { 1.0 } else { self.tp as f64 / union as f64 }
    }
    /// 2PR / (P + R) = 2TP / (2TP + FP + FN); 1 when both are empty.
    pub fn fscore(&self) -> f64 {
        let d = 2 * self.tp + self.fp + self.fn_;
        if d == 0 { 1.0 } else { (2 * self.tp) as f64 / d as f64 }
    }
}

/// Mean IoU and F-Score at one threshold.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SweepPoint {
    pub threshold: f32,
    pub miou: f64,
    pub fscore: f64,
}

/// Means over samples of IoU and F-Score at every threshold of the sweep.
pub fn sweep(samples: &[(&[f32], &[u8])], thresholds: &[f32]) -> Vec<SweepPoint> {
    thresholds
        .iter()
        .map(|&threshold| {
            let (mut iou, mut f) = (0.0, 0.0);
            for (p, t) in samples {
                let c = Confusion::of(p, t, threshold);
                iou += c.iou();
                f += c.fscore();
            }
            let n = samples.len().max(1) as f64;
            SweepPoint { threshold, miou: iou / n, fscore: f / n }
        })
        .collect()
}

/// The sweep points with the best mIoU and the best F-Score (the first of equals).
pub fn best(points: &[SweepPoint]) -> (SweepPoint, SweepPoint) {
    let pick = |key: fn(&SweepPoint) -> f64| *points.iter().reduce(|a, b| if key(b) > key(a) { b } else { a }).expect("non-empty sweep");
    (pick(|p| p.miou), pick(|p| p.fscore))
}
