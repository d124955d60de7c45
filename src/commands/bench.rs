//! `evox bench`: the model's speed and memory on this machine, and the hop from the node's sinks
//! to a subscriber in another process (`evox listen`), as tables.

use super::CommandError;
use crate::cli::BenchArgs;
use crate::transport::Transport;
use crate::config::{Config, OutputConfig};
use crate::dataset::{events_to_packets, read_recording};
use crate::model::reconstruct::{Reconstruction, Reconstructor};
use crate::model::{Model, scan_input};
use crate::publish::listen::monotonic_ns;
use crate::publish::{McapSink, Sink, SinkError};
use crate::source::McapSource;
use anyhow::Context;
use std::io::BufRead;
use std::process::{Command, Stdio};
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// A sink that times scan complete -> handed to the sink it wraps, in ms (the bench's MCAP sink,
/// the soak's three).
pub(super) struct TimedSink {
    pub inner: Box<dyn Sink>,
    pub latencies: Arc<Mutex<Vec<f64>>>,
}

impl Sink for TimedSink {
    fn voxels(&mut self, r: &Reconstruction) -> Result<(), SinkError> {
        self.inner.voxels(r)?;
        self.latencies.lock().expect("latencies").push(r.scan_complete.elapsed().as_secs_f64() * 1e3);
        Ok(())
    }
    fn frame(&mut self, f: &crate::payload::EventFrame) -> Result<(), SinkError> {
        self.inner.frame(f)
    }
    fn wants_frames(&self) -> bool {
        self.inner.wants_frames()
    }
    fn scan(&mut self, s: &crate::payload::Scan) -> Result<(), SinkError> {
        self.inner.scan(s)
    }
    fn dropped(&self) -> u64 {
        self.inner.dropped()
    }
    fn finish(&mut self) -> Result<(), SinkError> {
        self.inner.finish()
    }
}

/// The q-quantile of sorted values (NaN for none).
pub(super) fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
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

/// The bench's own DDS domain (loopback only), away from a ROS graph on the default domain 0.
const BENCH_DOMAIN: u32 = 231;
/// Grids sent while discovery matches the listener; not timed.
const PROBE_SEQ: u64 = u64::MAX;
/// Between timed grids of the idle run: the node publishes one grid per 0.5 s scan, so the hop is
/// never queued.
const GRID_GAP: Duration = Duration::from_millis(10);

/// What comes before each timed grid; after each, [`GRID_GAP`] of idle, as the node waits for its
/// next scan (back to back, the model's next run would take the cores from the sink and the
/// subscriber).
#[derive(Clone, Copy)]
enum Before {
    /// The model reconstructs a scan and the grid goes to the sinks at once, as in the node.
    Reconstruction,
    /// Nothing: the idle gap only (on a VM the worst case: caches and core go cold).
    Idle,
}

/// What one transport's hop measured.
struct Hop {
    micros: Vec<f64>,
    lost: usize,
    /// Share of CPU time the hypervisor took while it ran (a VM's tail latency is mostly this).
    steal: Option<f64>,
}

/// (steal, total) jiffies of all CPUs from /proc/stat; `None` where there is none.
fn cpu_steal() -> Option<(u64, u64)> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let v: Vec<u64> = stat.lines().next()?.split_whitespace().skip(1).map_while(|x| x.parse().ok()).collect();
    Some((*v.get(7)?, v.iter().take(8).sum()))
}

/// A grid handed to the transport's sink -> received by `evox listen` in a child process, for `n`
/// grids. Both ends read CLOCK_MONOTONIC, so the difference is the hop (serialisation included).
/// As in the node, an immediate sink (iceoryx2) takes the grid on the thread that made it, and a
/// queued one (ROS 2) on a thread of its own, through a channel.
fn transport_hop(kind: Transport, reconstructor: &mut Reconstructor, scans: &[crate::payload::Scan], before: Before, n: usize) -> anyhow::Result<Hop> {
    let dir = tempfile::tempdir().context("temp dir")?;
    let cfg_path = dir.path().join("bench.toml");
    let service = format!("evox-bench/{}/voxels", std::process::id());
    std::fs::write(&cfg_path, format!("[ros2]\ndomain_id = {BENCH_DOMAIN}\nlocalhost_only = true\n\n[shm]\nvoxels_service = \"{service}\"\n"))?;
    let cfg = Config::load(&cfg_path)?;
    let from = match kind {
        Transport::Ros2 => "ros2",
        _ => "shm",
    };
    let mut child = Command::new(std::env::current_exe()?)
        .args(["listen", "--log", "warn", "--busy-poll", "--timeout", "60", "--from", from, "--config"])
        .arg(&cfg_path)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .context("spawning evox listen")?;
    let stdout = child.stdout.take().context("listener stdout")?;
    let (tx, rx) = crossbeam_channel::unbounded::<serde_json::Value>();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stdout).lines().map_while(Result::ok) {
            if tx.send(serde_json::from_str(&line).unwrap_or_default()).is_err() {
                break;
            }
        }
    });
    let result = (|| {
        let hello = rx.recv_timeout(Duration::from_secs(30)).context("evox listen did not start")?;
        anyhow::ensure!(hello["listening"].is_string(), "evox listen said {hello}");
        let (sinks, _) = crate::publish::open(&OutputConfig { sinks: vec![kind], ..cfg.output.clone() }, &crate::ros2::Participant::new(&cfg.ros2), &cfg.shm, false)?;
        let mut route = match sinks.immediate {
            Some(sink) => Route::Here(sink),
            None => Route::thread(sinks.queued),
        };
        let mut r = reconstructor.reconstruct(&scans[0])?;
        // A volatile ROS 2 topic delivers nothing to a reader it has not matched yet: probe first.
        let t = Instant::now();
        r.scan_seq = PROBE_SEQ;
        loop {
            route.deliver(r.clone())?;
            if rx.recv_timeout(Duration::from_millis(100)).is_ok() {
                break;
            }
            anyhow::ensure!(t.elapsed() < Duration::from_secs(30), "{from}: the listener heard nothing in 30 s");
        }
        std::thread::sleep(Duration::from_millis(300));
        while rx.try_recv().is_ok() {}
        let steal0 = cpu_steal();
        let mut sent = vec![0u64; n];
        for (i, t0) in sent.iter_mut().enumerate() {
            let mut next = match before {
                Before::Reconstruction => reconstructor.reconstruct(&scans[i % scans.len()])?,
                Before::Idle => r.clone(),
            };
            next.scan_seq = i as u64;
            *t0 = monotonic_ns();
            route.deliver(next)?;
            std::thread::sleep(GRID_GAP);
        }
        let mut sink = route.into_sink()?;
        let mut micros = Vec::with_capacity(n);
        let deadline = Instant::now() + Duration::from_secs(5);
        while micros.len() < n && Instant::now() < deadline {
            let Ok(v) = rx.recv_timeout(Duration::from_millis(100)) else { continue };
            if let (Some(seq), Some(t1)) = (v["seq"].as_u64(), v["recv_mono_ns"].as_u64())
                && let Some(&t0) = sent.get(seq as usize)
            {
                micros.push(t1.saturating_sub(t0) as f64 / 1e3);
            }
        }
        let steal = steal0.zip(cpu_steal()).map(|((s0, t0), (s1, t1))| (s1 - s0) as f64 / (t1 - t0).max(1) as f64);
        sink.finish()?;
        Ok(Hop { lost: n - micros.len(), micros, steal })
    })();
    let _ = child.kill();
    let _ = child.wait();
    result
}

/// How a timed grid reaches its sink: on this thread (an immediate sink), or through a channel to
/// the sink's own thread (a queued one), as the pipeline routes them.
enum Route {
    Here(Box<dyn Sink>),
    Thread(crossbeam_channel::Sender<Reconstruction>, std::thread::JoinHandle<Result<Box<dyn Sink>, SinkError>>),
}

impl Route {
    fn thread(mut sink: Box<dyn Sink>) -> Self {
        let (tx, rx) = crossbeam_channel::bounded::<Reconstruction>(1);
        Self::Thread(
            tx,
            std::thread::spawn(move || {
                for r in rx {
                    sink.voxels(&r)?;
                }
                Ok(sink)
            }),
        )
    }

    fn deliver(&mut self, r: Reconstruction) -> anyhow::Result<()> {
        match self {
            Self::Here(sink) => sink.voxels(&r)?,
            // A closed channel is a failed sink thread, whose error `into_sink` returns.
            Self::Thread(tx, _) => tx.send(r).unwrap_or(()),
        }
        Ok(())
    }

    /// The sink back, once everything sent is delivered.
    fn into_sink(self) -> anyhow::Result<Box<dyn Sink>> {
        match self {
            Self::Here(sink) => Ok(sink),
            Self::Thread(tx, thread) => {
                drop(tx);
                Ok(thread.join().map_err(|_| anyhow::anyhow!("the bench's sink thread panicked"))??)
            }
        }
    }
}

/// Everything `evox bench` measured, printed as markdown tables.
struct Figures {
    model: String,
    backend: crate::model::BackendKind,
    input_shape: [usize; 4],
    /// Model only, per scan, ms.
    inference: Vec<f64>,
    /// Scan complete -> written, whole node, ms.
    node: Vec<f64>,
    hops: Vec<(&'static str, Hop)>,
    load: Duration,
    scans: usize,
    input: std::path::PathBuf,
    wall_per_run: Duration,
    rss_mib: f64,
    /// The model's worker threads in the node and hop figures.
    model_threads: usize,
}

/// Model load and the model alone on each of the recording's scans, `n` times.
fn time_model(a: &BenchArgs, model: &Model, inputs: &[Vec<f32>]) -> Vec<f64> {
    let _ = model.probabilities(&inputs[0]); // warm-up
    (0..a.scans.max(1))
        .map(|i| {
            let t = Instant::now();
            std::hint::black_box(model.probabilities(&inputs[i % inputs.len()]));
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect()
}

/// The whole node, recording -> VoxelGrid in an MCAP, repeated `runs` times: per-scan latencies
/// (ms) and the wall time of one run.
fn time_node(a: &BenchArgs, spec: &crate::model::InputSpec, runs: usize, threads: usize, out: &std::path::Path) -> Result<(Vec<f64>, Duration), CommandError> {
    let latencies = Arc::new(Mutex::new(Vec::new()));
    let mut cfg = Config::default();
    cfg.source.inputs = vec![a.input.clone()];
    cfg.adopt_framing(&spec.framing()).map_err(|e| CommandError::Usage(e.to_string()))?;
    let mut wall = Duration::ZERO;
    for _ in 0..runs {
        let m = Model::load(&a.model, a.backend)?;
        let sink = TimedSink { inner: Box::new(McapSink::create(out, &Default::default())?), latencies: latencies.clone() };
        let t = Instant::now();
        let report = crate::pipeline::run(&cfg, Box::new(McapSource::new(cfg.source.inputs.clone(), None, 0.0)), Some(Reconstructor::new(m, None, threads)?), sink, &AtomicBool::new(false), &|| {});
        wall += t.elapsed();
        if !report.clean() {
            return Err(anyhow::anyhow!("bench run failed:\n{report}").into());
        }
    }
    let node = latencies.lock().expect("latencies").clone();
    Ok((node, wall / runs as u32))
}

pub fn bench(a: BenchArgs) -> Result<(), CommandError> {
    if let Some(minutes) = a.soak {
        return super::soak::soak(&a, minutes);
    }
    let load_started = Instant::now();
    let model = Model::load(&a.model, a.backend).map_err(|e| CommandError::Usage(e.to_string()))?;
    let load = load_started.elapsed();
    let spec = model.manifest.model.input.clone();
    let rec = read_recording(&a.input).map_err(anyhow::Error::from)?;
    let (scans, _) = crate::framing::scans_offline(&spec.framing(), events_to_packets(&rec.events, rec.sensor.0, rec.sensor.1), a.scans.max(1));
    if scans.is_empty() {
        return Err(CommandError::Usage(format!("{}: no complete scan", a.input.display())));
    }
    let inputs: Vec<Vec<f32>> = scans.iter().map(|s| scan_input(s, &spec)).collect::<Result<_, _>>()?;
    let inference = time_model(&a, &model, &inputs);
    let dir = tempfile::tempdir().context("temp dir")?;
    let out = dir.path().join("bench.mcap");
    let model_threads = crate::config::model_worker_threads(a.model_threads);
    let (node, wall_per_run) = time_node(&a, &spec, a.scans.div_ceil(scans.len()).max(1), model_threads, &out)?;
    let rss_mib = run_peak_rss(&a, &out)?;
    let mut hops = Vec::new();
    if a.transport_grids > 0 {
        let mut reconstructor = Reconstructor::new(Model::load(&a.model, a.backend)?, None, model_threads)?;
        for (kind, before, name) in [
            (Transport::Shm, Before::Reconstruction, "iceoryx2 `evox/voxels` (VoxelFrame32, 163,896 B; busy-polling subscriber), right after the model, on its thread"),
            (Transport::Shm, Before::Idle, "the same after 10 ms idle"),
            (Transport::Ros2, Before::Reconstruction, "ROS 2 loopback `/evox/voxels` (VoxelGrid, reliable; then PointCloud2), right after the model, through the sink thread"),
        ] {
            hops.push((name, transport_hop(kind, &mut reconstructor, &scans, before, a.transport_grids)?));
        }
    }
    let figures = Figures {
        model: model.label(),
        backend: a.backend,
        input_shape: [spec.channels(), spec.depth(), spec.size, spec.size],
        inference,
        node,
        hops,
        load,
        scans: scans.len(),
        input: a.input.clone(),
        wall_per_run,
        rss_mib,
        model_threads,
    };
    super::print_stdout(&figures)
}

impl std::fmt::Display for Figures {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        let [c, d, h, w] = self.input_shape;
        writeln!(f, "evox bench: {} on {:?}, {threads} CPUs, input {c}x{d}x{h}x{w}; the node's model on {} worker thread(s)", self.model, self.backend, self.model_threads)?;
        writeln!(f)?;
        writeln!(f, "| latency (ms) | n | p50 | p99 | max |")?;
        writeln!(f, "|---|---:|---:|---:|---:|")?;
        writeln!(f, "{}", row("reconstruction (model only, per scan, on every CPU)", self.inference.clone()))?;
        writeln!(f, "{}", row("scan complete -> VoxelGrid + PointCloud2 written (whole node)", self.node.clone()))?;
        if !self.hops.is_empty() {
            writeln!(f)?;
            writeln!(f, "| voxels handed to the sink -> received by `evox listen` in another process (µs) | n | lost | p50 | p99 | max | CPU steal |")?;
            writeln!(f, "|---|---:|---:|---:|---:|---:|---:|")?;
            for (name, h) in &self.hops {
                let mut micros = h.micros.clone();
                micros.sort_by(f64::total_cmp);
                let steal = h.steal.map_or("-".into(), |s| format!("{:.1}%", s * 100.0));
                match micros.last() {
                    Some(&max) => writeln!(f, "| {name} | {} | {} | {:.1} | {:.1} | {max:.1} | {steal} |", micros.len(), h.lost, percentile(&micros, 0.5), percentile(&micros, 0.99))?,
                    None => writeln!(f, "| {name} | 0 | {} | - | - | - | {steal} |", h.lost)?,
                }
            }
        }
        writeln!(f)?;
        writeln!(f, "| figure | value |")?;
        writeln!(f, "|---|---:|")?;
        writeln!(f, "| model load | {:.0} ms |", self.load.as_secs_f64() * 1e3)?;
        writeln!(f, "| node wall time per {} scans of {} | {:.2} s |", self.scans, self.input.display(), self.wall_per_run.as_secs_f64())?;
        writeln!(f, "| peak RSS of `evox run` | {:.0} MiB |", self.rss_mib)
    }
}
