use super::eca::{Eca, eca_kernel_size};
use super::loss::FocalLoss;
use super::metrics::{Confusion, best, sweep, sweep_thresholds};
use super::*;
use burn::tensor::{Device, Tensor, TensorData};

/// burn's seed is one per process: tests that seed or initialise nets take turns, so a seeded
/// test's weights do not depend on which other test ran beside it.
fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

fn tiny(depth: usize) -> ModelConfig {
    ModelConfig { name: "tiny".into(), depth, stem_width: 4, widths: [2, 2, 4, 4], decoder: [2, 2, 4, 4], ..ModelConfig::cpu() }
}

fn input(cfg: &ModelConfig, batch: usize, seed: u64) -> Vec<f32> {
    let mut rng = crate::sim::Rng::new(seed);
    (0..cfg.input.len() * batch).map(|_| (rng.next_u64() % 1000) as f32 / 1000.0).collect()
}

#[test]
fn every_depth_gives_32_cubed_logits() {
    let _turn = one_at_a_time();
    let device = Device::flex();
    for depth in [10, 18, 34, 50, 101, 152] {
        let cfg = tiny(depth);
        let net = cfg.init(&device).unwrap().valid();
        let x = Tensor::<5>::from_data(TensorData::new(input(&cfg, 2, 1), cfg.input.dims(2)), &device);
        assert_eq!(net.forward(x).dims(), [2, 1, 32, 32, 32], "depth {depth}");
        let blocks: usize = resnet::stage_blocks(depth).unwrap().iter().sum();
        assert_eq!(net.encoder.eca_kernels().len(), blocks, "an ECA gate in every block of ResNet-{depth}");
    }
}

#[test]
fn named_configs_are_valid_with_the_expected_stage_shapes() {
    let _turn = one_at_a_time();
    let cpu = ModelConfig::cpu();
    cpu.validate().unwrap();
    assert_eq!(cpu.stage_shapes(), [(12, [20, 32, 32]), (24, [10, 16, 16]), (48, [5, 8, 8]), (96, [3, 4, 4])]);
    let net = cpu.init(&Device::flex()).unwrap().valid();
    let x = Tensor::<5>::from_data(TensorData::new(input(&cpu, 1, 2), cpu.input.dims(1)), &Device::flex());
    assert_eq!(net.forward(x).dims(), [1, 1, 32, 32, 32]);
    // The paper's ResNet-152 on 100 x 256 x 256 (too large to run in a unit test; shapes only).
    let paper = ModelConfig::paper();
    paper.validate().unwrap();
    assert_eq!(paper.stage_shapes(), [(256, [50, 64, 64]), (512, [25, 32, 32]), (1024, [13, 16, 16]), (2048, [7, 8, 8])]);
    assert_eq!(paper.input.dims(1), [1, 1, 100, 256, 256]);
    // Sep frames have two channels.
    let mut sep = ModelConfig::cpu();
    sep.input.mode = crate::frame::FrameMode::Sep;
    assert_eq!(sep.input.dims(3), [3, 2, 20, 64, 64]);
    // A size whose stages miss the skip grids is refused, naming the key.
    let mut bad = ModelConfig::cpu();
    bad.input.size = 48;
    assert!(bad.validate().unwrap_err().to_string().contains("input.size"));
    bad = ModelConfig::cpu();
    bad.depth = 20;
    assert!(bad.validate().is_err());
}

#[test]
fn eca_kernel_sizes_follow_eca_net() {
    let _turn = one_at_a_time();
    assert_eq!([64, 256, 512, 2048].map(eca_kernel_size), [3, 5, 5, 7]);
    let device = Device::flex();
    for c in [64, 256, 512, 2048] {
        assert_eq!(Eca::new(c, &device).kernel_size(), eca_kernel_size(c));
    }
    // The baseline has none.
    let mut e2v = tiny(10);
    e2v.eca = false;
    assert!(e2v.init(&device).unwrap().encoder.eca_kernels().is_empty());
}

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
fn iou_and_fscore_match_hand_computed_grids() {
    let _turn = one_at_a_time();
    let c = Confusion::of(&[0.9, 0.8, 0.1, 0.2], &[1, 0, 1, 0], 0.5);
    assert_eq!(c, Confusion { tp: 1, fp: 1, fn_: 1 });
    assert!((c.iou() - 1.0 / 3.0).abs() < 1e-12);
    assert!((c.fscore() - 0.5).abs() < 1e-12); // P = R = 1/2
    let c = Confusion::of(&[0.9, 0.9, 0.9, 0.1], &[1, 1, 0, 0], 0.5);
    assert!((c.iou() - 2.0 / 3.0).abs() < 1e-12);
    assert!((c.fscore() - 0.8).abs() < 1e-12); // P = 2/3, R = 1
    assert_eq!(Confusion::of(&[0.1], &[0], 0.5).iou(), 1.0);
    assert_eq!(Confusion::of(&[0.1], &[1], 0.5).fscore(), 0.0);
}

#[test]
fn sweep_covers_the_paper_range_and_picks_the_argmax() {
    let _turn = one_at_a_time();
    let t = sweep_thresholds();
    assert_eq!(t.len(), 36);
    assert!((t[0] - 0.15).abs() < 1e-6 && (t[35] - 0.50).abs() < 1e-6);
    // At p <= 0.20 all four voxels are on (IoU 1/2), from 0.21 to 0.30 {0, 1, 3} (IoU 2/3), then {3}.
    let (prob, truth) = ([0.3f32, 0.3, 0.2, 0.45], [1u8, 1, 0, 0]);
    let points = sweep(&[(&prob, &truth)], &t);
    let (by_iou, by_f) = best(&points);
    assert!((by_iou.threshold - 0.21).abs() < 1e-6, "{by_iou:?}");
    assert!((by_iou.miou - 2.0 / 3.0).abs() < 1e-12);
    assert!((by_f.threshold - 0.21).abs() < 1e-6 && (by_f.fscore - 0.8).abs() < 1e-12);
    assert!(points.iter().all(|p| p.miou <= by_iou.miou));
}

#[test]
fn scan_input_averages_consecutive_frames() {
    let _turn = one_at_a_time();
    let spec = InputSpec { mode: crate::frame::FrameMode::Pos, representation: crate::frame::Representation::Sobel, size: 2, frames: 4, time_pool: 2, window_us: 5_000, fit: crate::frame::Fit::Crop };
    let data: Vec<f32> = (0..16).map(|v| v as f32).collect(); // frame t holds 4t..4t+3
    let scan = Scan { seq: 0, start_ns: 0, end_ns: 1, frames: 4, channels: 1, height: 2, width: 2, events: 0, padded: 0, data, stamp_ns: 1, crop: Default::default() };
    assert_eq!(scan_input(&scan, &spec).unwrap(), vec![2.0, 3.0, 4.0, 5.0, 10.0, 11.0, 12.0, 13.0]);
    let wrong = Scan { width: 3, data: vec![0.0; 24], ..scan };
    assert!(scan_input(&wrong, &spec).unwrap_err().to_string().contains("scan 0"));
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
    let samples: Vec<data::Sample> = [(ball, 3), (slab, 4)]
        .into_iter()
        .map(|(target, seed)| data::Sample { entry: crate::dataset::Entry { synset: "x".into(), model_id: "y".into(), split: crate::dataset::Split::Train }, input: input(&cfg, 1, seed), target })
        .collect();
    let batch: Vec<(&[f32], &[u8])> = samples.iter().map(|s| (s.input.as_slice(), s.target.as_slice())).collect();
    let loss_fn = FocalLoss::default();
    let first = train::batch_forward(&net, &cfg, &loss_fn, &batch, &device).1.into_scalar::<f32>();
    let mut last = first;
    for _ in 0..60 {
        let (_, loss) = train::batch_forward(&net, &cfg, &loss_fn, &batch, &device);
        last = loss.clone().into_scalar::<f32>();
        let grads = GradientsParams::from_grads(loss.backward(), &net);
        net = optim.step(1e-2, net, grads);
    }
    assert!(last < 0.4 * first, "loss {first} -> {last}");
}

#[test]
fn saved_and_loaded_weights_give_identical_logits() {
    let _turn = one_at_a_time();
    let device = Device::flex();
    let cfg = tiny(18);
    let net = cfg.init(&device).unwrap().valid();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(WEIGHTS);
    save_weights(&net, &path).unwrap();
    let other = load_weights(cfg.init(&device).unwrap(), &path).unwrap().valid();
    let x = input(&cfg, 1, 5);
    let (a, b) = (probabilities(&net, &cfg.input, &x, &device), probabilities(&other, &cfg.input, &x, &device));
    assert_eq!(a.len(), VOXELS);
    assert_eq!(a, b);
    // A fresh init differs, so the equality above is the weights' doing.
    let fresh = cfg.init(&device).unwrap().valid();
    assert_ne!(probabilities(&fresh, &cfg.input, &x, &device), a);
    // Weights of another architecture are refused with the file named.
    let e = load_weights(tiny(10).init(&device).unwrap(), &path).err().unwrap().to_string();
    assert!(e.contains(WEIGHTS), "{e}");
}

#[test]
fn a_quarter_turn_shifts_the_frames_and_turns_the_label() {
    let _turn = one_at_a_time();
    let spec = InputSpec { mode: crate::frame::FrameMode::Sep, representation: crate::frame::Representation::Sobel, size: 2, frames: 8, time_pool: 1, window_us: 5_000, fit: crate::frame::Fit::Crop };
    assert!(data::quarter_turns_divide(&spec));
    let input: Vec<f32> = (0..spec.len()).map(|v| v as f32).collect();
    let target: Vec<u8> = (0..VOXELS).map(|i| u8::from(i % 7 == 0 || i / 1024 < 3)).collect();
    let (a, t) = data::turn_sample(&input, &target, &spec, 1);
    // Channel 1, network frame 0 is the original frame 2 (a quarter of 8 frames later).
    let plane = 4;
    assert_eq!(a[(8 + 0) * plane..][..plane], input[(8 + 2) * plane..][..plane]);
    assert_eq!(a[(8 + 7) * plane..][..plane], input[(8 + 1) * plane..][..plane]);
    assert_eq!(t, crate::sim::mesh::turn_grid_about_y(&target, GRID, -1));
    // Four quarter turns are the identity; k and k + 4 agree.
    let mut x = (input.clone(), target.clone());
    for _ in 0..4 {
        x = data::turn_sample(&x.0, &x.1, &spec, 1);
    }
    assert_eq!(x, (input.clone(), target.clone()));
    assert_eq!(data::turn_sample(&input, &target, &spec, 5), (a, t));
    let odd = InputSpec { time_pool: 4, frames: 100, ..spec };
    assert!(!data::quarter_turns_divide(&odd), "25 network frames: a quarter turn is 6.25 frames");
}

#[test]
fn cosine_schedule_runs_from_lr_to_lr_min() {
    let _turn = one_at_a_time();
    let cfg = train::TrainConfig { lr: 1e-3, lr_min: 1e-5, ..Default::default() };
    assert!((cfg.lr_at(0.0) - 1e-3).abs() < 1e-12);
    assert!((cfg.lr_at(1.0) - 1e-5).abs() < 1e-12);
    assert!((cfg.lr_at(0.5) - (1e-3 + 1e-5) / 2.0).abs() < 1e-12);
    assert!(cfg.lr_at(0.3) > cfg.lr_at(0.6));
    let constant = train::TrainConfig { schedule: train::Schedule::Constant, ..cfg };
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
    let (one, g1) = train::data_parallel_step(&net, &cfg, &loss, &batch, 1, &device);
    let (two, g2) = train::data_parallel_step(&net, &cfg, &loss, &batch, 2, &device);
    assert!((one - two).abs() <= 1e-5 * one.abs(), "loss {one} with one network, {two} with two replicas");
    let mut gap = GradientGap { a: &g1, b: &g2, compared: 0, worst: 0.0 };
    net.visit(&mut gap);
    assert!(gap.compared > 10 && gap.compared == g1.len() && g1.len() == g2.len(), "{} of {} / {} gradients compared", gap.compared, g1.len(), g2.len());
    assert!(gap.worst < 1e-3, "largest gradient difference {} of the parameter's largest gradient", gap.worst);
}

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
    let on_every_cpu = model.probabilities(&scan_input(&scan, &spec).unwrap());
    for threads in [1, 3] {
        let model = Model { manifest: model.manifest.clone(), net: model.net.clone(), device: model.device.clone(), dir: model.dir.clone() };
        let mut r = reconstruct::Reconstructor::new(model, None, threads).unwrap();
        assert_eq!(r.threads(), threads);
        let grid = r.reconstruct(&scan).unwrap();
        assert_eq!(grid.scan_seq, 4);
        let worst = grid.probability.iter().zip(&on_every_cpu).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
        assert!(worst <= 1e-6, "{threads} workers: probabilities differ by up to {worst}");
        let occupied: Vec<u8> = grid.probability.iter().map(|&p| u8::from(p >= 0.3)).collect();
        assert_eq!(grid.occupancy, occupied);
    }
}
