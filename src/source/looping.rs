//! A source that replays another again and again until a deadline: the soak's input, days of
//! events from a few recordings.

use super::{EventSource, SourcePacket, SourceReport};
use std::ops::ControlFlow;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// Runs a fresh source from `make` each pass, until `until`, a stop request or the consumer
/// hanging up.
pub struct LoopingSource<F> {
    until: Instant,
    make: F,
}

impl<F: FnMut() -> Box<dyn EventSource> + Send> LoopingSource<F> {
    pub fn new(until: Instant, make: F) -> Self {
        Self { until, make }
    }
}

impl<F: FnMut() -> Box<dyn EventSource> + Send> EventSource for LoopingSource<F> {
    fn run(&mut self, stop: &AtomicBool, out: &mut dyn FnMut(SourcePacket) -> ControlFlow<()>) -> SourceReport {
        let mut total = SourceReport::default();
        let mut ended = false;
        while !ended && Instant::now() < self.until && !stop.load(Ordering::Relaxed) {
            let until = self.until;
            let mut guarded = |p: SourcePacket| {
                if Instant::now() >= until {
                    ended = true;
                    return ControlFlow::Break(());
                }
                let r = out(p);
                ended |= r.is_break();
                r
            };
            let rep = (self.make)().run(stop, &mut guarded);
            total.add_counts(&rep);
            // One pass's errors are enough to name the problem; a loop must not grow a list.
            if total.input_errors.is_empty() {
                total.input_errors = rep.input_errors;
            }
        }
        total
    }
}
