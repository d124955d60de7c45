//! The hop from the node's sinks to a subscriber in another process: a grid handed to the
//! transport's sink -> received by `evox listen` in a child. Both ends read CLOCK_MONOTONIC, so
//! the difference is the hop (serialisation included). The grids go through the pipeline's own
//! [`Delivery`]: an immediate sink (iceoryx2) takes a grid on the thread that made it, a queued one
//! (ROS 2) on the sink thread, through an edge.

use super::BenchError;
use super::listener::{Listener, peer_config, write_config};
use super::process::{cpu_steal, steal_between};
use crate::config::OutputConfig;
use crate::payload::{NodeOutput, Scan};
use crate::pipeline::Delivery;
use crate::listen::monotonic_ns;
use crate::reconstruct::Reconstructor;
use crate::transport::Transport;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

/// The bench's own DDS domain (loopback only), away from a ROS graph on the default domain 0.
const BENCH_DOMAIN: u32 = 231;
/// Grids sent while discovery matches the listener; not timed.
const PROBE_SEQ: u64 = u64::MAX;
/// Between timed grids: the node publishes one grid per 0.5 s scan, so the hop is never queued.
const GRID_GAP: Duration = Duration::from_millis(10);

/// What comes before each timed grid; after each, [`GRID_GAP`] of idle, as the node waits for its
/// next scan (back to back, the model's next run would take the cores from the sink and the
/// subscriber).
#[derive(Debug, Clone, Copy)]
pub enum Before {
    /// The model reconstructs a scan and the grid goes to the sinks at once, as in the node.
    Reconstruction,
    /// Nothing: the idle gap only (on a VM the worst case: caches and core go cold).
    Idle,
}

/// What one transport's hop measured.
#[derive(Debug, Clone)]
pub struct Hop {
    pub micros: Vec<f64>,
    pub lost: usize,
    /// Share of CPU time the hypervisor took while it ran (a VM's tail latency is mostly this).
    pub steal: Option<f64>,
}

/// Times `n` grids over `kind` into a listener child, each after `before`.
pub fn transport_hop(kind: Transport, reconstructor: &Reconstructor, scans: &[Scan], before: Before, n: usize) -> Result<Hop, BenchError> {
    let dir = tempfile::tempdir().map_err(|source| BenchError::Io { what: "a temporary directory".into(), source })?;
    let cfg = peer_config(BENCH_DOMAIN, "bench");
    let listener = Listener::spawn(kind, &write_config(&cfg, dir.path())?, &["--busy-poll", "--timeout", "60"])?;
    let rx = &listener.lines;
    let hello = rx.recv_timeout(Duration::from_secs(30)).map_err(|_| BenchError::Failed("evox listen did not start".into()))?;
    if !hello["listening"].is_string() {
        return Err(BenchError::Failed(format!("evox listen said {hello}")));
    }
    let (sinks, _) = crate::connect::sinks(&OutputConfig { sinks: vec![kind], ..cfg.output.clone() }, &crate::ros2::Participant::new(&cfg.ros2), &cfg.shm, false)?;
    let stop = AtomicBool::new(false);
    std::thread::scope(|s| {
        let mut delivery = Delivery::start(s, sinks, 1, &stop);
        let mut deliver = |r: crate::payload::Reconstruction| delivery.deliver(NodeOutput::Voxels(r)).map_err(|_| BenchError::Failed(format!("{kind:?}: the sink failed")));
        let mut r = reconstructor.reconstruct(&scans[0], 0)?;
        // A volatile ROS 2 topic delivers nothing to a reader it has not matched yet: probe first.
        let t = Instant::now();
        r.scan_seq = PROBE_SEQ;
        loop {
            deliver(r.clone())?;
            if rx.recv_timeout(Duration::from_millis(100)).is_ok() {
                break;
            }
            if t.elapsed() > Duration::from_secs(30) {
                return Err(BenchError::Failed(format!("{kind:?}: the listener heard nothing in 30 s")));
            }
        }
        std::thread::sleep(Duration::from_millis(300));
        while rx.try_recv().is_ok() {}
        let steal0 = cpu_steal();
        let mut sent = vec![0u64; n];
        for (i, t0) in sent.iter_mut().enumerate() {
            let mut next = match before {
                Before::Reconstruction => reconstructor.reconstruct(&scans[i % scans.len()], 0)?,
                Before::Idle => r.clone(),
            };
            next.scan_seq = i as u64;
            *t0 = monotonic_ns();
            deliver(next)?;
            std::thread::sleep(GRID_GAP);
        }
        let micros = received(rx, &sent);
        let steal = steal_between(steal0, cpu_steal());
        if let Some(e) = delivery.finish().error {
            return Err(BenchError::Failed(e));
        }
        Ok(Hop { lost: n - micros.len(), micros, steal })
    })
}

/// The hops of the timed grids the listener reports within 5 s, µs.
fn received(rx: &crossbeam_channel::Receiver<serde_json::Value>, sent: &[u64]) -> Vec<f64> {
    let mut micros = Vec::with_capacity(sent.len());
    let deadline = Instant::now() + Duration::from_secs(5);
    while micros.len() < sent.len() && Instant::now() < deadline {
        let Ok(v) = rx.recv_timeout(Duration::from_millis(100)) else { continue };
        if let (Some(seq), Some(t1)) = (v["seq"].as_u64(), v["recv_mono_ns"].as_u64())
            && let Some(&t0) = sent.get(seq as usize)
        {
            micros.push(t1.saturating_sub(t0) as f64 / 1e3);
        }
    }
    micros
}
