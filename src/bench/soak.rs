//! The soak: the node for minutes or days on recordings replayed in a loop at recorded speed,
//! through all three sinks (MCAP, ROS 2, iceoryx2) into two `evox listen` subscribers in other
//! processes. Every minute a [`MinuteRow`] (RSS and its anonymous part, heap, fds, threads, scan
//! latency, what each subscriber received); at the end a [`SoakSummary`] with the RSS slopes.
//!
//! The MCAP output is split every [`SOAK_SPLIT_SCANS`] scans, as a node meant to run for days
//! should be: a file's summary indexes every scan in it, which is memory until the file ends.

use super::BenchError;
use super::listener::{Listener, peer_config, write_config};
use super::process::{ProcessSample, mean_max, slope_mib_per_hour};
use super::timing::{TimedSink, percentile, sorted};
use crate::model::Model;
use crate::pipeline::RunReport;
use crate::reconstruct::Reconstructor;
use crate::recording::McapSource;
use crate::source::{EventSource, looping::LoopingSource};
use crate::transport::Transport;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The soak's own DDS domains (loopback only; one picked by the process id, as its namespace and
/// iceoryx2 service are named by it), away from a running node, from a second soak beside it and
/// from the hop benchmark's domain 231.
const SOAK_DOMAINS: std::ops::RangeInclusive<u32> = 200..=230;

/// Ten minutes of scans at the default framing (0.5 s each) per output file.
pub const SOAK_SPLIT_SCANS: u64 = 1200;

/// What a soak runs.
pub struct SoakRequest {
    pub model: Model,
    pub inputs: Vec<PathBuf>,
    pub minutes: f64,
    pub model_threads: usize,
}

/// Every `.mcap` recording in the folder of `input`, sorted.
pub fn recordings_beside(input: &Path) -> Result<Vec<PathBuf>, BenchError> {
    let dir = input.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let entries = std::fs::read_dir(dir).map_err(|source| BenchError::Io { what: format!("reading {}", dir.display()), source })?;
    let mut inputs: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.extension().is_some_and(|x| x == "mcap")).collect();
    inputs.sort();
    if inputs.is_empty() {
        return Err(BenchError::Usage(format!("no .mcap recordings in {}", dir.display())));
    }
    Ok(inputs)
}

/// One minute of the soak.
#[derive(Debug, Clone, Copy, Default)]
pub struct MinuteRow {
    pub minute: u64,
    /// The minute's mean readings (fds and threads: its last).
    pub mean: ProcessSample,
    pub rss_max: f64,
    pub anon_max: f64,
    pub heap_max: f64,
    pub scans: usize,
    pub latency_p50_ms: f64,
    pub latency_p99_ms: f64,
    pub shm_received: u64,
    pub ros2_received: u64,
    pub loops: u64,
}

impl MinuteRow {
    pub const HEADER: &str = "| minute | RSS mean / max (MiB) | anonymous mean / max (MiB) | heap in use mean / max (MiB) | fds | threads | scans | latency p50 / p99 (ms) | shm received | ROS 2 received | loops |\n|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|";
}

impl std::fmt::Display for MinuteRow {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let m = &self.mean;
        write!(
            f,
            "| {} | {:.1} / {:.1} | {:.1} / {:.1} | {:.1} / {:.1} | {} | {} | {} | {:.1} / {:.1} | {} | {} | {} |",
            self.minute, m.rss, self.rss_max, m.anon, self.anon_max, m.heap, self.heap_max, m.fds, m.threads, self.scans, self.latency_p50_ms, self.latency_p99_ms, self.shm_received, self.ros2_received, self.loops
        )
    }
}

/// The whole soak.
#[derive(Debug)]
pub struct SoakSummary {
    pub wall: Duration,
    pub rows: Vec<MinuteRow>,
    /// Every grid's latency, sorted, ms.
    pub latencies: Vec<f64>,
    pub output_files: usize,
    /// Grids each subscriber received in all, and passes over the recordings.
    pub shm_received: u64,
    pub ros2_received: u64,
    pub loops: u64,
    pub report: RunReport,
}

/// What the soak's threads share: the counters the monitor reads each minute.
#[derive(Default)]
struct Counters {
    latencies: Arc<Mutex<Vec<f64>>>,
    passes: Arc<AtomicU64>,
    shm: Arc<AtomicU64>,
    ros2: Arc<AtomicU64>,
}

/// Runs the soak; `minute` gets each minute's row as it ends.
pub fn soak(req: SoakRequest, stop: &AtomicBool, minute: &(dyn Fn(&MinuteRow) + Sync)) -> Result<SoakSummary, BenchError> {
    if !(req.minutes > 0.0 && req.minutes <= 7.0 * 24.0 * 60.0) {
        return Err(BenchError::Usage("--soak takes minutes in (0, 10080]".into()));
    }
    let work = tempfile::tempdir().map_err(|source| BenchError::Io { what: "a temporary directory".into(), source })?;
    let domain = SOAK_DOMAINS.start() + std::process::id() % (SOAK_DOMAINS.end() - SOAK_DOMAINS.start() + 1);
    let mut cfg = peer_config(domain, "soak");
    cfg.ros2.linger_ms = 0;
    let peers = write_config(&cfg, work.path())?;
    cfg.adopt_framing(&req.model.manifest.model.input.framing()).map_err(|e| BenchError::Usage(e.to_string()))?;
    cfg.output.sinks = vec![Transport::Mcap, Transport::Ros2, Transport::Shm];
    cfg.output.path = work.path().join("soak.mcap");
    cfg.output.split_scans = SOAK_SPLIT_SCANS;
    let counters = Counters::default();
    let participant = crate::ros2::Participant::new(&cfg.ros2);
    let (sinks, _) = crate::connect::sinks(&cfg.output, &participant, &cfg.shm, false)?;
    let listeners = [Listener::spawn(Transport::Shm, &peers, &[])?, Listener::spawn(Transport::Ros2, &peers, &[])?];
    listeners[0].count_grids(counters.shm.clone());
    listeners[1].count_grids(counters.ros2.clone());
    let started = Instant::now();
    // A few seconds past the last whole minute, so that its sample sees the node still running.
    let until = started + Duration::from_secs_f64(req.minutes * 60.0 + 5.0);
    let (inputs, passes) = (req.inputs.clone(), counters.passes.clone());
    let source = LoopingSource::new(until, move || {
        passes.fetch_add(1, Ordering::Relaxed);
        Box::new(McapSource::new(inputs.clone(), None, 1.0)) as Box<dyn EventSource>
    });
    let sinks = crate::publish::Sinks { queued: Box::new(TimedSink { inner: sinks.queued, latencies: counters.latencies.clone() }), ..sinks };
    let reconstructor = Reconstructor::new(req.model, req.model_threads)?;
    let done = AtomicBool::new(false);
    let (report, rows) = std::thread::scope(|s| {
        let monitor = s.spawn(|| monitor(started, &counters, &done, stop, minute));
        let report = crate::pipeline::run(&cfg, Box::new(source), Some(reconstructor), sinks, stop, &|| {});
        done.store(true, Ordering::Relaxed);
        (report, monitor.join().expect("soak monitor panicked"))
    });
    std::thread::sleep(Duration::from_secs(2)); // the listeners' last grids
    drop(listeners);
    let mut latencies: Vec<f64> = rows.1;
    latencies.extend(std::mem::take(&mut *counters.latencies.lock().expect("latencies")));
    let output_files = std::fs::read_dir(work.path()).map_or(0, |d| d.filter_map(Result::ok).filter(|e| e.path().extension().is_some_and(|x| x == "mcap")).count());
    let (shm_received, ros2_received, loops) = (counters.shm.load(Ordering::Relaxed), counters.ros2.load(Ordering::Relaxed), counters.passes.load(Ordering::Relaxed));
    Ok(SoakSummary { wall: started.elapsed(), rows: rows.0, latencies: sorted(latencies), output_files, shm_received, ros2_received, loops, report })
}

/// Samples this process once a second and reports each whole minute, until `done` or `stop`.
/// Returns the rows and every latency it took off the counters.
fn monitor(started: Instant, c: &Counters, done: &AtomicBool, stop: &AtomicBool, report: &(dyn Fn(&MinuteRow) + Sync)) -> (Vec<MinuteRow>, Vec<f64>) {
    let (mut rows, mut all) = (Vec::new(), Vec::new());
    let running = || !done.load(Ordering::Relaxed) && !stop.load(Ordering::Relaxed);
    while running() {
        let minute = rows.len() as u64 + 1;
        let next = started + Duration::from_secs(60 * minute);
        // Once a second: the file pages in the RSS come and go by megabytes, so a minute's mean,
        // not one reading, is what the slopes are fitted to.
        let mut seen: Vec<ProcessSample> = Vec::with_capacity(61);
        let mut next_read = Instant::now();
        while Instant::now() < next && running() {
            if Instant::now() >= next_read {
                seen.push(ProcessSample::now());
                next_read += Duration::from_secs(1);
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        if Instant::now() < next {
            break;
        }
        let lat = sorted(std::mem::take(&mut *c.latencies.lock().expect("latencies")));
        let now = ProcessSample::now();
        seen.push(now);
        let ((rss, rss_max), (anon, anon_max), (heap, heap_max)) = (mean_max(&seen, |s| s.rss), mean_max(&seen, |s| s.anon), mean_max(&seen, |s| s.heap));
        let row = MinuteRow {
            minute,
            mean: ProcessSample { rss, anon, heap, ..now },
            rss_max,
            anon_max,
            heap_max,
            scans: lat.len(),
            latency_p50_ms: percentile(&lat, 0.5),
            latency_p99_ms: percentile(&lat, 0.99),
            shm_received: c.shm.load(Ordering::Relaxed),
            ros2_received: c.ros2.load(Ordering::Relaxed),
            loops: c.passes.load(Ordering::Relaxed),
        };
        report(&row);
        rows.push(row);
        all.extend(lat);
    }
    (rows, all)
}

impl SoakSummary {
    /// The slope of a reading over the minutes fitted: after the first 5 (model, allocator and DDS
    /// warm-up) where there are 10.
    fn slope(&self, f: fn(&ProcessSample) -> f64) -> (usize, f64) {
        let fitted: Vec<(f64, f64)> = self.rows.iter().filter(|r| self.rows.len() < 10 || r.minute > 5).map(|r| (r.minute as f64, f(&r.mean))).collect();
        (fitted.len(), if fitted.len() >= 2 { slope_mib_per_hour(&fitted) } else { f64::NAN })
    }
}

impl std::fmt::Display for SoakSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let range = |g: fn(&ProcessSample) -> usize| (self.rows.iter().map(|r| g(&r.mean)).min().unwrap_or(0), self.rows.iter().map(|r| g(&r.mean)).max().unwrap_or(0));
        let ((fd0, fd1), (th0, th1)) = (range(|s| s.fds), range(|s| s.threads));
        let (first, last) = (self.rows.first().copied().unwrap_or_default(), self.rows.last().copied().unwrap_or_default());
        let lat = &self.latencies;
        let (fitted, rss_slope) = self.slope(|s| s.rss);
        writeln!(f, "| soak figure | value |\n|---|---:|")?;
        writeln!(f, "| wall time | {:.1} min |", self.wall.as_secs_f64() / 60.0)?;
        writeln!(f, "| loops over the recordings | {} |", self.loops)?;
        writeln!(f, "| scans reconstructed / grids written | {} / {} |", self.report.scans, lat.len())?;
        writeln!(f, "| grids received: shm / ROS 2 | {} / {} |", self.shm_received, self.ros2_received)?;
        writeln!(f, "| latency p50 / p99 / max (ms) | {:.1} / {:.1} / {:.1} |", percentile(lat, 0.5), percentile(lat, 0.99), lat.last().copied().unwrap_or(f64::NAN))?;
        writeln!(f, "| output files | {} |", self.output_files)?;
        writeln!(f, "| RSS mean, first / last minute (MiB) | {:.1} / {:.1} |", first.mean.rss, last.mean.rss)?;
        writeln!(f, "| anonymous RSS mean, first / last minute (MiB) | {:.1} / {:.1} |", first.mean.anon, last.mean.anon)?;
        writeln!(f, "| heap in use mean, first / last minute (MiB) | {:.1} / {:.1} |", first.mean.heap, last.mean.heap)?;
        writeln!(f, "| RSS slope ({fitted} minutes fitted) | {rss_slope:.2} MiB/hour |")?;
        writeln!(f, "| anonymous RSS slope (the same minutes) | {:.2} MiB/hour |", self.slope(|s| s.anon).1)?;
        writeln!(f, "| heap in use slope (the same minutes) | {:.2} MiB/hour |", self.slope(|s| s.heap).1)?;
        writeln!(f, "| open fds min / max | {fd0} / {fd1} |")?;
        writeln!(f, "| threads min / max | {th0} / {th1} |")?;
        writeln!(f, "| run clean (inputs read, sinks delivered) | {} |", self.report.clean())
    }
}
