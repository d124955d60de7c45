//! `evox bench`: the model's speed and memory on this machine, as a table.

use super::CommandError;
use crate::cli::BenchArgs;
use crate::config::Config;
use crate::dataset::{events_to_packets, read_recording};
use crate::model::data::framing_config;
use crate::model::reconstruct::{Reconstruction, Reconstructor};
use crate::model::{Model, scan_input};
use crate::publish::{McapSink, Sink, SinkError};
use crate::source::McapSource;
use anyhow::Context;
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The node's MCAP sink, timing scan complete -> VoxelGrid + PointCloud2 written.
struct TimedSink {
    inner: McapSink,
    latencies: Arc<Mutex<Vec<Duration>>>,
}

impl Sink for TimedSink {
    fn voxels(&mut self, r: &Reconstruction) -> Result<(), SinkError> {
        self.inner.voxels(r)?;
        self.latencies.lock().expect("latencies").push(r.scan_complete.elapsed());
        Ok(())
    }
    fn finish(&mut self) -> Result<(), SinkError> {
        self.inner.finish()
    }
}

fn percentile(sorted_ms: &[f64], q: f64) -> f64 {
    sorted_ms[((sorted_ms.len() - 1) as f64 * q).round() as usize]
}

fn row(name: &str, mut ms: Vec<f64>) -> String {
    ms.sort_by(f64::total_cmp);
    format!("| {name} | {} | {:.1} | {:.1} | {:.1} |", ms.len(), percentile(&ms, 0.5), percentile(&ms, 0.99), ms[ms.len() - 1])
}

/// Peak RSS of a child `evox run` on the recording (getrusage of waited-for children), MiB.
fn run_peak_rss(a: &BenchArgs, out: &std::path::Path) -> anyhow::Result<f64> {
    let exe = std::env::current_exe()?;
    let status = std::process::Command::new(exe)
        .args(["run", "--log", "warn", "--input"])
        .arg(&a.input)
        .arg("--model")
        .arg(&a.model)
        .arg("--output")
        .arg(out)
        .stderr(std::process::Stdio::null())
        .status()?;
    anyhow::ensure!(status.success(), "evox run failed: {status}");
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: getrusage writes into the struct we own.
    let rc = unsafe { libc::getrusage(libc::RUSAGE_CHILDREN, &mut usage) };
    anyhow::ensure!(rc == 0, "getrusage failed");
    Ok(usage.ru_maxrss as f64 / 1024.0)
}

pub fn bench(a: BenchArgs) -> Result<(), CommandError> {
    let load_started = Instant::now();
    let model = Model::load(&a.model, a.backend).map_err(|e| CommandError::Usage(e.to_string()))?;
    let load = load_started.elapsed();
    let spec = model.manifest.model.input.clone();
    let rec = read_recording(&a.input).map_err(anyhow::Error::from)?;
    let (scans, _) = crate::pipeline::scans_offline(&framing_config(&spec), events_to_packets(&rec.events, rec.sensor.0, rec.sensor.1));
    if scans.is_empty() {
        return Err(CommandError::Usage(format!("{}: no complete scan", a.input.display())));
    }
    let inputs: Vec<Vec<f32>> = scans.iter().map(|s| scan_input(s, &spec)).collect::<Result<_, _>>().map_err(anyhow::Error::from)?;
    let _ = model.probabilities(&inputs[0]); // warm-up
    let mut infer = Vec::with_capacity(a.scans);
    for i in 0..a.scans.max(1) {
        let t = Instant::now();
        let p = model.probabilities(&inputs[i % inputs.len()]);
        infer.push(t.elapsed().as_secs_f64() * 1e3);
        std::hint::black_box(p);
    }

    // The whole node, recording -> VoxelGrid in an MCAP, repeated to get enough scans.
    let dir = tempfile::tempdir().context("temp dir")?;
    let out = dir.path().join("bench.mcap");
    let latencies = Arc::new(Mutex::new(Vec::new()));
    let runs = a.scans.div_ceil(scans.len()).max(1);
    let mut cfg = Config::default();
    cfg.source.inputs = vec![a.input.clone()];
    cfg.frame = framing_config(&spec).frame;
    cfg.scan.frames = spec.frames;
    let mut wall = Duration::ZERO;
    for _ in 0..runs {
        let m = Model::load(&a.model, a.backend).map_err(|e| CommandError::Usage(e.to_string()))?;
        let sink = TimedSink { inner: McapSink::create(&out, false, "evox").map_err(anyhow::Error::from)?, latencies: latencies.clone() };
        let t = Instant::now();
        let report = crate::pipeline::run(&cfg, Box::new(McapSource::new(cfg.source.inputs.clone(), None, 0.0)), Some(Reconstructor::new(m, None)), Box::new(sink), &AtomicBool::new(false), &|| {});
        wall += t.elapsed();
        if !report.clean() {
            return Err(anyhow::anyhow!("bench run failed:\n{report}").into());
        }
    }
    let e2e: Vec<f64> = latencies.lock().expect("latencies").iter().map(|d| d.as_secs_f64() * 1e3).collect();
    let rss = run_peak_rss(&a, &out)?;

    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!("evox bench: {} on {:?}, {threads} threads, input {}x{}x{}x{}", model.label(), a.backend, spec.channels(), spec.depth(), spec.size, spec.size);
    println!();
    println!("| latency (ms) | n | p50 | p99 | max |");
    println!("|---|---:|---:|---:|---:|");
    println!("{}", row("reconstruction (model only, per scan)", infer));
    println!("{}", row("scan complete -> VoxelGrid + PointCloud2 written (whole node)", e2e));
    println!();
    println!("| figure | value |");
    println!("|---|---:|");
    println!("| model load | {:.0} ms |", load.as_secs_f64() * 1e3);
    println!("| node wall time per {} scans of {} | {:.2} s |", scans.len(), a.input.display(), wall.as_secs_f64() / runs as f64);
    println!("| peak RSS of `evox run` | {rss:.0} MiB |");
    Ok(())
}
