//! Training: focal loss, Adam, a checkpoint every epoch (`--resume` continues from it), a metrics
//! CSV row per epoch, and p* chosen on the validation split at the end.
//!
//! No augmentation: for Pos/Neg frames none is label-consistent without camera geometry (a
//! horizontal flip plus time reversal mirrors the object but swaps event polarity).

use super::data::{Sample, load_split};
use super::loss::FocalLoss;
use super::metrics::{best, sweep, sweep_thresholds};
use super::{BackendKind, Manifest, ModelConfig, ModelError, Thresholds, VOXELS, VoxelNet, load_weights, probabilities, save_weights};
use crate::dataset::{Dataset, Split};
use crate::frame::{FrameMode, Representation};
use crate::sim::Rng;
use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// `evox train --config F`: a named model config with the ablation's switches, and the schedule.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// "cpu" or "paper".
    pub preset: String,
    /// Overrides of the preset (the ablation's rows).
    pub mode: Option<FrameMode>,
    pub representation: Option<Representation>,
    pub eca: Option<bool>,
    /// Dataset root (SynthEVox3D layout).
    pub data: PathBuf,
    /// Model directory written.
    pub out: PathBuf,
    pub epochs: usize,
    pub batch: usize,
    pub lr: f64,
    pub beta_1: f32,
    pub beta_2: f32,
    pub seed: u64,
    /// Data-loading threads.
    pub workers: usize,
    /// At most this many samples per split (0 = all): for smoke runs and tests.
    pub limit: usize,
    pub loss: FocalLoss,
    pub backend: BackendKind,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            preset: "cpu".into(),
            mode: None,
            representation: None,
            eca: None,
            data: "data/tiny".into(),
            out: "models/evox-cpu".into(),
            epochs: 6,
            batch: 4,
            lr: 1e-3,
            beta_1: 0.9,
            beta_2: 0.999,
            seed: 1,
            workers: 2,
            limit: 0,
            loss: FocalLoss::default(),
            backend: BackendKind::Flex,
        }
    }
}

impl TrainConfig {
    pub fn load(path: &Path) -> Result<Self, ModelError> {
        let text = std::fs::read_to_string(path).map_err(|e| super::file_err(path, e))?;
        let cfg: Self = toml::from_str(&text).map_err(|e| super::file_err(path, e.message()))?;
        cfg.model_config().map_err(|e| super::file_err(path, e))?;
        if cfg.epochs == 0 || cfg.batch == 0 || !(cfg.lr > 0.0) {
            return Err(super::file_err(path, "epochs, batch and lr must be positive"));
        }
        Ok(cfg)
    }

    /// The preset with this config's overrides.
    pub fn model_config(&self) -> Result<ModelConfig, ModelError> {
        let mut m = ModelConfig::named(&self.preset).ok_or_else(|| ModelError::Config(format!("preset = {:?}: expected \"cpu\" or \"paper\"", self.preset)))?;
        if let Some(mode) = self.mode {
            m.input.mode = mode;
        }
        if let Some(r) = self.representation {
            m.input.representation = r;
        }
        if let Some(e) = self.eca {
            m.eca = e;
        }
        m.validate()?;
        Ok(m)
    }

    fn limit(&self) -> Option<usize> {
        (self.limit > 0).then_some(self.limit)
    }
}

/// One row of `metrics.csv`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EpochMetrics {
    pub epoch: usize,
    pub train_loss: f64,
    pub val_loss: f64,
    pub val_miou: f64,
    pub val_fscore: f64,
    pub threshold: f32,
    pub seconds: f64,
}

/// What training reports as it goes (for progress bars).
#[derive(Debug, Clone)]
pub enum TrainEvent {
    Loading { split: Split, total: usize },
    Loaded,
    Epoch { epoch: usize, batches: usize },
    Batch { loss: f64, samples_per_s: f64 },
    EpochDone(EpochMetrics),
}

/// Where a run left off: written after every epoch.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
struct State {
    epochs_done: usize,
    seconds: f64,
}

/// The result of a whole run.
#[derive(Debug, Clone)]
pub struct TrainSummary {
    pub manifest: Manifest,
    pub metrics: Vec<EpochMetrics>,
    pub train_samples: usize,
    pub val_samples: usize,
    pub seconds: f64,
}

fn io_err(path: &Path) -> impl Fn(std::io::Error) -> ModelError + '_ {
    move |e| super::file_err(path, e)
}

/// Focal loss of a batch; `net` decides whether gradients are tracked.
pub fn batch_loss(net: &VoxelNet, cfg: &ModelConfig, loss: &FocalLoss, batch: &[&Sample], device: &Device) -> Tensor<1> {
    let input: Vec<f32> = batch.iter().flat_map(|s| s.input.iter().copied()).collect();
    let target: Vec<f32> = batch.iter().flat_map(|s| s.target.iter().map(|&v| f32::from(v))).collect();
    let x = Tensor::<5>::from_data(TensorData::new(input, cfg.input.dims(batch.len())), device);
    let y = Tensor::<5>::from_data(TensorData::new(target, [batch.len(), 1, 32, 32, 32]), device);
    loss.forward(net.forward(x), y)
}

/// Probabilities for every sample, in batches.
pub fn predict(net: &VoxelNet, cfg: &ModelConfig, samples: &[Sample], batch: usize, device: &Device) -> Vec<Vec<f32>> {
    let mut out = Vec::with_capacity(samples.len());
    for chunk in samples.chunks(batch.max(1)) {
        let input: Vec<f32> = chunk.iter().flat_map(|s| s.input.iter().copied()).collect();
        let probs = probabilities(net, &cfg.input, &input, device);
        out.extend(probs.chunks(VOXELS).map(<[f32]>::to_vec));
    }
    out
}

/// The threshold sweep over `samples` given their probabilities.
pub fn sweep_samples(samples: &[Sample], probs: &[Vec<f32>]) -> Vec<super::metrics::SweepPoint> {
    let pairs: Vec<(&[f32], &[u8])> = probs.iter().zip(samples).map(|(p, s)| (p.as_slice(), s.target.as_slice())).collect();
    sweep(&pairs, &sweep_thresholds())
}

/// Trains (or, with `resume`, continues) the model of `cfg` into `cfg.out`.
pub fn train(cfg: &TrainConfig, resume: bool, report: &(dyn Fn(TrainEvent) + Sync)) -> anyhow::Result<TrainSummary> {
    let model_cfg = cfg.model_config()?;
    let ds = Dataset::open(&cfg.data)?;
    let load = |split| -> anyhow::Result<Vec<Sample>> {
        report(TrainEvent::Loading { split, total: ds.split(split).take(cfg.limit().unwrap_or(usize::MAX)).count() });
        let (samples, errors) = load_split(&ds, split, &model_cfg.input, cfg.limit(), cfg.workers, &|| report(TrainEvent::Loaded));
        if !errors.is_empty() {
            anyhow::bail!("{} {} samples could not be read:\n  {}", errors.len(), split.as_str(), errors.join("\n  "));
        }
        if samples.is_empty() {
            anyhow::bail!("{}: no {} samples", cfg.data.display(), split.as_str());
        }
        Ok(samples)
    };
    let train_set = load(Split::Train)?;
    let val_set = load(Split::Val)?;

    let out = &cfg.out;
    let ckpt = out.join("checkpoint");
    std::fs::create_dir_all(&ckpt).map_err(io_err(&ckpt))?;
    let device = cfg.backend.device().autodiff();
    device.seed(cfg.seed);
    let mut net = model_cfg.init(&device)?;
    let mut optim = AdamConfig::new().with_beta_1(cfg.beta_1).with_beta_2(cfg.beta_2).init();
    let (state_path, metrics_path) = (ckpt.join("state.toml"), out.join("metrics.csv"));
    let mut state = State::default();
    let mut metrics = Vec::new();
    if resume && state_path.exists() {
        let text = std::fs::read_to_string(&state_path).map_err(io_err(&state_path))?;
        state = toml::from_str(&text).map_err(|e| super::file_err(&state_path, e.message()))?;
        net = load_weights(net, &ckpt.join("model.bpk"))?;
        optim = optim.load(ckpt.join("optim.bpk")).map_err(|e| super::file_err(&ckpt.join("optim.bpk"), e))?;
        metrics = read_metrics(&metrics_path)?;
        metrics.truncate(state.epochs_done);
    } else if resume {
        tracing::warn!("{}: no checkpoint; starting from scratch", state_path.display());
    }

    let mut rng = Rng::new(cfg.seed);
    for _ in 0..state.epochs_done {
        shuffled(&mut rng, train_set.len()); // the same order a run without a stop would have used
    }
    for epoch in state.epochs_done..cfg.epochs {
        let started = Instant::now();
        let order = shuffled(&mut rng, train_set.len());
        let batches: Vec<Vec<&Sample>> = order.chunks(cfg.batch).map(|c| c.iter().map(|&i| &train_set[i]).collect()).collect();
        report(TrainEvent::Epoch { epoch: epoch + 1, batches: batches.len() });
        let (mut total, mut seen) = (0.0, 0usize);
        for batch in &batches {
            let loss = batch_loss(&net, &model_cfg, &cfg.loss, batch, &device);
            let value = f64::from(loss.clone().into_scalar::<f32>());
            let grads = GradientsParams::from_grads(loss.backward(), &net);
            net = optim.step(cfg.lr, net, grads);
            total += value * batch.len() as f64;
            seen += batch.len();
            report(TrainEvent::Batch { loss: value, samples_per_s: seen as f64 / started.elapsed().as_secs_f64() });
        }
        let valid = net.valid();
        let plain = device.clone().without_autodiff();
        let val_loss = val_set.chunks(cfg.batch).map(|c| f64::from(batch_loss(&valid, &model_cfg, &cfg.loss, &c.iter().collect::<Vec<_>>(), &plain).into_scalar::<f32>()) * c.len() as f64).sum::<f64>()
            / val_set.len() as f64;
        let probs = predict(&valid, &model_cfg, &val_set, cfg.batch, &plain);
        let (by_iou, _) = best(&sweep_samples(&val_set, &probs));
        let m = EpochMetrics {
            epoch: epoch + 1,
            train_loss: total / seen as f64,
            val_loss,
            val_miou: by_iou.miou,
            val_fscore: by_iou.fscore,
            threshold: by_iou.threshold,
            seconds: started.elapsed().as_secs_f64(),
        };
        metrics.push(m);
        state = State { epochs_done: epoch + 1, seconds: state.seconds + m.seconds };
        save_weights(&net, &ckpt.join("model.bpk"))?;
        optim.save(ckpt.join("optim.bpk")).map_err(|e| super::file_err(&ckpt.join("optim.bpk"), e))?;
        write_metrics(&metrics_path, &metrics)?;
        std::fs::write(&state_path, toml::to_string(&state)?).map_err(io_err(&state_path))?;
        report(TrainEvent::EpochDone(m));
    }

    // p* on the validation split (the Optimal Binarization Threshold Selection Principle).
    let valid = net.valid();
    let plain = device.clone().without_autodiff();
    let probs = predict(&valid, &model_cfg, &val_set, cfg.batch, &plain);
    let (by_iou, by_f) = best(&sweep_samples(&val_set, &probs));
    let manifest = Manifest {
        model: model_cfg,
        threshold: Thresholds { miou: by_iou.threshold, fscore: by_f.threshold, chosen_on: format!("val split of {}", cfg.data.display()) },
    };
    save_weights(&valid, &out.join(super::WEIGHTS))?;
    manifest.save(out)?;
    Ok(TrainSummary { manifest, metrics, train_samples: train_set.len(), val_samples: val_set.len(), seconds: state.seconds })
}

fn shuffled(rng: &mut Rng, n: usize) -> Vec<usize> {
    let mut v: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        v.swap(i, (rng.next_u64() % (i as u64 + 1)) as usize);
    }
    v
}

const METRICS_HEADER: &str = "epoch,train_loss,val_loss,val_miou,val_fscore,threshold,seconds";

fn write_metrics(path: &Path, rows: &[EpochMetrics]) -> Result<(), ModelError> {
    let mut text = format!("{METRICS_HEADER}\n");
    for m in rows {
        text.push_str(&format!("{},{:.6},{:.6},{:.4},{:.4},{:.2},{:.1}\n", m.epoch, m.train_loss, m.val_loss, m.val_miou, m.val_fscore, m.threshold, m.seconds));
    }
    std::fs::write(path, text).map_err(io_err(path))
}

fn read_metrics(path: &Path) -> Result<Vec<EpochMetrics>, ModelError> {
    let Ok(text) = std::fs::read_to_string(path) else { return Ok(Vec::new()) };
    let bad = |n: usize| super::file_err(path, format!("line {}: expected {METRICS_HEADER}", n + 1));
    text.lines()
        .enumerate()
        .skip(1)
        .map(|(n, line)| {
            let v: Vec<f64> = line.split(',').map(|c| c.parse::<f64>()).collect::<Result<_, _>>().map_err(|_| bad(n))?;
            let [epoch, train_loss, val_loss, val_miou, val_fscore, threshold, seconds] = v[..] else { return Err(bad(n)) };
            Ok(EpochMetrics { epoch: epoch as usize, train_loss, val_loss, val_miou, val_fscore, threshold: threshold as f32, seconds })
        })
        .collect()
}
