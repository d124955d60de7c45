//! iceoryx2 shared memory: the payload types consumers in any language map, and the service
//! settings both sides must agree on; the source ([`source`]) and sinks ([`sink`]) beside them.
//!
//! Services (publish-subscribe, `ipc` service type, iceoryx2 0.10.0 exactly — the service files
//! record the version, and a mismatch refuses to open):
//! - `evox/voxels`: [`VoxelFrame32`], written in place in shared memory (zero copy);
//! - `evox/events`: a `[u8]` slice of EVT3 or mono bytes with an [`EventPacketHeader`] user header.
//!
//! Ports of `ipc::Service` are not `Send`; evox's sources and sinks move between threads, so they
//! use `ipc_threadsafe::Service`, the same shared-memory layout behind a mutex.

pub mod sink;
pub mod source;

pub use sink::{ShmPacketSink, ShmSink};
pub use source::ShmSource;

use iceoryx2::node::NodeCreationFailure;
use iceoryx2::port::{LoanError, ReceiveError, SendError};
use iceoryx2::service::service_name::ServiceNameError;
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::port::subscriber::SubscriberCreateError;
use iceoryx2::prelude::*;
use serde::{Deserialize, Serialize};
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;

/// Why a shared-memory node, service or port could not be made or used; each variant names the
/// node or service.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ShmError {
    #[error("iceoryx2 node name {name:?}: {reason}")]
    NodeName { name: String, reason: String },
    #[error("creating the iceoryx2 node {name}: {source}")]
    Node { name: String, source: NodeCreationFailure },
    #[error("iceoryx2 service name {name:?}: {source}")]
    ServiceName { name: String, source: ServiceNameError },
    /// Also what a service created first by another process with other settings gives.
    #[error("opening or creating the iceoryx2 service {name}: {source} (a process that creates it first must use evox's settings, `evox::shm::qos`)")]
    Service { name: String, source: PublishSubscribeOpenOrCreateError },
    #[error("{service}: creating the publisher: {source}")]
    Publisher { service: String, source: PublisherCreateError },
    #[error("{service}: creating the subscriber: {source}")]
    Subscriber { service: String, source: SubscriberCreateError },
    #[error("{service}: loaning a sample: {source}")]
    Loan { service: String, source: LoanError },
    #[error("{service}: sending: {source}")]
    Send { service: String, source: SendError },
    #[error("{service}: receiving: {source}")]
    Receive { service: String, source: ReceiveError },
    #[error("{service}: encoding {encoding:?} has no shared-memory code (evt3, mono)")]
    Encoding { service: String, encoding: String },
    #[error("{service}: scan {scan} is not a 32^3 grid")]
    NotAGrid { service: String, scan: u64 },
}

pub type Result<T, E = ShmError> = std::result::Result<T, E>;

impl From<ShmError> for crate::publish::SinkError {
    fn from(e: ShmError) -> Self {
        Self::Live(Box::new(e))
    }
}

pub type Svc = ipc_threadsafe::Service;

pub const VOXELS_SERVICE: &str = "evox/voxels";
pub const EVENTS_SERVICE: &str = "evox/events";
pub use crate::msgs::VOXELS;

/// One scan's voxels. Same order as evox_msgs/msg/VoxelGrid: index = (x*32 + y)*32 + z.
/// 163,896 bytes, alignment 8, no padding.
#[repr(C)]
#[derive(Debug, ZeroCopySend)]
#[type_name("evox::VoxelFrame32")]
pub struct VoxelFrame32 {
    pub seq: u64,
    pub scan_start_ns: u64,
    pub scan_end_ns: u64,
    pub size: [u32; 3],
    pub threshold: f32,
    /// The part of the sensor the scan's frames showed, pixels: x, y (negative past the sensor's
    /// left and top edges), width, height.
    pub crop: [i32; 4],
    pub occupancy: [u8; VOXELS],
    pub probability: [f32; VOXELS],
}

const _: () = {
    assert!(size_of::<VoxelFrame32>() == 163_896);
    assert!(align_of::<VoxelFrame32>() == 8);
    assert!(std::mem::offset_of!(VoxelFrame32, occupancy) == 56);
    assert!(std::mem::offset_of!(VoxelFrame32, probability) == 56 + VOXELS);
};

/// User header of an `evox/events` sample; the payload is the packet's encoded bytes.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("evox::EventPacketHeader")]
pub struct EventPacketHeader {
    /// [`ENCODING_EVT3`] or [`ENCODING_MONO`].
    pub encoding: u32,
    pub width: u32,
    pub height: u32,
    /// Bit 0: big endian.
    pub flags: u32,
    /// Sensor time (ns) of the packet's time base (mono's dt = 0; EVT3 packets carry their own).
    pub time_base: u64,
    /// 0, 1, 2 ... per publisher: gaps mean lost packets.
    pub seq: u64,
}

const _: () = assert!(size_of::<EventPacketHeader>() == 32 && align_of::<EventPacketHeader>() == 8);

pub const ENCODING_EVT3: u32 = 1;
pub const ENCODING_MONO: u32 = 2;

impl EventPacketHeader {
    pub fn encoding_name(&self) -> Option<&'static str> {
        match self.encoding {
            ENCODING_EVT3 => Some("evt3"),
            ENCODING_MONO => Some("mono"),
            _ => None,
        }
    }
    pub fn encoding_code(name: &str) -> Option<u32> {
        match name {
            "evt3" => Some(ENCODING_EVT3),
            "mono" => Some(ENCODING_MONO),
            _ => None,
        }
    }
}

/// Service settings. Whoever comes first creates the service with these, and an opener asking
/// for more is refused, so the Python peers (tests/py/iox_common.py) use the same numbers.
pub mod qos {
    pub const VOX_MAX_PUBLISHERS: usize = 2;
    pub const VOX_MAX_SUBSCRIBERS: usize = 8;
    pub const VOX_MAX_NODES: usize = 16;
    pub const VOX_SUB_BUFFER: usize = 4;
    pub const VOX_HISTORY: usize = 1;
    pub const EV_MAX_PUBLISHERS: usize = 2;
    pub const EV_MAX_SUBSCRIBERS: usize = 2;
    pub const EV_MAX_NODES: usize = 8;
    pub const EV_SUB_BUFFER: usize = 1024;
    pub const EV_INITIAL_MAX_SLICE: usize = 64 * 1024;
    pub const BORROWED: usize = 2;
}

/// One node per port owner. iceoryx2's own signal handling is off (evox has its own); the
/// built-in config is used so Rust and Python agree on paths whatever `./config/` holds.
pub fn node(name: &str) -> Result<Node<Svc>> {
    let node_name = NodeName::new(name).map_err(|e| ShmError::NodeName { name: name.into(), reason: e.to_string() })?;
    NodeBuilder::new()
        .name(&node_name)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .config(&Config::default())
        .create::<Svc>()
        .map_err(|source| ShmError::Node { name: name.into(), source })
}

fn service_name(name: &str) -> Result<ServiceName> {
    name.try_into().map_err(|source| ShmError::ServiceName { name: name.into(), source })
}

fn service_error(name: &str) -> impl Fn(PublishSubscribeOpenOrCreateError) -> ShmError + '_ {
    move |source| ShmError::Service { name: name.into(), source }
}

pub type VoxelService = iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, VoxelFrame32, ()>;
pub type EventService = iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, [u8], EventPacketHeader>;

/// A service that another process created first with settings evox does not ask for (for
/// example iceoryx2's defaults) is opened as it is, with a warning, rather than refused; only
/// when that fails too is the first error returned.
fn or_existing<S>(name: &str, wanted: std::result::Result<S, PublishSubscribeOpenOrCreateError>, existing: impl FnOnce() -> Result<S, String>) -> Result<S> {
    wanted.or_else(|e| match existing() {
        Ok(s) => {
            tracing::warn!("{name}: the service exists with other settings than evox asks for ({e}); using it with its own");
            Ok(s)
        }
        Err(_) => Err(service_error(name)(e)),
    })
}

pub fn voxel_service(node: &Node<Svc>, name: &str) -> Result<VoxelService> {
    let service = service_name(name)?;
    let wanted = node
        .service_builder(&service)
        .publish_subscribe::<VoxelFrame32>()
        .max_publishers(qos::VOX_MAX_PUBLISHERS)
        .max_subscribers(qos::VOX_MAX_SUBSCRIBERS)
        .max_nodes(qos::VOX_MAX_NODES)
        .subscriber_max_buffer_size(qos::VOX_SUB_BUFFER)
        .subscriber_max_borrowed_samples(qos::BORROWED)
        .history_size(qos::VOX_HISTORY)
        .enable_safe_overflow(true)
        .open_or_create();
    or_existing(name, wanted, || node.service_builder(&service).publish_subscribe::<VoxelFrame32>().open().map_err(|e| e.to_string()))
}

pub fn event_service(node: &Node<Svc>, name: &str) -> Result<EventService> {
    let service = service_name(name)?;
    let wanted = node
        .service_builder(&service)
        .publish_subscribe::<[u8]>()
        .user_header::<EventPacketHeader>()
        .max_publishers(qos::EV_MAX_PUBLISHERS)
        .max_subscribers(qos::EV_MAX_SUBSCRIBERS)
        .max_nodes(qos::EV_MAX_NODES)
        .subscriber_max_buffer_size(qos::EV_SUB_BUFFER)
        .subscriber_max_borrowed_samples(qos::BORROWED)
        .history_size(0)
        .enable_safe_overflow(true)
        .open_or_create();
    or_existing(name, wanted, || node.service_builder(&service).publish_subscribe::<[u8]>().user_header::<EventPacketHeader>().open().map_err(|e| e.to_string()))
}

/// `[shm]`: iceoryx2 service names.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ShmConfig {
    pub events_service: String,
    pub voxels_service: String,
    /// The grid fused over the last revolutions (`[fusion]`), as [`VoxelFrame32`] too; "" =
    /// `voxels_service` + "/fused", so that each node's pair of services goes together.
    pub fused_service: String,
}

impl Default for ShmConfig {
    fn default() -> Self {
        Self { events_service: EVENTS_SERVICE.into(), voxels_service: VOXELS_SERVICE.into(), fused_service: String::new() }
    }
}

impl ShmConfig {
    /// The fused grids' service name.
    pub fn fused_service(&self) -> String {
        if self.fused_service.is_empty() { format!("{}/fused", self.voxels_service) } else { self.fused_service.clone() }
    }
}
