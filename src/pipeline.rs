//! Wiring only: each stage on its own thread, joined by bounded crossbeam channels.
//!
//! ```text
//! per camera: source -> [packets] -> windower -> [windows] -> renderer -> [frames] -> scans -> [scans]
//! all cameras' [scans] -> reconstruct (one model, when loaded) -> per camera: [voxels] -> queued sinks
//!                                     \-> immediate sinks (iceoryx2), on the reconstruction thread
//! ```
//! A full channel blocks (`block`, files: nothing lost) or drops its oldest item and counts it
//! (`drop-oldest`, live sources: the source never waits). The last edge, into the sink, always
//! blocks: a finished scan is never dropped, so a slow sink shows up as dropped frames upstream. The end of the source's input (or a stop
//! request) closes the channels one after the other; every stage flushes and the report is returned.

use crate::config::{Config, OverloadPolicy};
use crate::frame::WindowerReport;
use crate::frame::Windower;
use crate::framing::{FramingChain, Renderer};
use crate::payload::NodeOutput;
use crate::reconstruct::{ReconstructReport, Reconstructor, StreamState};
use crate::payload::ScanOutput;
use crate::scan::ScanStage;
use crate::publish::{Sink, SinkError, Sinks};
use crate::scan::Leftover;
use crate::source::{EventSource, SourceReport};
use crate::stage::Stage;
use crossbeam_channel::{Receiver, Sender, TrySendError, bounded};
use std::fmt;
use std::ops::ControlFlow;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// The sending end of one edge, applying its overload policy.
pub struct EdgeSender<T> {
    tx: Sender<T>,
    /// Held only for `drop-oldest`, to take the oldest item out of a full channel.
    oldest: Option<Receiver<T>>,
    dropped: Arc<AtomicU64>,
}

/// The receiver went away.
#[derive(Debug)]
pub struct Disconnected;

impl<T> EdgeSender<T> {
    pub fn send(&self, mut item: T) -> Result<(), Disconnected> {
        let Some(oldest) = &self.oldest else {
            return self.tx.send(item).map_err(|_| Disconnected);
        };
        loop {
            match self.tx.try_send(item) {
                Ok(()) => return Ok(()),
                Err(TrySendError::Disconnected(_)) => return Err(Disconnected),
                Err(TrySendError::Full(back)) => {
                    if oldest.try_recv().is_ok() {
                        self.dropped.fetch_add(1, Ordering::Relaxed);
                    }
                    item = back;
                }
            }
        }
    }

    /// Like [`EdgeSender::send`], but a blocked send gives up when `stop` is set (Ctrl-C while a
    /// stalled stage holds the edge full): the item is dropped and `Disconnected` returned.
    pub fn send_unless_stopped(&self, mut item: T, stop: &AtomicBool) -> Result<(), Disconnected> {
        if self.oldest.is_some() {
            return self.send(item);
        }
        loop {
            match self.tx.send_timeout(item, Duration::from_millis(50)) {
                Ok(()) => return Ok(()),
                Err(crossbeam_channel::SendTimeoutError::Disconnected(_)) => return Err(Disconnected),
                Err(crossbeam_channel::SendTimeoutError::Timeout(back)) if !stop.load(Ordering::Relaxed) => item = back,
                Err(crossbeam_channel::SendTimeoutError::Timeout(_)) => return Err(Disconnected),
            }
        }
    }
}

/// A bounded edge: sender, receiver and its drop counter.
pub fn edge<T>(capacity: usize, policy: OverloadPolicy) -> (EdgeSender<T>, Receiver<T>, Arc<AtomicU64>) {
    let (tx, rx) = bounded(capacity);
    let dropped = Arc::new(AtomicU64::new(0));
    let oldest = (policy == OverloadPolicy::DropOldest).then(|| rx.clone());
    (EdgeSender { tx, oldest, dropped: dropped.clone() }, rx, dropped)
}

/// What `rx` yields until the channel closes; after `stop` is set, items are taken off and counted
/// in `skipped` instead of being handed on.
fn until_stopped<'a, T>(rx: &'a Receiver<T>, stop: &'a AtomicBool, skipped: &'a mut u64) -> impl Iterator<Item = T> + 'a {
    rx.iter().filter(move |_| {
        let stopped = stop.load(Ordering::Relaxed);
        *skipped += u64::from(stopped);
        !stopped
    })
}

/// Runs `stage` over everything `rx` yields, then flushes it; each output goes to `emit` (an edge's
/// send). Once `stop` is set (Ctrl-C), queued items are dropped unprocessed and counted, so a slow
/// stage cannot hold the node up. Returns the stage, its busy time and the items dropped on stop.
pub fn run_stage<S: Stage>(mut stage: S, rx: Receiver<S::In>, mut emit: impl FnMut(S::Out) -> Result<(), Disconnected>, stop: &AtomicBool) -> (S, Duration, u64) {
    let mut busy = Duration::ZERO;
    let mut out = Vec::new();
    let mut open = true;
    let mut skipped = 0;
    for item in until_stopped(&rx, stop, &mut skipped) {
        let t = Instant::now();
        stage.process(item, &mut out);
        busy += t.elapsed();
        if out.drain(..).try_for_each(&mut emit).is_err() {
            open = false;
            break;
        }
    }
    if open {
        let t = Instant::now();
        stage.finish(&mut out);
        busy += t.elapsed();
        let _ = out.drain(..).try_for_each(emit);
    }
    (stage, busy, skipped)
}

/// Everything the run counted.
#[derive(Debug, Default, Clone)]
pub struct RunReport {
    /// The camera's name in a node of several ("" in a node of one).
    pub camera: String,
    pub source: SourceReport,
    pub windower: WindowerReport,
    /// What the period lock found (`scan.revolution_s = "auto"`).
    pub revolution: Option<crate::frame::revolution::RevolutionReport>,
    pub frames: u64,
    pub scans: u64,
    pub leftover: Leftover,
    /// Items dropped by `drop-oldest` edges: packets, windows, frames, scan outputs.
    pub edge_drops: [u64; 4],
    /// Busy time of source, windower, renderer, scans, reconstruct, sink.
    pub busy: [Duration; 6],
    pub reconstruct: Option<ReconstructReport>,
    pub sink_error: Option<String>,
    /// Results a sink dropped instead of delivering (see `Sink::dropped`).
    pub sink_drops: u64,
    /// Queued items the stages dropped unprocessed after a stop request (Ctrl-C).
    pub dropped_on_stop: u64,
    pub elapsed: Duration,
    pub sensor: Option<(u32, u32)>,
}

impl RunReport {
    /// True when every input was read to its end, something in it was usable, and the sinks
    /// delivered everything.
    pub fn clean(&self) -> bool {
        self.source.input_errors.is_empty() && self.sink_error.is_none() && self.sink_drops == 0 && self.nothing_usable().is_none()
    }

    /// What keeps the run from being clean, in a line (for the last line a command prints).
    pub fn first_problem(&self) -> String {
        let first = self.source.input_errors.first().cloned().or_else(|| self.sink_error.clone()).or_else(|| self.nothing_usable());
        first.unwrap_or_else(|| format!("{} results not delivered by the sinks", self.sink_drops))
    }

    /// Why the input gave the node nothing, when messages or packets came and every one was
    /// refused.
    pub fn nothing_usable(&self) -> Option<String> {
        let (s, w) = (&self.source, &self.windower);
        if s.messages > 0 && s.bad_messages == s.messages {
            return Some(format!("no event message was usable: all {} were undecodable", s.messages));
        }
        let refused = w.unknown_encoding + w.bad_sensor_size + w.big_endian;
        (w.packets > 0 && refused == w.packets).then(|| {
            format!("no packet was usable: all {} were refused ({} unknown encoding, {} bad sensor size, {} big-endian)", w.packets, w.unknown_encoding, w.bad_sensor_size, w.big_endian)
        })
    }
}

impl fmt::Display for RunReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (s, r, d) = (&self.source, &self.windower, &self.windower.decode);
        let secs = self.elapsed.as_secs_f64().max(1e-9);
        match self.camera.as_str() {
            "" => writeln!(f, "evox run: {secs:.3} s wall")?,
            name => writeln!(f, "evox run, camera {name}: {secs:.3} s wall")?,
        }
        if let Some((w, h)) = self.sensor {
            writeln!(f, "  sensor            {w}x{h}")?;
        }
        writeln!(f, "  messages          {} read, {} skipped (other topics), {} undecodable", s.messages, s.skipped_messages, s.bad_messages)?;
        if s.other_publisher > 0 {
            writeln!(f, "  second publisher  {} packets refused (another publisher sent on the topic while the followed one did)", s.other_publisher)?;
        }
        writeln!(f, "  packets           {} ({} bytes), {} lost (seq gaps)", r.packets, r.bytes, r.lost_packets)?;
        writeln!(f, "  packets refused   {} unknown encoding, {} truncated, {} bad sensor size, {} big-endian", r.unknown_encoding, r.truncated_packets, r.bad_sensor_size, r.big_endian)?;
        writeln!(f, "  events            {} ({:.1} Mev/s wall)", d.events, d.events as f64 / secs / 1e6)?;
        writeln!(
            f,
            "  events dropped    {} out of range, {} before time sync, {} late (time went back; {} backward steps)",
            d.out_of_range, d.before_time_sync, r.late_events, d.time_backwards
        )?;
        if r.sensor_changes > 0 {
            writeln!(f, "  sensor changes    {} (size or encoding changed: a new stream began at the next scan)", r.sensor_changes)?;
        }
        if r.stream_restarts > 0 {
            writeln!(f, "  stream restarts   {} (seq went back or another publisher took over: a new scan began)", r.stream_restarts)?;
        }
        if r.time_jumps > 0 {
            writeln!(f, "  time jumps        {} (forward gaps over 60 s: window grid restarted)", r.time_jumps)?;
        }
        if r.bad_time_events > 0 {
            writeln!(f, "  bad times         {} events dropped, their time past 2^62 ns (a corrupt time base)", r.bad_time_events)?;
        }
        writeln!(f, "  other words       {} triggers, {} other", d.triggers, d.other_words)?;
        if let Some(rv) = &self.revolution {
            write_revolution(f, rv)?;
        }
        writeln!(f, "  frames            {}", self.frames)?;
        let left = match (self.leftover.frames, self.leftover.padded) {
            (0, _) => String::new(),
            (n, true) => format!(", last padded from {n} frames"),
            (n, false) => format!(", {n} trailing frames dropped (partial scan)"),
        };
        writeln!(f, "  scans             {}{left}", self.scans)?;
        let e = &self.edge_drops;
        writeln!(f, "  overload drops    {} packets, {} windows, {} frames, {} outputs", e[0], e[1], e[2], e[3])?;
        if self.dropped_on_stop > 0 {
            writeln!(f, "  dropped on stop   {} queued items (stopped before they were processed)", self.dropped_on_stop)?;
        }
        if let Some(rc) = &self.reconstruct {
            write_reconstruct(f, rc)?;
        }
        let b: Vec<String> = ["source", "windower", "renderer", "scans", "reconstruct", "sink"]
            .iter()
            .zip(&self.busy)
            .map(|(n, t)| format!("{n} {:.3} ({:.1}%)", t.as_secs_f64(), 100.0 * t.as_secs_f64() / self.elapsed.as_secs_f64().max(1e-9)))
            .collect();
        // Each stage is one thread: a share near 100% of the wall time is a stage that cannot keep up.
        writeln!(f, "  busy s (% wall)   {}", b.join(", "))?;
        for err in &s.input_errors {
            writeln!(f, "  input error       {err}")?;
        }
        if let Some(err) = &self.sink_error {
            writeln!(f, "  sink error        {err}")?;
        }
        if self.sink_drops > 0 {
            writeln!(f, "  sink drops        {} results not delivered (a reliable ROS 2 reader stayed behind ros2.max_blocking_ms)", self.sink_drops)?;
        }
        if let Some(why) = self.nothing_usable() {
            writeln!(f, "  nothing usable    {why}")?;
        }
        Ok(())
    }
}

/// The period lock's line of the run report.
fn write_revolution(f: &mut fmt::Formatter<'_>, rv: &crate::frame::revolution::RevolutionReport) -> fmt::Result {
    match (rv.period_ns, rv.first_lock_ns) {
        (Some(p), Some(at)) => writeln!(
            f,
            "  turntable period  {:.4} s (confidence {:.2}), locked {} time(s), first at {:.3} s; {} ms of events before it are in no scan",
            p as f64 * 1e-9,
            rv.confidence,
            rv.locks,
            at as f64 * 1e-9,
            rv.before_lock
        )?,
        _ => writeln!(f, "  turntable period  not found in {} ms of events (none of them is in a scan)", rv.before_lock)?,
    }
    Ok(())
}

/// The reconstruction's lines of the run report.
fn write_reconstruct(f: &mut fmt::Formatter<'_>, rc: &ReconstructReport) -> fmt::Result {
    let p50 = rc.inference.quantile(0.5).map_or(0.0, |d| d.as_secs_f64() * 1e3);
    write!(f, "  voxel grids       {} ({} scans refused), inference p50 {p50:.1} ms", rc.reconstructed, rc.rejected)?;
    if let Some(iou) = rc.mean_iou() {
        write!(f, ", mean IoU {iou:.3} against the ground truth")?;
    }
    if let Some(iou) = rc.mean_fused_iou() {
        write!(f, ", fused {iou:.3}")?;
    }
    writeln!(f)?;
    if let Some(why) = &rc.first_rejection {
        writeln!(f, "  first refusal     {why}")?;
    }
    Ok(())
}

/// Called once per packet the source delivers (progress display).
pub type Progress<'a> = &'a (dyn Fn() + Sync);

/// The source's thread: every packet into the first edge, until the input ends, `stop` is set
/// or the windower hangs up. Returns the source's report and its run time.
fn run_source(source: &mut dyn EventSource, stop: &AtomicBool, progress: Progress, tx: EdgeSender<crate::payload::SourcePacket>) -> (SourceReport, Duration) {
    let t = Instant::now();
    let rep = source.run(stop, &mut |p| {
        progress();
        if tx.send_unless_stopped(p, stop).is_ok() { ControlFlow::Continue(()) } else { ControlFlow::Break(()) }
    });
    (rep, t.elapsed())
}

/// What the sink's thread did.
#[derive(Debug)]
struct SinkRun {
    error: Option<String>,
    busy: Duration,
    skipped_on_stop: u64,
    dropped: u64,
}

/// The sink's thread: every output in order until the first sink error (or, after a stop, none),
/// then `finish` always.
fn run_sink(sink: &mut dyn Sink, rx: Receiver<NodeOutput>, stop: &AtomicBool) -> SinkRun {
    let mut busy = Duration::ZERO;
    let mut error = None;
    let mut skipped = 0;
    let mut grids = 0u64;
    for item in until_stopped(&rx, stop, &mut skipped) {
        let t = Instant::now();
        let r = match &item {
            NodeOutput::Frame(f) => sink.frame(f),
            NodeOutput::Scan(sc) => sink.scan(sc),
            NodeOutput::Voxels(v) => sink.voxels(v),
            NodeOutput::Fused(v) => sink.fused(v),
        };
        busy += t.elapsed();
        if let Err(e) = r {
            error = Some(e.to_string());
            break;
        }
        // On this thread, which no subscriber waits on: the node's resident set stays near what
        // it uses, however long it runs.
        if matches!(item, NodeOutput::Voxels(_)) {
            grids += 1;
            if grids.is_multiple_of(crate::memory::RELEASE_EVERY_SCANS) {
                crate::memory::release_free_pages();
            }
        }
    }
    drop(rx);
    if let Err(e) = sink.finish() {
        error.get_or_insert(e.to_string());
    }
    SinkRun { error, busy, skipped_on_stop: skipped, dropped: sink.dropped() }
}

/// The immediate sinks, on the reconstruction thread: each grid the moment it exists. The first
/// error sets them aside (logged, reported at the end) and the queued sinks go on.
struct ImmediateSinks {
    sink: Option<Box<dyn Sink>>,
    error: Option<SinkError>,
    busy: Duration,
}

impl ImmediateSinks {
    fn give(&mut self, item: &NodeOutput) {
        let Some(sink) = self.sink.as_mut().filter(|_| self.error.is_none()) else { return };
        let t = Instant::now();
        let r = match item {
            NodeOutput::Voxels(v) => sink.voxels(v),
            NodeOutput::Fused(v) => sink.fused(v),
            NodeOutput::Frame(_) | NodeOutput::Scan(_) => return,
        };
        if let Err(e) = r {
            tracing::error!("{e}; the other sinks go on");
            self.error = Some(e);
        }
        self.busy += t.elapsed();
    }

    /// Still taking grids.
    fn working(&self) -> bool {
        self.sink.is_some() && self.error.is_none()
    }

    /// Hands `item` to the immediate sinks, then to the queued ones through `tx`. Once the queued
    /// sinks have all failed (their thread hung up), only the immediate ones go on.
    fn then_queue(&mut self, tx: &EdgeSender<NodeOutput>, item: NodeOutput) -> Result<(), Disconnected> {
        self.give(&item);
        match tx.send(item) {
            Err(Disconnected) if self.working() => Ok(()),
            sent => sent,
        }
    }

    /// Finishes them: (first error, busy time, results dropped).
    fn finish(mut self) -> (Option<SinkError>, Duration, u64) {
        let Some(mut sink) = self.sink.take() else { return (None, self.busy, 0) };
        let finished = sink.finish();
        (self.error.or(finished.err()), self.busy, sink.dropped())
    }
}

/// The node's last hop, as [`run`] wires it: each output to the immediate sinks on the caller's
/// thread (the reconstruction thread), then through a blocking edge to the queued sinks on a
/// thread of their own. `evox bench` times grids through this same hop.
pub struct Delivery<'scope> {
    immediate: ImmediateSinks,
    tx: EdgeSender<NodeOutput>,
    queued: std::thread::ScopedJoinHandle<'scope, SinkRun>,
}

/// What the sinks did, once a [`Delivery`] is finished.
#[derive(Debug, Default)]
pub struct DeliveryReport {
    /// The first error of the queued sinks and of the immediate ones.
    pub error: Option<String>,
    /// The immediate sinks' time (on the caller's thread) and the sink thread's.
    pub immediate_busy: Duration,
    pub queued_busy: Duration,
    pub skipped_on_stop: u64,
    /// Results the sinks dropped instead of delivering (see `Sink::dropped`).
    pub dropped: u64,
}

impl<'scope> Delivery<'scope> {
    /// Starts the queued sinks' thread in `scope`, behind an edge of `capacity` outputs.
    pub fn start(scope: &'scope std::thread::Scope<'scope, '_>, sinks: Sinks, capacity: usize, stop: &'scope AtomicBool) -> Self {
        let Sinks { queued: mut sink, immediate } = sinks;
        let (tx, rx, _) = edge::<NodeOutput>(capacity, OverloadPolicy::Block);
        let queued = scope.spawn(move || run_sink(sink.as_mut(), rx, stop));
        Self { immediate: ImmediateSinks { sink: immediate, error: None, busy: Duration::ZERO }, tx, queued }
    }

    /// Hands `item` on; `Disconnected` once no sink is left to take it.
    pub fn deliver(&mut self, item: NodeOutput) -> Result<(), Disconnected> {
        self.immediate.then_queue(&self.tx, item)
    }

    /// Closes the edge, waits for the queued sinks to finish and finishes the immediate ones.
    pub fn finish(self) -> DeliveryReport {
        drop(self.tx);
        let (immediate_error, immediate_busy, immediate_dropped) = self.immediate.finish();
        let queued = self.queued.join().expect("sink thread panicked");
        let error = match (queued.error, immediate_error) {
            (Some(q), Some(i)) => Some(format!("{q}; {i}")),
            (q, i) => q.or(i.map(|e| e.to_string())),
        };
        DeliveryReport { error, immediate_busy, queued_busy: queued.busy, skipped_on_stop: queued.skipped_on_stop, dropped: queued.dropped + immediate_dropped }
    }
}

/// One camera's stream through the node: its own source, framing stages and sinks. The model
/// is the node's, shared by every camera ([`run_cameras`]).
pub struct Camera {
    /// Its name in the report ("" for a node of one camera).
    pub name: String,
    /// Its framing, edges and fusion (a camera's settings are the node's, its names its own:
    /// `Config::cameras`).
    pub cfg: Config,
    pub source: Box<dyn EventSource>,
    pub sinks: Sinks,
    /// The recording's ground truth, when it has one.
    pub ground_truth: Option<Vec<u8>>,
}

/// Runs source -> windower -> renderer -> scans [-> reconstruct] -> sinks until the source ends or
/// `stop` is set: one camera ([`run_cameras`] with the one).
pub fn run(cfg: &Config, source: Box<dyn EventSource>, model: Option<Reconstructor>, sinks: impl Into<Sinks>, stop: &AtomicBool, progress: Progress) -> RunReport {
    let camera = Camera { name: String::new(), cfg: cfg.clone(), source, sinks: sinks.into(), ground_truth: None };
    run_cameras(vec![camera], model, stop, progress).pop().expect("one camera, one report")
}

/// The stages of one camera up to its scans, on threads of a scope; what they did, once joined.
struct Framing<'scope> {
    source: std::thread::ScopedJoinHandle<'scope, (SourceReport, Duration)>,
    windower: std::thread::ScopedJoinHandle<'scope, (Windower, Duration, u64)>,
    renderer: std::thread::ScopedJoinHandle<'scope, (Renderer, Duration, u64)>,
    scans: std::thread::ScopedJoinHandle<'scope, (ScanStage, Duration, u64)>,
    /// Drop counters of its edges: packets, windows, frames, scan outputs.
    drops: [Arc<AtomicU64>; 4],
}

impl<'scope> Framing<'scope> {
    /// Starts the camera's stages in `s`; its scan outputs come out of the returned receiver.
    fn start(s: &'scope std::thread::Scope<'scope, '_>, cfg: &Config, mut source: Box<dyn EventSource>, wants_frames: bool, stop: &'scope AtomicBool, progress: Progress<'scope>) -> (Self, Receiver<ScanOutput>) {
        let (cap, policy) = (cfg.pipeline.capacity, cfg.pipeline.overload);
        let (p_tx, p_rx, p_drop) = edge(cap, policy);
        let (w_tx, w_rx, w_drop) = edge(cap, policy);
        let (f_tx, f_rx, f_drop) = edge(cap, policy);
        // The last edge blocks: a finished scan is never dropped.
        let (o_tx, o_rx, o_drop) = edge(cap, OverloadPolicy::Block);
        let FramingChain { windower, renderer, scans } = FramingChain::new(&cfg.framing(), wants_frames);
        let framing = Self {
            source: s.spawn(move || run_source(source.as_mut(), stop, progress, p_tx)),
            windower: s.spawn(move || run_stage(windower, p_rx, |o| w_tx.send(o), stop)),
            renderer: s.spawn(move || run_stage(renderer, w_rx, |o| f_tx.send(o), stop)),
            scans: s.spawn(move || run_stage(scans, f_rx, |o| o_tx.send(o), stop)),
            drops: [p_drop, w_drop, f_drop, o_drop],
        };
        (framing, o_rx)
    }

    /// Waits for the camera's stages and puts what they counted in a report; the reconstruction
    /// and sink fields are the caller's to fill in.
    fn join(self) -> RunReport {
        let (source, src_busy) = self.source.join().expect("source thread panicked");
        let (windower, wd_busy, wd_skip) = self.windower.join().expect("windower thread panicked");
        let (renderer, rd_busy, rd_skip) = self.renderer.join().expect("renderer thread panicked");
        let (scans, sc_busy, sc_skip) = self.scans.join().expect("scan thread panicked");
        RunReport {
            source,
            windower: windower.report(),
            sensor: windower.sensor(),
            revolution: renderer.first.map(|l| l.report),
            frames: scans.frames,
            scans: scans.scans,
            leftover: scans.leftover,
            edge_drops: self.drops.map(|d| d.load(Ordering::Relaxed)),
            busy: [src_busy, wd_busy, rd_busy, sc_busy, Duration::ZERO, Duration::ZERO],
            dropped_on_stop: wd_skip + rd_skip + sc_skip,
            ..Default::default()
        }
    }
}

/// What the reconstruction thread did for one camera.
#[derive(Default)]
struct Delivered {
    busy: Duration,
    skipped_on_stop: u64,
    sinks: DeliveryReport,
}

/// Runs the node: per camera source -> windower -> renderer -> scans, each stage on its own
/// thread; then one thread that runs the model over every camera's scans in the order they
/// complete and hands each camera's outputs to that camera's sinks. When all of a camera's sinks
/// have failed, its last edge is closed, so its stages stop as a one-camera node does; the other
/// cameras go on. Returns a report per camera, in their order.
pub fn run_cameras(cameras: Vec<Camera>, model: Option<Reconstructor>, stop: &AtomicBool, progress: Progress) -> Vec<RunReport> {
    let started = Instant::now();
    let mut streams: Vec<StreamState> = cameras.iter().map(|c| StreamState::new(c.ground_truth.clone(), c.cfg.fusion.clone())).collect();
    let has_model = model.is_some();
    let mut reports = std::thread::scope(|s| {
        let mut sinks = Vec::new();
        let mut outputs = Vec::new();
        let mut framing = Vec::new();
        let mut names = Vec::new();
        for Camera { name, cfg, source, sinks: camera_sinks, .. } in cameras {
            names.push(name);
            let (f, rx) = Framing::start(s, &cfg, source, camera_sinks.queued.wants_frames(), stop, progress);
            framing.push(f);
            outputs.push((rx, cfg.pipeline.capacity));
            sinks.push(camera_sinks);
        }
        let streams = &mut streams;
        let worker = s.spawn(move || reconstruct_and_deliver(s, outputs, model.as_ref(), streams, sinks, stop));
        let framed: Vec<RunReport> = framing.into_iter().map(Framing::join).collect();
        let delivered = worker.join().expect("reconstruction thread panicked");
        framed
            .into_iter()
            .zip(delivered)
            .zip(names)
            .map(|((mut report, d), camera)| {
                report.camera = camera;
                // The immediate sinks' time is the reconstruction thread's.
                report.busy[4] = d.busy + d.sinks.immediate_busy;
                report.busy[5] = d.sinks.queued_busy;
                report.sink_error = d.sinks.error;
                report.sink_drops = d.sinks.dropped;
                report.dropped_on_stop += d.skipped_on_stop + d.sinks.skipped_on_stop;
                report
            })
            .collect::<Vec<_>>()
    });
    for (report, stream) in reports.iter_mut().zip(streams) {
        report.elapsed = started.elapsed();
        report.reconstruct = has_model.then_some(stream.report);
    }
    reports
}

/// The reconstruction thread: every camera's scan outputs as they come (one `Select` over the
/// cameras' last edges), through the model when there is one, into that camera's [`Delivery`].
fn reconstruct_and_deliver<'scope>(
    s: &'scope std::thread::Scope<'scope, '_>,
    outputs: Vec<(Receiver<ScanOutput>, usize)>,
    model: Option<&Reconstructor>,
    streams: &mut [StreamState],
    sinks: Vec<Sinks>,
    stop: &'scope AtomicBool,
) -> Vec<Delivered> {
    let mut deliveries: Vec<Delivery> = sinks.into_iter().zip(&outputs).map(|(k, (_, cap))| Delivery::start(s, k, *cap, stop)).collect();
    let mut open: Vec<Option<Receiver<ScanOutput>>> = outputs.into_iter().map(|(rx, _)| Some(rx)).collect();
    let mut done: Vec<Delivered> = open.iter().map(|_| Delivered::default()).collect();
    let mut out = Vec::new();
    loop {
        let mut select = crossbeam_channel::Select::new();
        let cameras: Vec<usize> = open.iter().enumerate().filter_map(|(i, rx)| rx.as_ref().map(|rx| (select.recv(rx), i).1)).collect();
        if cameras.is_empty() {
            break;
        }
        let op = select.select();
        let i = cameras[op.index()];
        let Ok(item) = op.recv(open[i].as_ref().expect("selected edges are open")) else {
            open[i] = None; // the camera's stream ended
            streams[i].finish();
            continue;
        };
        if stop.load(Ordering::Relaxed) {
            done[i].skipped_on_stop += 1;
            continue;
        }
        let t = Instant::now();
        match model {
            Some(m) => streams[i].process(m, item, &mut out),
            None => out.push(item.into()),
        }
        done[i].busy += t.elapsed();
        if out.drain(..).try_for_each(|o| deliveries[i].deliver(o)).is_err() {
            open[i] = None; // no sink left: hanging up stops the camera's stages
            out.clear();
        }
    }
    for (d, delivery) in done.iter_mut().zip(deliveries) {
        d.sinks = delivery.finish();
    }
    done
}
#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drop_oldest_never_blocks_and_counts() {
        let (tx, rx, dropped) = edge(2, OverloadPolicy::DropOldest);
        for i in 0..10 {
            tx.send(i).unwrap();
        }
        assert_eq!(dropped.load(Ordering::Relaxed), 8);
        assert_eq!(rx.try_iter().collect::<Vec<_>>(), vec![8, 9]);
    }

    /// Records the grids it gets; fails from the `fail_at`-th on.
    struct Grids {
        got: std::sync::Arc<std::sync::Mutex<Vec<u64>>>,
        fail_at: usize,
    }

    impl Sink for Grids {
        fn voxels(&mut self, r: &crate::payload::Reconstruction) -> Result<(), SinkError> {
            let mut got = self.got.lock().unwrap();
            if got.len() == self.fail_at {
                return Err(SinkError::NoSchema { name: "test" });
            }
            got.push(r.scan_seq);
            Ok(())
        }
        fn finish(&mut self) -> Result<(), SinkError> {
            Ok(())
        }
    }

    fn grid(seq: u64) -> NodeOutput {
        let t = Instant::now();
        NodeOutput::Voxels(crate::payload::Reconstruction { scan_seq: seq, start_ns: 0, end_ns: 0, stamp_ns: 0, threshold: 0.5, occupancy: vec![], probability: vec![], model: String::new(), iou: None, crop: Default::default(), scan_complete: t, inference: Duration::ZERO })
    }

    /// Immediate sinks get each grid before it is queued; they go on when the queued sinks' thread
    /// has hung up, and the node stops only when no sink is left.
    #[test]
    fn immediate_sinks_get_grids_first_and_outlive_the_queued_ones() {
        let got = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let mut imm = ImmediateSinks { sink: Some(Box::new(Grids { got: got.clone(), fail_at: 3 })), error: None, busy: Duration::ZERO };
        let (tx, rx, _) = edge::<NodeOutput>(4, OverloadPolicy::Block);
        imm.then_queue(&tx, grid(0)).unwrap();
        assert_eq!(*got.lock().unwrap(), [0]);
        assert!(matches!(rx.try_recv(), Ok(NodeOutput::Voxels(r)) if r.scan_seq == 0));
        drop(rx);
        // The queued side is gone; the immediate sink still takes grids.
        imm.then_queue(&tx, grid(1)).unwrap();
        imm.then_queue(&tx, grid(2)).unwrap();
        // Its failure leaves no sink: the stage is told to stop.
        assert!(imm.then_queue(&tx, grid(3)).is_err());
        assert_eq!(*got.lock().unwrap(), [0, 1, 2]);
        let (error, _, dropped) = imm.finish();
        assert!(error.is_some_and(|e| e.to_string().contains("test")) && dropped == 0);
    }

    #[test]
    fn block_policy_keeps_everything() {
        let (tx, rx, dropped) = edge(1, OverloadPolicy::Block);
        let h = std::thread::spawn(move || (0..100).for_each(|i| tx.send(i).unwrap()));
        let got: Vec<i32> = rx.iter().collect();
        h.join().unwrap();
        assert_eq!(got, (0..100).collect::<Vec<_>>());
        assert_eq!(dropped.load(Ordering::Relaxed), 0);
    }
}
