//! Fixed-duration windows over the event stream: the state every event frame mode is read from.
//!
//! Window k covers `[t0 + k*W, t0 + (k+1)*W)`, t0 = the stream's first decoded event. Each pixel keeps
//! four bits: any ON, any OFF, last was ON, last was OFF, so all five modes come from one pass.
//! Windows without events are still emitted (as empty windows): time never skips, up to a gap of
//! [`MAX_GAP_WINDOWS`]; a longer forward jump (a clock reset) is counted and restarts the grid.
//!
//! A window that touched few pixels (most windows of a real sensor) leaves as a sparse list of
//! (pixel, state), so closing and rendering it costs O(events), not O(pixels); a busy window leaves
//! as the dense buffer.

use crate::codec::EventSink;
use crate::payload::{EventWindow, WindowState};

pub(crate) const ANY_ON: u8 = 0b0001;
pub(crate) const ANY_OFF: u8 = 0b0010;
pub(crate) const LAST_ON: u8 = 0b0100;
pub(crate) const LAST_OFF: u8 = 0b1000;
/// Bits written by an event of polarity `p`; the "any" bits survive, the "last" bits are replaced.
/// A shift, not a table: the OFF bits are the ON bits one place up.
#[inline(always)]
fn write(p: bool) -> u8 {
    const _: () = assert!((ANY_OFF | LAST_OFF) >> 1 == ANY_ON | LAST_ON);
    (ANY_OFF | LAST_OFF) >> u8::from(p)
}
const KEEP: u8 = ANY_ON | ANY_OFF;
const BYTES: u64 = 0x0101_0101_0101_0101;

/// 8 mask bits -> 8 bytes of 0x00 / 0xFF, to update 8 pixels with one load and store.
static EXPAND8: [u64; 256] = {
    let mut t = [0u64; 256];
    let mut i = 0;
    while i < 256 {
        let mut b = 0;
        while b < 8 {
            if i & (1 << b) != 0 {
                t[i] |= 0xFF << (8 * b);
            }
            b += 1;
        }
        i += 1;
    }
    t
};

/// Pixels `s` where `m` is 0xFF take an event's bits `f` (broadcast), the rest stay. Branch-free.
/// Returns bit 0 set in each byte that was untouched (zero) before and is written now.
#[inline(always)]
fn merge8(b: &mut [u8; 8], m: u64, f: u64) -> u64 {
    let v = u64::from_le_bytes(*b);
    *b = ((v & ((u64::from(KEEP) * BYTES) | !m)) | (f & m)).to_le_bytes();
    // State bits live in bits 0..3 of each byte: fold them onto bit 0 of the same byte.
    let nonzero = (v | v >> 1 | v >> 2 | v >> 3) & BYTES;
    m & BYTES & !nonzero
}

/// [`merge8`] for 4 pixels.
#[inline(always)]
fn merge4(b: &mut [u8; 4], m: u32, f: u32) -> u32 {
    let v = u32::from_le_bytes(*b);
    *b = ((v & ((u32::from(KEEP) * 0x0101_0101) | !m)) | (f & m)).to_le_bytes();
    let nonzero = (v | v >> 1 | v >> 2 | v >> 3) & 0x0101_0101;
    m & 0x0101_0101 & !nonzero
}

/// Silence up to this many windows (60 s of 5 ms windows) is filled with empty windows; a longer
/// forward jump restarts the window grid at the new time (counted as a time jump).
pub const MAX_GAP_WINDOWS: u64 = 12_000;

/// Sensor times from 2^62 ns (146 years) on come from a corrupt time base, not a clock (the
/// decoders' arithmetic wraps, as sensor clocks do): their events are dropped and counted, which
/// also keeps the window grid's arithmetic far from `u64::MAX`.
pub const MAX_TIME_NS: u64 = 1 << 62;

/// A window leaves sparse while it touched fewer than 1/SPARSE_DIVISOR of the pixels.
const SPARSE_DIVISOR: usize = 16;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Gate {
    /// No event seen yet: the next one fixes t0.
    BeforeFirst,
    Open,
    /// Time is before the current window: events are counted as late and dropped.
    Late,
    /// Time is at or past [`MAX_TIME_NS`]: events are counted as bad and dropped. `before_first`:
    /// no usable time came yet.
    BadTime { before_first: bool },
}

/// Accumulates decoded events into [`EventWindow`]s; sits directly behind a decoder.
#[derive(Debug)]
pub struct WindowAccumulator {
    width: u32,
    height: u32,
    window_ns: u64,
    gate: Gate,
    now: u64,
    index: u64,
    start: u64,
    events: u64,
    state: Vec<u8>,
    /// Pixels first touched in the open window (`touched[..ntouched]`), while fewer than `cap`;
    /// one spare slot takes the branch-free writes of untracked events.
    touched: Vec<u32>,
    ntouched: usize,
    cap: usize,
    tracking: bool,
    /// Closed windows, oldest first; drain after each packet.
    pub out: Vec<EventWindow>,
    /// Events dropped because their time was before the open window (time went back).
    pub late_events: u64,
    /// Forward jumps of more than [`MAX_GAP_WINDOWS`] windows, after which the grid restarted.
    pub time_jumps: u64,
    /// Events dropped because their time was at or past [`MAX_TIME_NS`].
    pub bad_time_events: u64,
    /// The next window closed begins a restarted stream.
    restarted: bool,
}

impl WindowAccumulator {
    pub fn new(width: u32, height: u32, window_ns: u64) -> Self {
        assert!(window_ns > 0, "window length must be > 0 (config validation guarantees this)");
        assert!(u64::from(width) * u64::from(height) <= crate::frame::windower::MAX_SENSOR_PIXELS, "{width}x{height}: over the sensor size the windower admits");
        Self {
            width,
            height,
            window_ns,
            gate: Gate::BeforeFirst,
            now: 0,
            index: 0,
            start: 0,
            events: 0,
            state: vec![0; width as usize * height as usize],
            touched: vec![0; (width as usize * height as usize / SPARSE_DIVISOR).max(1) + 1],
            ntouched: 0,
            cap: (width as usize * height as usize / SPARSE_DIVISOR).max(1),
            tracking: true,
            out: Vec::new(),
            late_events: 0,
            time_jumps: 0,
            bad_time_events: 0,
            restarted: false,
        }
    }

    pub fn width(&self) -> u32 {
        self.width
    }

    /// The latest usable event time seen, once there has been one.
    pub fn last_time(&self) -> Option<u64> {
        self.started().then_some(self.now)
    }

    /// Whether the stream has had its first event (and so its window grid).
    fn started(&self) -> bool {
        !matches!(self.gate, Gate::BeforeFirst | Gate::BadTime { before_first: true })
    }
    pub fn height(&self) -> u32 {
        self.height
    }

    fn close(&mut self) {
        let state = if self.events == 0 {
            WindowState::Empty
        } else if self.tracking {
            // A local slice: through `self.state` every entry stored would reload its pointer and length.
            let state = &mut self.state[..];
            WindowState::Sparse(self.touched[..self.ntouched].iter().map(|&p| WindowState::pack(p, std::mem::take(&mut state[p as usize]))).collect())
        } else {
            WindowState::Dense(std::mem::replace(&mut self.state, vec![0; self.width as usize * self.height as usize]))
        };
        self.tracking = true;
        self.ntouched = 0;
        self.out.push(EventWindow {
            index: self.index,
            start_ns: self.start,
            end_ns: self.start + self.window_ns,
            width: self.width,
            height: self.height,
            events: self.events,
            state,
            restart: std::mem::take(&mut self.restarted),
            stamp_ns: self.start + self.window_ns,
        });
        self.index += 1;
        self.start += self.window_ns;
        self.events = 0;
    }

    /// Closes the open window (end of stream). Emits nothing if no event was ever seen.
    pub fn finish(&mut self) {
        if self.started() {
            self.close();
            self.gate = Gate::BeforeFirst;
        }
    }

    /// A new stream from a sensor of another size or encoding: this stream ends (as at
    /// [`Self::restart`]) and an accumulator for the new size continues its window numbering.
    pub fn resized(&mut self, width: u32, height: u32, align: u64) -> Self {
        self.restart(align);
        let mut next = Self::new(width, height, self.window_ns);
        next.index = self.index;
        next.restarted = true;
        next.out = std::mem::take(&mut self.out);
        next.late_events = self.late_events;
        next.time_jumps = self.time_jumps;
        next.bad_time_events = self.bad_time_events;
        next
    }

    /// A new stream from the same sensor (its publisher restarted): the open window closes, the
    /// next event fixes t0 again, and window numbering goes on from the next multiple of `align`,
    /// so frames of the old and the new stream never share a scan.
    pub fn restart(&mut self, align: u64) {
        self.finish();
        self.index = self.index.div_ceil(align.max(1)) * align.max(1);
        self.restarted = true;
    }

    /// Window boundaries, time going back, and the time before the first event.
    #[cold]
    #[inline(never)]
    fn time_slow(&mut self, t_ns: u64) {
        if t_ns >= MAX_TIME_NS {
            self.gate = Gate::BadTime { before_first: !self.started() };
            return;
        }
        self.now = t_ns;
        match self.gate {
            Gate::BeforeFirst | Gate::BadTime { before_first: true } => self.gate = Gate::BeforeFirst,
            _ if t_ns < self.start => self.gate = Gate::Late,
            _ => {
                self.gate = Gate::Open;
                if (t_ns - self.start) / self.window_ns > MAX_GAP_WINDOWS {
                    // A jump this far forward is a clock reset, not silence: close the open window
                    // and continue the window grid from here rather than emit millions of empty ones.
                    self.close();
                    self.time_jumps += 1;
                    self.start = t_ns;
                    return;
                }
                while t_ns >= self.start.saturating_add(self.window_ns) {
                    self.close();
                }
            }
        }
    }

    #[cold]
    fn stop_tracking(&mut self) {
        self.tracking = false;
    }

    #[inline(always)]
    fn track(&mut self, i: usize) {
        self.touched[self.ntouched] = i as u32;
        self.ntouched += 1;
        if self.ntouched >= self.cap {
            self.stop_tracking();
        }
    }

    /// Tracks the pixels `base + k` for each byte k with bit 0 set in `bits`.
    #[inline]
    fn track_bytes(&mut self, base: usize, mut bits: u64) {
        while bits != 0 && self.tracking {
            self.track(base + (bits.trailing_zeros() / 8) as usize);
            bits &= bits - 1;
        }
    }

    #[cold]
    fn first_or_late(&mut self, x: u16, y: u16, p: bool) {
        match self.gate {
            Gate::BeforeFirst => {
                self.gate = Gate::Open;
                self.start = self.now;
                self.event(x, y, p);
            }
            Gate::BadTime { .. } => self.bad_time_events += 1,
            _ => self.late_events += 1,
        }
    }
}

impl EventSink for WindowAccumulator {
    #[inline]
    fn time(&mut self, t_ns: u64) {
        if self.gate == Gate::Open && t_ns >= self.start && t_ns < self.start.saturating_add(self.window_ns) {
            self.now = t_ns;
            return;
        }
        self.time_slow(t_ns);
    }

    #[inline]
    fn event(&mut self, x: u16, y: u16, p: bool) {
        if self.gate != Gate::Open {
            return self.first_or_late(x, y, p);
        }
        let i = y as usize * self.width as usize + x as usize;
        if let Some(s) = self.state.get_mut(i) {
            let old = *s;
            *s = (old & KEEP) | write(p);
            self.events += 1;
            // Branch-free: always write the slot, advance only for a first touch while tracking.
            self.touched[self.ntouched] = i as u32;
            self.ntouched += usize::from(old == 0) & usize::from(self.tracking);
            if self.tracking & (self.ntouched >= self.cap) {
                self.stop_tracking();
            }
        }
    }

    #[inline]
    fn run(&mut self, events: impl Iterator<Item = (u64, u16, u16, bool)>, last_ns: u64) {
        let in_window = self.gate == Gate::Open && last_ns >= self.start && last_ns < self.start.saturating_add(self.window_ns);
        if !in_window {
            for (t, x, y, p) in events {
                self.time(t);
                self.event(x, y, p);
            }
            return self.time(last_ns);
        }
        // Every event falls in the open window (its time is between the last announced one and
        // `last_ns`): no time checks, and the counters in locals, since each state byte written
        // could alias them for the compiler.
        // Tracking stops exactly when `cap` pixels are tracked, so a count held at `cap` says it all.
        debug_assert_eq!(self.tracking, self.ntouched < self.cap);
        let (width, cap, state, touched) = (self.width as usize, self.cap, &mut self.state[..], &mut self.touched[..]);
        let (mut ntouched, mut n) = (self.ntouched, 0);
        for (_, x, y, p) in events {
            let i = y as usize * width + x as usize;
            let Some(s) = state.get_mut(i) else { continue };
            let old = *s;
            *s = (old & KEEP) | write(p);
            n += 1;
            touched[ntouched] = i as u32;
            ntouched = (ntouched + usize::from(old == 0)).min(cap);
        }
        (self.ntouched, self.tracking) = (ntouched, ntouched < cap);
        self.events += n;
        self.now = last_ns;
    }

    #[inline(always)]
    fn vector(&mut self, x0: u16, y: u16, p: bool, mask: u32, n: u32) {
        let i = y as usize * self.width as usize + x0 as usize;
        if self.gate != Gate::Open || mask > 0xFFFF || i + 16 > self.state.len() {
            // Rare: first event, late events, a wide mask, or the last 16 pixels of the sensor.
            let mut m = mask;
            while m != 0 {
                self.event(x0 + m.trailing_zeros() as u16, y, p);
                m &= m - 1;
            }
            return;
        }
        let f = u64::from(write(p)) * BYTES;
        let (lo_m, hi_m) = (EXPAND8[(mask & 0xFF) as usize], EXPAND8[(mask >> 8) as usize]);
        self.events += u64::from(n);
        // Touch exactly 12 bytes for an EVT3 vector (8 + 4): the next vector starts 12 pixels on,
        // and a load that straddles an earlier, wider store would stall on store forwarding.
        let (a, rest) = self.state[i..i + 16].split_at_mut(8);
        let a: &mut [u8; 8] = a.try_into().expect("8 bytes");
        let (lo, hi) = if mask <= 0xFFF {
            let b: &mut [u8; 4] = (&mut rest[..4]).try_into().expect("4 bytes");
            (merge8(a, lo_m, f), u64::from(merge4(b, hi_m as u32, f as u32)))
        } else {
            let b: &mut [u8; 8] = rest.try_into().expect("8 bytes");
            (merge8(a, lo_m, f), merge8(b, hi_m, f))
        };
        if self.tracking && (lo | hi) != 0 {
            self.track_bytes(i, lo);
            self.track_bytes(i + 8, hi);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_start_at_first_event_and_never_skip() {
        let mut w = WindowAccumulator::new(4, 2, 5_000_000);
        w.time(1_000); // time word before any event: not t0
        w.time(2_000_000);
        w.event(1, 0, true);
        w.time(6_999_999);
        w.event(2, 0, false);
        w.time(7_000_000); // exactly the end of window 0
        w.event(3, 1, true);
        w.time(2_000_000 + 25_000_000); // skips windows 2..4
        w.event(0, 0, true);
        w.finish();
        let idx: Vec<_> = w.out.iter().map(|o| (o.index, o.start_ns, o.events)).collect();
        assert_eq!(idx, vec![(0, 2_000_000, 2), (1, 7_000_000, 1), (2, 12_000_000, 0), (3, 17_000_000, 0), (4, 22_000_000, 0), (5, 27_000_000, 1)]);
        assert_eq!(w.out[2].state, WindowState::Empty);
        let s0 = w.out[0].state.to_dense(8);
        assert_eq!(s0[1], ANY_ON | LAST_ON);
        assert_eq!(s0[2], ANY_OFF | LAST_OFF);
    }

    #[test]
    fn last_polarity_replaces_but_any_accumulates() {
        let mut w = WindowAccumulator::new(3, 1, 1000);
        w.time(0);
        w.event(0, 0, true);
        w.event(0, 0, false);
        w.vector(0, 0, true, 0b110, 2);
        w.vector(0, 0, false, 0b100, 1);
        w.finish();
        let s = w.out[0].state.to_dense(3);
        assert_eq!(s[0], ANY_ON | ANY_OFF | LAST_OFF);
        assert_eq!(s[1], ANY_ON | LAST_ON);
        assert_eq!(s[2], ANY_ON | ANY_OFF | LAST_OFF);
        assert_eq!(w.out[0].events, 5);
    }

    #[test]
    fn vector_fast_path_equals_event_by_event() {
        let (w, h) = (40u32, 3u32);
        let mut fast = WindowAccumulator::new(w, h, 1000);
        let mut slow = WindowAccumulator::new(w, h, 1000);
        let mut seed = 7u64;
        for t in 0..200u64 {
            fast.time(t);
            slow.time(t);
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            let (y, x0, p) = ((seed >> 20) as u16 % 3, (seed >> 30) as u16 % 36, seed >> 40 & 1 == 1);
            let mask = ((seed >> 44) as u32 & 0xFFF) & ((1 << (w - u32::from(x0)).min(12)) - 1);
            fast.vector(x0, y, p, mask, mask.count_ones());
            for i in 0..12 {
                if mask >> i & 1 == 1 {
                    slow.event(x0 + i, y, p);
                }
            }
        }
        fast.finish();
        slow.finish();
        let dense = |o: &Vec<EventWindow>| o.iter().map(|w| (w.index, w.events, w.state.to_dense(120))).collect::<Vec<_>>();
        assert_eq!(dense(&fast.out), dense(&slow.out));
        assert!(fast.out.iter().map(|o| o.events).sum::<u64>() > 500);
    }

    #[test]
    fn few_touched_pixels_leave_sparse_many_leave_dense_and_the_buffer_is_reset() {
        let mut w = WindowAccumulator::new(64, 64, 1000);
        w.time(0);
        w.vector(10, 3, true, 0b1011, 3);
        w.event(5, 5, false);
        w.event(11, 3, false); // touched already
        w.time(1000);
        for y in 0..64 {
            w.vector(0, y, true, 0xFFF, 12);
        }
        w.time(2000);
        w.event(0, 0, true);
        w.finish();
        let WindowState::Sparse(entries) = &w.out[0].state else { panic!("{:?}", w.out[0].state) };
        let (pixels, states): (Vec<u32>, Vec<u8>) = entries.iter().map(|&e| WindowState::unpack(e)).unzip();
        assert_eq!(pixels, vec![3 * 64 + 10, 3 * 64 + 11, 3 * 64 + 13, 5 * 64 + 5]); // first-touch order
        assert_eq!(states, vec![ANY_ON | LAST_ON, ANY_ON | ANY_OFF | LAST_OFF, ANY_ON | LAST_ON, ANY_OFF | LAST_OFF]);
        // 768 of 4096 pixels > 1/16: dense.
        assert!(matches!(w.out[1].state, WindowState::Dense(_)));
        assert_eq!(w.out[1].state.to_dense(4096).iter().filter(|&&s| s != 0).count(), 768);
        // The sparse close reset exactly its pixels: window 2 sees only its own event.
        assert_eq!(w.out[2].state, WindowState::Sparse(vec![WindowState::pack(0, ANY_ON | LAST_ON)]));
    }

    #[test]
    fn a_huge_forward_jump_restarts_the_grid_instead_of_emitting_empty_windows() {
        let mut w = WindowAccumulator::new(4, 4, 1000);
        w.time(0);
        w.event(0, 0, true);
        w.time(1 << 61);
        w.event(1, 1, true);
        w.time((1 << 61) + 2500);
        w.finish();
        assert_eq!(w.time_jumps, 1);
        assert_eq!(w.out.iter().map(|o| (o.index, o.events)).collect::<Vec<_>>(), vec![(0, 1), (1, 1), (2, 0), (3, 0)]);
        assert_eq!(w.out[1].start_ns, 1 << 61);
    }

    /// Found by the `codec` fuzz target: a mono packet's time base near 2^64 overflowed the
    /// window's end time (a panic with overflow checks, a wrapped window without).
    #[test]
    fn times_past_the_limit_are_dropped_and_counted_before_and_after_the_first_event() {
        let mut w = WindowAccumulator::new(4, 4, 1000);
        w.time(u64::MAX - 10);
        w.event(0, 0, true);
        assert_eq!((w.bad_time_events, w.last_time()), (1, None), "no stream starts at a bad time");
        w.time(5000);
        w.event(1, 1, true);
        w.time(MAX_TIME_NS);
        w.event(2, 2, false);
        w.vector(0, 3, true, 0b11, 2);
        w.time(5500);
        w.event(3, 3, true);
        w.finish();
        assert_eq!(w.bad_time_events, 4);
        assert_eq!(w.out.iter().map(|o| (o.start_ns, o.end_ns, o.events)).collect::<Vec<_>>(), vec![(5000, 6000, 2)]);
        assert_eq!(w.last_time(), None, "finished");
    }

    #[test]
    fn a_restart_closes_the_window_and_numbers_on_from_the_next_scan() {
        let mut w = WindowAccumulator::new(4, 4, 1000);
        w.time(10_000);
        w.event(1, 1, true);
        w.time(12_500); // windows 0, 1 closed; window 2 open
        w.event(2, 2, true);
        w.restart(4);
        assert_eq!(w.out.iter().map(|x| x.index).collect::<Vec<_>>(), [0, 1, 2]);
        w.out.clear();
        w.time(3_000); // the new stream's clock starts low: not late
        w.event(0, 0, false);
        w.time(4_100);
        w.finish();
        assert_eq!(w.late_events, 0);
        assert_eq!(w.out.iter().map(|x| (x.index, x.start_ns, x.events, x.restart)).collect::<Vec<_>>(), [(4, 3_000, 1, true), (5, 4_000, 0, false)]);
    }

    #[test]
    fn time_going_back_drops_and_counts() {
        let mut w = WindowAccumulator::new(2, 1, 1000);
        w.time(5000);
        w.event(0, 0, true);
        w.time(6500);
        w.time(5200); // back into the closed window 0
        w.event(1, 0, true);
        w.vector(0, 0, true, 0b11, 2);
        w.time(6600);
        w.event(1, 0, false);
        w.finish();
        assert_eq!(w.late_events, 3);
        assert_eq!(w.out.iter().map(|o| o.events).collect::<Vec<_>>(), vec![1, 1]);
    }
}
