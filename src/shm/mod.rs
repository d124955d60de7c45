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
    /// The service carries another layout of the payload (an older or newer evox, or another
    /// program): the type names carry the layout's version, so both are named.
    #[error("{service} carries {found} ({found_size} B), this evox reads {wanted} ({wanted_size} B): another layout of the payload (docs/messages.md, layout versions)")]
    Layout { service: String, found: String, found_size: usize, wanted: &'static str, wanted_size: usize },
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

/// iceoryx2's name of [`VoxelFrame32`]: the layout's version is part of it, so a consumer of
/// another layout is refused by name, not handed bytes it misreads. v1 (163,880 B) had no `crop`.
pub const VOXEL_FRAME_TYPE: &str = "evox::VoxelFrame32.v2";
/// iceoryx2's name of [`EventPacketHeader`], versioned as [`VOXEL_FRAME_TYPE`] is.
pub const EVENT_HEADER_TYPE: &str = "evox::EventPacketHeader.v1";

/// One scan's voxels. Same order as evox_msgs/msg/VoxelGrid: index = (x*32 + y)*32 + z.
/// 163,896 bytes, alignment 8, no padding.
#[repr(C)]
#[derive(Debug, ZeroCopySend)]
#[type_name("evox::VoxelFrame32.v2")]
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
#[type_name("evox::EventPacketHeader.v1")]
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
        .map_err(|e| layout_error(&service, name, VOXEL_FRAME_TYPE, size_of::<VoxelFrame32>(), |t| &t.payload).unwrap_or(e))
}

/// [`ShmError::Layout`] when the service `name` exists with a `part` (payload or user header)
/// other than `wanted` (read from the service's static config, which holds its type's name and size).
fn layout_error(service: &ServiceName, name: &str, wanted: &'static str, wanted_size: usize, part: impl Fn(&iceoryx2::service::static_config::message_type_details::MessageTypeDetails) -> &iceoryx2::service::static_config::message_type_details::TypeDetail) -> Option<ShmError> {
    let details = Svc::details(service, &Config::default(), iceoryx2::service::messaging_pattern::MessagingPattern::PublishSubscribe).ok()??;
    let found = part(details.static_details.publish_subscribe().message_type_details());
    let found_name = String::from_utf8_lossy(found.type_name()).into_owned();
    (found_name != wanted).then(|| ShmError::Layout { service: name.into(), found: found_name, found_size: found.size(), wanted, wanted_size })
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
        .map_err(|e| layout_error(&service, name, EVENT_HEADER_TYPE, size_of::<EventPacketHeader>(), |t| &t.user_header).unwrap_or(e))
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

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::offset_of;

    /// (name, offset, bytes, element type as C spells it) of each field.
    type Layout = Vec<(String, usize, usize, String)>;

    /// C's name of a field's element type (arrays: of their elements), for signedness and width.
    trait CType {
        const C: &'static str;
    }
    macro_rules! c_type {
        ($($t:ty => $c:literal),*) => { $(impl CType for $t { const C: &'static str = $c; })* };
    }
    c_type!(u8 => "uint8_t", u32 => "uint32_t", i32 => "int32_t", u64 => "uint64_t", f32 => "float");
    impl<T: CType, const N: usize> CType for [T; N] {
        const C: &'static str = T::C;
    }
    fn field<S, T: CType>(name: &str, offset: usize, _: fn(&S) -> &T) -> (String, usize, usize, String) {
        (name.into(), offset, size_of::<T>(), T::C.into())
    }

    fn rust_layouts() -> [(&'static str, Layout); 2] {
        type V = VoxelFrame32;
        type E = EventPacketHeader;
        let voxels = vec![
            field("seq", offset_of!(V, seq), |v: &V| &v.seq),
            field("scan_start_ns", offset_of!(V, scan_start_ns), |v: &V| &v.scan_start_ns),
            field("scan_end_ns", offset_of!(V, scan_end_ns), |v: &V| &v.scan_end_ns),
            field("size", offset_of!(V, size), |v: &V| &v.size),
            field("threshold", offset_of!(V, threshold), |v: &V| &v.threshold),
            field("crop", offset_of!(V, crop), |v: &V| &v.crop),
            field("occupancy", offset_of!(V, occupancy), |v: &V| &v.occupancy),
            field("probability", offset_of!(V, probability), |v: &V| &v.probability),
        ];
        let header = vec![
            field("encoding", offset_of!(E, encoding), |v: &E| &v.encoding),
            field("width", offset_of!(E, width), |v: &E| &v.width),
            field("height", offset_of!(E, height), |v: &E| &v.height),
            field("flags", offset_of!(E, flags), |v: &E| &v.flags),
            field("time_base", offset_of!(E, time_base), |v: &E| &v.time_base),
            field("seq", offset_of!(E, seq), |v: &E| &v.seq),
        ];
        [("VoxelFrame32", voxels), ("EventPacketHeader", header)]
    }

    fn c_size(c: &str) -> usize {
        match c {
            "uint8_t" => 1,
            "uint32_t" | "int32_t" | "float" => 4,
            "uint64_t" => 8,
            other => panic!("C type {other}"),
        }
    }

    /// Lays out `(name, C type, count)` fields as a C compiler does (natural alignment).
    fn c_layout(fields: &[(String, String, usize)]) -> Layout {
        let mut at = 0usize;
        fields
            .iter()
            .map(|(name, c, n)| {
                let size = c_size(c);
                at = at.next_multiple_of(size);
                let f = (name.clone(), at, size * n, c.clone());
                at += size * n;
                f
            })
            .collect()
    }

    /// The fields of `struct NAME { ... };` in a C block: `uint32_t width, height;`, `float x[3];`.
    fn c_struct(text: &str, name: &str) -> Vec<(String, String, usize)> {
        let body = text.split(&format!("struct {name} {{")).nth(1).unwrap_or_else(|| panic!("no C struct {name}")).split("};").next().unwrap();
        let mut out = Vec::new();
        for line in body.lines().map(|l| l.split("/*").next().unwrap().trim()).filter(|l| !l.is_empty()) {
            let (ty, names) = line.trim_end_matches(';').split_once(' ').unwrap();
            for n in names.split(',').map(str::trim) {
                let (n, count) = match n.split_once('[') {
                    Some((n, c)) => (n, c.trim_end_matches(']').parse().unwrap()),
                    None => (n, 1),
                };
                out.push((n.to_string(), ty.to_string(), count));
            }
        }
        out
    }

    /// The `_fields_` of `class NAME(ctypes.Structure)` in Python text, as C types.
    fn ctypes_struct(text: &str, name: &str) -> Vec<(String, String, usize)> {
        let body = text.split(&format!("class {name}(ctypes.Structure):")).nth(1).unwrap_or_else(|| panic!("no ctypes class {name}"));
        let fields = body.split("_fields_ = [").nth(1).unwrap().split(']').next().unwrap();
        fields
            .split('(')
            .skip(1)
            .map(|f| {
                let (n, t) = f.split_once(',').unwrap();
                let t = t.split(')').next().unwrap().trim().trim_start_matches("ctypes.");
                let (t, count) = match t.split_once('*') {
                    Some((t, c)) => (t.trim(), c.trim().replace("VOXELS", "32768").parse().unwrap()),
                    None => (t, 1),
                };
                let c = match t {
                    "c_uint8" => "uint8_t",
                    "c_uint32" => "uint32_t",
                    "c_int32" => "int32_t",
                    "c_uint64" => "uint64_t",
                    "c_float" => "float",
                    other => panic!("{name}: ctypes {other}"),
                };
                (n.trim().trim_matches('"').to_string(), c.to_string(), count)
            })
            .collect()
    }

    /// What consumers in other languages copy (docs/messages.md's C and Python structs, the
    /// README's C struct, the Python test peer) is the Rust layout, field by field: names,
    /// offsets, sizes and signedness; and so are the type names they give iceoryx2.
    #[test]
    fn the_documented_and_python_layouts_are_the_rust_layout() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        let read = |p: &str| std::fs::read_to_string(root.join(p)).unwrap();
        let (messages, readme, peer) = (read("docs/messages.md"), read("README.md"), read("tests/py/iox_common.py"));
        for (name, rust) in rust_layouts() {
            assert_eq!(c_layout(&c_struct(&messages, name)), rust, "docs/messages.md's C {name}");
            assert_eq!(c_layout(&ctypes_struct(&messages, name)), rust, "docs/messages.md's Python {name}");
            assert_eq!(c_layout(&ctypes_struct(&peer, name)), rust, "tests/py/iox_common.py's {name}");
            if readme.contains(&format!("struct {name} {{")) {
                assert_eq!(c_layout(&c_struct(&readme, name)), rust, "README's C {name}");
            }
        }
        // SAFETY: type_name only returns the derive's string.
        let names = unsafe { (<VoxelFrame32 as ZeroCopySend>::type_name(), <EventPacketHeader as ZeroCopySend>::type_name()) };
        assert_eq!(names, (VOXEL_FRAME_TYPE, EVENT_HEADER_TYPE));
        for text in [&messages, &peer] {
            for t in [VOXEL_FRAME_TYPE, EVENT_HEADER_TYPE] {
                assert!(text.contains(&format!("return \"{t}\"")), "{t} not the type name a Python consumer gives");
            }
        }
    }

    /// The payload as evox wrote it before `crop` (layout v1).
    #[repr(C)]
    #[derive(Debug, ZeroCopySend)]
    #[type_name("evox::VoxelFrame32")]
    struct VoxelFrame32V1 {
        seq: u64,
        scan_start_ns: u64,
        scan_end_ns: u64,
        size: [u32; 3],
        threshold: f32,
        occupancy: [u8; VOXELS],
        probability: [f32; VOXELS],
    }

    #[test]
    fn a_service_of_another_layout_is_refused_naming_both() {
        let name = format!("evox-test/layout-{}/voxels", std::process::id());
        let old = node("evox-test-old-layout").unwrap();
        let _v1 = old.service_builder(&service_name(&name).unwrap()).publish_subscribe::<VoxelFrame32V1>().create().unwrap();
        let new = node("evox-test-new-layout").unwrap();
        let err = voxel_service(&new, &name).map(|_| ()).unwrap_err();
        assert!(matches!(&err, ShmError::Layout { found, found_size: 163_880, wanted: VOXEL_FRAME_TYPE, wanted_size: 163_896, .. } if found == "evox::VoxelFrame32"), "{err:?}");
        let text = err.to_string();
        assert!(text.contains("evox::VoxelFrame32 (163880 B)") && text.contains("evox::VoxelFrame32.v2 (163896 B)") && text.contains(&name), "{text}");
    }
}
