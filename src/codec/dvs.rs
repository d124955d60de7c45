//! dvs_msgs/msg/EventArray: one struct per event, each with its own ROS time stamp.
//!
//! evox turns an EventArray into "mono" payloads (the same bits, 8 bytes an event) so one decoder
//! path serves every encoding. A payload's time base is its first event; an array spanning more than
//! the 32-bit ns offset (4.29 s) becomes several payloads.

use super::Event;
use crate::msgs::{DvsEventArray, time_to_ns};

/// `(time_base_ns, mono payload)` pieces for one EventArray, in order.
pub fn to_mono(msg: &DvsEventArray) -> Vec<(u64, Vec<u8>)> {
    let events: Vec<Event> = msg.events.iter().map(|e| Event { t: time_to_ns(&e.ts), x: e.x, y: e.y, p: e.polarity }).collect();
    super::mono::pack(&events, usize::MAX)
}
