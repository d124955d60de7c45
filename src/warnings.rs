//! Warnings that cannot flood. A reason that repeats (a refused packet, an undecodable message)
//! is logged the first [`FIRST`] times; after that, one line every [`EVERY`] says how many more
//! came, and a last one when the stage ends. A live camera refusing 1,000 packets a second then
//! prints a line every 10 s, not 1,000; the run report keeps the exact counts.

use std::time::{Duration, Instant};

/// Warnings logged per reason before they are only counted.
pub const FIRST: u64 = 5;
/// Between two summary lines of one reason.
pub const EVERY: Duration = Duration::from_secs(10);

/// One stage's repeating warnings, by reason.
#[derive(Debug, Default)]
pub struct Warnings {
    reasons: Vec<Reason>,
}

#[derive(Debug)]
struct Reason {
    key: &'static str,
    seen: u64,
    /// Seen since the last line, and when that line was.
    held: u64,
    last_line: Instant,
}

impl Warnings {
    /// Logs `message()` (built only when it is logged), or counts it under `key`.
    pub fn warn(&mut self, key: &'static str, message: impl FnOnce() -> String) {
        if let Some(line) = self.warn_at(key, Instant::now(), message) {
            tracing::warn!("{line}");
        }
    }

    /// Logs what is still held back; for a stage's `finish`.
    pub fn flush(&mut self) {
        for line in self.flush_lines() {
            tracing::warn!("{line}");
        }
    }

    /// The line to log for this warning at `now`, if any.
    fn warn_at(&mut self, key: &'static str, now: Instant, message: impl FnOnce() -> String) -> Option<String> {
        let r = match self.reasons.iter().position(|r| r.key == key) {
            Some(i) => &mut self.reasons[i],
            None => {
                self.reasons.push(Reason { key, seen: 0, held: 0, last_line: now });
                self.reasons.last_mut().expect("just pushed")
            }
        };
        r.seen += 1;
        if r.seen <= FIRST {
            r.last_line = now;
            let more = if r.seen == FIRST { format!(" (the first {FIRST} of this kind are shown; more are counted, with a line every {} s)", EVERY.as_secs()) } else { String::new() };
            return Some(format!("{}{more}", message()));
        }
        r.held += 1;
        if now.duration_since(r.last_line) < EVERY {
            return None;
        }
        r.last_line = now;
        Some(Self::summary(r))
    }

    fn flush_lines(&mut self) -> Vec<String> {
        self.reasons.iter_mut().filter(|r| r.held > 0).map(Self::summary).collect()
    }

    fn summary(r: &mut Reason) -> String {
        format!("{} more: {} ({} in all)", std::mem::take(&mut r.held), r.key, r.seen)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_repeating_reason_is_shown_a_few_times_then_summed_up_every_ten_seconds() {
        let (mut w, t0) = (Warnings::default(), Instant::now());
        let mut lines = Vec::new();
        // 1,000 refusals a second for 25 s, and one other reason once.
        for i in 0..25_000u64 {
            lines.extend(w.warn_at("packets refused: bad sensor size", t0 + Duration::from_millis(i), || format!("packet {i}")));
        }
        lines.extend(w.warn_at("undecodable message", t0, || "other".into()));
        lines.extend(w.flush_lines());
        assert_eq!(lines[..FIRST as usize].iter().map(|l| l.split(' ').take(2).collect::<Vec<_>>().join(" ")).collect::<Vec<_>>(), ["packet 0", "packet 1", "packet 2", "packet 3", "packet 4"]);
        assert!(lines[4].contains("the first 5 of this kind are shown"), "{lines:?}");
        assert_eq!(lines[5], "10000 more: packets refused: bad sensor size (10005 in all)");
        assert_eq!(lines[6], "10000 more: packets refused: bad sensor size (20005 in all)");
        assert_eq!(lines[7], "other");
        assert_eq!(lines[8], "4995 more: packets refused: bad sensor size (25000 in all)");
        assert_eq!(lines.len(), 9);
        assert!(w.flush_lines().is_empty());
    }
}
