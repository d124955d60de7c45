//! The other end of the voxel sinks: a subscriber of the iceoryx2 service or the ROS 2 topic in
//! its own process. `evox listen` prints what it gets (like `ros2 topic echo`); `evox bench`
//! times the hop with it, so receive times are CLOCK_MONOTONIC, comparable across processes.

use crate::msgs::{RosMessage, VoxelGrid, time_to_ns};
use crate::ros2::{Ros2Config, Ros2Error, subscription};
use crate::shm::{ShmError, Svc, VoxelService, node, voxel_service};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::Node as IoxNode;
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::{Node, Subscription};
use crate::transport::Transport;
use std::time::{Duration, Instant};

/// Why a listener could not subscribe or receive.
#[derive(Debug, thiserror::Error)]
pub enum ListenError {
    #[error(transparent)]
    Ros2(#[from] Ros2Error),
    #[error(transparent)]
    Shm(#[from] ShmError),
    #[error("{0:?} is not a live transport (ros2, shm)")]
    NotLive(Transport),
}

pub type Result<T, E = ListenError> = std::result::Result<T, E>;

/// CLOCK_MONOTONIC in ns: one clock for every process on the machine.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes into the timespec we own; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// What a listener saw of one grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct ReceivedGrid {
    pub seq: u64,
    pub scan_end_ns: u64,
    pub occupied: usize,
    /// When the grid was usable here ([`monotonic_ns`]).
    pub recv_mono_ns: u64,
}

/// A subscriber of voxel grids on one transport.
pub trait VoxelListener {
    /// The next grid, or `None` after `timeout` without one.
    fn next(&mut self, timeout: Duration) -> Result<Option<ReceivedGrid>>;
    /// The service or topic listened to.
    fn name(&self) -> &str;
}

/// Reads `VoxelFrame32` samples in place from `evox/voxels`. `busy` polls without sleeping (a core
/// stays busy; what a latency-critical consumer does); otherwise it polls every 200 µs.
pub struct ShmListener {
    subscriber: Subscriber<Svc, crate::shm::VoxelFrame32, ()>,
    service: String,
    busy: bool,
    _service: VoxelService,
    _node: IoxNode<Svc>,
}

impl ShmListener {
    pub fn new(service: &str, busy: bool) -> Result<Self> {
        let node = node("evox_listen")?;
        let svc = voxel_service(&node, service)?;
        let subscriber = svc.subscriber_builder().create().map_err(|source| ShmError::Subscriber { service: service.into(), source })?;
        Ok(Self { subscriber, service: service.into(), busy, _service: svc, _node: node })
    }
}

impl VoxelListener for ShmListener {
    fn next(&mut self, timeout: Duration) -> Result<Option<ReceivedGrid>> {
        let t = Instant::now();
        loop {
            if let Some(sample) = self.subscriber.receive().map_err(|source| ShmError::Receive { service: self.service.clone(), source })? {
                let recv_mono_ns = monotonic_ns();
                let f = sample.payload();
                let occupied = f.occupancy.iter().filter(|&&v| v != 0).count();
                return Ok(Some(ReceivedGrid { seq: f.seq, scan_end_ns: f.scan_end_ns, occupied, recv_mono_ns }));
            }
            if t.elapsed() >= timeout {
                return Ok(None);
            }
            if self.busy {
                std::hint::spin_loop();
            } else {
                std::thread::sleep(Duration::from_micros(200));
            }
        }
    }
    fn name(&self) -> &str {
        &self.service
    }
}

/// Takes evox_msgs/msg/VoxelGrid from `ros2.voxels_topic`, woken by the DDS reader (no polling).
pub struct Ros2Listener {
    sub: Subscription<VoxelGrid>,
    poll: Poll,
    events: Events,
    topic: String,
    _node: Node,
}

impl Ros2Listener {
    pub fn new(cfg: &Ros2Config) -> Result<Self> {
        let mut node = cfg.node("_listen")?;
        let qos = cfg.qos();
        let (mut sub, resolved) = subscription(cfg, &mut node, &cfg.voxels_topic, VoxelGrid::NAME, &qos)?;
        let poll_error = |source| Ros2Error::Poll { topic: resolved.clone(), source };
        let poll = Poll::new().map_err(poll_error)?;
        poll.registry().register(&mut sub, Token(0), Interest::READABLE).map_err(poll_error)?;
        Ok(Self { sub, poll, events: Events::with_capacity(4), topic: resolved, _node: node })
    }
}

impl Drop for Ros2Listener {
    fn drop(&mut self) {
        crate::ros2::mark_closing();
    }
}

impl VoxelListener for Ros2Listener {
    fn next(&mut self, timeout: Duration) -> Result<Option<ReceivedGrid>> {
        let t = Instant::now();
        loop {
            // Edge-triggered: take before every wait, so nothing already queued is missed.
            match self.sub.take() {
                Ok(Some((g, _))) => {
                    let recv_mono_ns = monotonic_ns();
                    let occupied = g.occupancy.iter().filter(|&&v| v != 0).count();
                    return Ok(Some(ReceivedGrid { seq: g.scan_seq, scan_end_ns: time_to_ns(&g.scan_end), occupied, recv_mono_ns }));
                }
                Ok(None) => {}
                Err(source) => return Err(Ros2Error::Read { topic: self.topic.clone(), source }.into()),
            }
            let left = timeout.saturating_sub(t.elapsed());
            if left.is_zero() {
                return Ok(None);
            }
            if let Err(e) = self.poll.poll(&mut self.events, Some(left))
                && e.kind() != std::io::ErrorKind::Interrupted
            {
                return Err(Ros2Error::Poll { topic: self.topic.clone(), source: e }.into());
            }
        }
    }
    fn name(&self) -> &str {
        &self.topic
    }
}

/// A subscriber of the node's voxels on `from`: `ros2.voxels_topic` or `shm.voxels_service`
/// (`busy`: poll shared memory without sleeping).
pub fn open(from: Transport, ros2: &Ros2Config, shm: &crate::shm::ShmConfig, busy: bool) -> Result<Box<dyn VoxelListener>> {
    Ok(match from {
        Transport::Ros2 => Box::new(Ros2Listener::new(ros2)?),
        Transport::Shm => Box::new(ShmListener::new(&shm.voxels_service, busy)?),
        Transport::Mcap => return Err(ListenError::NotLive(from)),
    })
}
