//! ROS 2 on the wire without a ROS installation (ros2-client on RustDDS): the participant, node,
//! topic and QoS settings evox's ROS 2 source ([`source`]) and sinks ([`sink`]) share, beside them.
//!
//! - Domain: `ros2.domain_id`, else `ROS_DOMAIN_ID`, else 0 (neither crate reads the variable).
//! - Loopback only when `ros2.localhost_only`, `ROS_LOCALHOST_ONLY=1` or
//!   `ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`: the participant then advertises and multicasts on
//!   127.0.0.1 only; discovery still works through unicast to the well-known loopback ports.
//! - QoS: ROS 2's default profile (reliable, volatile, keep last 10) unless configured.

pub mod sink;
pub mod source;

pub use sink::{Ros2PacketSink, Ros2Sink};
pub use source::Ros2Source;

use crate::msgs::{EventPacket, RosMessage};
use ros2_client::error::{CreateError, ReadError};
use ros2_client::names::NameError;
use ros2_client::NodeCreateError;
use ros2_client::dds::rustdds::DomainParticipantBuilder;
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{Context, MessageTypeName, Name, Node, NodeName, NodeOptions, QosProfile};
use serde::{Deserialize, Serialize};
use std::borrow::Cow;
use std::net::Ipv4Addr;
use std::time::Duration;

/// Why a ROS 2 entity could not be made or used; each variant names the setting, topic or domain.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Ros2Error {
    #[error("ROS_DOMAIN_ID={value:?} is not a number")]
    DomainEnv { value: String },
    #[error("ROS domain id {domain} is out of range (0..=232)")]
    DomainRange { domain: i64 },
    #[error("creating the DDS participant on domain {domain}: {source}")]
    Participant { domain: u16, source: ros2_client::dds::rustdds::dds::CreateError },
    #[error("creating the ROS 2 context on domain {domain}: {source}")]
    Context { domain: u16, source: CreateError },
    #[error("ros2.node_name / ros2.namespace {namespace:?} {name:?}: {source}")]
    NodeName { namespace: String, name: String, source: NameError },
    #[error("creating the ROS 2 node {name}: {source}")]
    Node { name: String, source: NodeCreateError },
    #[error("{name:?} is not a pkg/msg/Type name")]
    TypeName { name: String },
    #[error("topic name {name:?}: {source}")]
    TopicName { name: String, source: NameError },
    #[error("ros2.events_type = {value:?}: expected {} or {}", EventPacket::NAME, crate::msgs::DvsEventArray::NAME)]
    EventsType { value: String },
    /// Creating the topic, publisher or subscription of `topic`.
    #[error("ROS 2 {topic}: {source}")]
    Create { topic: String, source: CreateError },
    #[error("ROS 2 publish on {topic}: {reason}")]
    Publish { topic: String, reason: String },
    #[error("ROS 2 {topic}: {source}")]
    Read { topic: String, source: ReadError },
    #[error("ROS 2 {topic}: waiting for messages: {source}")]
    Poll { topic: String, source: std::io::Error },
}

pub type Result<T, E = Ros2Error> = std::result::Result<T, E>;

/// Set once this process begins to close a DDS entity (a sink, source or listener is dropped).
/// RustDDS logs, as errors, what is expected of entities that close: leaving a multicast group
/// on an interface that never joined it (loopback), removing a writer whose event loop has ended.
/// The command layer's log filter drops RustDDS's errors from then on; before, they are shown.
static CLOSING: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Whether a DDS entity of this process has begun to close (see [`CLOSING`]).
pub fn closing() -> bool {
    CLOSING.load(std::sync::atomic::Ordering::Relaxed)
}

/// Called by every DDS entity's `Drop`, before its fields (the RustDDS objects) go.
pub(crate) fn mark_closing() {
    CLOSING.store(true, std::sync::atomic::Ordering::Relaxed);
}

impl From<Ros2Error> for crate::publish::SinkError {
    fn from(e: Ros2Error) -> Self {
        Self::Live(Box::new(e))
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Reliability {
    Reliable,
    BestEffort,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DurabilityKind {
    Volatile,
    TransientLocal,
}

/// `[ros2]` of the node config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Ros2Config {
    pub node_name: String,
    pub namespace: String,
    /// -1: ROS_DOMAIN_ID, else 0.
    pub domain_id: i32,
    /// Keep all DDS traffic on 127.0.0.1 (also set by ROS_LOCALHOST_ONLY=1 or
    /// ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST).
    pub localhost_only: bool,
    /// Event packets in (event_camera_msgs/msg/EventPacket or dvs_msgs/msg/EventArray).
    pub events_topic: String,
    /// "event_camera_msgs/msg/EventPacket" or "dvs_msgs/msg/EventArray".
    pub events_type: String,
    /// Topics: relative names resolve in `namespace` (one namespace per camera), absolute names
    /// (leading `/`) are taken as they are.
    pub voxels_topic: String,
    pub points_topic: String,
    /// visualization_msgs/msg/MarkerArray: a CUBE_LIST of the occupied voxels (RViz, Foxglove).
    pub markers_topic: String,
    /// The grid fused over the last revolutions (evox_msgs/msg/VoxelGrid; `[fusion]`).
    pub fused_topic: String,
    /// The voxel topics' reliability and durability (ROS 2's defaults).
    pub reliability: Reliability,
    pub durability: DurabilityKind,
    /// The event topic's reader: best effort and volatile by default, as metavision_driver and
    /// libcaer_driver publish (a reliable reader never matches a best-effort writer).
    pub events_reliability: Reliability,
    pub events_durability: DurabilityKind,
    /// Keep last N on the voxel topics.
    pub depth: usize,
    /// Keep last N on the event topic: packets come at 1 kHz, and a reader that keeps 10 loses
    /// some whenever the node is busy for 10 ms (metavision_driver's send queue is 1000 too).
    pub events_depth: usize,
    /// How long a reliable publish may wait for a lagging reader before the sample is dropped
    /// and counted (the pipeline never stalls longer).
    pub max_blocking_ms: u64,
    /// At the end of a run that published, the voxel publishers wait this long before the
    /// process ends, so that their last samples are sent and any lost ones repaired.
    pub linger_ms: u64,
}

impl Default for Ros2Config {
    fn default() -> Self {
        Self {
            node_name: "evox".into(),
            namespace: "/".into(),
            domain_id: -1,
            localhost_only: false,
            events_topic: "event_camera/events".into(),
            events_type: "event_camera_msgs/msg/EventPacket".into(),
            voxels_topic: "evox/voxels".into(),
            points_topic: "evox/voxels/points".into(),
            markers_topic: "evox/voxels/markers".into(),
            fused_topic: "evox/voxels/fused".into(),
            reliability: Reliability::Reliable,
            durability: DurabilityKind::Volatile,
            events_reliability: Reliability::BestEffort,
            events_durability: DurabilityKind::Volatile,
            depth: 10,
            events_depth: 1000,
            max_blocking_ms: 20,
            linger_ms: 1000,
        }
    }
}

impl Ros2Config {
    pub fn domain(&self) -> Result<u16> {
        let d = if self.domain_id >= 0 {
            i64::from(self.domain_id)
        } else {
            match std::env::var("ROS_DOMAIN_ID") {
                Ok(s) if !s.trim().is_empty() => s.trim().parse().map_err(|_| Ros2Error::DomainEnv { value: s.clone() })?,
                _ => 0,
            }
        };
        if !(0..=232).contains(&d) {
            return Err(Ros2Error::DomainRange { domain: d });
        }
        Ok(d as u16)
    }

    /// The absolute name of `topic` for this node: relative names go under `namespace`, as
    /// rclcpp resolves them.
    pub fn resolve(&self, topic: &str) -> String {
        if topic.starts_with('/') {
            return topic.into();
        }
        let ns = self.namespace.trim_matches('/');
        if ns.is_empty() { format!("/{topic}") } else { format!("/{ns}/{topic}") }
    }

    pub fn loopback_only(&self) -> bool {
        let env = |k: &str| std::env::var(k).unwrap_or_default();
        self.localhost_only || env("ROS_LOCALHOST_ONLY") == "1" || env("ROS_AUTOMATIC_DISCOVERY_RANGE").eq_ignore_ascii_case("localhost")
    }

    /// /tf_static's QoS, as tf2's static broadcaster offers it: reliable, transient local, keep
    /// last 1, so a listener that starts later still gets the transform.
    pub fn tf_static_qos(&self) -> QosProfile {
        self.profile(Reliability::Reliable, DurabilityKind::TransientLocal, 1)
    }

    /// The voxel topics' QoS.
    pub fn qos(&self) -> QosProfile {
        self.profile(self.reliability, self.durability, self.depth)
    }

    /// The event topic's reader QoS (`events_reliability`, `events_durability`, `events_depth`).
    pub fn events_qos(&self) -> QosProfile {
        self.profile(self.events_reliability, self.events_durability, self.events_depth)
    }

    /// An event publisher's QoS (`evox replay`): reliable, so that it matches best-effort and
    /// reliable readers alike, keeping `events_depth`.
    pub fn events_writer_qos(&self) -> QosProfile {
        self.profile(Reliability::Reliable, self.events_durability, self.events_depth)
    }

    fn profile(&self, reliability: Reliability, durability: DurabilityKind, depth: usize) -> QosProfile {
        let q = QosProfile::publisher_default();
        let q = match reliability {
            Reliability::Reliable => q.reliability_reliable(WhenFull::Wait(Duration::from_millis(self.max_blocking_ms))),
            Reliability::BestEffort => q.reliability_best_effort(),
        };
        let q = q.durability(match durability {
            DurabilityKind::Volatile => Durability::Volatile,
            DurabilityKind::TransientLocal => Durability::TransientLocal,
        });
        q.history(History::KeepLast { depth })
    }

    /// A node named `suffix` appended to the configured name, on a participant of its own (a
    /// run's source and sink share one: [`Participant`]).
    pub fn node(&self, suffix: &str) -> Result<Node> {
        Participant::new(self).node(suffix)
    }
}

/// The DDS participant (ROS 2 context) of a run, on the configured domain and loopback-only where
/// asked, made on first use. Every node of the run is a node on it, so a process is one
/// participant on the wire, as an rclcpp process is.
pub struct Participant {
    cfg: Ros2Config,
    ctx: std::sync::Arc<std::sync::OnceLock<Context>>,
}

impl Participant {
    pub fn new(cfg: &Ros2Config) -> Self {
        Self { cfg: cfg.clone(), ctx: Default::default() }
    }

    /// The same participant under another camera's names (`cfg`'s namespace and topics; the
    /// domain and network settings stay this one's).
    pub fn with_config(&self, cfg: &Ros2Config) -> Self {
        Self { cfg: cfg.clone(), ctx: self.ctx.clone() }
    }

    pub fn config(&self) -> &Ros2Config {
        &self.cfg
    }

    pub fn context(&self) -> Result<Context> {
        if let Some(ctx) = self.ctx.get() {
            return Ok(ctx.clone());
        }
        let domain = self.cfg.domain()?;
        let mut b = DomainParticipantBuilder::new(domain);
        if self.cfg.loopback_only() {
            b = b.with_only_networks([Ipv4Addr::LOCALHOST]);
        }
        let dp = b.build().map_err(|source| Ros2Error::Participant { domain, source })?;
        let ctx = Context::from_domain_participant(dp).map_err(|source| Ros2Error::Context { domain, source })?;
        Ok(self.ctx.get_or_init(|| ctx).clone())
    }

    /// A node named `suffix` appended to `ros2.node_name` ("" for the node itself), in
    /// `ros2.namespace`.
    pub fn node(&self, suffix: &str) -> Result<Node> {
        let ctx = self.context()?;
        let base = format!("{}{suffix}", self.cfg.node_name);
        let ns = &self.cfg.namespace;
        let name = NodeName::new(ns, &base).map_err(|source| Ros2Error::NodeName { namespace: ns.clone(), name: base.clone(), source })?;
        ctx.new_node(name, NodeOptions::new().enable_rosout(false)).map_err(|source| Ros2Error::Node { name: base, source })
    }

}

/// The QoS (reliability, durability) of each publisher discovered on `topic` so far.
pub fn offered_qos(ctx: &Context, topic: &str) -> Vec<(Reliability, DurabilityKind)> {
    use ros2_client::dds::rustdds::policy;
    let dds_name = format!("rt{topic}");
    ctx.domain_participant()
        .discovered_writers()
        .iter()
        .filter(|w| w.publication_topic_data.topic_name == dds_name)
        .map(|w| {
            let t = &w.publication_topic_data;
            // DDS defaults for writers: reliable, volatile.
            let r = match t.reliability {
                Some(policy::Reliability::BestEffort) => Reliability::BestEffort,
                _ => Reliability::Reliable,
            };
            let d = match t.durability {
                Some(policy::Durability::TransientLocal | policy::Durability::Transient | policy::Durability::Persistent) => DurabilityKind::TransientLocal,
                _ => DurabilityKind::Volatile,
            };
            (r, d)
        })
        .collect()
}

/// Why a reader with `wanted` QoS cannot match a writer offering `offered`, if it cannot.
pub fn qos_mismatch(wanted: (Reliability, DurabilityKind), offered: (Reliability, DurabilityKind)) -> Option<&'static str> {
    match (wanted, offered) {
        ((Reliability::Reliable, _), (Reliability::BestEffort, _)) => Some("the publisher is best-effort and the reader reliable (set ros2.events_reliability = \"best-effort\")"),
        ((_, DurabilityKind::TransientLocal), (_, DurabilityKind::Volatile)) => Some("the publisher is volatile and the reader transient-local (set ros2.events_durability = \"volatile\")"),
        _ => None,
    }
}

/// Host (ROS) time now, in nanoseconds since the epoch.
pub fn now_ns() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64)
}

/// `pkg/msg/Type` -> the ROS 2 type name ros2-client wants.
fn type_name(ros_name: &str) -> Result<MessageTypeName> {
    match ros_name.split('/').collect::<Vec<_>>()[..] {
        [pkg, "msg", ty] => Ok(MessageTypeName::new(pkg, ty)),
        _ => Err(Ros2Error::TypeName { name: ros_name.into() }),
    }
}

fn topic_name(name: &str) -> Result<Name> {
    Name::parse(name).map_err(|source| Ros2Error::TopicName { name: name.into(), source })
}

/// `name` resolved in `cfg.namespace` (see [`Ros2Config::resolve`]) as a topic of `node` carrying
/// `ty` (`pkg/msg/Type`), with its resolved name for messages. Every ROS 2 endpoint evox makes goes
/// through here, so every topic resolves the same way.
pub fn node_topic(cfg: &Ros2Config, node: &Node, name: &str, ty: &str, qos: &QosProfile) -> Result<(ros2_client::dds::rustdds::Topic, String)> {
    let resolved = cfg.resolve(name);
    let t = node.create_topic(&topic_name(&resolved)?, type_name(ty)?, qos).map_err(create_error(&resolved))?;
    Ok((t, resolved))
}

/// A publisher of `M` (`ty`) on `name`, resolved as [`node_topic`] does; with the resolved name.
pub fn publisher<M: Serialize>(cfg: &Ros2Config, node: &mut Node, name: &str, ty: &str, qos: &QosProfile) -> Result<(ros2_client::Publisher<M>, String)> {
    let (t, resolved) = node_topic(cfg, node, name, ty, qos)?;
    let p = node.create_publisher(&t, Some(qos.clone())).map_err(create_error(&resolved))?;
    Ok((p, resolved))
}

/// A subscription of `M` (`ty`) on `name`, resolved as [`node_topic`] does; with the resolved name.
pub fn subscription<M: 'static>(cfg: &Ros2Config, node: &mut Node, name: &str, ty: &str, qos: &QosProfile) -> Result<(ros2_client::Subscription<M>, String)> {
    let (t, resolved) = node_topic(cfg, node, name, ty, qos)?;
    let s = node.create_subscription(&t, Some(qos.clone())).map_err(create_error(&resolved))?;
    Ok((s, resolved))
}

/// The error of creating `topic`'s topic, publisher or subscription.
fn create_error(topic: &str) -> impl Fn(CreateError) -> Ros2Error + '_ {
    move |source| Ros2Error::Create { topic: topic.into(), source }
}

/// An EventPacket that owns its bytes (ros2-client's `take` needs `DeserializeOwned`).
#[derive(Debug, Clone)]
pub struct OwnedEventPacket(pub EventPacket<'static>);

impl<'de> Deserialize<'de> for OwnedEventPacket {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let p = EventPacket::deserialize(d)?;
        Ok(Self(EventPacket {
            header: p.header,
            height: p.height,
            width: p.width,
            seq: p.seq,
            time_base: p.time_base,
            encoding: p.encoding,
            is_bigendian: p.is_bigendian,
            events: Cow::Owned(p.events.into_owned()),
        }))
    }
}

impl Serialize for OwnedEventPacket {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.0.serialize(s)
    }
}
