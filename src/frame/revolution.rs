//! The turntable's period, found from the events alone (`scan.revolution_s = "auto"`).
//!
//! The windower cuts the stream into fine windows ([`FINE_NS`]). Each fine window's touched pixels,
//! counted on a coarse grid, describe what the camera saw then; a turntable makes that description
//! repeat once a revolution. [`RevolutionLock`] finds the lag at which the latest stretch of the
//! turn best matches the same stretch earlier (half of it when that matches as well: an object
//! that looks the same after half a turn), refines it to a fraction of a fine window, and locks once two estimates in a row
//! agree. From then on it merges the fine windows into frames of a revolution / `frames` each,
//! numbered so that every scan starts at the same phase of the turn (successive grids are in one
//! object frame). It keeps estimating: a period that has moved (the turntable changed speed) is
//! locked again, and the scan in progress ends there as at a restart.
//!
//! Merging is exact: a frame's window state is what one window of its span would have had (any-bits
//! or-ed, the last event's polarity from the last fine window that touched the pixel).

use super::window::{ANY_OFF, ANY_ON, LAST_OFF, LAST_ON};
use crate::payload::{EventWindow, WindowState};
use std::collections::VecDeque;

/// The fine windows the period is found from and frames are merged from.
pub const FINE_NS: u64 = 1_000_000;
/// The periods searched.
pub const MIN_PERIOD_NS: u64 = 100_000_000;
pub const MAX_PERIOD_NS: u64 = 4_000_000_000;
/// Coarse grid cells per side of a fine window's description.
const GRID: usize = 8;
const CELLS: usize = GRID * GRID;
/// Fine windows per bin of the coarse search.
const BIN: usize = 4;
/// Fine windows between estimates, before and after a lock.
const ESTIMATE_UNLOCKED: u64 = 50;
const ESTIMATE_LOCKED: u64 = 500;
/// Two estimates agree within this share; a locked period moves when estimates leave it by more
/// than [`DRIFT`] twice in a row.
const AGREE: f64 = 0.01;
const DRIFT: f64 = 0.02;
/// Estimates below this confidence are not used.
pub const MIN_CONFIDENCE: f64 = 0.3;
/// A dip this close to the deepest (in shares of the mean mismatch above it) is as good: the
/// shortest such lag is the period (an object that looks the same after half a turn locks on half).
const NEAR_DEEPEST: f64 = 0.2;

/// What the lock did, for the run's report.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RevolutionReport {
    /// The period locked on, ns, and its confidence (0..1: how much better the period's match is
    /// than the average lag's).
    pub period_ns: Option<u64>,
    pub confidence: f64,
    /// Times the period was locked, and the stream time of the first lock.
    pub locks: u64,
    pub first_lock_ns: Option<u64>,
    /// Fine windows that came before the first lock, and so are in no scan.
    pub before_lock: u64,
}

/// One estimate: the period in fine windows, and its confidence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    pub period: f64,
    pub confidence: f64,
}

#[derive(Debug, Clone, Copy)]
struct Lock {
    /// Period in fine windows.
    period: f64,
    /// Fine window index where scan `first_scan` starts.
    origin: u64,
    first_scan: u64,
}

/// The frame being merged from fine windows.
#[derive(Debug, Clone, Default)]
struct Merge {
    frame: Option<u64>,
    start_ns: u64,
    end_ns: u64,
    stamp_ns: u64,
    events: u64,
    width: u32,
    height: u32,
    restart: bool,
    state: Vec<u8>,
    touched: Vec<u32>,
}

/// Fine windows in, frames of one revolution / `frames` out (see the module doc).
#[derive(Debug, Clone)]
pub struct RevolutionLock {
    frames: u64,
    /// Descriptions of the latest fine windows, oldest first, and the index of the first.
    history: VecDeque<[f32; CELLS]>,
    first_index: u64,
    since_estimate: u64,
    candidate: Option<Estimate>,
    /// Estimates in a row that left the locked period.
    drifting: u32,
    lock: Option<Lock>,
    merge: Merge,
    /// The next frame begins a new scan after a re-lock.
    restart_next: bool,
    pub report: RevolutionReport,
}

impl RevolutionLock {
    pub fn new(frames: usize) -> Self {
        Self {
            frames: frames as u64,
            history: VecDeque::new(),
            first_index: 0,
            since_estimate: 0,
            candidate: None,
            drifting: 0,
            lock: None,
            merge: Merge::default(),
            restart_next: false,
            report: RevolutionReport::default(),
        }
    }

    /// The locked period, ns.
    pub fn period_ns(&self) -> Option<u64> {
        self.report.period_ns
    }

    fn describe(w: &EventWindow) -> [f32; CELLS] {
        let mut d = [0f32; CELLS];
        let (width, height) = (w.width.max(1) as usize, w.height.max(1) as usize);
        let mut add = |p: usize| {
            let (x, y) = (p % width, p / width);
            d[(y * GRID / height).min(GRID - 1) * GRID + (x * GRID / width).min(GRID - 1)] += 1.0;
        };
        match &w.state {
            WindowState::Empty => {}
            WindowState::Sparse(e) => e.iter().for_each(|&e| add(WindowState::unpack(e).0 as usize)),
            WindowState::Dense(s) => s.iter().enumerate().filter(|(_, s)| **s != 0).for_each(|(p, _)| add(p)),
        }
        d
    }

    /// Takes one fine window (in order); pushes the frames it completes.
    pub fn push(&mut self, w: EventWindow, out: &mut Vec<EventWindow>) {
        if w.restart || (!self.history.is_empty() && w.index != self.first_index + self.history.len() as u64) {
            // A new stream or a gap: what was seen no longer continues.
            self.flush(out);
            self.history.clear();
            self.lock = None;
            self.candidate = None;
        }
        if self.history.is_empty() {
            self.first_index = w.index;
        }
        self.history.push_back(Self::describe(&w));
        let keep = (2 * MAX_PERIOD_NS / FINE_NS) as usize + BIN;
        while self.history.len() > keep {
            self.history.pop_front();
            self.first_index += 1;
        }
        self.since_estimate += 1;
        let every = if self.lock.is_some() { ESTIMATE_LOCKED } else { ESTIMATE_UNLOCKED };
        if self.since_estimate >= every {
            self.since_estimate = 0;
            self.update_lock(w.index, w.start_ns);
        }
        match self.lock {
            None => self.report.before_lock += 1,
            Some(lock) => self.merge_into(lock, w, out),
        }
    }

    /// Ends the stream: the frame being merged goes out.
    pub fn finish(&mut self, out: &mut Vec<EventWindow>) {
        self.flush(out);
    }

    fn update_lock(&mut self, index: u64, start_ns: u64) {
        let Some(e) = estimate(&self.history) else { return };
        let agrees = |a: f64, b: f64| (a - b).abs() <= AGREE * b;
        match self.lock {
            None => {
                if let Some(c) = self.candidate
                    && agrees(e.period, c.period)
                {
                    let period = (e.period + c.period) / 2.0;
                    self.set_lock(period, e.confidence, index + 1, 0, start_ns);
                }
                self.candidate = Some(e);
            }
            Some(lock) => {
                if (e.period - lock.period).abs() > DRIFT * lock.period {
                    self.drifting += 1;
                } else {
                    self.drifting = 0;
                    self.report.confidence = e.confidence;
                }
                if self.drifting >= 2 {
                    // The next scan starts on the new period, numbered after the one in progress.
                    let next_scan = self.merge.frame.map_or(lock.first_scan, |f| f / self.frames + 1);
                    self.set_lock(e.period, e.confidence, index + 1, next_scan, start_ns);
                    self.restart_next = true;
                }
            }
        }
    }

    fn set_lock(&mut self, period: f64, confidence: f64, origin: u64, first_scan: u64, start_ns: u64) {
        self.lock = Some(Lock { period, origin, first_scan });
        self.drifting = 0;
        self.report.locks += 1;
        self.report.period_ns = Some((period * FINE_NS as f64).round() as u64);
        self.report.confidence = confidence;
        self.report.first_lock_ns.get_or_insert(start_ns);
        tracing::info!("turntable period {:.4} s (confidence {confidence:.2}); scans start {:.3} s into the stream", period * FINE_NS as f64 * 1e-9, start_ns as f64 * 1e-9);
    }

    fn merge_into(&mut self, lock: Lock, w: EventWindow, out: &mut Vec<EventWindow>) {
        if w.index < lock.origin {
            self.report.before_lock += 1;
            return;
        }
        let r = (w.index - lock.origin) as f64;
        let frame = lock.first_scan * self.frames + (r * self.frames as f64 / lock.period).floor() as u64;
        if self.merge.frame != Some(frame) {
            self.flush(out);
            self.merge.frame = Some(frame);
            self.merge.start_ns = w.start_ns;
            self.merge.restart = std::mem::take(&mut self.restart_next) || w.restart;
            (self.merge.width, self.merge.height) = (w.width, w.height);
        }
        let m = &mut self.merge;
        m.end_ns = w.end_ns;
        m.stamp_ns = w.stamp_ns;
        m.events += w.events;
        m.state.resize(w.width as usize * w.height as usize, 0);
        let mut add = |p: usize, s: u8| {
            let old = m.state[p];
            if old == 0 {
                m.touched.push(p as u32);
            }
            let last = if s & (LAST_ON | LAST_OFF) != 0 { s & (LAST_ON | LAST_OFF) } else { old & (LAST_ON | LAST_OFF) };
            m.state[p] = (old | s) & (ANY_ON | ANY_OFF) | last;
        };
        match &w.state {
            WindowState::Empty => {}
            WindowState::Sparse(e) => e.iter().for_each(|&e| {
                let (p, s) = WindowState::unpack(e);
                add(p as usize, s);
            }),
            WindowState::Dense(s) => s.iter().enumerate().filter(|(_, s)| **s != 0).for_each(|(p, &s)| add(p, s)),
        }
    }

    /// The merged frame, if one is open.
    fn flush(&mut self, out: &mut Vec<EventWindow>) {
        let m = &mut self.merge;
        let Some(index) = m.frame.take() else { return };
        let n = m.state.len();
        let state = if m.touched.is_empty() {
            WindowState::Empty
        } else if m.touched.len() * 4 < n {
            let s = &mut m.state;
            WindowState::Sparse(m.touched.iter().map(|&p| WindowState::pack(p, std::mem::take(&mut s[p as usize]))).collect())
        } else {
            WindowState::Dense(std::mem::replace(&mut m.state, vec![0; n]))
        };
        m.touched.clear();
        out.push(EventWindow { index, start_ns: m.start_ns, end_ns: m.end_ns, width: m.width, height: m.height, events: std::mem::take(&mut m.events), state, restart: std::mem::take(&mut m.restart), stamp_ns: m.stamp_ns });
    }
}

impl crate::stage::Stage for RevolutionLock {
    type In = EventWindow;
    type Out = EventWindow;
    fn process(&mut self, w: EventWindow, out: &mut Vec<EventWindow>) {
        self.push(w, out);
    }
    fn finish(&mut self, out: &mut Vec<EventWindow>) {
        RevolutionLock::finish(self, out);
    }
}

/// How much of the latest history a lag compares: an eighth of it (at least 8 bins), so that
/// twice a candidate period (and some) can be searched within 2.5 turns.
fn span(lag: usize) -> usize {
    (lag / 8).max(8)
}

/// The mismatch of the last `span` descriptions with those `lag` earlier: summed absolute
/// difference over summed mass, 0 (the same) .. 1.
fn mismatch(d: &[[f32; CELLS]], lag: usize, span: usize) -> f64 {
    let n = d.len();
    let (mut diff, mut mass) = (0f64, 0f64);
    for t in n - span..n {
        let (a, b) = (&d[t], &d[t - lag]);
        for k in 0..CELLS {
            diff += f64::from((a[k] - b[k]).abs());
            mass += f64::from(a[k] + b[k]);
        }
    }
    if mass > 0.0 { diff / mass } else { 1.0 }
}

/// The period of a history of fine windows' descriptions, once it holds about 2.5 revolutions
/// of the period found (enough to search 2.2 times that lag too): the coarse search over
/// bins of [`BIN`] windows, then a parabola through the fine mismatches around it.
pub fn estimate(history: &VecDeque<[f32; CELLS]>) -> Option<Estimate> {
    let fine: Vec<[f32; CELLS]> = history.iter().copied().collect();
    let bins: Vec<[f32; CELLS]> = fine[fine.len() % BIN..]
        .chunks_exact(BIN)
        .map(|c| {
            let mut s = [0f32; CELLS];
            c.iter().for_each(|d| s.iter_mut().zip(d).for_each(|(s, v)| *s += v));
            s
        })
        .collect();
    // Every lag whose span fits in the history.
    let max_lag = (MAX_PERIOD_NS / FINE_NS) as usize / BIN;
    let (lo, hi) = ((MIN_PERIOD_NS / FINE_NS) as usize / BIN, (0..=max_lag).rev().find(|&l| l + span(l) <= bins.len()).unwrap_or(0));
    if hi < lo + 2 {
        return None;
    }
    // The latest stretch of the turn against the same stretch `lag` earlier, at every lag.
    let m: Vec<f64> = (lo..=hi).map(|lag| mismatch(&bins, lag, span(lag))).collect();
    let dips: Vec<usize> = (1..m.len() - 1).filter(|&i| m[i] <= m[i - 1] && m[i] <= m[i + 1]).collect();
    let deepest = dips.iter().map(|&i| m[i]).fold(f64::INFINITY, f64::min);
    let mean = m.iter().sum::<f64>() / m.len() as f64;
    // Two turns (and three ...) match as well as one: the shortest lag whose dip is as deep.
    let &best = dips.iter().find(|&&i| m[i] <= deepest + NEAR_DEEPEST * (mean - deepest))?;
    // Not yet, while twice the lag (and some) is beyond the history: it may be half the period.
    let twice = (lo + best) * 22 / 10 + 1;
    if twice > hi && twice <= max_lag {
        return None;
    }
    let confidence = if mean > 0.0 { 1.0 - m[best] / mean } else { 0.0 };
    if confidence < MIN_CONFIDENCE {
        return None;
    }
    // Refine on the fine windows around the coarse lag.
    let centre = (lo + best) * BIN;
    let lags: Vec<usize> = (centre.saturating_sub(BIN + 1)..=centre + BIN + 1).filter(|&l| l > 0 && l + BIN * span(l / BIN) <= fine.len()).collect();
    let fm: Vec<f64> = lags.iter().map(|&l| mismatch(&fine, l, BIN * span(l / BIN))).collect();
    let k = (0..fm.len()).min_by(|&a, &b| fm[a].total_cmp(&fm[b]))?;
    let mut period = lags[k] as f64;
    if k > 0 && k + 1 < fm.len() {
        let (a, b, c) = (fm[k - 1], fm[k], fm[k + 1]);
        let denom = a - 2.0 * b + c;
        if denom > 0.0 {
            period += (0.5 * (a - c) / denom).clamp(-0.5, 0.5);
        }
    }
    Some(Estimate { period, confidence })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Fine windows of a dot circling a 64x64 sensor once every `period` windows, a second dot
    /// fixed (so the description is not symmetric), from window `from`.
    fn circling(period: f64, from: u64, n: u64) -> Vec<EventWindow> {
        (from..from + n)
            .map(|i| {
                let a = std::f64::consts::TAU * i as f64 / period;
                let (x, y) = ((32.0 + 24.0 * a.cos()) as u32, (32.0 + 24.0 * a.sin()) as u32);
                let mut e: Vec<u32> = Vec::new();
                for dy in 0..3 {
                    for dx in 0..3 {
                        e.push(WindowState::pack((y + dy) * 64 + x + dx, ANY_ON | LAST_ON));
                    }
                }
                e.push(WindowState::pack(5 * 64 + 5, ANY_OFF | LAST_OFF));
                EventWindow { index: i, start_ns: i * FINE_NS, end_ns: (i + 1) * FINE_NS, width: 64, height: 64, events: 10, state: WindowState::Sparse(e), restart: false, stamp_ns: (i + 1) * FINE_NS }
            })
            .collect()
    }

    #[test]
    fn a_circling_dot_locks_on_its_period_within_three_turns_and_frames_start_on_one_phase() {
        for period in [250.0, 613.7, 1500.0] {
            let mut lock = RevolutionLock::new(100);
            let mut out = Vec::new();
            for w in circling(period, 0, (period * 6.0) as u64) {
                lock.push(w, &mut out);
            }
            let found = lock.period_ns().unwrap() as f64 / FINE_NS as f64;
            assert!((found / period - 1.0).abs() < 0.02, "{period}: found {found}");
            let first = lock.report.first_lock_ns.unwrap() as f64 / FINE_NS as f64;
            assert!(first <= 3.0 * period, "{period}: locked after {:.2} turns", first / period);
            // Frames are numbered from scan 0 on, 100 a turn, and span a hundredth of it each.
            assert_eq!(out[0].index, 0);
            let span = (out[10].start_ns - out[0].start_ns) as f64 / FINE_NS as f64;
            assert!((span / (period / 10.0) - 1.0).abs() < 0.05, "{period}: 10 frames span {span}");
            assert!(out.windows(2).all(|w| w[1].index == w[0].index + 1));
        }
    }

    #[test]
    fn merged_frames_have_the_state_one_window_of_their_span_would_have() {
        let mut lock = RevolutionLock::new(4);
        lock.lock = Some(Lock { period: 8.0, origin: 0, first_scan: 0 });
        let w = |i: u64, e: Vec<u32>| EventWindow { index: i, start_ns: i, end_ns: i + 1, width: 4, height: 1, events: e.len() as u64, state: WindowState::Sparse(e), restart: false, stamp_ns: i + 1 };
        let mut out = Vec::new();
        // Frame 0 = fine windows 0 and 1: pixel 0 ON then OFF, pixel 1 OFF, then ON in window 1.
        lock.merge_into(lock.lock.unwrap(), w(0, vec![WindowState::pack(0, ANY_ON | LAST_ON), WindowState::pack(1, ANY_OFF | LAST_OFF)]), &mut out);
        lock.merge_into(lock.lock.unwrap(), w(1, vec![WindowState::pack(0, ANY_OFF | LAST_OFF), WindowState::pack(2, ANY_ON | LAST_ON)]), &mut out);
        lock.merge_into(lock.lock.unwrap(), w(2, vec![]), &mut out);
        assert_eq!(out.len(), 1);
        assert_eq!((out[0].index, out[0].start_ns, out[0].end_ns, out[0].events), (0, 0, 2, 4));
        assert_eq!(out[0].state.to_dense(4), vec![ANY_ON | ANY_OFF | LAST_OFF, ANY_OFF | LAST_OFF, ANY_ON | LAST_ON, 0]);
    }

    #[test]
    fn a_change_of_speed_locks_again_and_starts_a_new_scan() {
        let mut lock = RevolutionLock::new(100);
        let mut out = Vec::new();
        let (a, b) = (800.0, 500.0);
        let first = circling(a, 0, 4000);
        // The second speed continues where the first left off, at another phase.
        for w in first.into_iter().chain(circling(b, 4000, 4000)) {
            lock.push(w, &mut out);
        }
        assert!(lock.report.locks >= 2, "{:?}", lock.report);
        let found = lock.period_ns().unwrap() as f64 / FINE_NS as f64;
        assert!((found / b - 1.0).abs() < 0.02, "found {found}");
        let restarts: Vec<_> = out.iter().filter(|w| w.restart).collect();
        assert!(!restarts.is_empty() && restarts.iter().all(|w| w.index % 100 == 0), "a re-lock starts a whole scan");
    }
}
