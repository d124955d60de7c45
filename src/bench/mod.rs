//! What `evox bench` measures, as a library the command only prints: the model alone, the whole
//! node (recording -> VoxelGrid written), its peak RSS, the hop from the node's sinks to a
//! subscriber in another process ([`hop`]) and the soak ([`soak`]). [`Figures`] prints as
//! markdown tables.

pub mod cameras;
pub mod data;
pub mod hop;
pub mod listener;
pub mod process;
pub mod soak;
pub mod timing;

use crate::config::Config;
use crate::dataset::{events_to_packets, read_recording};
use crate::model::{BackendKind, InputSpec, Model, ModelError, scan_input};
use crate::recording::McapSink;
use crate::reconstruct::Reconstructor;
use crate::recording::McapSource;
use crate::transport::Transport;
use hop::{Before, Hop, transport_hop};
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use timing::{TimedSink, percentile, sorted};

/// Why a measurement could not be made.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BenchError {
    /// What was asked cannot be measured (exit 2).
    #[error("{0}")]
    Usage(String),
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error(transparent)]
    Sink(#[from] crate::publish::SinkError),
    #[error(transparent)]
    Dataset(#[from] crate::dataset::DatasetError),
    #[error("{what}: {source}")]
    Io { what: String, source: std::io::Error },
    /// A run or a peer that did not do its part.
    #[error("{0}")]
    Failed(String),
}

/// What `evox bench` measures on.
#[derive(Debug, Clone)]
pub struct BenchRequest {
    pub model: PathBuf,
    pub backend: BackendKind,
    /// Recording replayed through the whole node.
    pub input: PathBuf,
    /// Scans timed through the model alone (and at least this many through the node).
    pub scans: usize,
    /// The model's worker threads in the node and hop figures.
    pub model_threads: usize,
    /// Grids timed per live transport; 0 skips the hops.
    pub transport_grids: usize,
}

/// Everything `evox bench` measured.
pub struct Figures {
    pub model: String,
    pub backend: BackendKind,
    pub input_shape: [usize; 4],
    /// Model only, per scan, ms.
    pub inference: Vec<f64>,
    /// Scan complete -> written, whole node, ms.
    pub node: Vec<f64>,
    pub hops: Vec<(&'static str, Hop)>,
    pub load: Duration,
    pub scans: usize,
    pub input: PathBuf,
    pub wall_per_run: Duration,
    pub rss_mib: f64,
    pub model_threads: usize,
}

/// Measures everything [`Figures`] holds.
pub fn measure(req: &BenchRequest) -> Result<Figures, BenchError> {
    let load_started = Instant::now();
    let model = Model::load(&req.model, req.backend).map_err(|e| BenchError::Usage(e.to_string()))?;
    let load = load_started.elapsed();
    let spec = model.manifest.model.input.clone();
    let rec = read_recording(&req.input)?;
    let (scans, _) = crate::framing::scans_offline(&spec.framing(), events_to_packets(&rec.events, rec.sensor.0, rec.sensor.1), req.scans.max(1));
    if scans.is_empty() {
        return Err(BenchError::Usage(format!("{}: no complete scan", req.input.display())));
    }
    let inputs: Vec<Vec<f32>> = scans.iter().map(|s| scan_input(s, &spec)).collect::<Result<_, _>>()?;
    let inference = time_model(req.scans, &model, &inputs);
    let dir = tempfile::tempdir().map_err(|source| BenchError::Io { what: "a temporary directory".into(), source })?;
    let out = dir.path().join("bench.mcap");
    let (node, wall_per_run) = time_node(req, &spec, req.scans.div_ceil(scans.len()).max(1), &out)?;
    let rss_mib = run_peak_rss(&["--input".into(), req.input.clone().into(), "--model".into(), req.model.clone().into(), "--output".into(), out.clone().into()])?;
    let mut hops = Vec::new();
    if req.transport_grids > 0 {
        let reconstructor = Reconstructor::new(Model::load(&req.model, req.backend)?, req.model_threads)?;
        for (kind, before, name) in [
            (Transport::Shm, Before::Reconstruction, "iceoryx2 `evox/voxels` (VoxelFrame32, 163,896 B; busy-polling subscriber), right after the model, on its thread"),
            (Transport::Shm, Before::Idle, "the same after 10 ms idle"),
            (Transport::Ros2, Before::Reconstruction, "ROS 2 loopback `/evox/voxels` (VoxelGrid, reliable; then PointCloud2), right after the model, through the sink thread"),
        ] {
            hops.push((name, transport_hop(kind, &reconstructor, &scans, before, req.transport_grids)?));
        }
    }
    Ok(Figures {
        model: model.label(),
        backend: req.backend,
        input_shape: [spec.channels(), spec.depth(), spec.size, spec.size],
        inference,
        node,
        hops,
        load,
        scans: scans.len(),
        input: req.input.clone(),
        wall_per_run,
        rss_mib,
        model_threads: req.model_threads,
    })
}

/// The model alone on the recording's scans in turn, `n` times (after one warm-up), ms.
fn time_model(n: usize, model: &Model, inputs: &[Vec<f32>]) -> Vec<f64> {
    let _ = model.probabilities(&inputs[0]);
    (0..n.max(1))
        .map(|i| {
            let t = Instant::now();
            std::hint::black_box(model.probabilities(&inputs[i % inputs.len()]));
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect()
}

/// The whole node, recording -> VoxelGrid in an MCAP, `runs` times: per-scan latencies (ms) and
/// the wall time of one run.
fn time_node(req: &BenchRequest, spec: &InputSpec, runs: usize, out: &Path) -> Result<(Vec<f64>, Duration), BenchError> {
    let latencies = Arc::new(Mutex::new(Vec::new()));
    let mut cfg = Config::default();
    cfg.source.inputs = vec![req.input.clone()];
    cfg.adopt_framing(&spec.framing()).map_err(|e| BenchError::Usage(e.to_string()))?;
    let mut wall = Duration::ZERO;
    for _ in 0..runs {
        let m = Model::load(&req.model, req.backend)?;
        let sink = TimedSink { inner: Box::new(McapSink::create(out, &Default::default())?), latencies: latencies.clone() };
        let t = Instant::now();
        let source = Box::new(McapSource::new(cfg.source.inputs.clone(), None, 0.0));
        let report = crate::pipeline::run(&cfg, source, Some(Reconstructor::new(m, req.model_threads)?), sink, &AtomicBool::new(false), &|| {});
        wall += t.elapsed();
        if !report.clean() {
            return Err(BenchError::Failed(format!("bench run failed:\n{report}")));
        }
    }
    let node = latencies.lock().expect("latencies").clone();
    Ok((node, wall / runs as u32))
}

/// Peak RSS of a child `evox run ARGS`, MiB.
pub(crate) fn run_peak_rss(args: &[std::ffi::OsString]) -> Result<f64, BenchError> {
    fn io(what: &'static str) -> impl Fn(std::io::Error) -> BenchError {
        move |source| BenchError::Io { what: what.into(), source }
    }
    let exe = std::env::current_exe().map_err(io("this program's path"))?;
    let status = std::process::Command::new(exe).args(["run", "--log", "warn"]).args(args).stderr(std::process::Stdio::null()).status().map_err(io("running evox run"))?;
    if !status.success() {
        return Err(BenchError::Failed(format!("evox run failed: {status}")));
    }
    process::children_peak_rss_mib().map_err(io("getrusage"))
}

fn row(name: &str, ms: &[f64]) -> String {
    let ms = sorted(ms.to_vec());
    format!("| {name} | {} | {:.1} | {:.1} | {:.1} |", ms.len(), percentile(&ms, 0.5), percentile(&ms, 0.99), ms.last().copied().unwrap_or(f64::NAN))
}

impl std::fmt::Display for Figures {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        let [c, d, h, w] = self.input_shape;
        writeln!(f, "evox bench: {} on {:?}, {threads} CPUs, input {c}x{d}x{h}x{w}; the node's model on {} worker thread(s)", self.model, self.backend, self.model_threads)?;
        writeln!(f)?;
        writeln!(f, "| latency (ms) | n | p50 | p99 | max |\n|---|---:|---:|---:|---:|")?;
        writeln!(f, "{}", row("reconstruction (model only, per scan, on every CPU)", &self.inference))?;
        writeln!(f, "{}", row("scan complete -> VoxelGrid + PointCloud2 written (whole node)", &self.node))?;
        if !self.hops.is_empty() {
            writeln!(f)?;
            writeln!(f, "| voxels handed to the sink -> received by `evox listen` in another process (µs) | n | lost | p50 | p99 | max | CPU steal |")?;
            writeln!(f, "|---|---:|---:|---:|---:|---:|---:|")?;
            for (name, h) in &self.hops {
                let micros = sorted(h.micros.clone());
                let steal = h.steal.map_or("-".into(), |s| format!("{:.1}%", s * 100.0));
                match micros.last() {
                    Some(&max) => writeln!(f, "| {name} | {} | {} | {:.1} | {:.1} | {max:.1} | {steal} |", micros.len(), h.lost, percentile(&micros, 0.5), percentile(&micros, 0.99))?,
                    None => writeln!(f, "| {name} | 0 | {} | - | - | - | {steal} |", h.lost)?,
                }
            }
        }
        writeln!(f)?;
        writeln!(f, "| figure | value |\n|---|---:|")?;
        writeln!(f, "| model load | {:.0} ms |", self.load.as_secs_f64() * 1e3)?;
        writeln!(f, "| node wall time per {} scans of {} | {:.2} s |", self.scans, self.input.display(), self.wall_per_run.as_secs_f64())?;
        writeln!(f, "| peak RSS of `evox run` | {:.0} MiB |", self.rss_mib)
    }
}
