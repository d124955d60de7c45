//! `evox bench --soak MINUTES`: the node runs for that long on recordings replayed in a loop at
//! recorded speed, through all three sinks (MCAP, ROS 2, iceoryx2) into two `evox listen`
//! subscribers in other processes. Every minute it prints the node's RSS (and its anonymous part), open fds and threads,
//! the scan latency (scan complete -> written to every sink) and what each subscriber received;
//! at the end, the RSS slope. A benchmark, not a test: it only reports.
//!
//! The MCAP output is split every [`SOAK_SPLIT_SCANS`] scans, as a node meant to run for days
//! should be: a file's summary indexes every scan in it, which is memory until the file ends.

use super::CommandError;
use super::bench::{TimedSink, percentile};
use crate::cli::BenchArgs;
use crate::config::Config;
use crate::model::Model;
use crate::model::reconstruct::Reconstructor;
use crate::source::{EventSource, McapSource, SourcePacket, SourceReport};
use crate::transport::Transport;
use anyhow::Context;
use std::io::{BufRead, Write};
use std::ops::ControlFlow;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The soak's own DDS domains (loopback only; one picked by the process id, as its iceoryx2
/// service is named by it), away from a running node and from a second soak beside it.
const SOAK_DOMAINS: std::ops::RangeInclusive<u32> = 200..=231;

/// Ten minutes of scans at the default framing (0.5 s each) per output file.
const SOAK_SPLIT_SCANS: u64 = 1200;

/// Replays its recordings again and again until the deadline or a stop request.
struct LoopingSource {
    inputs: Vec<PathBuf>,
    until: Instant,
    passes: Arc<AtomicU64>,
}

impl EventSource for LoopingSource {
    fn run(&mut self, stop: &AtomicBool, out: &mut dyn FnMut(SourcePacket) -> ControlFlow<()>) -> SourceReport {
        let mut total = SourceReport::default();
        let mut ended = false;
        while !ended && Instant::now() < self.until && !stop.load(Ordering::Relaxed) {
            let mut guarded = |p: SourcePacket| {
                if Instant::now() >= self.until {
                    ended = true;
                    return ControlFlow::Break(());
                }
                let r = out(p);
                ended |= r.is_break();
                r
            };
            let rep = McapSource::new(self.inputs.clone(), None, 1.0).run(stop, &mut guarded);
            total.add_counts(&rep);
            // One pass's errors are enough to name the problem; a loop must not grow a list.
            if total.input_errors.is_empty() {
                total.input_errors = rep.input_errors;
            }
            self.passes.fetch_add(1, Ordering::Relaxed);
        }
        total
    }
}

/// One reading of this process, from /proc/self.
#[derive(Clone, Copy, Default)]
struct ProcessSample {
    /// Resident set, MiB.
    rss: f64,
    /// Its anonymous part (heap, stacks), MiB: where a leak shows. The rest is mostly file pages
    /// (the binary, the memory-mapped recordings) that the kernel maps and reclaims at will.
    anon: f64,
    /// Bytes allocated and not yet freed, MiB (`memory::heap_in_use`; NaN where unknown). A leak
    /// grows this; the anonymous RSS also holds what the allocator keeps between trims, and lacks
    /// allocated pages never written (zeroed blocks straight from mmap).
    heap: f64,
    fds: usize,
    threads: usize,
}

fn process_sample() -> ProcessSample {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let field = |name: &str| status.lines().find_map(|l| l.strip_prefix(name)).and_then(|v| v.split_whitespace().next()?.parse::<f64>().ok()).unwrap_or(0.0);
    let fds = std::fs::read_dir("/proc/self/fd").map_or(0, |d| d.count());
    let heap = crate::memory::heap_in_use().map_or(f64::NAN, |b| b as f64 / (1024.0 * 1024.0));
    ProcessSample { rss: field("VmRSS:") / 1024.0, anon: field("RssAnon:") / 1024.0, heap, fds, threads: field("Threads:") as usize }
}

/// The mean and max of a minute's readings of `f`.
fn mean_max(seen: &[ProcessSample], f: fn(&ProcessSample) -> f64) -> (f64, f64) {
    (seen.iter().map(f).sum::<f64>() / seen.len().max(1) as f64, seen.iter().map(f).fold(f64::MIN, f64::max))
}

/// An `evox listen` child that counts the grids it prints.
fn listener(from: &str, cfg: &std::path::Path, received: Arc<AtomicU64>) -> anyhow::Result<Child> {
    let mut child = Command::new(std::env::current_exe()?)
        .args(["listen", "--log", "warn", "--from", from, "--config"])
        .arg(cfg)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .with_context(|| format!("spawning evox listen --from {from}"))?;
    let stdout = child.stdout.take().context("listener stdout")?;
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stdout).lines().map_while(Result::ok) {
            if line.contains("\"seq\"") {
                received.fetch_add(1, Ordering::Relaxed);
            }
        }
    });
    Ok(child)
}

/// Least-squares slope of (minute, MiB), in MiB per hour.
fn slope_mib_per_hour(points: &[(f64, f64)]) -> f64 {
    let n = points.len() as f64;
    let (mx, my) = (points.iter().map(|p| p.0).sum::<f64>() / n, points.iter().map(|p| p.1).sum::<f64>() / n);
    let (sxy, sxx) = points.iter().fold((0.0, 0.0), |(sxy, sxx), (x, y)| (sxy + (x - mx) * (y - my), sxx + (x - mx) * (x - mx)));
    if sxx == 0.0 { 0.0 } else { sxy / sxx * 60.0 }
}

pub fn soak(a: &BenchArgs, minutes: f64) -> Result<(), CommandError> {
    if !(minutes > 0.0 && minutes <= 7.0 * 24.0 * 60.0) {
        return Err(CommandError::Usage("--soak takes minutes in (0, 10080]".into()));
    }
    let dir = a.input.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(std::path::Path::new("."));
    let mut inputs: Vec<PathBuf> = std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))?.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.extension().is_some_and(|x| x == "mcap")).collect();
    inputs.sort();
    if inputs.is_empty() {
        return Err(CommandError::Usage(format!("no .mcap recordings in {}", dir.display())));
    }
    let work = tempfile::tempdir().context("temp dir")?;
    let cfg_path = work.path().join("soak.toml");
    let service = format!("evox-soak/{}/voxels", std::process::id());
    let domain = SOAK_DOMAINS.start() + std::process::id() % (SOAK_DOMAINS.end() - SOAK_DOMAINS.start() + 1);
    std::fs::write(&cfg_path, format!("[ros2]\ndomain_id = {domain}\nlocalhost_only = true\nlinger_ms = 0\n\n[shm]\nvoxels_service = \"{service}\"\n")).context("writing the soak config")?;
    let mut cfg = Config::load(&cfg_path)?;
    let model = Model::load(&a.model, a.backend).map_err(|e| CommandError::Usage(e.to_string()))?;
    cfg.adopt_framing(&model.manifest.model.input.framing()).map_err(|e| CommandError::Usage(e.to_string()))?;
    cfg.output.sinks = vec![Transport::Mcap, Transport::Ros2, Transport::Shm];
    let out = work.path().join("soak.mcap");
    cfg.output.path = out.clone();
    cfg.output.split_scans = SOAK_SPLIT_SCANS;

    let stop = super::stop_on_signals()?;
    let (shm_rx, ros2_rx) = (Arc::new(AtomicU64::new(0)), Arc::new(AtomicU64::new(0)));
    let participant = crate::ros2::Participant::new(&cfg.ros2);
    let (sinks, _) = crate::publish::open(&cfg.output, &participant, &cfg.shm, false)?;
    let mut children = vec![listener("shm", &cfg_path, shm_rx.clone())?, listener("ros2", &cfg_path, ros2_rx.clone())?];
    let latencies = Arc::new(Mutex::new(Vec::new()));
    let passes = Arc::new(AtomicU64::new(0));
    let started = Instant::now();
    // A few seconds past the last whole minute, so that its sample sees the node still running.
    let until = started + Duration::from_secs_f64(minutes * 60.0 + 5.0);
    let source = LoopingSource { inputs: inputs.clone(), until, passes: passes.clone() };
    let sinks = crate::publish::Sinks { queued: Box::new(TimedSink { inner: sinks.queued, latencies: latencies.clone() }), ..sinks };

    println!("evox bench --soak {minutes} min: {} in a loop at recorded speed, sinks mcap (a new file every {SOAK_SPLIT_SCANS} scans) + ros2 + shm, `evox listen --from shm` and `--from ros2` in other processes (DDS domain {domain}), allocator {}", inputs.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", "), crate::memory::ALLOCATOR_NAME);
    println!();
    println!("| minute | RSS mean / max (MiB) | anonymous mean / max (MiB) | heap in use mean / max (MiB) | fds | threads | scans | latency p50 / p99 (ms) | shm received | ROS 2 received | loops |");
    println!("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    let done = Arc::new(AtomicBool::new(false));
    let monitor = {
        let (done, stop, latencies, passes, shm_rx, ros2_rx) = (done.clone(), stop.clone(), latencies.clone(), passes.clone(), shm_rx.clone(), ros2_rx.clone());
        std::thread::spawn(move || {
            let mut samples = Vec::new();
            let mut all = Vec::new();
            let mut minute = 0u64;
            while !done.load(Ordering::Relaxed) && !stop.load(Ordering::Relaxed) {
                let next = started + Duration::from_secs(60 * (minute + 1));
                // Once a second: the file pages in the RSS come and go by megabytes, so a minute's
                // mean, not one reading, is what the slopes are fitted to.
                let mut seen: Vec<ProcessSample> = Vec::with_capacity(61);
                let mut next_read = Instant::now();
                while Instant::now() < next && !done.load(Ordering::Relaxed) && !stop.load(Ordering::Relaxed) {
                    if Instant::now() >= next_read {
                        seen.push(process_sample());
                        next_read += Duration::from_secs(1);
                    }
                    std::thread::sleep(Duration::from_millis(100));
                }
                if Instant::now() < next {
                    break;
                }
                minute += 1;
                let mut lat: Vec<f64> = std::mem::take(&mut *latencies.lock().expect("latencies"));
                lat.sort_by(f64::total_cmp);
                let now = process_sample();
                seen.push(now);
                let ((rss, rss_max), (anon, anon_max), (heap, heap_max)) = (mean_max(&seen, |s| s.rss), mean_max(&seen, |s| s.anon), mean_max(&seen, |s| s.heap));
                println!(
                    "| {minute} | {rss:.1} / {rss_max:.1} | {anon:.1} / {anon_max:.1} | {heap:.1} / {heap_max:.1} | {} | {} | {} | {:.1} / {:.1} | {} | {} | {} |",
                    now.fds,
                    now.threads,
                    lat.len(),
                    percentile(&lat, 0.5),
                    percentile(&lat, 0.99),
                    shm_rx.load(Ordering::Relaxed),
                    ros2_rx.load(Ordering::Relaxed),
                    passes.load(Ordering::Relaxed)
                );
                let _ = std::io::stdout().flush();
                samples.push((minute as f64, ProcessSample { rss, anon, heap, ..now }));
                all.extend(lat);
            }
            (samples, all)
        })
    };
    let reconstructor = Some(Reconstructor::new(model, None, crate::config::model_worker_threads(a.model_threads))?);
    let report = crate::pipeline::run(&cfg, Box::new(source), reconstructor, sinks, &stop, &|| {});
    done.store(true, Ordering::Relaxed);
    let (samples, mut all) = monitor.join().map_err(|_| anyhow::anyhow!("soak monitor panicked"))?;
    all.extend(std::mem::take(&mut *latencies.lock().expect("latencies")));
    std::thread::sleep(Duration::from_secs(2)); // the listeners' last grids
    for c in &mut children {
        let _ = c.kill();
        let _ = c.wait();
    }
    all.sort_by(f64::total_cmp);
    // The slope after the first 5 minutes (model, allocator and DDS warm-up), where there are 10.
    let fitted: Vec<&(f64, ProcessSample)> = samples.iter().filter(|s| samples.len() < 10 || s.0 > 5.0).collect();
    let slope = |f: fn(&ProcessSample) -> f64| {
        let points: Vec<(f64, f64)> = fitted.iter().map(|(m, s)| (*m, f(s))).collect();
        if points.len() >= 2 { slope_mib_per_hour(&points) } else { f64::NAN }
    };
    let range = |f: fn(&ProcessSample) -> usize| (samples.iter().map(|s| f(&s.1)).min().unwrap_or(0), samples.iter().map(|s| f(&s.1)).max().unwrap_or(0));
    let ((fd0, fd1), (th0, th1)) = (range(|s| s.fds), range(|s| s.threads));
    let (first, last) = (samples.first().map(|s| s.1).unwrap_or_default(), samples.last().map(|s| s.1).unwrap_or_default());
    println!();
    println!("| soak figure | value |");
    println!("|---|---:|");
    println!("| wall time | {:.1} min |", started.elapsed().as_secs_f64() / 60.0);
    println!("| loops over the recordings | {} |", passes.load(Ordering::Relaxed));
    println!("| scans reconstructed / grids written | {} / {} |", report.scans, all.len());
    println!("| grids received: shm / ROS 2 | {} / {} |", shm_rx.load(Ordering::Relaxed), ros2_rx.load(Ordering::Relaxed));
    println!("| latency p50 / p99 / max (ms) | {:.1} / {:.1} / {:.1} |", percentile(&all, 0.5), percentile(&all, 0.99), all.last().copied().unwrap_or(f64::NAN));
    println!("| output files | {} |", std::fs::read_dir(work.path()).map_or(0, |d| d.filter_map(Result::ok).filter(|e| e.path().extension().is_some_and(|x| x == "mcap")).count()));
    println!("| RSS mean, first / last minute (MiB) | {:.1} / {:.1} |", first.rss, last.rss);
    println!("| anonymous RSS mean, first / last minute (MiB) | {:.1} / {:.1} |", first.anon, last.anon);
    println!("| heap in use mean, first / last minute (MiB) | {:.1} / {:.1} |", first.heap, last.heap);
    println!("| RSS slope ({} minutes fitted) | {:.2} MiB/hour |", fitted.len(), slope(|s| s.rss));
    println!("| anonymous RSS slope (the same minutes) | {:.2} MiB/hour |", slope(|s| s.anon));
    println!("| heap in use slope (the same minutes) | {:.2} MiB/hour |", slope(|s| s.heap));
    println!("| open fds min / max | {fd0} / {fd1} |");
    println!("| threads min / max | {th0} / {th1} |");
    println!("| run clean (inputs read, sinks delivered) | {} |", report.clean());
    if !report.clean() {
        eprintln!("{report}");
        return Err(CommandError::Unclean);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn slope_is_per_hour() {
        let pts: Vec<(f64, f64)> = (0..10).map(|m| (m as f64, 100.0 + 0.5 * m as f64)).collect();
        assert!((super::slope_mib_per_hour(&pts) - 30.0).abs() < 1e-9);
        assert_eq!(super::slope_mib_per_hour(&[(1.0, 5.0), (1.0, 6.0)]), 0.0);
    }
}
