//! The ESIM / v2e event model. Per pixel: log intensity L = ln(I + eps), a reference level, ON and OFF
//! contrast thresholds drawn once with mismatch (normal, sigma), an event at every threshold crossing
//! with its time interpolated linearly (in L) between render steps, and a refractory period.
//! Noise, as v2e models it: shot noise (ON and OFF events at random pixels and times, `shot_hz` per
//! pixel) and leak events (the reference drifts down by `leak_hz` thresholds per second, so a static
//! pixel fires ON events at about that rate). Simplification: v2e's intensity-dependent shot-noise
//! rate and photoreceptor low-pass filter are not modelled.

use super::Rng;
use crate::codec::Event;

/// log(I + EPS): keeps dark pixels finite.
pub const EPS: f64 = 1e-3;

/// Sensor noise and threshold settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EventConfig {
    /// Mean ON / OFF contrast thresholds (log intensity).
    pub threshold: f64,
    /// Per-pixel threshold mismatch (standard deviation).
    pub threshold_sigma: f64,
    pub refractory_ns: u64,
    /// Shot noise rate per pixel, Hz (ON + OFF).
    pub shot_hz: f64,
    /// Leak event rate per pixel, Hz.
    pub leak_hz: f64,
}

impl EventConfig {
    /// No noise; v2e's "clean" thresholds (0.2, sigma 0.02).
    pub const CLEAN: Self = Self { threshold: 0.2, threshold_sigma: 0.02, refractory_ns: 100_000, shot_hz: 0.0, leak_hz: 0.0 };
    /// v2e's "noisy" rates: shot noise 5 Hz and leak 0.1 Hz per pixel; thresholds 0.2 with
    /// mismatch 0.03.
    pub const NOISY: Self = Self { threshold: 0.2, threshold_sigma: 0.03, refractory_ns: 100_000, shot_hz: 5.0, leak_hz: 0.1 };
}

/// Log intensity of an intensity in [0, 1]; what the renderer stores for the event model.
pub fn log_intensity(i: f64) -> f32 {
    (i + EPS).ln() as f32
}

/// Per-pixel ESIM state. Frames are given as log intensities ([`log_intensity`]).
pub struct EventModel {
    cfg: EventConfig,
    width: u32,
    /// The leak drift so far, in thresholds: a pixel's reference is `base - on * drift`, so the
    /// leak costs nothing for pixels that are not looked at.
    drift: f32,
    // f32 state: log intensities are small numbers, and half the memory traffic per step.
    base: Vec<f32>,
    /// The drift at which a static pixel's leak fires its next ON event.
    next_leak: Vec<f32>,
    last_log: Vec<f32>,
    on: Vec<f32>,
    off: Vec<f32>,
    last_event: Vec<u64>,
    /// The least `next_leak` of each block of [`BLOCK`] pixels: a block outside the changed
    /// pixels is visited only when its leak is due.
    block_leak: Vec<f32>,
    rng: Rng,
}

/// Pixels per leak block of [`EventModel::step_changed`].
const BLOCK: usize = 64;

impl EventModel {
    pub fn new(first_log: &[f32], width: u32, cfg: EventConfig, mut rng: Rng) -> Self {
        let n = first_log.len();
        let mut th = || (cfg.threshold + cfg.threshold_sigma * rng.normal()).max(0.01) as f32;
        let on: Vec<f32> = (0..n).map(|_| th()).collect();
        let off: Vec<f32> = (0..n).map(|_| th()).collect();
        // With leak, every pixel starts at a random phase of its leak cycle (as v2e does), so leak
        // events are spread in time instead of all firing together.
        let (base, next_leak): (Vec<f32>, Vec<f32>) = if cfg.leak_hz > 0.0 {
            first_log.iter().zip(&on).map(|(&l, &on)| { let u = rng.uniform() as f32; (l - u * on, 1.0 - u) }).unzip()
        } else {
            (first_log.to_vec(), vec![f32::INFINITY; n])
        };
        let block_leak = next_leak.chunks(BLOCK).map(|b| b.iter().copied().fold(f32::INFINITY, f32::min)).collect();
        Self { cfg, width, drift: 0.0, base, next_leak, last_log: first_log.to_vec(), on, off, last_event: vec![u64::MAX; n], block_leak, rng }
    }

    fn emit(&mut self, i: usize, t: u64, p: bool, out: &mut Vec<Event>) {
        let last = self.last_event[i];
        if last == u64::MAX || t >= last.saturating_add(self.cfg.refractory_ns) {
            self.last_event[i] = t;
            out.push(Event { t, x: (i as u32 % self.width) as u16, y: (i as u32 / self.width) as u16, p });
        }
    }

    /// Emits the events between the previous frame (at `t0`) and `frame` (log intensities, at `t1`),
    /// sorted by time.
    pub fn step(&mut self, frame: &[f32], t0: u64, t1: u64, out: &mut Vec<Event>) {
        let width = self.width as usize;
        self.step_changed(frame, t0, t1, Some((0, width, 0, frame.len() / width)), out);
    }

    /// [`Self::step`] for a `frame` that differs from the previous one only inside `changed`
    /// (`x0, x1, y0, y1`, ends exclusive; None: nowhere). Outside it only the blocks whose leak is
    /// due are visited; the events are the same.
    pub fn step_changed(&mut self, frame: &[f32], t0: u64, t1: u64, changed: Option<(usize, usize, usize, usize)>, out: &mut Vec<Event>) {
        let start = out.len();
        let dt_ns = (t1 - t0) as f64;
        let d1 = self.drift + (self.cfg.leak_hz * dt_ns * 1e-9) as f32;
        let width = self.width as usize;
        let mut visit = vec![false; self.block_leak.len()];
        if let Some((x0, x1, y0, y1)) = changed.filter(|b| b.0 < b.1) {
            for y in y0..y1 {
                visit[(y * width + x0) / BLOCK..=(y * width + x1 - 1) / BLOCK].fill(true);
            }
        }
        for b in 0..visit.len() {
            if visit[b] || d1 >= self.block_leak[b] {
                let pixels = b * BLOCK..((b + 1) * BLOCK).min(frame.len());
                for i in pixels.clone() {
                    self.pixel(i, frame[i], d1, t0, dt_ns, out);
                }
                self.block_leak[b] = self.next_leak[pixels].iter().copied().fold(f32::INFINITY, f32::min);
            }
        }
        self.drift = d1;
        if self.cfg.shot_hz > 0.0 {
            let n = self.rng.poisson(self.cfg.shot_hz * dt_ns * 1e-9 * frame.len() as f64);
            for _ in 0..n {
                let i = (self.rng.next_u64() % frame.len() as u64) as usize;
                let t = t0 + (self.rng.uniform() * dt_ns) as u64;
                let p = self.rng.next_u64() & 1 == 1;
                self.emit(i, t, p, out);
            }
        }
        out[start..].sort_unstable_by_key(|e| (e.t, e.y, e.x));
    }

    /// One pixel's threshold crossings from its last level to `l1`, with the leak drift at `d1`.
    fn pixel(&mut self, i: usize, l1: f32, d1: f32, t0: u64, dt_ns: f64, out: &mut Vec<Event>) {
        let l0 = self.last_log[i];
        // Most pixels: unchanged and not due to leak.
        if l1 == l0 && d1 < self.next_leak[i] {
            return;
        }
        self.last_log[i] = l1;
        let (on, off) = (self.on[i], self.off[i]);
        let mut r = self.base[i] - on * d1;
        loop {
            let (level, p) = if l1 >= r + on {
                (r + on, true)
            } else if l1 <= r - off {
                (r - off, false)
            } else {
                break;
            };
            r = level;
            // Linear in log intensity between the two render steps (a leak crossing, with no
            // change of L, happens at the end of the step).
            let frac = if l1 != l0 { f64::from((level - l0) / (l1 - l0)).clamp(0.0, 1.0) } else { 1.0 };
            self.emit(i, t0 + (frac * dt_ns) as u64, p, out);
        }
        self.base[i] = r + on * d1;
        if self.cfg.leak_hz > 0.0 {
            self.next_leak[i] = (self.base[i] - l1) / on + 1.0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn brightening_pixel_fires_expected_events_at_expected_times() {
        // I = 0.1 -> 0.1 e^1, linear in log over 1 ms: with threshold 0.2 (no mismatch) the pixel
        // crosses 5 ON levels, at 0.2, 0.4, ... 1.0 of the way.
        let cfg = EventConfig { threshold_sigma: 0.0, refractory_ns: 0, ..EventConfig::CLEAN };
        let mut m = EventModel::new(&[log_intensity(0.1 - EPS)], 1, cfg, Rng::new(1));
        let mut out = Vec::new();
        // (A hair past e^1, so that f32 rounding cannot leave the fifth level just uncrossed.)
        m.step(&[log_intensity(0.1 * 1.0001f64.exp() - EPS)], 0, 1_000_000, &mut out);
        assert_eq!(out.len(), 5, "{out:?}");
        for (k, e) in out.iter().enumerate() {
            assert!(e.p);
            let want = (k as f64 + 1.0) * 0.2 * 1e6;
            assert!((e.t as f64 - want).abs() < 2e4, "event {k} at {} want {want}", e.t);
        }
        let mut out = Vec::new();
        m.step(&[log_intensity(0.1 - EPS)], 1_000_000, 2_000_000, &mut out);
        assert_eq!(out.len(), 5);
        assert!(out.iter().all(|e| !e.p));
    }

    #[test]
    fn refractory_period_suppresses_fast_repeats() {
        let cfg = EventConfig { threshold_sigma: 0.0, refractory_ns: 500_000, ..EventConfig::CLEAN };
        let mut m = EventModel::new(&[log_intensity(0.1 - EPS)], 1, cfg, Rng::new(1));
        let mut out = Vec::new();
        m.step(&[log_intensity(0.1 * 1f64.exp() - EPS)], 0, 1_000_000, &mut out);
        // Crossings at 0.2, 0.4, ..., 1.0 ms; 0.5 ms refractory keeps 0.2 and 0.8 (and 1.0 is 0.2 after).
        assert_eq!(out.iter().map(|e| (e.t + 50_000) / 100_000).collect::<Vec<_>>(), vec![2, 8]);
    }

    #[test]
    fn static_scene_fires_only_noise_at_the_configured_rate() {
        let (w, h) = (64u32, 64u32);
        let img = vec![log_intensity(0.5); (w * h) as usize];
        let cfg = EventConfig { refractory_ns: 0, ..EventConfig::NOISY };
        let mut m = EventModel::new(&img, w, cfg, Rng::new(4));
        let mut out = Vec::new();
        let steps = 2000u64; // 2 s at 1 kHz
        for k in 0..steps {
            m.step(&img, k * 1_000_000, (k + 1) * 1_000_000, &mut out);
        }
        let px = f64::from(w * h);
        let on = out.iter().filter(|e| e.p).count() as f64;
        let off = out.len() as f64 - on;
        // Shot: 5 Hz x 2 s per pixel, half ON half OFF; leak: 0.1 Hz x 2 s ON per pixel.
        let (want_off, want_on) = (5.0 * px, 5.0 * px + 0.1 * 2.0 * px);
        assert!((off - want_off).abs() / want_off < 0.05, "OFF {off} vs {want_off}");
        assert!((on - want_on).abs() / want_on < 0.05, "ON {on} vs {want_on}");
        let clean = EventConfig { refractory_ns: 0, ..EventConfig::CLEAN };
        let mut m = EventModel::new(&img, w, clean, Rng::new(4));
        let mut out = Vec::new();
        for k in 0..100 {
            m.step(&img, k * 1_000_000, (k + 1) * 1_000_000, &mut out);
        }
        assert!(out.is_empty());
    }
}
