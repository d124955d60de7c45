//! The iceoryx2 source: event packets from a driver process on `evox/events` (a slice of EVT3 or
//! mono bytes with an [`EventPacketHeader`]). Publishers may come and go, one is followed at a time
//! ([`PublisherFollower`]); each sample is copied out and released at once.

use crate::payload::SourcePacket;
use crate::source::{EventSource, Follow, PublisherFollower, SourceReport};
use crate::shm::{EventPacketHeader, EventService, ShmError, Svc, event_service, node, qos};
use iceoryx2::identifiers::UniquePublisherId;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::ops::ControlFlow;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

pub struct ShmSource {
    subscriber: Subscriber<Svc, [u8], EventPacketHeader>,
    service_name: String,
    idle_timeout: Option<Duration>,
    follower: PublisherFollower<UniquePublisherId>,
    service: EventService,
    warnings: crate::warnings::Warnings,
    _node: Node<Svc>,
}

impl ShmSource {
    pub fn new(service: &str, idle_timeout: Option<Duration>) -> crate::shm::Result<Self> {
        let node = node("evox_events")?;
        let svc = event_service(&node, service)?;
        let subscriber = svc.subscriber_builder().buffer_size(qos::EV_SUB_BUFFER).create().map_err(|source| ShmError::Subscriber { service: service.into(), source })?;
        Ok(Self { subscriber, service_name: service.into(), idle_timeout, follower: PublisherFollower::new(), service: svc, warnings: Default::default(), _node: node })
    }
}

impl EventSource for ShmSource {
    fn run(&mut self, stop: &AtomicBool, out: &mut dyn FnMut(SourcePacket) -> ControlFlow<()>) -> SourceReport {
        let mut report = SourceReport::default();
        let mut last = None::<Instant>;
        while !stop.load(Ordering::Relaxed) {
            let mut got = false;
            loop {
                let sample = match self.subscriber.receive() {
                    Ok(Some(s)) => s,
                    Ok(None) => break,
                    Err(e) => {
                        report.input_errors.push(ShmError::Receive { service: self.service_name.clone(), source: e }.to_string());
                        return report;
                    }
                };
                got = true;
                report.messages += 1;
                let h = *sample.user_header();
                let service = &self.service;
                let connected = |id: UniquePublisherId| {
                    let mut found = false;
                    service.dynamic_config().list_publishers(|p| {
                        found |= p.publisher_id == id;
                        CallbackProgression::Continue
                    });
                    found
                };
                let follow = self.follower.admit(sample.header().publisher_id(), Instant::now(), &self.service_name, connected);
                if follow == Follow::Refuse {
                    report.other_publisher += 1;
                    continue;
                }
                let Some(encoding) = h.encoding_name() else {
                    report.bad_messages += 1;
                    let name = &self.service_name;
                    self.warnings.warn("packets with an unknown encoding code", || format!("{name}: packet seq {} has unknown encoding code {}", h.seq, h.encoding));
                    continue;
                };
                let p = SourcePacket {
                    stream: self.service_name.clone(),
                    encoding: encoding.into(),
                    width: h.width,
                    height: h.height,
                    seq: h.seq,
                    time_base_ns: h.time_base,
                    log_time_ns: 0,
                    stamp_ns: 0,
                    big_endian: h.flags & 1 != 0,
                    new_stream: follow == Follow::TakeOver,
                    payload: sample.payload().to_vec(),
                };
                drop(sample);
                report.packets += 1;
                report.bytes += p.payload.len() as u64;
                if out(p).is_break() {
                    return report;
                }
            }
            if got {
                last = Some(Instant::now());
            } else {
                if let (Some(t), Some(idle)) = (last, self.idle_timeout)
                    && t.elapsed() >= idle
                {
                    tracing::info!("{}: no packet for {:.1} s; end of stream", self.service_name, idle.as_secs_f64());
                    break;
                }
                std::thread::sleep(Duration::from_micros(200));
            }
        }
        self.warnings.flush();
        report
    }
}
