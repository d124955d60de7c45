//! The event-camera simulator: turntable scans of objects rendered with a pinhole camera and turned
//! into events with the ESIM / v2e model.
//!
//! - [`shapes`]: procedural objects of the 13 SynthEVox3D categories;
//! - [`mesh`]: primitives, normalisation, voxelisation (the ground truth), real mesh files;
//! - [`render`]: rasteriser and camera;
//! - [`events`]: the per-pixel event model with noise.
//!
//! A scan: the camera orbits the object once in `revolution_s` (0.5 s) from a fixed start azimuth
//! and elevation, each jittered per sample by up to `jitter_deg`, so time in the scan stays tied to
//! the viewing angle (the network gets no trajectory).

pub mod events;
pub mod mesh;
pub mod render;
pub mod shapes;

use crate::codec::Event;
pub use events::{EventConfig, EventModel};
use mesh::Mesh;
use render::{Camera, Renderer};
pub use shapes::Category;

/// Simulation settings.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    pub width: u32,
    pub height: u32,
    /// One full revolution, seconds (the paper: 0.5).
    pub revolution_s: f64,
    /// Revolutions to record.
    pub revolutions: u32,
    /// Render rate, Hz (>= 2 kHz: a pixel crosses only a few thresholds between steps).
    pub render_hz: f64,
    pub events: EventConfig,
    /// Start azimuth and elevation, degrees, and the per-sample jitter of both.
    pub azimuth_deg: f64,
    pub elevation_deg: f64,
    pub jitter_deg: f64,
    /// Camera distance from the object centre (the object fits the unit cube) and field of view.
    pub distance: f64,
    pub fov_deg: f64,
    /// Surface checker texture contrast (0 = plain) and a moving textured background.
    pub texture: f64,
    pub textured_background: bool,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            width: 512,
            height: 512,
            revolution_s: 0.5,
            revolutions: 1,
            render_hz: 2000.0,
            events: EventConfig::NOISY,
            azimuth_deg: 0.0,
            elevation_deg: 25.0,
            jitter_deg: 3.0,
            distance: 2.2,
            fov_deg: 40.0,
            texture: 0.0,
            textured_background: false,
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
    /// A generator for sub-stream `k` of `seed` (independent of how many numbers others drew).
    pub fn derive(seed: u64, k: u64) -> Self {
        let mut r = Self(seed ^ k.wrapping_mul(0xD1B5_4A32_D192_ED03));
        r.next_u64();
        r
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
        let (u, v) = (self.uniform().max(1e-300), self.uniform());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
    /// Poisson with mean `mean` (Knuth below 30, normal approximation above).
    pub fn poisson(&mut self, mean: f64) -> u64 {
        if mean <= 0.0 {
            return 0;
        }
        if mean > 30.0 {
            return (mean + mean.sqrt() * self.normal()).round().max(0.0) as u64;
        }
        let (limit, mut k, mut p) = ((-mean).exp(), 0u64, 1.0);
        loop {
            p *= self.uniform();
            if p <= limit {
                return k;
            }
            k += 1;
        }
    }
}

/// The camera pose actually used for one sample (stored as metadata with the recording).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Orbit {
    pub azimuth_deg: f64,
    pub elevation_deg: f64,
}

impl SimConfig {
    /// The jittered start pose for a sample drawn from `rng`.
    pub fn orbit(&self, rng: &mut Rng) -> Orbit {
        Orbit {
            azimuth_deg: self.azimuth_deg + self.jitter_deg * (2.0 * rng.uniform() - 1.0),
            elevation_deg: self.elevation_deg + self.jitter_deg * (2.0 * rng.uniform() - 1.0),
        }
    }

    pub fn steps(&self) -> u64 {
        (self.revolution_s * f64::from(self.revolutions) * self.render_hz).round() as u64
    }
}

/// Simulates a turntable scan of `mesh`, calling `emit` with each render step's events (time-sorted,
/// times continuing across steps). Returns the pose used.
pub fn simulate(mesh: &Mesh, cfg: &SimConfig, rng: &mut Rng, mut emit: impl FnMut(&[Event])) -> Orbit {
    let orbit = cfg.orbit(rng);
    let mut renderer = Renderer::new(cfg.width, cfg.height, cfg.fov_deg);
    renderer.texture = cfg.texture;
    renderer.textured_background = cfg.textured_background;
    let camera_at = |t_s: f64| {
        let az = orbit.azimuth_deg.to_radians() + std::f64::consts::TAU * t_s / cfg.revolution_s;
        Camera::orbit(az, orbit.elevation_deg.to_radians(), cfg.distance)
    };
    let step_ns = (1e9 / cfg.render_hz) as u64;
    let mut image = vec![0.0f32; (cfg.width * cfg.height) as usize];
    renderer.render_into(mesh, &camera_at(0.0), &mut image, events::log_intensity);
    let mut model = EventModel::new(&image, cfg.width, cfg.events, Rng::new(rng.next_u64()));
    let mut events = Vec::new();
    for k in 1..=cfg.steps() {
        let t1 = k * step_ns;
        renderer.render_into(mesh, &camera_at(t1 as f64 * 1e-9), &mut image, events::log_intensity);
        events.clear();
        model.step(&image, t1 - step_ns, t1, &mut events);
        emit(&events);
    }
    orbit
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> SimConfig {
        SimConfig { width: 64, height: 64, render_hz: 1000.0, ..Default::default() }
    }

    #[test]
    fn rotation_fires_events_on_the_object_and_same_seed_same_events() {
        let run = |seed| {
            let mesh = Category::Chair.generate(&mut Rng::new(3));
            let mut all = Vec::new();
            simulate(&mesh, &SimConfig { events: EventConfig::CLEAN, ..small() }, &mut Rng::new(seed), |e| all.extend_from_slice(e));
            all
        };
        let a = run(9);
        assert!(a.len() > 1000, "{} events", a.len());
        assert!(a.windows(2).all(|w| w[0].t <= w[1].t));
        assert_eq!(a, run(9));
        assert_ne!(a, run(10));
    }

    #[test]
    fn poisson_mean() {
        let mut r = Rng::new(5);
        for mean in [0.5, 7.0, 400.0] {
            let n = 4000;
            let avg = (0..n).map(|_| r.poisson(mean) as f64).sum::<f64>() / n as f64;
            assert!((avg - mean).abs() / mean < 0.05, "{mean}: {avg}");
        }
    }
}
