//! The ROS 2 source: subscribes to event_camera_msgs/msg/EventPacket (evt3, mono) or
//! dvs_msgs/msg/EventArray on `ros2.events_topic`, as metavision_driver and libcaer_driver
//! publish. Sensor time comes from the packets; lost packets show as `seq` gaps in the windower.

use crate::payload::SourcePacket;
use crate::source::{EventSource, Follow, PublisherFollower, SourceReport};
use crate::msgs::{DvsEventArray, EventPacket, RosMessage};
use crate::ros2::{DurabilityKind, OwnedEventPacket, Participant, Reliability, Ros2Error, offered_qos, qos_mismatch, subscription};
use ros2_client::Context;
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::{Gid, Node, Subscription};
use std::ops::ControlFlow;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

enum Sub {
    Packets(Subscription<OwnedEventPacket>),
    Dvs(Subscription<DvsEventArray>),
}

impl Drop for Ros2Source {
    fn drop(&mut self) {
        super::mark_closing();
    }
}

pub struct Ros2Source {
    sub: Sub,
    topic: String,
    idle_timeout: Option<Duration>,
    ctx: Context,
    wanted: (Reliability, DurabilityKind),
    follower: PublisherFollower<Gid>,
    warnings: crate::warnings::Warnings,
    _node: Node,
}

/// Until the first message, says (once per new finding) why none comes: no publisher on the
/// topic, or only publishers whose QoS cannot match the reader's.
struct MatchWatch {
    started: Instant,
    last_check: Option<Instant>,
    said: Option<String>,
}

/// Discovery takes a moment; only after this long is silence worth a word.
const MATCH_GRACE: Duration = Duration::from_secs(3);

impl MatchWatch {
    fn check(&mut self, src: &Ros2Source) {
        if self.started.elapsed() < MATCH_GRACE || self.last_check.is_some_and(|t| t.elapsed() < Duration::from_secs(1)) {
            return;
        }
        self.last_check = Some(Instant::now());
        let (r, d) = src.wanted;
        let offered = offered_qos(&src.ctx, &src.topic);
        let why: Vec<&str> = offered.iter().filter_map(|&o| qos_mismatch(src.wanted, o)).collect();
        let message = if offered.is_empty() {
            format!("{}: no publisher yet (evox reads it {r:?}, {d:?})", src.topic)
        } else if why.len() == offered.len() {
            format!("{}: {} publisher(s), none with a QoS evox's reader can match: {}", src.topic, offered.len(), why[0])
        } else {
            return;
        };
        if self.said.as_ref() != Some(&message) {
            tracing::warn!("{message}");
            self.said = Some(message);
        }
    }
}

impl Ros2Source {
    /// `idle_timeout`: end the stream after this long without a message, once one has come.
    pub fn new(participant: &Participant, idle_timeout: Option<Duration>) -> crate::ros2::Result<Self> {
        let cfg = participant.config();
        let mut node = participant.node("_events")?;
        let qos = cfg.events_qos();
        let (sub, resolved) = match cfg.events_type.as_str() {
            t if t == EventPacket::NAME => {
                let (s, name) = subscription(cfg, &mut node, &cfg.events_topic, t, &qos)?;
                (Sub::Packets(s), name)
            }
            t if t == DvsEventArray::NAME => {
                let (s, name) = subscription(cfg, &mut node, &cfg.events_topic, t, &qos)?;
                (Sub::Dvs(s), name)
            }
            other => return Err(Ros2Error::EventsType { value: other.into() }),
        };
        let wanted = (cfg.events_reliability, cfg.events_durability);
        Ok(Self { sub, topic: resolved, idle_timeout, ctx: participant.context()?, wanted, follower: PublisherFollower::new(), warnings: Default::default(), _node: node })
    }

    /// Takes every queued message; false when `out` wants no more.
    fn drain(&mut self, report: &mut SourceReport, out: &mut dyn FnMut(SourcePacket) -> ControlFlow<()>) -> (bool, bool) {
        let now_ns = crate::ros2::now_ns;
        let mut got = false;
        loop {
            let taken = match &self.sub {
                Sub::Packets(s) => s.take().map(|m| m.map(|(OwnedEventPacket(p), info)| (vec![SourcePacket::from_event_packet(&self.topic, p, now_ns())], info.publisher_gid()))),
                Sub::Dvs(s) => s.take().map(|m| m.map(|(a, info)| (SourcePacket::from_dvs(&self.topic, &a, now_ns()), info.publisher_gid()))),
            };
            let (mut packets, publisher) = match taken {
                Ok(Some(taken)) => taken,
                Ok(None) => break,
                Err(e) => {
                    report.bad_messages += 1;
                    let topic = &self.topic;
                    self.warnings.warn("undecodable messages", || format!("{topic}: undecodable message: {e}"));
                    continue;
                }
            };
            got = true;
            report.messages += 1;
            // DDS tells no more than that a writer went quiet, so a publisher hands over after silence.
            match self.follower.admit(publisher, Instant::now(), &self.topic, |_| true) {
                Follow::Refuse => {
                    report.other_publisher += packets.len() as u64;
                    continue;
                }
                Follow::TakeOver => packets.iter_mut().take(1).for_each(|p| p.new_stream = true),
                Follow::Take => {}
            }
            for p in packets {
                report.packets += 1;
                report.bytes += p.payload.len() as u64;
                if out(p).is_break() {
                    return (got, false);
                }
            }
        }
        (got, true)
    }
}

impl EventSource for Ros2Source {
    fn run(&mut self, stop: &AtomicBool, out: &mut dyn FnMut(SourcePacket) -> ControlFlow<()>) -> SourceReport {
        let mut report = SourceReport::default();
        let mut poll = match Poll::new() {
            Ok(p) => p,
            Err(e) => {
                report.input_errors.push(format!("{}: {e}", self.topic));
                return report;
            }
        };
        let registered = match &mut self.sub {
            Sub::Packets(s) => poll.registry().register(s, Token(0), Interest::READABLE),
            Sub::Dvs(s) => poll.registry().register(s, Token(0), Interest::READABLE),
        };
        if let Err(e) = registered {
            report.input_errors.push(format!("{}: {e}", self.topic));
            return report;
        }
        let mut events = Events::with_capacity(8);
        let mut last = None::<Instant>;
        let mut watch = MatchWatch { started: Instant::now(), last_check: None, said: None };
        while !stop.load(Ordering::Relaxed) {
            if let Err(e) = poll.poll(&mut events, Some(Duration::from_millis(50)))
                && e.kind() != std::io::ErrorKind::Interrupted
            {
                report.input_errors.push(format!("{}: {e}", self.topic));
                break;
            }
            // Registrations are edge-triggered: take until empty every time.
            let (got, open) = self.drain(&mut report, out);
            if !open {
                break;
            }
            if got {
                last = Some(Instant::now());
            } else if last.is_none() {
                watch.check(self);
            } else if let (Some(t), Some(idle)) = (last, self.idle_timeout)
                && t.elapsed() >= idle
            {
                tracing::info!("{}: no message for {:.1} s; end of stream", self.topic, idle.as_secs_f64());
                break;
            }
        }
        self.warnings.flush();
        report
    }
}
