//! The network's tests, and the small nets and inputs that the training and reconstruct tests
//! share with them.

use super::eca::{Eca, eca_kernel_size};
use super::metrics::{Confusion, best, sweep, sweep_thresholds};
use super::*;
use crate::payload::Scan;
use burn::tensor::{Device, Tensor, TensorData};

/// burn's seed is one per process: tests that seed or initialise nets take turns, so a seeded
/// test's weights do not depend on which other test ran beside it.
pub(crate) fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

pub(crate) fn tiny(depth: usize) -> ModelConfig {
    ModelConfig { name: "tiny".into(), depth, stem_width: 4, widths: [2, 2, 4, 4], decoder: [2, 2, 4, 4], ..ModelConfig::cpu() }
}

pub(crate) fn input(cfg: &ModelConfig, batch: usize, seed: u64) -> Vec<f32> {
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


/// Every float of a network scaled by a random factor in [0.5, 1.5) and shifted by up to ±0.1, so
/// that norms and biases are not at their fresh values (variances stay positive).
struct Jitter(crate::sim::Rng);

impl burn::module::ModuleMapper for Jitter {
    fn map_float<const D: usize>(&mut self, param: burn::module::Param<Tensor<D>>) -> burn::module::Param<Tensor<D>> {
        let rng = &mut self.0;
        param.map(|t| {
            let (shape, device) = (t.dims(), t.device());
            let n = shape.iter().product();
            let mut draw = |scale: f32, offset: f32| Tensor::<D>::from_data(TensorData::new((0..n).map(|_| offset + scale * rng.uniform() as f32).collect::<Vec<f32>>(), shape), &device);
            t * draw(1.0, 0.5) + draw(0.2, -0.1)
        })
    }
}

#[test]
fn a_widened_network_computes_what_the_narrow_one_did() {
    use burn::module::Module;
    let _turn = one_at_a_time();
    let device = Device::flex();
    for depth in [10, 50] {
        let narrow_cfg = ModelConfig { eca: false, ..tiny(depth) };
        let wide_cfg = ModelConfig { stem_width: 6, widths: [3, 4, 6, 8], decoder: [3, 4, 5, 8], ..narrow_cfg.clone() };
        wide_cfg.check_widens(&narrow_cfg).unwrap();
        let narrow = narrow_cfg.init(&device).unwrap().valid().map(&mut Jitter(crate::sim::Rng::new(depth as u64)));
        let wide = wide_cfg.init(&device).unwrap().valid().widened(&narrow);
        let x = input(&narrow_cfg, 2, 9);
        let (a, b) = (probabilities(&narrow, &narrow_cfg.input, &x, &device), probabilities(&wide, &wide_cfg.input, &x, &device));
        let worst = a.iter().zip(&b).map(|(p, q)| (p - q).abs()).fold(0.0f32, f32::max);
        assert!(worst < 1e-5, "depth {depth}: widened probabilities differ by up to {worst}");
        // Not a copy of a fresh network: the narrow one's outputs are its own.
        assert_ne!(probabilities(&wide_cfg.init(&device).unwrap().valid(), &wide_cfg.input, &x, &device), a);
    }
    // What cannot be widened is refused, saying why.
    let narrow = ModelConfig { eca: false, ..tiny(10) };
    let refused = |wide: ModelConfig, narrow: &ModelConfig, why: &str| {
        let e = wide.check_widens(narrow).unwrap_err().to_string();
        assert!(e.contains(why), "{e}");
    };
    refused(ModelConfig { widths: [1, 2, 4, 4], ..narrow.clone() }, &narrow, "at least");
    refused(ModelConfig { widths: [3, 4, 6, 8], ..tiny(10) }, &tiny(10), "ECA");
    refused(ModelConfig { depth: 18, widths: [3, 4, 6, 8], ..narrow.clone() }, &narrow, "more than their widths");
    refused(ModelConfig { stem_width: 6, widths: [6, 4, 6, 8], ..narrow.clone() }, &narrow, "shortcut");
}

/// Four looks are every quarter turn of the scan, so their reconstruction does not depend on the
/// quarter of the turn the scan started at; one look does.
#[test]
fn four_looks_reconstruct_the_same_object_from_any_starting_quarter() {
    let _turn = one_at_a_time();
    let device = Device::flex();
    let cfg = ModelConfig { eca: false, ..tiny(10) };
    let net = cfg.init(&device).unwrap().valid().map(&mut Jitter(crate::sim::Rng::new(5)));
    let x = input(&cfg, 1, 11);
    let later = turn_input(&x, &cfg.input, 1);
    let worst = |looks: usize| {
        let a = infer::predict_looks(&net, &cfg.input, &[&x], looks, 1, &device).remove(0);
        let b = infer::predict_looks(&net, &cfg.input, &[&later], looks, 1, &device).remove(0);
        let b = crate::sim::mesh::turn_grid_about_y(&b, GRID, 1);
        a.iter().zip(&b).map(|(p, q)| (p - q).abs()).fold(0.0f32, f32::max)
    };
    assert!(worst(4) < 1e-4, "four looks: {}", worst(4));
    assert!(worst(1) > 1e-3, "one look: {}", worst(1));
    // One look is the plain prediction.
    assert_eq!(infer::predict_looks(&net, &cfg.input, &[&x], 1, 1, &device), predict(&net, &cfg.input, &[&x], 1, &device));
}
