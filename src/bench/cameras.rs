//! `evox bench --cameras N`: N cameras at recorded speed through one node, each with its own
//! framing stages and sinks, one model for all: per camera, what it dropped and how long a
//! finished scan waited to be written; and the peak RSS of `evox run` with N cameras.

use super::timing::{TimedSink, percentile, sorted};
use super::{BenchError, run_peak_rss};
use crate::config::{CameraConfig, Config, OverloadPolicy};
use crate::model::{BackendKind, Model};
use crate::pipeline::Camera;
use crate::recording::{McapSink, McapSource};
use crate::reconstruct::Reconstructor;
use crate::source::EventSource;
use crate::source::looping::LoopingSource;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// What `evox bench --cameras` runs.
#[derive(Debug, Clone)]
pub struct CamerasRequest {
    pub model: PathBuf,
    pub backend: BackendKind,
    /// The recording every camera replays, in a loop, at recorded speed.
    pub input: PathBuf,
    pub cameras: usize,
    /// The cameras run for this many scans' time (and a quarter of one, for the last to finish).
    pub scans: usize,
    pub model_threads: usize,
}

/// One camera's figures.
pub struct CameraRow {
    pub name: String,
    pub scans: u64,
    /// Scan complete -> VoxelGrid written to its MCAP, ms, sorted.
    pub latencies: Vec<f64>,
    /// Packets, windows and frames its `drop-oldest` edges dropped, and results its sink dropped.
    pub drops: [u64; 4],
}

pub struct CamerasFigures {
    pub model: String,
    pub model_threads: usize,
    pub input: PathBuf,
    pub wall: Duration,
    pub rows: Vec<CameraRow>,
    pub rss_mib: f64,
}

/// Runs the cameras, then `evox run` with as many cameras over the recording once for its RSS.
pub fn measure_cameras(req: &CamerasRequest) -> Result<CamerasFigures, BenchError> {
    if req.cameras == 0 || req.cameras > crate::config::MAX_CAMERAS {
        return Err(BenchError::Usage(format!("--cameras {}: 1 to {}", req.cameras, crate::config::MAX_CAMERAS)));
    }
    let model = Model::load(&req.model, req.backend).map_err(|e| BenchError::Usage(e.to_string()))?;
    let label = model.label();
    let dir = tempfile::tempdir().map_err(|source| BenchError::Io { what: "a temporary directory".into(), source })?;
    let mut cfg = Config::default();
    cfg.adopt_framing(&model.manifest.model.input.framing()).map_err(|e| BenchError::Usage(e.to_string()))?;
    // Recorded speed is a live camera's: a camera that falls behind drops, and the drops count.
    cfg.pipeline.overload = OverloadPolicy::DropOldest;
    cfg.output.path = dir.path().join("bench.mcap");
    cfg.cameras = (0..req.cameras).map(|i| CameraConfig { name: format!("cam{i}"), inputs: vec![req.input.clone()] }).collect();
    let scan_ns = cfg.window_ns() * cfg.scan.frames as u64;
    let until = Instant::now() + Duration::from_nanos(scan_ns * req.scans.max(1) as u64 + scan_ns / 4);
    let mut cameras = Vec::new();
    let mut latencies = Vec::new();
    for (name, cam) in cfg.cameras() {
        let inputs = cam.source.inputs.clone();
        let source = LoopingSource::new(until, move || Box::new(McapSource::new(inputs.clone(), None, 1.0)) as Box<dyn EventSource>);
        let timed = Arc::new(Mutex::new(Vec::new()));
        let sink = TimedSink { inner: Box::new(McapSink::create(&cam.output.path, &cam.output)?), latencies: timed.clone() };
        latencies.push(timed);
        cameras.push(Camera { name, cfg: cam, source: Box::new(source), sinks: sink.into(), ground_truth: None });
    }
    let reconstructor = Reconstructor::new(model, req.model_threads)?;
    let t = Instant::now();
    let reports = crate::pipeline::run_cameras(cameras, Some(reconstructor), &AtomicBool::new(false), &|| {});
    let wall = t.elapsed();
    if let Some(r) = reports.iter().find(|r| !r.clean()) {
        return Err(BenchError::Failed(format!("bench run failed:\n{r}")));
    }
    let rows = reports
        .iter()
        .zip(latencies)
        .map(|(r, l)| {
            let [p, w, f, _] = r.edge_drops;
            CameraRow { name: r.camera.clone(), scans: r.scans, latencies: sorted(std::mem::take(&mut *l.lock().expect("latencies"))), drops: [p, w, f, r.sink_drops] }
        })
        .collect();
    let mut args: Vec<std::ffi::OsString> = ["--rate", "1", "--overload", "drop-oldest", "--model"].map(Into::into).into();
    args.push(req.model.clone().into());
    args.push("--output".into());
    args.push(dir.path().join("rss.mcap").into());
    for i in 0..req.cameras {
        args.push("--camera".into());
        args.push(format!("cam{i}={}", req.input.display()).into());
    }
    let rss_mib = run_peak_rss(&args)?;
    Ok(CamerasFigures { model: label, model_threads: req.model_threads, input: req.input.clone(), wall, rows, rss_mib })
}

impl std::fmt::Display for CamerasFigures {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
        writeln!(
            f,
            "evox bench --cameras {}: {} replaying {} in a loop at recorded speed for {:.1} s, {cpus} CPUs, one model ({}) on {} worker thread(s)",
            self.rows.len(),
            if self.rows.len() == 1 { "one camera" } else { "each camera" },
            self.input.display(),
            self.wall.as_secs_f64(),
            self.model,
            self.model_threads
        )?;
        writeln!(f)?;
        writeln!(f, "| camera | scans | grids written | dropped packets / windows / frames / results | scan complete -> written p50 (ms) | p99 | max |")?;
        writeln!(f, "|---|---:|---:|---:|---:|---:|---:|")?;
        for r in &self.rows {
            let [p, w, fr, s] = r.drops;
            let max = r.latencies.last().copied().unwrap_or(f64::NAN);
            writeln!(f, "| {} | {} | {} | {p} / {w} / {fr} / {s} | {:.1} | {:.1} | {max:.1} |", r.name, r.scans, r.latencies.len(), percentile(&r.latencies, 0.5), percentile(&r.latencies, 0.99))?;
        }
        writeln!(f)?;
        writeln!(f, "| figure | value |\n|---|---:|")?;
        let n = self.rows.len();
        writeln!(f, "| peak RSS of `evox run` with {n} camera{} | {:.0} MiB |", if n == 1 { "" } else { "s" }, self.rss_mib)
    }
}
