//! The node's reconstruction stage: every complete scan through the model once, binarised at the
//! model's p*. Frames and scans pass through for sinks that want them.

use crate::model::metrics::Confusion;
use crate::model::{Model, ModelError, VOXELS};
use crate::payload::{NodeOutput, Reconstruction, Scan, ScanOutput};
use std::time::{Duration, Instant};

/// Counters of the reconstruction stage; their size does not grow with the run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ReconstructReport {
    pub reconstructed: u64,
    /// Scans the model could not read (wrong size or mode); each is logged, the first kept.
    pub rejected: u64,
    pub first_rejection: Option<String>,
    pub inference: LatencyHistogram,
    /// Scans compared with the recording's ground truth, and the sum of their IoUs.
    pub iou_scans: u64,
    pub iou_sum: f64,
    /// The same for the fused grids, and how often fusion started again.
    pub fused_iou_scans: u64,
    pub fused_iou_sum: f64,
    pub fusion_resets: u64,
}

impl ReconstructReport {
    pub fn mean_iou(&self) -> Option<f64> {
        (self.iou_scans > 0).then(|| self.iou_sum / self.iou_scans as f64)
    }

    pub fn mean_fused_iou(&self) -> Option<f64> {
        (self.fused_iou_scans > 0).then(|| self.fused_iou_sum / self.fused_iou_scans as f64)
    }
}

/// Durations in log-spaced buckets (5% wide, 10 µs to about 100 s): quantiles within 5%, in
/// constant memory however long the node runs.
#[derive(Debug, Clone, PartialEq)]
pub struct LatencyHistogram {
    counts: Vec<u64>,
    n: u64,
}

const BUCKET_RATIO: f64 = 1.05;
const BUCKET_FLOOR_S: f64 = 1e-5;
const BUCKETS: usize = 330;

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self { counts: vec![0; BUCKETS], n: 0 }
    }
}

impl LatencyHistogram {
    pub fn record(&mut self, d: Duration) {
        let s = d.as_secs_f64().max(BUCKET_FLOOR_S);
        let i = ((s / BUCKET_FLOOR_S).ln() / BUCKET_RATIO.ln()) as usize;
        self.counts[i.min(BUCKETS - 1)] += 1;
        self.n += 1;
    }

    pub fn len(&self) -> u64 {
        self.n
    }

    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The q-quantile (0..=1), as its bucket's geometric middle; None before any record.
    pub fn quantile(&self, q: f64) -> Option<Duration> {
        let rank = ((self.n as f64 - 1.0) * q.clamp(0.0, 1.0)).round() as u64;
        let mut seen = 0;
        for (i, &c) in self.counts.iter().enumerate() {
            seen += c;
            if c > 0 && seen > rank {
                return Some(Duration::from_secs_f64(BUCKET_FLOOR_S * BUCKET_RATIO.powf(i as f64 + 0.5)));
            }
        }
        None
    }
}

/// The model on its own workers. A node has one, shared by all its cameras' streams
/// ([`StreamState`]): the model is loaded once and its scans are run one at a time.
pub struct Reconstructor {
    model: Model,
    /// The model's own workers: fewer than the CPUs by default, so the threads that publish a
    /// grid are not queued behind the model's (see `model.threads`).
    pool: rayon::ThreadPool,
    label: String,
}

impl Reconstructor {
    /// Loads nothing: `model` is loaded already. Starts `threads` workers for it and runs one
    /// warm-up inference there, so the first scan does not pay for allocation and kernel set-up.
    pub fn new(model: Model, threads: usize) -> Result<Self, ModelError> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads.max(1))
            .thread_name(|i| format!("evox-model-{i}"))
            .build()
            .map_err(|e| ModelError::Threads { threads, reason: e.to_string() })?;
        let zeros = vec![0f32; model.manifest.model.input.len()];
        let _ = pool.install(|| model.probabilities(&zeros));
        let label = model.label();
        Ok(Self { model, pool, label })
    }

    /// The model's worker threads.
    pub fn threads(&self) -> usize {
        self.pool.current_num_threads()
    }

    /// The scan's grid, binarised at the model's p* (no IoU: that is the stream's); the network's
    /// view turned by `quarter_turns` (`Model::scan_probabilities`).
    pub fn reconstruct(&self, scan: &Scan, quarter_turns: usize) -> Result<Reconstruction, ModelError> {
        let scan_complete = Instant::now();
        let model = &self.model;
        let probability = self.pool.install(|| model.scan_probabilities(scan, quarter_turns))?;
        let inference = scan_complete.elapsed();
        let threshold = self.model.manifest.threshold.miou;
        let occupancy: Vec<u8> = probability.iter().map(|&p| u8::from(p >= threshold)).collect();
        Ok(Reconstruction {
            scan_seq: scan.seq,
            start_ns: scan.start_ns,
            end_ns: scan.end_ns,
            stamp_ns: scan.stamp_ns,
            threshold,
            occupancy,
            probability,
            model: self.label.clone(),
            iou: None,
            crop: scan.crop,
            scan_complete,
            inference,
        })
    }
}

/// What the reconstruction keeps per camera: the recording's ground truth, the fusion over its
/// revolutions and its counters.
pub struct StreamState {
    ground_truth: Option<Vec<u8>>,
    fusion: crate::fusion::Fusion,
    warnings: crate::warnings::Warnings,
    pub report: ReconstructReport,
}

impl StreamState {
    /// A stream compared against `ground_truth` (when it is a whole grid), fused as `fusion` says.
    pub fn new(ground_truth: Option<Vec<u8>>, fusion: crate::fusion::FusionConfig) -> Self {
        Self { ground_truth: ground_truth.filter(|g| g.len() == VOXELS), fusion: crate::fusion::Fusion::new(fusion), warnings: Default::default(), report: ReconstructReport::default() }
    }

    /// One item of this stream's scan stage through `model`: a scan becomes its grid, then its
    /// fused grid (when fusion is on), then the scan itself; frames pass through.
    pub fn process(&mut self, model: &Reconstructor, item: ScanOutput, out: &mut Vec<NodeOutput>) {
        let ScanOutput::Scan(scan) = item else {
            out.push(item.into());
            return;
        };
        match model.reconstruct(&scan, self.fusion.quarter_turns(scan.seq, scan.start_ns)) {
            Ok(mut r) => {
                r.iou = self.ground_truth.as_ref().map(|g| Confusion::of(&r.probability, g, r.threshold).iou());
                self.report.reconstructed += 1;
                self.report.inference.record(r.inference);
                let occupied = r.occupancy.iter().filter(|&&v| v == 1).count();
                match r.iou {
                    Some(iou) => {
                        self.report.iou_scans += 1;
                        self.report.iou_sum += iou;
                        tracing::info!("scan {}: {occupied} occupied voxels, IoU {iou:.3} against the ground truth ({:.0} ms)", r.scan_seq, r.inference.as_secs_f64() * 1e3);
                    }
                    None => tracing::info!("scan {}: {occupied} occupied voxels ({:.0} ms)", r.scan_seq, r.inference.as_secs_f64() * 1e3),
                }
                let (fused, reset) = self.fusion.add(&r);
                out.push(NodeOutput::Voxels(r));
                if let Some(reset) = reset {
                    self.report.fusion_resets += 1;
                    tracing::info!("fusion starts again: {reset:?}");
                }
                if let Some(mut f) = fused {
                    if let Some(g) = &self.ground_truth {
                        let iou = Confusion::of(&f.probability, g, f.threshold).iou();
                        f.iou = Some(iou);
                        self.report.fused_iou_scans += 1;
                        self.report.fused_iou_sum += iou;
                        tracing::info!("scan {}: fused over {} scan(s), IoU {iou:.3}", f.scan_seq, self.fusion.len());
                    }
                    out.push(NodeOutput::Fused(f));
                }
            }
            Err(e) => {
                self.warnings.warn("scans the model could not read", || e.to_string());
                self.report.rejected += 1;
                self.report.first_rejection.get_or_insert_with(|| e.to_string());
            }
        }
        out.push(NodeOutput::Scan(scan));
    }

    /// End of stream.
    pub fn finish(&mut self) {
        self.warnings.flush();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::tests::{one_at_a_time, tiny};
    use crate::model::{Manifest, Thresholds};
    use burn::module::Module;
    use burn::tensor::Device;

    #[test]
    fn the_reconstructor_runs_the_model_on_its_own_workers_with_the_same_result() {
        let _turn = one_at_a_time();
        let device = Device::flex();
        let cfg = tiny(10);
        let spec = cfg.input.clone();
        let net = cfg.init(&device).unwrap().valid();
        let manifest = Manifest { model: cfg, threshold: Thresholds { miou: 0.3, fscore: 0.3, chosen_on: "test".into() } };
        let model = Model { manifest, net, device, dir: "tiny".into() };
        let (frames, channels, size) = (spec.frames, spec.channels(), spec.size);
        let mut rng = crate::sim::Rng::new(9);
        let data: Vec<f32> = (0..frames * channels * size * size).map(|_| (rng.next_u64() % 1000) as f32 / 1000.0).collect();
        let scan = Scan { seq: 4, start_ns: 0, end_ns: 1, frames, channels, height: size, width: size, events: 0, padded: 0, data, stamp_ns: 1, crop: Default::default() };
        let on_every_cpu = model.probabilities(&crate::model::scan_input(&scan, &spec).unwrap());
        for threads in [1, 3] {
            let model = Model { manifest: model.manifest.clone(), net: model.net.clone(), device: model.device.clone(), dir: model.dir.clone() };
            let r = Reconstructor::new(model, threads).unwrap();
            assert_eq!(r.threads(), threads);
            let grid = r.reconstruct(&scan, 0).unwrap();
            assert_eq!(grid.scan_seq, 4);
            let worst = grid.probability.iter().zip(&on_every_cpu).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
            assert!(worst <= 1e-6, "{threads} workers: probabilities differ by up to {worst}");
            let occupied: Vec<u8> = grid.probability.iter().map(|&p| u8::from(p >= 0.3)).collect();
            assert_eq!(grid.occupancy, occupied);
        }
    }

    #[test]
    fn the_latency_histogram_keeps_quantiles_within_its_bucket_width_in_fixed_memory() {
        let mut h = LatencyHistogram::default();
        assert_eq!(h.quantile(0.5), None);
        for ms in 1..=1000u64 {
            h.record(Duration::from_millis(ms));
        }
        for (q, want) in [(0.5, 500.0), (0.99, 990.0), (0.0, 1.0)] {
            let got = h.quantile(q).unwrap().as_secs_f64() * 1e3;
            assert!((got / want - 1.0).abs() < 0.05, "q{q}: {got} ms, want {want}");
        }
        h.record(Duration::from_secs(100_000));
        h.record(Duration::ZERO);
        assert_eq!((h.len(), h.counts.len()), (1002, BUCKETS));
    }
}
