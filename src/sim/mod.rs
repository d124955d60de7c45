//! The event-camera simulator: a turntable scan of an object rendered with a pinhole camera, turned
//! into events with the ESIM / v2e model (log intensity, per-pixel contrast thresholds with mismatch,
//! linear interpolation of crossing times between render steps, refractory period).
//!
//! This is the core the dataset generator builds on: objects are unions of boxes (procedural
//! shapes), the ground truth is a 32^3 occupancy grid in VoxelGrid order.

pub mod render;

use crate::codec::Event;
use render::{Camera, Mesh, Renderer};

/// Simulation settings.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    pub width: u32,
    pub height: u32,
    /// Scan duration: one full revolution, seconds (the paper: 0.5).
    pub revolution_s: f64,
    /// Revolutions to record.
    pub revolutions: u32,
    /// Render rate, Hz (fine enough that a pixel crosses only a few thresholds per step).
    pub render_hz: f64,
    /// Mean ON / OFF contrast thresholds (log intensity).
    pub threshold: f64,
    /// Per-pixel threshold mismatch (standard deviation).
    pub threshold_sigma: f64,
    pub refractory_ns: u64,
    /// Camera elevation, degrees, and distance from the object centre (object fits the unit cube).
    pub elevation_deg: f64,
    pub distance: f64,
    pub fov_deg: f64,
    pub seed: u64,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            width: 256,
            height: 256,
            revolution_s: 0.5,
            revolutions: 2,
            render_hz: 4000.0,
            threshold: 0.2,
            threshold_sigma: 0.03,
            refractory_ns: 100_000,
            elevation_deg: 25.0,
            distance: 2.4,
            fov_deg: 40.0,
            seed: 1,
        }
    }
}

/// A small deterministic generator (SplitMix64): same seed, same scan, on every machine.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }
    /// Standard normal (Box-Muller).
    pub fn normal(&mut self) -> f64 {
        let (u, v) = (self.uniform().max(1e-12), self.uniform());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

/// Per-pixel ESIM state: reference log intensity, thresholds, last event time.
pub struct EventModel {
    reference: Vec<f64>,
    last_log: Vec<f64>,
    on: Vec<f64>,
    off: Vec<f64>,
    last_event: Vec<u64>,
    refractory_ns: u64,
    width: u32,
}

/// log(I + EPS): keeps dark pixels finite.
const EPS: f64 = 1e-3;

impl EventModel {
    pub fn new(first: &[f32], width: u32, cfg: &SimConfig, rng: &mut Rng) -> Self {
        let l: Vec<f64> = first.iter().map(|&i| (f64::from(i) + EPS).ln()).collect();
        let n = l.len();
        let mut th = || (cfg.threshold + cfg.threshold_sigma * rng.normal()).max(0.01);
        let on = (0..n).map(|_| th()).collect();
        let off = (0..n).map(|_| th()).collect();
        Self { reference: l.clone(), last_log: l, on, off, last_event: vec![0; n], refractory_ns: cfg.refractory_ns, width }
    }

    /// Emits the events between the previous frame (at `t0`) and `frame` (at `t1`), sorted by time.
    pub fn step(&mut self, frame: &[f32], t0: u64, t1: u64, out: &mut Vec<Event>) {
        let start = out.len();
        let dt = (t1 - t0) as f64;
        for (i, &v) in frame.iter().enumerate() {
            let l1 = (f64::from(v) + EPS).ln();
            let l0 = self.last_log[i];
            self.last_log[i] = l1;
            if l1 == l0 {
                continue;
            }
            let (x, y) = ((i as u32 % self.width) as u16, (i as u32 / self.width) as u16);
            loop {
                let r = self.reference[i];
                let (level, p) = if l1 >= r + self.on[i] {
                    (r + self.on[i], true)
                } else if l1 <= r - self.off[i] {
                    (r - self.off[i], false)
                } else {
                    break;
                };
                self.reference[i] = level;
                // Linear in log intensity between the two render steps.
                let frac = ((level - l0) / (l1 - l0)).clamp(0.0, 1.0);
                let t = t0 + (frac * dt) as u64;
                if t >= self.last_event[i] + self.refractory_ns || self.last_event[i] == 0 {
                    self.last_event[i] = t.max(1);
                    out.push(Event { t, x, y, p });
                }
            }
        }
        out[start..].sort_unstable_by_key(|e| (e.t, e.y, e.x));
    }
}

/// Simulates a turntable scan of `mesh`, calling `emit` with each render step's events in time order.
pub fn simulate(mesh: &Mesh, cfg: &SimConfig, mut emit: impl FnMut(&[Event])) {
    let mut rng = Rng::new(cfg.seed);
    let renderer = Renderer::new(cfg.width, cfg.height, cfg.fov_deg);
    let camera_at = |t_s: f64| Camera::orbit(std::f64::consts::TAU * t_s / cfg.revolution_s, cfg.elevation_deg.to_radians(), cfg.distance);
    let steps = (cfg.revolution_s * f64::from(cfg.revolutions) * cfg.render_hz).round() as u64;
    let step_ns = (1e9 / cfg.render_hz) as u64;
    let mut image = renderer.render(mesh, &camera_at(0.0));
    let mut model = EventModel::new(&image, cfg.width, cfg, &mut rng);
    let mut events = Vec::new();
    for k in 1..=steps {
        let t1 = k * step_ns;
        renderer.render_into(mesh, &camera_at(t1 as f64 * 1e-9), &mut image);
        events.clear();
        model.step(&image, t1 - step_ns, t1, &mut events);
        emit(&events);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn brightening_pixel_fires_expected_events_at_expected_times() {
        // One pixel going from I = 0.1 to 0.1 * e^1 linearly in log over 1 ms: with threshold 0.2
        // (no mismatch) it crosses 5 ON levels at 0.2, 0.4, ... 1.0 of the way.
        let cfg = SimConfig { threshold_sigma: 0.0, refractory_ns: 0, ..Default::default() };
        let mut m = EventModel::new(&[0.1 - EPS as f32], 1, &cfg, &mut Rng::new(1));
        let mut out = Vec::new();
        let i1 = (0.1f64 * 1f64.exp() - EPS) as f32;
        m.step(&[i1], 0, 1_000_000, &mut out);
        assert_eq!(out.len(), 5, "{out:?}");
        for (k, e) in out.iter().enumerate() {
            assert!(e.p);
            let want = (k as f64 + 1.0) * 0.2 * 1e6;
            assert!((e.t as f64 - want).abs() < 2e4, "event {k} at {} want {want}", e.t);
        }
        let mut out = Vec::new();
        m.step(&[0.1 - EPS as f32], 1_000_000, 2_000_000, &mut out);
        assert_eq!(out.iter().filter(|e| !e.p).count(), 5);
    }

    #[test]
    fn static_scene_fires_nothing_and_rotation_fires_edges() {
        let mesh = Mesh::chair(&mut Rng::new(3));
        let cfg = SimConfig { width: 64, height: 64, revolutions: 1, render_hz: 1000.0, ..Default::default() };
        let mut n = 0usize;
        simulate(&mesh, &cfg, |e| n += e.len());
        assert!(n > 1000, "{n} events");
        let r = Renderer::new(64, 64, 40.0);
        let img = r.render(&mesh, &Camera::orbit(0.0, 0.4, 2.4));
        let mut m = EventModel::new(&img, 64, &cfg, &mut Rng::new(1));
        let mut out = Vec::new();
        m.step(&img, 0, 1_000_000, &mut out);
        assert!(out.is_empty());
    }

    #[test]
    fn same_seed_same_events() {
        let run = || {
            let mesh = Mesh::chair(&mut Rng::new(9));
            let cfg = SimConfig { width: 48, height: 48, revolutions: 1, render_hz: 500.0, ..Default::default() };
            let mut all = Vec::new();
            simulate(&mesh, &cfg, |e| all.extend_from_slice(e));
            all
        };
        assert_eq!(run(), run());
    }
}
