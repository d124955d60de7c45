//! Training's tests: the loss, the schedule, the augmentation and the data-parallel step.

use super::data::{self, Sample};
use super::loss::FocalLoss;
use super::*;
use crate::model::tests::{input, one_at_a_time, tiny};
use crate::model::GRID;
use burn::tensor::{Device, Tensor, TensorData};

#[test]
fn focal_loss_matches_hand_computed_values() {
    let _turn = one_at_a_time();
    let device = Device::flex();
    let logits = Tensor::<1>::from_data(TensorData::new(vec![0.0f32, 2.0, -1.0], [3]), &device);
    let targets = Tensor::<1>::from_data(TensorData::new(vec![1.0f32, 0.0, 1.0], [3]), &device);
    // -alpha_t (1 - p_t)^2 ln p_t: 0.25*0.25*ln 2 = 0.043322; 0.75*0.880797^2*2.126928 = 1.237559;
    // 0.25*0.731059^2*1.313262 = 0.175467; mean 0.485449.
    let v = FocalLoss::default().forward(logits.clone(), targets.clone()).into_scalar::<f32>();
    assert!((v - 0.485449).abs() < 1e-5, "{v}");
    // gamma = 0, alpha = 0.5 is half the binary cross-entropy.
    let bce = FocalLoss { alpha: 0.5, gamma: 0.0 }.forward(logits, targets).into_scalar::<f32>();
    let want = 0.5 * (2f32.ln() + (1.0 + 2f32.exp()).ln() + (1.0 + 1f32.exp()).ln()) / 3.0;
    assert!((bce - want).abs() < 1e-5, "{bce} vs {want}");
}

#[test]
fn a_tiny_net_overfits_a_few_samples() {
    let _turn = one_at_a_time();
    use burn::optim::{AdamConfig, GradientsParams};
    let device = Device::flex().autodiff();
    device.seed(7);
    let cfg = tiny(10);
    let mut net = cfg.init(&device).unwrap();
    let mut optim = AdamConfig::new().init();
    let ball: Vec<u8> = (0..VOXELS).map(|i| u8::from({ let (x, y, z) = (i / 1024, (i / 32) % 32, i % 32); [x, y, z].iter().map(|&c| (c as f32 - 15.5).powi(2)).sum::<f32>() < 100.0 })).collect();
    let slab: Vec<u8> = (0..VOXELS).map(|i| u8::from((i / 32) % 32 < 8)).collect();
    let samples: Vec<Sample> = [(ball, 3), (slab, 4)]
        .into_iter()
        .map(|(target, seed)| Sample { entry: crate::dataset::Entry { synset: "x".into(), model_id: "y".into(), split: crate::dataset::Split::Train }, input: input(&cfg, 1, seed), target })
        .collect();
    let batch: Vec<(&[f32], &[u8])> = samples.iter().map(|s| (s.input.as_slice(), s.target.as_slice())).collect();
    let loss_fn = FocalLoss::default();
    let first = batch_forward(&net, &cfg, &loss_fn, &batch, &device).1.into_scalar::<f32>();
    let mut last = first;
    for _ in 0..60 {
        let (_, loss) = batch_forward(&net, &cfg, &loss_fn, &batch, &device);
        last = loss.clone().into_scalar::<f32>();
        let grads = GradientsParams::from_grads(loss.backward(), &net);
        net = optim.step(1e-2, net, grads);
    }
    assert!(last < 0.4 * first, "loss {first} -> {last}");
}

#[test]
fn a_quarter_turn_shifts_the_frames_and_turns_the_label() {
    let _turn = one_at_a_time();
    let spec = crate::model::InputSpec { mode: crate::frame::FrameMode::Sep, representation: crate::frame::Representation::Sobel, size: 2, frames: 8, time_pool: 1, window_us: 5_000, fit: crate::frame::Fit::Crop };
    assert!(spec.quarter_turns_divide());
    let input: Vec<f32> = (0..spec.len()).map(|v| v as f32).collect();
    let target: Vec<u8> = (0..VOXELS).map(|i| u8::from(i % 7 == 0 || i / 1024 < 3)).collect();
    let (a, t) = data::turn_sample(&input, &target, &spec, 1);
    // Channel 1, network frame 0 is the original frame 2 (a quarter of 8 frames later).
    let plane = 4;
    assert_eq!(a[8 * plane..][..plane], input[(8 + 2) * plane..][..plane]);
    assert_eq!(a[(8 + 7) * plane..][..plane], input[(8 + 1) * plane..][..plane]);
    assert_eq!(t, crate::sim::mesh::turn_grid_about_y(&target, GRID, -1));
    // Four quarter turns are the identity; k and k + 4 agree.
    let mut x = (input.clone(), target.clone());
    for _ in 0..4 {
        x = data::turn_sample(&x.0, &x.1, &spec, 1);
    }
    assert_eq!(x, (input.clone(), target.clone()));
    assert_eq!(data::turn_sample(&input, &target, &spec, 5), (a, t));
    let odd = crate::model::InputSpec { time_pool: 4, frames: 100, ..spec };
    assert!(!odd.quarter_turns_divide(), "25 network frames: a quarter turn is 6.25 frames");
}

#[test]
fn a_mirrored_sample_reverses_and_flips_the_partners_frames_and_mirrors_the_label() {
    let _turn = one_at_a_time();
    let spec = crate::model::InputSpec { mode: crate::frame::FrameMode::Sep, representation: crate::frame::Representation::Sobel, size: 3, frames: 4, time_pool: 1, window_us: 5_000, fit: crate::frame::Fit::Crop };
    assert_eq!(spec.mirror_partner().map(|p| p.mode), Some(crate::frame::FrameMode::Sep));
    let pos = crate::model::InputSpec { mode: crate::frame::FrameMode::Pos, ..spec.clone() };
    assert_eq!(pos.mirror_partner().map(|p| p.mode), Some(crate::frame::FrameMode::Neg));
    assert!(crate::model::InputSpec { mode: crate::frame::FrameMode::Last, ..spec.clone() }.mirror_partner().is_none());
    let partner: Vec<f32> = (0..spec.len()).map(|v| v as f32).collect();
    let target: Vec<u8> = (0..VOXELS).map(|i| u8::from(i % 5 == 0 || i / 1024 < 3)).collect();
    let (a, t) = data::mirror_sample(&partner, &target, &spec);
    // Channel 0, frame 0, row 1 is the partner's channel 1 (Sep swaps ON and OFF), last frame,
    // row 1 right to left.
    let (plane, at) = (9, |c: usize, f: usize, y: usize, x: usize| ((c * 4 + f) * 3 + y) * 3 + x);
    assert_eq!(a[at(0, 0, 1, 0)..][..3], [partner[at(1, 3, 1, 2)], partner[at(1, 3, 1, 1)], partner[at(1, 3, 1, 0)]]);
    assert_eq!(a[at(1, 2, 0, 0)], partner[at(0, 1, 0, 2)]);
    assert_eq!(a.len(), 2 * 4 * plane);
    // Voxel (x, y, z) of the label is voxel (31 - x, y, z) of the original.
    assert_eq!(t[(4 * 32 + 7) * 32 + 9], target[(27 * 32 + 7) * 32 + 9]);
    // Mirroring twice is the identity.
    assert_eq!(data::mirror_sample(&a, &t, &spec), (partner, target));
    let bad = TrainConfig { mode: Some(crate::frame::FrameMode::Last), augment_mirror: true, ..Default::default() };
    assert!(matches!(bad.validate(), Err(ModelError::Config(m)) if m.contains("augment_mirror")));
}

#[test]
fn cosine_schedule_runs_from_lr_to_lr_min() {
    let _turn = one_at_a_time();
    let cfg = TrainConfig { lr: 1e-3, lr_min: 1e-5, ..Default::default() };
    assert!((cfg.lr_at(0.0) - 1e-3).abs() < 1e-12);
    assert!((cfg.lr_at(1.0) - 1e-5).abs() < 1e-12);
    assert!((cfg.lr_at(0.5) - (1e-3 + 1e-5) / 2.0).abs() < 1e-12);
    assert!(cfg.lr_at(0.3) > cfg.lr_at(0.6));
    let constant = TrainConfig { schedule: Schedule::Constant, ..cfg };
    assert_eq!(constant.lr_at(0.9), constant.lr);
}

/// Collects the largest gradient difference between two gradient sets, parameter by parameter.
struct GradientGap<'a> {
    a: &'a burn::optim::GradientsParams,
    b: &'a burn::optim::GradientsParams,
    compared: usize,
    worst: f32,
}

impl burn::module::ModuleVisitor for GradientGap<'_> {
    fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
        let (Some(a), Some(b)) = (self.a.get::<D>(param.id), self.b.get::<D>(param.id)) else { return };
        let (a, b) = (a.into_data().try_to_vec::<f32>().unwrap(), b.into_data().try_to_vec::<f32>().unwrap());
        // The floor: a parameter whose gradient vanishes in exact arithmetic (the bias of a layer
        // that batch norm follows) carries only float rounding, about 1e-9.
        let scale = a.iter().fold(1e-5f32, |m, v| m.max(v.abs()));
        self.worst = a.iter().zip(&b).fold(self.worst, |m, (x, y)| m.max((x - y).abs() / scale));
        self.compared += 1;
    }
}

#[test]
fn two_replicas_give_the_gradients_of_one_network() {
    let _turn = one_at_a_time();
    // Dropout off, and a batch of one sample twice: each replica's share then has the whole
    // batch's batch-norm statistics, so the summed gradients must equal one network's.
    let cfg = ModelConfig { dropout: 0.0, ..tiny(10) };
    let device = Device::flex().autodiff();
    device.seed(3);
    let net = cfg.init(&device).unwrap();
    let x = input(&cfg, 1, 5);
    let y: Vec<u8> = (0..VOXELS).map(|i| u8::from(i % 7 == 0)).collect();
    let batch = [(x.as_slice(), y.as_slice()), (x.as_slice(), y.as_slice())];
    let loss = FocalLoss::default();
    let (one, g1) = data_parallel_step(&net, &cfg, &loss, &batch, 1, &device);
    let (two, g2) = data_parallel_step(&net, &cfg, &loss, &batch, 2, &device);
    assert!((one - two).abs() <= 1e-5 * one.abs(), "loss {one} with one network, {two} with two replicas");
    let mut gap = GradientGap { a: &g1, b: &g2, compared: 0, worst: 0.0 };
    net.visit(&mut gap);
    assert!(gap.compared > 10 && gap.compared == g1.len() && g1.len() == g2.len(), "{} of {} / {} gradients compared", gap.compared, g1.len(), g2.len());
    assert!(gap.worst < 1e-3, "largest gradient difference {} of the parameter's largest gradient", gap.worst);
}

