//! Inference, the one path from a scan to voxel probabilities: the node's reconstruct stage,
//! evaluation, the validation pass of training and the benchmarks all run [`probabilities`].

use super::store::{Manifest, WEIGHTS, load_weights};
use super::{BackendKind, InputSpec, ModelError, VOXELS, VoxelNet};
use crate::payload::Scan;
use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};
use std::path::{Path, PathBuf};

/// A trained model directory, loaded for inference.
pub struct Model {
    pub manifest: Manifest,
    pub net: VoxelNet,
    pub device: Device,
    pub dir: PathBuf,
}

impl Model {
    pub fn load(dir: &Path, backend: BackendKind) -> Result<Self, ModelError> {
        let manifest = Manifest::load(dir)?;
        let device = backend.device();
        let net = load_weights(manifest.model.init(&device)?, &dir.join(WEIGHTS))?.valid();
        Ok(Self { manifest, net, device, dir: dir.into() })
    }

    /// Sigmoid probabilities for a batch of inputs (each [`InputSpec::len`] values), 32^3 each.
    pub fn probabilities(&self, inputs: &[f32]) -> Vec<f32> {
        probabilities(&self.net, &self.manifest.model.input, inputs, &self.device)
    }

    /// A scan's 32^3 probabilities. With `quarter_turns` (mod 4) not 0 and a spec whose quarter
    /// turn is whole frames, the network sees the scan as if it had started that many quarter turns
    /// later and its grid is turned back: the same object in the same frame, another look by the
    /// network (fusion over revolutions gives each scan its own, see `crate::fusion`).
    pub fn scan_probabilities(&self, scan: &Scan, quarter_turns: usize) -> Result<Vec<f32>, ModelError> {
        let spec = &self.manifest.model.input;
        let input = scan_input(scan, spec)?;
        Ok(predict_look(&self.net, spec, &[&input], quarter_turns % 4, 1, &self.device).remove(0))
    }

    /// "name (config, p*)" for messages and VoxelGrid.model.
    pub fn label(&self) -> String {
        let name = self.dir.file_name().map_or_else(|| self.manifest.model.name.clone(), |n| n.to_string_lossy().into_owned());
        format!("evox/{name} ({}, ResNet-{}{})", self.manifest.model.name, self.manifest.model.depth, if self.manifest.model.eca { "+ECA" } else { " E2V" })
    }
}

/// Runs `net` on a batch of inputs; returns sigmoid probabilities, 32^3 per sample.
pub fn probabilities(net: &VoxelNet, spec: &InputSpec, inputs: &[f32], device: &Device) -> Vec<f32> {
    probabilities_of(net.forward(input_tensor(spec, inputs, device)))
}

/// The network's input tensor for a batch of inputs laid end to end.
pub fn input_tensor(spec: &InputSpec, inputs: &[f32], device: &Device) -> Tensor<5> {
    Tensor::<5>::from_data(TensorData::new(inputs.to_vec(), spec.dims(inputs.len() / spec.len())), device)
}

/// Logits -> probabilities, 32^3 per sample (training's validation pass takes its loss from the
/// same logits).
pub fn probabilities_of(logits: Tensor<5>) -> Vec<f32> {
    burn::tensor::activation::sigmoid(logits).into_data().try_to_vec::<f32>().expect("f32 output")
}

/// Probabilities for each input, `batch` at a time.
pub fn predict(net: &VoxelNet, spec: &InputSpec, inputs: &[&[f32]], batch: usize, device: &Device) -> Vec<Vec<f32>> {
    let mut out = Vec::with_capacity(inputs.len());
    for chunk in inputs.chunks(batch.max(1)) {
        out.extend(probabilities(net, spec, &chunk.concat(), device).chunks(VOXELS).map(<[f32]>::to_vec));
    }
    out
}

/// Probabilities for each input as the mean log-odds of `looks` (1 to 4) looks at it: look k is
/// the input as if its scan had started k quarter turns later ([`turn_input`]), its grid turned
/// back, so every look is the same object in the same frame, and the network's errors differ in
/// part from one look to the next. One look (or a spec whose quarter turn is not whole frames) is
/// [`predict`].
pub fn predict_looks(net: &VoxelNet, spec: &InputSpec, inputs: &[&[f32]], looks: usize, batch: usize, device: &Device) -> Vec<Vec<f32>> {
    let looks = looks.clamp(1, 4);
    if looks == 1 || !spec.quarter_turns_divide() {
        return predict(net, spec, inputs, batch, device);
    }
    let mut sum = vec![vec![0f32; VOXELS]; inputs.len()];
    for k in 0..looks {
        for (acc, p) in sum.iter_mut().zip(predict_look(net, spec, inputs, k, batch, device)) {
            acc.iter_mut().zip(p).for_each(|(a, p)| *a += logit(p));
        }
    }
    sum.into_iter().map(|l| l.into_iter().map(|v| sigmoid(v / looks as f32)).collect()).collect()
}

/// Look `k` (mod 4) at each input: the scan as if started k quarter turns later, its grid turned
/// back. Look 0, or a spec whose quarter turn is not whole frames, is [`predict`].
fn predict_look(net: &VoxelNet, spec: &InputSpec, inputs: &[&[f32]], k: usize, batch: usize, device: &Device) -> Vec<Vec<f32>> {
    let k = k % 4;
    if k == 0 || !spec.quarter_turns_divide() {
        return predict(net, spec, inputs, batch, device);
    }
    let turned: Vec<Vec<f32>> = inputs.iter().map(|x| turn_input(x, spec, k)).collect();
    let turned: Vec<&[f32]> = turned.iter().map(Vec::as_slice).collect();
    predict(net, spec, &turned, batch, device).into_iter().map(|p| crate::sim::mesh::turn_grid_about_y(&p, super::GRID, k as i32)).collect()
}

/// Probabilities are clamped to this distance from 0 and 1 before the log-odds.
const CLAMP: f32 = 1e-4;

/// Log-odds of a probability, clamped so that a saturated voxel stays finite (fusion and looks).
pub fn logit(p: f32) -> f32 {
    let p = p.clamp(CLAMP, 1.0 - CLAMP);
    (p / (1.0 - p)).ln()
}

/// The inverse of [`logit`].
pub fn sigmoid(l: f32) -> f32 {
    1.0 / (1.0 + (-l).exp())
}

/// The input of the object's mirror image on the same turntable, from `partner`, this scan's input
/// as [`InputSpec::mirror_partner`] frames it: every frame flipped left-right, the frames in
/// reverse order (Sep's channels swapped). Played backwards the turntable turns back, mirrored it
/// turns forward again: the mirror (x -> -x) of an object seen from start azimuth `a` is then seen
/// from `-a`, and its label is [`crate::sim::mesh::mirror_grid_x`] of the label. Exact up to the
/// windows where a pixel fired both polarities (test `a_mirrored_scan_is_the_scan_of_the_mirrored_object`).
pub fn mirror_input(partner: &[f32], spec: &InputSpec) -> Vec<f32> {
    let (c, t, side) = (spec.channels(), spec.depth(), spec.size);
    let plane = side * side;
    let mut out = vec![0f32; partner.len()];
    for ch in 0..c {
        for f in 0..t {
            let src = &partner[((c - 1 - ch) * t + (t - 1 - f)) * plane..][..plane];
            let dst = &mut out[(ch * t + f) * plane..][..plane];
            for (d, s) in dst.chunks_exact_mut(side).zip(src.chunks_exact(side)) {
                d.iter_mut().zip(s.iter().rev()).for_each(|(d, s)| *d = *s);
            }
        }
    }
    out
}

/// The network's input as the scan started `k` quarter turns later: its network frames shifted
/// circularly by k quarters. On a turntable (the camera orbits towards +azimuth, lights turn with
/// it) that is exactly the object turned by -k x 90 degrees about y, seen from the original start.
/// Exact when [`InputSpec::quarter_turns_divide`].
pub fn turn_input(input: &[f32], spec: &InputSpec, k: usize) -> Vec<f32> {
    let (c, t, plane) = (spec.channels(), spec.depth(), spec.size * spec.size);
    let shift = k % 4 * t / 4;
    let mut out = vec![0f32; input.len()];
    for ch in 0..c {
        for f in 0..t {
            let src = &input[(ch * t + (f + shift) % t) * plane..][..plane];
            out[(ch * t + f) * plane..][..plane].copy_from_slice(src);
        }
    }
    out
}

/// A scan as the network's input: [T, C, H, W] frames -> [C, T / pool, H, W], averaging `time_pool`
/// consecutive frames.
pub fn scan_input(scan: &Scan, spec: &InputSpec) -> Result<Vec<f32>, ModelError> {
    let err = |reason: String| Err(ModelError::Input { seq: scan.seq, reason });
    if scan.channels != spec.channels() || scan.height != spec.size || scan.width != spec.size || scan.frames != spec.frames {
        return err(format!(
            "scan is {} frames x {} channels x {}x{}, the model reads {} x {} x {}x{} (frame.mode/size and scan.frames must match the model)",
            scan.frames,
            scan.channels,
            scan.width,
            scan.height,
            spec.frames,
            spec.channels(),
            spec.size,
            spec.size
        ));
    }
    let plane = spec.size * spec.size;
    let (c, t_out, pool) = (spec.channels(), spec.depth(), spec.time_pool);
    let mut out = vec![0f32; spec.len()];
    let scale = 1.0 / pool as f32;
    for t in 0..scan.frames {
        let frame = scan.frame(t);
        for ch in 0..c {
            let dst = &mut out[(ch * t_out + t / pool) * plane..][..plane];
            for (d, s) in dst.iter_mut().zip(&frame[ch * plane..(ch + 1) * plane]) {
                *d += s * scale;
            }
        }
    }
    Ok(out)
}

