//! Training, the room of everything that only training and evaluation need: focal loss
//! ([`loss`]), the input cache of a dataset's scans ([`data`]), evaluation reports ([`eval`]), Adam with a cosine learning-rate schedule, a checkpoint every epoch
//! (`--resume` continues from it, across sessions), the best-validation weights kept, a metrics
//! CSV row per epoch, and p* chosen on the validation split at the end.
//!
//! Augmentation keeps the label consistent without camera geometry: a quarter-turn shift of the
//! scan with the label turned to match ([`data::turn_sample`], exact), and the mirror image
//! ([`data::mirror_sample`]): a horizontal flip plus time reversal mirrors the object and swaps
//! event polarity, so it is made from the scan's input in the opposite polarity, loaded beside it
//! (close, not exact: test `a_mirrored_scan_is_the_scan_of_the_mirrored_object`).

pub mod data;
pub mod eval;
pub mod loss;

use crate::model::infer::{input_tensor, probabilities_of};
use crate::model::metrics::{SweepPoint, best, sweep, sweep_thresholds};
use crate::model::{BackendKind, InputSpec, Manifest, ModelConfig, ModelError, Thresholds, VOXELS, VoxelNet, WEIGHTS, load_weights, save_weights};
use data::{Sample, SplitLoad, mirror_sample, turn_sample};
use loss::FocalLoss;
use crate::dataset::{Dataset, Split};
use crate::frame::{FrameMode, Representation};
use crate::sim::Rng;
use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};
use std::borrow::Cow;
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
    /// Which part of the sensor the frames show (the presets: `object`).
    pub fit: Option<crate::frame::Fit>,
    /// Wider channels than the preset's (with `init`: the init model widened, [`crate::model::widen`]).
    pub stem_width: Option<usize>,
    pub widths: Option<[usize; 4]>,
    pub decoder: Option<[usize; 4]>,
    /// Dropout before the decoder and before its head, over the preset's.
    pub dropout: Option<f64>,
    /// Dataset root (SynthEVox3D layout).
    pub data: PathBuf,
    /// Model directory written.
    pub out: PathBuf,
    pub epochs: usize,
    pub batch: usize,
    /// Peak learning rate.
    pub lr: f64,
    pub schedule: Schedule,
    /// Learning rate at the end of a cosine schedule.
    pub lr_min: f64,
    /// Shift each training scan by a random number of quarter turns, label turned to match.
    pub augment_quarter_turns: bool,
    /// Show half the training scans as the scan of the mirrored object ([`crate::model::mirror_input`],
    /// from the scan's input in the opposite polarity, which is loaded too), label mirrored to match.
    pub augment_mirror: bool,
    pub beta_1: f32,
    pub beta_2: f32,
    pub seed: u64,
    /// Data-loading threads.
    pub workers: usize,
    /// Copies of the network that each take an even share of every batch, side by side on rayon's
    /// pool; their gradients are summed into one step. One copy's single-threaded stretches (small
    /// ops, the autodiff bookkeeping) then overlap another's work, so both cores stay busy. 1 = no copies.
    pub replicas: usize,
    /// Start from the weights of this model directory (fine-tuning) instead of a fresh network,
    /// with a fresh optimiser and schedule; ignored when `--resume` finds a checkpoint.
    pub init: Option<PathBuf>,
    /// At most this many samples per split (0 = all): for smoke runs and tests.
    pub limit: usize,
    pub loss: FocalLoss,
    pub backend: BackendKind,
    /// The data this run makes where `data` lacks it (`[[generate]]`): each request is an
    /// `evox simulate --preset tiny --format inputs` of this run's inputs, resumed where it stopped.
    pub generate: Vec<GenerateRequest>,
}

/// One `[[generate]]` request of a training config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GenerateRequest {
    pub seed: u64,
    pub per_category: usize,
    #[serde(default)]
    pub composites: usize,
    /// Only this split (all three when absent).
    #[serde(default)]
    pub split: Option<Split>,
    /// A file of appearance ranges (`config/appearance/`); the training ranges when absent.
    #[serde(default)]
    pub appearance: Option<PathBuf>,
    /// Sensor width and height, pixels, for every sample (as `evox simulate --size`); drawn per
    /// sample when absent.
    #[serde(default)]
    pub size: Option<u32>,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            preset: "cpu".into(),
            mode: None,
            representation: None,
            eca: None,
            fit: None,
            stem_width: None,
            widths: None,
            decoder: None,
            dropout: None,
            data: "data/tiny".into(),
            out: "models/evox-cpu".into(),
            epochs: 6,
            batch: 4,
            lr: 1e-3,
            schedule: Schedule::Cosine,
            lr_min: 2e-5,
            augment_quarter_turns: true,
            augment_mirror: false,
            beta_1: 0.9,
            beta_2: 0.999,
            seed: 1,
            workers: 2,
            replicas: 2,
            init: None,
            limit: 0,
            loss: FocalLoss::default(),
            backend: BackendKind::Flex,
            generate: Vec::new(),
        }
    }
}

/// How the learning rate changes over a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Schedule {
    Constant,
    /// From `lr` down to `lr_min` along half a cosine, per batch, over all epochs.
    Cosine,
}

impl TrainConfig {
    pub fn load(path: &Path) -> Result<Self, ModelError> {
        let text = crate::text::read(path, crate::text::Syntax::Brackets)?;
        let cfg: Self = toml::from_str(&text).map_err(|e| ModelError::file(path, e.message()))?;
        cfg.validate().map_err(|e| ModelError::file(path, e))?;
        Ok(cfg)
    }

    /// Checks the schedule and the model; call again after overriding fields.
    pub fn validate(&self) -> Result<(), ModelError> {
        let m = self.model_config()?;
        if self.epochs == 0 || self.batch == 0 || self.replicas == 0 || self.lr.is_nan() || self.lr <= 0.0 || !(self.lr_min >= 0.0 && self.lr_min <= self.lr) {
            return Err(ModelError::Config("epochs, batch, replicas and lr must be positive, and 0 <= lr_min <= lr".into()));
        }
        if self.augment_mirror && m.input.mirror_partner().is_none() {
            return Err(ModelError::Config(format!("augment_mirror needs a frame mode whose mirror image has a partner (pos, neg, any, sep), not {:?}", m.input.mode)));
        }
        if self.augment_quarter_turns && !m.input.quarter_turns_divide() {
            return Err(ModelError::Config(format!(
                "augment_quarter_turns needs a quarter turn to be whole network frames: input.frames = {} / time_pool = {} gives {} frames, not a multiple of 4",
                m.input.frames,
                m.input.time_pool,
                m.input.depth()
            )));
        }
        Ok(())
    }

    /// Learning rate at `progress` in [0, 1] of the whole run.
    pub fn lr_at(&self, progress: f64) -> f64 {
        match self.schedule {
            Schedule::Constant => self.lr,
            Schedule::Cosine => self.lr_min + 0.5 * (self.lr - self.lr_min) * (1.0 + (std::f64::consts::PI * progress.clamp(0.0, 1.0)).cos()),
        }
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
        if let Some(f) = self.fit {
            m.input.fit = f;
        }
        m.stem_width = self.stem_width.unwrap_or(m.stem_width);
        m.widths = self.widths.unwrap_or(m.widths);
        m.decoder = self.decoder.unwrap_or(m.decoder);
        m.dropout = self.dropout.unwrap_or(m.dropout);
        m.validate()?;
        Ok(m)
    }

    /// The rig model's training setting as far as its inputs go: the `cpu` preset with the mirror
    /// augmentation (what `--format inputs` stores by default).
    pub fn rig_inputs() -> Self {
        Self { preset: "cpu".into(), augment_mirror: true, ..Self::default() }
    }

    /// The inputs this run reads: the model's, and its mirror partner's with `augment_mirror`.
    pub fn input_specs(&self) -> Result<Vec<InputSpec>, ModelError> {
        let input = self.model_config()?.input;
        let partner = input.mirror_partner().filter(|_| self.augment_mirror);
        Ok(std::iter::once(input).chain(partner).collect())
    }

    fn limit(&self) -> Option<usize> {
        (self.limit > 0).then_some(self.limit)
    }
}

/// One row of `metrics.csv`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EpochMetrics {
    pub epoch: usize,
    /// Learning rate at the end of the epoch.
    pub lr: f64,
    pub train_loss: f64,
    pub val_loss: f64,
    pub val_miou: f64,
    pub val_fscore: f64,
    pub threshold: f32,
    pub seconds: f64,
    /// Training samples per second (the network only: inputs come from the cache).
    pub samples_per_s: f64,
}

/// What training reports as it goes (for progress bars).
#[derive(Debug, Clone)]
pub enum TrainEvent {
    /// Making a `[[generate]]` request's samples (those there already are kept).
    Generating { seed: u64, total: usize },
    Generated,
    Loading { split: Split, total: usize },
    Loaded,
    Epoch { epoch: usize, batches: usize },
    /// `eta_s`: seconds until the last epoch ends at this epoch's rate (validation not included).
    Batch { loss: f64, samples_per_s: f64, eta_s: f64 },
    EpochDone(EpochMetrics),
}

/// Where a run left off: written after every epoch.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
struct State {
    epochs_done: usize,
    seconds: f64,
    /// Best validation mIoU so far and its epoch (its weights are in `best.bpk`).
    #[serde(default)]
    best_miou: f64,
    #[serde(default)]
    best_epoch: usize,
}

/// How `train` runs besides its config.
#[derive(Debug, Clone, Copy, Default)]
pub struct RunOptions {
    /// Continue from the checkpoint in `out`.
    pub resume: bool,
    /// Commit the checkpoint to git once this much training would otherwise be at risk.
    pub commit_every: Option<std::time::Duration>,
}

/// Steps over which a re-warmed optimiser's learning rate rises from 0 to the schedule's: a fresh
/// Adam's first steps move every weight by about the learning rate, whatever its gradient.
const REWARM_STEPS: usize = 200;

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
    move |e| ModelError::file(path, e)
}

/// Logits and focal loss of a batch of (input, target) pairs; `net` decides whether gradients are
/// tracked.
pub fn batch_forward(net: &VoxelNet, cfg: &ModelConfig, loss: &FocalLoss, batch: &[(&[f32], &[u8])], device: &Device) -> (Tensor<5>, Tensor<1>) {
    let input: Vec<f32> = batch.iter().flat_map(|s| s.0.iter().copied()).collect();
    let target: Vec<f32> = batch.iter().flat_map(|s| s.1.iter().map(|&v| f32::from(v))).collect();
    let x = input_tensor(&cfg.input, &input, device);
    let y = Tensor::<5>::from_data(TensorData::new(target, [batch.len(), 1, 32, 32, 32]), device);
    let logits = net.forward(x);
    (logits.clone(), loss.forward(logits, y))
}

/// The validation pass: one forward pass per batch gives both the mean loss and the
/// probabilities. The batches run side by side on rayon's pool (inference needs no copies of the
/// network).
pub fn validation_pass(net: &VoxelNet, cfg: &ModelConfig, loss: &FocalLoss, samples: &[Sample], batch: usize, device: &Device) -> (f64, Vec<Vec<f32>>) {
    use rayon::prelude::*;
    let parts: Vec<(f64, Vec<f32>)> = samples
        .par_chunks(batch.max(1))
        .map(|chunk| {
            let pairs: Vec<(&[f32], &[u8])> = chunk.iter().map(|s| (s.input.as_slice(), s.target.as_slice())).collect();
            let (logits, l) = batch_forward(net, cfg, loss, &pairs, device);
            let p = probabilities_of(logits);
            (f64::from(l.into_scalar::<f32>()) * chunk.len() as f64, p)
        })
        .collect();
    let total: f64 = parts.iter().map(|p| p.0).sum();
    (total / samples.len().max(1) as f64, parts.iter().flat_map(|p| p.1.chunks(VOXELS).map(<[f32]>::to_vec)).collect())
}

/// One training step's loss and gradients, the batch shared out among `replicas` copies of `net`
/// running side by side on rayon's pool. Each copy's loss is weighted by its share of the batch, so the summed
/// gradients are those of the whole batch's mean loss (batch-norm statistics are per share, and
/// burn's `RunningState` averages the copies' running statistics).
pub(crate) fn data_parallel_step(net: &VoxelNet, cfg: &ModelConfig, loss: &FocalLoss, batch: &[(&[f32], &[u8])], replicas: usize, device: &Device) -> (f64, GradientsParams) {
    use rayon::prelude::*;
    let share = batch.len().div_ceil(replicas.clamp(1, batch.len().max(1)));
    // On rayon's pool, so that each copy's thread also runs the kernels it splits up: no more
    // threads than cores, and no core idles while one copy is in a single-threaded stretch.
    let parts: Vec<(f64, GradientsParams)> = batch
        .par_chunks(share)
        .map(|part| {
            // A fork has its own autodiff leaves (same parameter ids), so the copies' graphs stay apart.
            let replica = net.clone().fork(device);
            let weight = part.len() as f64 / batch.len() as f64;
            let (_, l) = batch_forward(&replica, cfg, loss, part, device);
            let value = f64::from(l.clone().into_scalar::<f32>()) * weight;
            let grads = GradientsParams::from_grads((l * weight as f32).backward(), &replica);
            (value, grads)
        })
        .collect();
    let mut parts = parts.into_iter();
    let (mut value, mut grads) = parts.next().expect("a batch has at least one sample");
    for (v, mut g) in parts {
        value += v;
        net.visit(&mut SumGradients { into: &mut grads, from: &mut g });
    }
    (value, grads)
}

/// Adds one copy's gradients into another's, parameter by parameter.
struct SumGradients<'a> {
    into: &'a mut GradientsParams,
    from: &'a mut GradientsParams,
}

impl ModuleVisitor for SumGradients<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.from.remove::<D>(param.id) {
            let sum = match self.into.remove::<D>(param.id) {
                Some(a) => a + g,
                None => g,
            };
            self.into.register(param.id, sum);
        }
    }
}

/// The threshold sweep over `samples` given their probabilities.
pub fn sweep_samples(samples: &[Sample], probs: &[Vec<f32>]) -> Vec<SweepPoint> {
    let pairs: Vec<(&[f32], &[u8])> = probs.iter().zip(samples).map(|(p, s)| (p.as_slice(), s.target.as_slice())).collect();
    sweep(&pairs, &sweep_thresholds())
}

/// A run's checkpoint directory: the last epoch's weights and optimiser state, the best
/// epoch's weights, the progress, and the metrics CSV beside it.
struct Checkpoint {
    weights: PathBuf,
    optim: PathBuf,
    best: PathBuf,
    state: PathBuf,
    metrics: PathBuf,
}

/// A saved run as [`Checkpoint::resume`] reads it back: weights, optimiser, progress and metrics.
type Resumed = (VoxelNet, Option<ModuleOptimizer>, State, Vec<EpochMetrics>);

impl Checkpoint {
    fn create(out: &Path) -> crate::model::Result<Self> {
        let dir = out.join("checkpoint");
        std::fs::create_dir_all(&dir).map_err(io_err(&dir))?;
        Ok(Self { weights: dir.join("model.bpk"), optim: dir.join("optim.bpk"), best: dir.join("best.bpk"), state: dir.join("state.toml"), metrics: out.join("metrics.csv") })
    }

    /// The saved run, if there is one: weights, optimiser (None where it is not there, as in a
    /// clone: only the weights are committed), progress and metrics so far.
    fn resume(&self, net: VoxelNet, optim: ModuleOptimizer) -> crate::model::Result<Option<Resumed>> {
        if !self.state.exists() {
            tracing::warn!("{}: no checkpoint; starting at epoch 1 (from `init` where the config names one)", self.state.display());
            return Ok(None);
        }
        let text = crate::text::read(&self.state, crate::text::Syntax::Brackets)?;
        let state: State = toml::from_str(&text).map_err(|e| ModelError::file(&self.state, e.message()))?;
        let net = load_weights(net, &self.weights)?;
        let optim = if self.optim.exists() {
            Some(optim.load(&self.optim).map_err(|e| ModelError::file(&self.optim, e))?)
        } else {
            tracing::info!("{}: no optimiser state (a checkpoint from git keeps the weights only); Adam re-warmed over {REWARM_STEPS} steps", self.optim.display());
            None
        };
        let mut metrics = read_metrics(&self.metrics)?;
        metrics.truncate(state.epochs_done);
        Ok(Some((net, optim, state, metrics)))
    }

    /// Writes the epoch's checkpoint. The best epoch's weights are `best.bpk` only while they differ
    /// from the last epoch's (`model.bpk`): never two copies of the same weights.
    fn save(&self, net: &VoxelNet, optim: &ModuleOptimizer, state: &State, metrics: &[EpochMetrics], improved: bool) -> crate::model::Result<()> {
        if improved {
            if self.best.exists() {
                std::fs::remove_file(&self.best).map_err(io_err(&self.best))?;
            }
        } else if !self.best.exists() && self.weights.exists() {
            // The weights being replaced were the best so far.
            std::fs::rename(&self.weights, &self.best).map_err(io_err(&self.best))?;
        }
        save_weights(net, &self.weights)?;
        optim.save(&self.optim).map_err(|e| ModelError::file(&self.optim, e))?;
        write_metrics(&self.metrics, metrics)?;
        let text = toml::to_string(state).map_err(|e| ModelError::file(&self.state, e))?;
        std::fs::write(&self.state, text).map_err(io_err(&self.state))
    }

    /// The best epoch's weights file.
    fn best_weights(&self) -> &Path {
        if self.best.exists() { &self.best } else { &self.weights }
    }

    /// Commits the checkpoint's weights, progress and metrics (never the optimiser state) to the
    /// git repository that holds them, and nothing else that is staged.
    fn commit(&self, state: &State, metrics: &[EpochMetrics]) -> crate::model::Result<()> {
        let dir = self.state.parent().expect("checkpoint folder");
        // Run in the checkpoint's folder, so git finds the repository that holds it.
        let (here, optim, csv) = (Path::new("."), ":(exclude)optim.bpk", Path::new("../metrics.csv"));
        let last = metrics.last().map_or(String::new(), |m| format!(", val mIoU {:.4}", m.val_miou));
        let message = format!("{}: checkpoint after epoch {}{last}", dir.display(), state.epochs_done);
        let git = |args: &[&dyn AsRef<std::ffi::OsStr>]| {
            let mut c = std::process::Command::new("git");
            c.current_dir(dir);
            for a in args {
                c.arg(a);
            }
            let out = c.output().map_err(|e| ModelError::file(dir, format!("git: {e}")))?;
            if out.status.success() { Ok(()) } else { Err(ModelError::file(dir, format!("git: {}", String::from_utf8_lossy(&out.stderr).trim()))) }
        };
        git(&[&"add", &"-A", &"-f", &"--", &here, &optim, &csv])?;
        git(&[&"commit", &"-q", &"-m", &message, &"--", &here, &csv])?;
        tracing::info!("{message}: committed");
        Ok(())
    }
}

/// What one pass over the training set did.
struct EpochPass {
    mean_loss: f64,
    samples: usize,
    /// The learning rate of its last step.
    lr: f64,
    /// Training only (validation not included).
    seconds: f64,
}

/// The training loop's fixed parts.
struct Run<'a> {
    cfg: &'a TrainConfig,
    model_cfg: &'a ModelConfig,
    train_set: &'a [Sample],
    /// With `augment_mirror`: each training sample's input in the opposite polarity, in the same order.
    mirror_partners: &'a [Sample],
    device: &'a Device,
    report: &'a (dyn Fn(TrainEvent) + Sync),
    /// The first step of a re-warmed optimiser (its learning rate rises over [`REWARM_STEPS`]).
    rewarm_from: Option<usize>,
}

impl Run<'_> {
    /// One epoch: the training set in a fresh order, each sample mirrored with probability 1/2 and
    /// turned by a random quarter turn when augmenting, one optimiser step per batch.
    fn epoch(&self, epoch: usize, mut net: VoxelNet, optim: &mut ModuleOptimizer) -> (VoxelNet, EpochPass) {
        let (cfg, n) = (self.cfg, self.train_set.len());
        let started = Instant::now();
        let batches_per_epoch = n.div_ceil(cfg.batch);
        let total_batches = (cfg.epochs * batches_per_epoch) as f64;
        // Each epoch draws from its own stream, so a resumed run continues exactly as one without a stop.
        let mut rng = Rng::derive(cfg.seed, epoch as u64);
        let order = shuffled(&mut rng, n);
        (self.report)(TrainEvent::Epoch { epoch: epoch + 1, batches: batches_per_epoch });
        let (mut total, mut seen, mut lr) = (0.0, 0usize, cfg.lr);
        for (b, idx) in order.chunks(cfg.batch).enumerate() {
            let turned: Vec<(Vec<f32>, Vec<u8>)> = idx
                .iter()
                .map(|&i| {
                    let s = &self.train_set[i];
                    let spec = &self.model_cfg.input;
                    let mirrored = cfg.augment_mirror && rng.next_u64() % 2 == 1;
                    let k = if cfg.augment_quarter_turns { (rng.next_u64() % 4) as usize } else { 0 };
                    // Borrowed unless mirrored, so each sample is copied once, as without the mirror.
                    let (input, target): (Cow<[f32]>, Cow<[u8]>) = if mirrored {
                        let (input, target) = mirror_sample(&self.mirror_partners[i].input, &s.target, spec);
                        (Cow::Owned(input), Cow::Owned(target))
                    } else {
                        (Cow::Borrowed(&s.input), Cow::Borrowed(&s.target))
                    };
                    if k == 0 { (input.into_owned(), target.into_owned()) } else { turn_sample(&input, &target, spec, k) }
                })
                .collect();
            let pairs: Vec<(&[f32], &[u8])> = turned.iter().map(|(i, t)| (i.as_slice(), t.as_slice())).collect();
            let (value, grads) = data_parallel_step(&net, self.model_cfg, &cfg.loss, &pairs, cfg.replicas, self.device);
            let step = epoch * batches_per_epoch + b;
            let warm = self.rewarm_from.map_or(1.0, |first| ((step - first + 1) as f64 / REWARM_STEPS as f64).min(1.0));
            lr = cfg.lr_at(step as f64 / total_batches) * warm;
            net = optim.step(lr, net, grads);
            total += value * idx.len() as f64;
            seen += idx.len();
            let rate = seen as f64 / started.elapsed().as_secs_f64();
            let left = (cfg.epochs - epoch) * n - seen;
            (self.report)(TrainEvent::Batch { loss: value, samples_per_s: rate, eta_s: left as f64 / rate });
        }
        (net, EpochPass { mean_loss: total / seen as f64, samples: seen, lr, seconds: started.elapsed().as_secs_f64() })
    }
}

/// `fresh` carrying the weights of the model in `dir`: loaded as they are, or widened when the
/// training config is wider than that model.
fn start_from(fresh: VoxelNet, model_cfg: &ModelConfig, dir: &Path, device: &Device) -> crate::model::Result<VoxelNet> {
    let weights = dir.join(WEIGHTS);
    let init_cfg = Manifest::load(dir)?.model;
    if (init_cfg.stem_width, init_cfg.widths, init_cfg.decoder) == (model_cfg.stem_width, model_cfg.widths, model_cfg.decoder) {
        return load_weights(fresh, &weights);
    }
    model_cfg.check_widens(&init_cfg).map_err(|e| ModelError::file(dir, e))?;
    let narrow = load_weights(init_cfg.init(&device.clone().without_autodiff())?, &weights)?;
    tracing::info!("{}: widened from {:?} to {:?}", dir.display(), init_cfg.widths, model_cfg.widths);
    let wide = fresh.valid().widened(&narrow);
    fresh.try_load_record(wide.into_record()).map_err(|e| ModelError::file(&weights, e))
}

/// Trains (or, with `opts.resume`, continues) the model of `cfg` into `cfg.out`, first making the
/// data its `[[generate]]` requests name where `cfg.data` lacks it.
pub fn train(cfg: &TrainConfig, opts: RunOptions, report: &(dyn Fn(TrainEvent) + Sync)) -> crate::model::Result<TrainSummary> {
    cfg.validate()?;
    let model_cfg = cfg.model_config()?;
    make_data(cfg, report)?;
    let ds = Dataset::open(&cfg.data)?;
    let partner = model_cfg.input.mirror_partner().filter(|_| cfg.augment_mirror);
    let load = |split, spec| {
        report(TrainEvent::Loading { split, total: ds.split(split).take(cfg.limit().unwrap_or(usize::MAX)).count() });
        SplitLoad { ds: &ds, split, spec, limit: cfg.limit(), workers: cfg.workers }.all(&|| report(TrainEvent::Loaded))
    };
    let train_set = load(Split::Train, &model_cfg.input)?;
    let mirror_partners = match &partner {
        Some(spec) => load(Split::Train, spec)?,
        None => Vec::new(),
    };
    let val_set = load(Split::Val, &model_cfg.input)?;

    let ckpt = Checkpoint::create(&cfg.out)?;
    let device = cfg.backend.device().autodiff();
    device.seed(cfg.seed);
    let mut net = model_cfg.init(&device)?;
    if let Some(dir) = &cfg.init {
        net = start_from(net, &model_cfg, dir, &device)?;
    }
    let mut optim = AdamConfig::new().with_beta_1(cfg.beta_1).with_beta_2(cfg.beta_2).init();
    let mut state = State::default();
    let mut metrics = Vec::new();
    let mut rewarm_from = None;
    if opts.resume && let Some((n, o, st, m)) = ckpt.resume(net.clone(), optim.clone())? {
        rewarm_from = o.is_none().then(|| st.epochs_done * train_set.len().div_ceil(cfg.batch));
        (net, state, metrics) = (n, st, m);
        optim = o.unwrap_or(optim);
    }

    let run = Run { cfg, model_cfg: &model_cfg, train_set: &train_set, mirror_partners: &mirror_partners, device: &device, report, rewarm_from };
    let mut last_commit = Instant::now();
    let plain = device.clone().without_autodiff();
    for epoch in state.epochs_done..cfg.epochs {
        let started = Instant::now();
        let pass;
        (net, pass) = run.epoch(epoch, net, &mut optim);
        let (val_loss, probs) = validation_pass(&net.valid(), &model_cfg, &cfg.loss, &val_set, cfg.batch, &plain);
        let (by_iou, _) = best(&sweep_samples(&val_set, &probs));
        let m = EpochMetrics {
            epoch: epoch + 1,
            lr: pass.lr,
            train_loss: pass.mean_loss,
            val_loss,
            val_miou: by_iou.miou,
            val_fscore: by_iou.fscore,
            threshold: by_iou.threshold,
            seconds: started.elapsed().as_secs_f64(),
            samples_per_s: pass.samples as f64 / pass.seconds,
        };
        metrics.push(m);
        let improved = m.val_miou > state.best_miou;
        state = State {
            epochs_done: epoch + 1,
            seconds: state.seconds + m.seconds,
            best_miou: state.best_miou.max(m.val_miou),
            best_epoch: if improved { epoch + 1 } else { state.best_epoch },
        };
        ckpt.save(&net, &optim, &state, &metrics, improved)?;
        report(TrainEvent::EpochDone(m));
        // Commit before another epoch would leave more than `every` at risk.
        if let Some(every) = opts.commit_every
            && (epoch + 1 == cfg.epochs || last_commit.elapsed() + started.elapsed() > every)
        {
            // Training goes on when git fails: the checkpoint is on disk, and the log says why.
            match ckpt.commit(&state, &metrics) {
                Ok(()) => last_commit = Instant::now(),
                Err(e) => tracing::warn!("checkpoint not committed: {e}"),
            }
        }
    }

    // The best validation epoch's weights, and p* on the validation split (the Optimal
    // Binarization Threshold Selection Principle).
    let valid = if state.epochs_done > 0 { load_weights(model_cfg.init(&plain)?, ckpt.best_weights())? } else { net.valid() };
    let (_, probs) = validation_pass(&valid, &model_cfg, &cfg.loss, &val_set, cfg.batch, &plain);
    let (by_iou, by_f) = best(&sweep_samples(&val_set, &probs));
    let manifest = Manifest {
        model: model_cfg,
        threshold: Thresholds {
            miou: by_iou.threshold,
            fscore: by_f.threshold,
            chosen_on: format!("val split of {} (epoch {} of {}, the best by val mIoU)", cfg.data.display(), state.best_epoch.max(1), state.epochs_done),
        },
    };
    save_weights(&valid, &cfg.out.join(WEIGHTS))?;
    manifest.save(&cfg.out)?;
    Ok(TrainSummary { manifest, metrics, train_samples: train_set.len(), val_samples: val_set.len(), seconds: state.seconds })
}

/// Makes the samples of `cfg.generate` that `cfg.data` lacks, as network inputs for this run.
fn make_data(cfg: &TrainConfig, report: &(dyn Fn(TrainEvent) + Sync)) -> crate::model::Result<()> {
    use crate::dataset::generate::{DataFormat, DatasetRequest, InputMaker, generate_dataset};
    let specs = cfg.input_specs()?;
    let make = |events: &[crate::codec::Event], sensor, revolution_ns| data::stored_inputs(&specs, events, sensor, revolution_ns);
    let make: &InputMaker = &make;
    let base = crate::sim::SimConfig::default();
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    for g in &cfg.generate {
        let mut appearance = match &g.appearance {
            Some(path) => crate::sim::Appearance::load(path).map_err(|e| ModelError::file(path, e))?,
            None => crate::sim::Appearance::default(),
        };
        if let Some(size) = g.size {
            appearance.sensors = vec![(size, size, 1.0)];
        }
        let req = DatasetRequest { out: &cfg.data, seed: g.seed, per_category: g.per_category, composites: g.composites, split: g.split, format: DataFormat::Inputs, base: &base, appearance: Some(&appearance), threads, inputs: Some(make), resume: true };
        report(TrainEvent::Generating { seed: g.seed, total: req.jobs().len() });
        generate_dataset(&req, &|| report(TrainEvent::Generated)).map_err(|e| ModelError::file(&cfg.data, e))?;
    }
    Ok(())
}

fn shuffled(rng: &mut Rng, n: usize) -> Vec<usize> {
    let mut v: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        v.swap(i, (rng.next_u64() % (i as u64 + 1)) as usize);
    }
    v
}

const METRICS_HEADER: &str = "epoch,lr,train_loss,val_loss,val_miou,val_fscore,threshold,seconds,samples_per_s";

fn write_metrics(path: &Path, rows: &[EpochMetrics]) -> Result<(), ModelError> {
    let mut text = format!("{METRICS_HEADER}\n");
    for m in rows {
        text.push_str(&format!(
            "{},{:.3e},{:.6},{:.6},{:.4},{:.4},{:.2},{:.1},{:.3}\n",
            m.epoch, m.lr, m.train_loss, m.val_loss, m.val_miou, m.val_fscore, m.threshold, m.seconds, m.samples_per_s
        ));
    }
    std::fs::write(path, text).map_err(io_err(path))
}

fn read_metrics(path: &Path) -> Result<Vec<EpochMetrics>, ModelError> {
    if !path.exists() {
        return Ok(Vec::new());
    }
    let text = crate::text::read(path, crate::text::Syntax::Flat)?;
    let bad = |n: usize| ModelError::file(path, format!("line {}: expected {METRICS_HEADER}", n + 1));
    text.lines()
        .enumerate()
        .skip(1)
        .map(|(n, line)| {
            let v: Vec<f64> = line.split(',').map(|c| c.parse::<f64>()).collect::<Result<_, _>>().map_err(|_| bad(n))?;
            let [epoch, lr, train_loss, val_loss, val_miou, val_fscore, threshold, seconds, samples_per_s] = v[..] else { return Err(bad(n)) };
            Ok(EpochMetrics { epoch: epoch as usize, lr, train_loss, val_loss, val_miou, val_fscore, threshold: threshold as f32, seconds, samples_per_s })
        })
        .collect()
}

#[cfg(test)]
mod tests;
