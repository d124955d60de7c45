//! The node's reconstruction stage: every complete scan through the model once, binarised at the
//! model's p*. Frames and scans pass through for sinks that want them.

use super::metrics::Confusion;
use super::{Model, ModelError, VOXELS, scan_input};
pub use crate::payload::{NodeOutput, Reconstruction};
use crate::payload::{Scan, ScanOutput};
use std::time::{Duration, Instant};

/// Counters of the reconstruction stage.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ReconstructReport {
    pub reconstructed: u64,
    /// Scans the model could not read (wrong size or mode), with the reason.
    pub rejected: Vec<String>,
    pub inference: Vec<Duration>,
    pub ious: Vec<f64>,
}

pub struct Reconstructor {
    model: Model,
    label: String,
    ground_truth: Option<Vec<u8>>,
    pub report: ReconstructReport,
}

impl Reconstructor {
    /// Loads nothing: `model` is loaded already. Runs one warm-up inference so the first scan does
    /// not pay for allocation and kernel set-up.
    pub fn new(model: Model, ground_truth: Option<Vec<u8>>) -> Self {
        let zeros = vec![0f32; model.manifest.model.input.len()];
        let _ = model.probabilities(&zeros);
        let label = model.label();
        Self { model, label, ground_truth: ground_truth.filter(|g| g.len() == VOXELS), report: ReconstructReport::default() }
    }

    pub fn reconstruct(&mut self, scan: &Scan) -> Result<Reconstruction, ModelError> {
        let scan_complete = Instant::now();
        let input = scan_input(scan, &self.model.manifest.model.input)?;
        let probability = self.model.probabilities(&input);
        let inference = scan_complete.elapsed();
        let threshold = self.model.manifest.threshold.miou;
        let occupancy: Vec<u8> = probability.iter().map(|&p| u8::from(p >= threshold)).collect();
        let iou = self.ground_truth.as_ref().map(|g| Confusion::of(&probability, g, threshold).iou());
        Ok(Reconstruction {
            scan_seq: scan.seq,
            start_ns: scan.start_ns,
            end_ns: scan.end_ns,
            threshold,
            occupancy,
            probability,
            model: self.label.clone(),
            iou,
            scan_complete,
            inference,
        })
    }
}

impl crate::stage::Stage for Reconstructor {
    type In = ScanOutput;
    type Out = NodeOutput;
    fn process(&mut self, item: ScanOutput, out: &mut Vec<NodeOutput>) {
        let ScanOutput::Scan(scan) = item else {
            out.push(item.into());
            return;
        };
        match self.reconstruct(&scan) {
            Ok(r) => {
                self.report.reconstructed += 1;
                self.report.inference.push(r.inference);
                match r.iou {
                    Some(iou) => {
                        self.report.ious.push(iou);
                        tracing::info!("scan {}: {} occupied voxels, IoU {iou:.3} against the ground truth ({:.0} ms)", r.scan_seq, r.occupancy.iter().filter(|&&v| v == 1).count(), r.inference.as_secs_f64() * 1e3);
                    }
                    None => tracing::info!("scan {}: {} occupied voxels ({:.0} ms)", r.scan_seq, r.occupancy.iter().filter(|&&v| v == 1).count(), r.inference.as_secs_f64() * 1e3),
                }
                out.push(NodeOutput::Voxels(r));
            }
            Err(e) => {
                tracing::warn!("{e}");
                self.report.rejected.push(e.to_string());
            }
        }
        out.push(NodeOutput::Scan(scan));
    }
}
