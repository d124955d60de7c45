//! The event-camera simulator: turntable scans of objects rendered with a pinhole camera and turned
//! into events with the ESIM / v2e model.
//!
//! - [`shapes`]: procedural objects of the 13 SynthEVox3D categories;
//! - [`mesh`]: primitives, normalisation, voxelisation (the ground truth), real mesh files;
//! - [`render`]: rasteriser and camera;
//! - [`events`]: the per-pixel event model with noise;
//! - [`generate`]: recordings and whole datasets written from jobs, on a pool of threads.
//!
//! A scan: the camera orbits the object once in `revolution_s` from a fixed start azimuth and
//! elevation, each jittered per sample by up to `jitter_deg`, so time in the scan stays tied to the
//! viewing angle (the network gets no trajectory).
//!
//! [`Appearance`] draws everything that changes how a sample looks but not what it is (lights,
//! albedo, shading, texture, background, sensor size, thresholds, noise, render rate) and the rig
//! (the object's share of the frame, its offset from the centre, field of view, elevation, roll,
//! the turntable's period) per sample from documented ranges, so that a model learns shapes, not
//! one renderer's look or one rig.

pub mod events;
pub mod mesh;
pub mod render;
pub mod shapes;

use crate::codec::Event;
pub use events::{EventConfig, EventModel};
use mesh::Mesh;
use render::{Camera, Renderer, Shading};
use serde::{Deserialize, Serialize};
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
    /// Camera distance from the object centre (the object fits the unit cube) and vertical field
    /// of view.
    pub distance: f64,
    pub fov_deg: f64,
    /// Camera roll about its view axis, degrees.
    pub roll_deg: f64,
    /// Where the object's centre appears, from the image centre, in shares of the frame height
    /// (right, down).
    pub offset: [f64; 2],
    /// Lights, surface and background.
    pub shading: Shading,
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
            roll_deg: 0.0,
            offset: [0.0, 0.0],
            shading: Shading::default(),
        }
    }
}

/// A closed range `[lo, hi]` to draw from uniformly (`lo == hi` fixes the value).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Range(pub f64, pub f64);

impl Range {
    fn draw(self, rng: &mut Rng) -> f64 {
        rng.range(self.0, self.1)
    }
    fn check(self, name: &str, lo: f64, hi: f64) -> Result<(), String> {
        if self.0.is_finite() && self.1.is_finite() && self.0 <= self.1 && self.0 >= lo && self.1 <= hi {
            Ok(())
        } else {
            Err(format!("{name} = [{}, {}]: must be a range within [{lo}, {hi}]", self.0, self.1))
        }
    }
}

/// The per-sample randomisation of appearance, sensor and rig (README, "Simulator"). Geometry and
/// the start azimuth are not touched; a scan is always one whole revolution. Shares are
/// probabilities in [0, 1]. Written next to every generated dataset (`evox_dataset.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Appearance {
    /// Light direction in the camera frame: degrees to the right of the view axis, and above it.
    pub light_azimuth_deg: Range,
    pub light_elevation_deg: Range,
    pub light_intensity: Range,
    pub ambient: Range,
    /// Albedo of each part, drawn per part.
    pub albedo: Range,
    pub smooth_share: f64,
    pub textured_share: f64,
    /// Checker contrast of a textured object.
    pub texture: Range,
    pub textured_background_share: f64,
    pub background: Range,
    /// Mean contrast threshold (log intensity), and its per-pixel mismatch (sigma).
    pub threshold: Range,
    pub threshold_sigma: Range,
    /// Share of clean sensors (no shot or leak noise); the others draw the rates below.
    pub clean_share: f64,
    pub shot_hz: Range,
    pub leak_hz: Range,
    pub refractory_us: Range,
    /// Render steps per revolution (the render rate is this over the period).
    pub steps_per_revolution: Range,
    /// The unit cube's extent (the object's largest) as a share of the frame height; sets the
    /// camera distance for the drawn field of view (never nearer than [`MIN_DISTANCE`]).
    pub coverage: Range,
    /// Vertical field of view, degrees.
    pub fov_deg: Range,
    /// Distance of the object's centre from the image centre, in shares of the frame height
    /// (direction uniform; never so far that the object leaves the frame).
    pub offset: Range,
    pub roll_deg: Range,
    pub elevation_deg: Range,
    /// The turntable's period, seconds (drawn log-uniformly).
    pub revolution_s: Range,
    /// Sensor (width, height) and the weight of each.
    pub sensors: Vec<(u32, u32, f64)>,
}

impl Default for Appearance {
    /// The training ranges.
    fn default() -> Self {
        Self {
            light_azimuth_deg: Range(-75.0, 75.0),
            light_elevation_deg: Range(-10.0, 70.0),
            light_intensity: Range(0.7, 1.3),
            ambient: Range(0.05, 0.35),
            albedo: Range(0.45, 0.95),
            smooth_share: 0.5,
            textured_share: 0.35,
            texture: Range(0.1, 0.4),
            textured_background_share: 0.3,
            background: Range(0.1, 0.5),
            threshold: Range(0.15, 0.35),
            threshold_sigma: Range(0.0, 0.05),
            clean_share: 0.25,
            shot_hz: Range(0.5, 5.0),
            leak_hz: Range(0.0, 0.2),
            refractory_us: Range(0.0, 500.0),
            steps_per_revolution: Range(500.0, 1250.0),
            coverage: Range(0.2, 0.95),
            fov_deg: Range(30.0, 75.0),
            offset: Range(0.0, 0.25),
            roll_deg: Range(-10.0, 10.0),
            elevation_deg: Range(0.0, 60.0),
            revolution_s: Range(0.25, 2.0),
            sensors: vec![(256, 256, 0.35), (346, 260, 0.2), (320, 240, 0.1), (480, 360, 0.1), (512, 512, 0.1), (640, 480, 0.1), (1280, 720, 0.05)],
        }
    }
}

impl Appearance {
    /// Reads a TOML file of ranges (keys missing from it keep the training ranges).
    pub fn load(path: &std::path::Path) -> Result<Self, String> {
        let text = crate::text::read(path, crate::text::Syntax::Brackets).map_err(|e| e.to_string())?;
        let a: Self = toml::from_str(&text).map_err(|e| format!("{}: {}", path.display(), e.message()))?;
        a.validate().map_err(|e| format!("{}: {e}", path.display()))?;
        Ok(a)
    }

    pub fn validate(&self) -> Result<(), String> {
        self.light_azimuth_deg.check("light_azimuth_deg", -180.0, 180.0)?;
        self.light_elevation_deg.check("light_elevation_deg", -90.0, 90.0)?;
        self.light_intensity.check("light_intensity", 0.0, 10.0)?;
        self.ambient.check("ambient", 0.0, 0.99)?;
        self.albedo.check("albedo", 0.0, 1.0)?;
        self.texture.check("texture", 0.0, 1.0)?;
        self.background.check("background", 0.0, 1.0)?;
        self.threshold.check("threshold", 0.01, 2.0)?;
        self.threshold_sigma.check("threshold_sigma", 0.0, 1.0)?;
        self.shot_hz.check("shot_hz", 0.0, 1000.0)?;
        self.leak_hz.check("leak_hz", 0.0, 100.0)?;
        self.refractory_us.check("refractory_us", 0.0, 100_000.0)?;
        self.steps_per_revolution.check("steps_per_revolution", 50.0, 100_000.0)?;
        self.coverage.check("coverage", 0.01, 2.0)?;
        self.fov_deg.check("fov_deg", 5.0, 150.0)?;
        self.offset.check("offset", 0.0, 1.0)?;
        self.roll_deg.check("roll_deg", -90.0, 90.0)?;
        self.elevation_deg.check("elevation_deg", -89.0, 89.0)?;
        self.revolution_s.check("revolution_s", 0.01, 100.0)?;
        if self.revolution_s.0 <= 0.0 {
            return Err("revolution_s must be above 0".into());
        }
        for (name, p) in [("smooth_share", self.smooth_share), ("textured_share", self.textured_share), ("textured_background_share", self.textured_background_share), ("clean_share", self.clean_share)] {
            if !(0.0..=1.0).contains(&p) {
                return Err(format!("{name} = {p}: must be in [0, 1]"));
            }
        }
        if self.sensors.is_empty() || self.sensors.iter().any(|&(w, h, p)| w == 0 || h == 0 || w > 2048 || h > 2048 || p.is_nan() || p <= 0.0) {
            return Err("sensors: need at least one (width, height, weight) with sizes in 1..=2048 and weight > 0".into());
        }
        Ok(())
    }

    /// Draws one sample's settings from `rng`: the returned config, and `mesh` with new albedos.
    /// Everything not randomised (start azimuth, jitter, revolutions) comes from `base`.
    pub fn draw(&self, base: &SimConfig, mesh: &mut Mesh, rng: &mut Rng) -> SimConfig {
        let (az, el) = (self.light_azimuth_deg.draw(rng).to_radians(), self.light_elevation_deg.draw(rng).to_radians());
        let mut share = |p: f64| rng.uniform() < p;
        let (smooth, textured, textured_background, clean) = (share(self.smooth_share), share(self.textured_share), share(self.textured_background_share), share(self.clean_share));
        let shading = Shading {
            light: [az.sin() * el.cos(), el.sin(), az.cos() * el.cos()],
            intensity: self.light_intensity.draw(rng),
            ambient: self.ambient.draw(rng),
            smooth,
            texture: if textured { self.texture.draw(rng) } else { 0.0 },
            background: self.background.draw(rng),
            textured_background,
            two_sided: base.shading.two_sided,
        };
        for part in &mut mesh.parts {
            part.albedo = self.albedo.draw(rng);
        }
        let events = EventConfig {
            threshold: self.threshold.draw(rng),
            threshold_sigma: self.threshold_sigma.draw(rng),
            refractory_ns: (self.refractory_us.draw(rng) * 1e3) as u64,
            shot_hz: if clean { 0.0 } else { self.shot_hz.draw(rng) },
            leak_hz: if clean { 0.0 } else { self.leak_hz.draw(rng) },
        };
        let total: f64 = self.sensors.iter().map(|s| s.2).sum();
        let mut pick = rng.uniform() * total;
        let &(width, height, _) = self.sensors.iter().find(|s| { pick -= s.2; pick < 0.0 }).unwrap_or(&self.sensors[self.sensors.len() - 1]);
        let revolution_s = rng.range(self.revolution_s.0.ln(), self.revolution_s.1.ln()).exp();
        let (fov_deg, coverage) = (self.fov_deg.draw(rng), self.coverage.draw(rng));
        let offset = self.offset.draw(rng).min((1.0 - coverage).max(0.0) / 2.0);
        let direction = rng.uniform() * std::f64::consts::TAU;
        SimConfig {
            width,
            height,
            revolution_s,
            render_hz: self.steps_per_revolution.draw(rng) / revolution_s,
            events,
            elevation_deg: self.elevation_deg.draw(rng),
            distance: distance_for_coverage(coverage, fov_deg),
            fov_deg,
            roll_deg: self.roll_deg.draw(rng),
            offset: [offset * direction.cos(), offset * direction.sin()],
            shading,
            ..base.clone()
        }
    }
}

/// The nearest the camera comes to the object's centre: outside the unit cube's bounding sphere
/// (radius 0.87) with room to spare.
pub const MIN_DISTANCE: f64 = 1.3;

/// Camera distance at which the unit cube's extent covers `coverage` of the frame height.
pub fn distance_for_coverage(coverage: f64, fov_deg: f64) -> f64 {
    (1.0 / (2.0 * coverage * (fov_deg.to_radians() / 2.0).tan())).max(MIN_DISTANCE)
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

    /// The renderer of this rig: sensor, field of view, the object's offset in the frame.
    pub fn renderer(&self) -> Renderer {
        let h = f64::from(self.height);
        let mut r = Renderer::new(self.width, self.height, self.fov_deg).with_offset(self.offset[0] * h, self.offset[1] * h);
        r.shading = self.shading;
        r
    }

    /// The camera `t_s` seconds into the scan of `orbit`.
    pub fn camera(&self, orbit: &Orbit, t_s: f64) -> Camera {
        let az = orbit.azimuth_deg.to_radians() + std::f64::consts::TAU * t_s / self.revolution_s;
        Camera::orbit(az, orbit.elevation_deg.to_radians(), self.distance).rolled(self.roll_deg.to_radians())
    }
}

/// Simulates a turntable scan of `mesh`, calling `emit` with each render step's events (time-sorted,
/// times continuing across steps). Returns the pose used.
pub fn simulate(mesh: &Mesh, cfg: &SimConfig, rng: &mut Rng, mut emit: impl FnMut(&[Event])) -> Orbit {
    let orbit = cfg.orbit(rng);
    let mut renderer = cfg.renderer();
    let camera_at = |t_s: f64| cfg.camera(&orbit, t_s);
    let step_ns = (1e9 / cfg.render_hz) as u64;
    let mut image = vec![0.0f32; (cfg.width * cfg.height) as usize];
    renderer.render_into(mesh, &camera_at(0.0), &mut image, events::log_intensity);
    let mut model = EventModel::new(&image, cfg.width, cfg.events, Rng::new(rng.next_u64()));
    let mut events = Vec::new();
    for k in 1..=cfg.steps() {
        let t1 = k * step_ns;
        renderer.render_next(mesh, &camera_at(t1 as f64 * 1e-9), &mut image, events::log_intensity);
        events.clear();
        model.step_changed(&image, t1 - step_ns, t1, renderer.changed(), &mut events);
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
    fn rendering_only_the_changed_pixels_gives_the_whole_render_and_its_events() {
        // The whole image painted and every pixel visited at every step, as before render_next
        // and step_changed: the same images and the same events, leak and shot noise included.
        let mesh = Category::Lamp.generate(&mut Rng::new(4));
        let shading = Shading { texture: 0.3, textured_background: true, smooth: true, ..Shading::default() };
        let cfg = SimConfig { width: 96, height: 80, render_hz: 400.0, offset: [0.2, -0.1], events: EventConfig { leak_hz: 4.0, ..EventConfig::NOISY }, shading, ..Default::default() };
        let mut fast = Vec::new();
        simulate(&mesh, &cfg, &mut Rng::new(7), |e| fast.extend_from_slice(e));
        let mut rng = Rng::new(7);
        let orbit = cfg.orbit(&mut rng);
        let (mut whole, mut next) = (cfg.renderer(), cfg.renderer());
        let mut image = vec![0.0f32; 96 * 80];
        whole.render_into(&mesh, &cfg.camera(&orbit, 0.0), &mut image, events::log_intensity);
        let mut partial = image.clone();
        next.render_into(&mesh, &cfg.camera(&orbit, 0.0), &mut partial, events::log_intensity);
        let mut model = EventModel::new(&image, cfg.width, cfg.events, Rng::new(rng.next_u64()));
        let (step_ns, mut all) = ((1e9 / cfg.render_hz) as u64, Vec::new());
        for k in 1..=cfg.steps() {
            let cam = cfg.camera(&orbit, (k * step_ns) as f64 * 1e-9);
            whole.render_into(&mesh, &cam, &mut image, events::log_intensity);
            next.render_next(&mesh, &cam, &mut partial, events::log_intensity);
            assert_eq!(image, partial, "step {k}");
            let mut events = Vec::new();
            model.step(&image, (k - 1) * step_ns, k * step_ns, &mut events);
            all.extend(events);
        }
        assert!(all.len() > 2000 && all.iter().any(|e| e.x < 5), "{} events, some of them noise far from the object", all.len());
        assert_eq!(fast, all);
    }

    #[test]
    fn appearance_draws_within_its_ranges_and_the_same_seed_draws_the_same() {
        let a = Appearance::default();
        a.validate().unwrap();
        let base = SimConfig::default();
        let mesh = Category::Chair.generate(&mut Rng::new(3));
        let draw = |seed| {
            let mut m = mesh.clone();
            let c = a.draw(&base, &mut m, &mut Rng::new(seed));
            (c, m)
        };
        let mut sensors = std::collections::BTreeSet::new();
        let mut smooth = 0;
        for seed in 0..200 {
            let (c, m) = draw(seed);
            assert_eq!(draw(seed).0, c);
            assert!((0.0..=60.0).contains(&c.elevation_deg) && (0.15..=0.35).contains(&c.events.threshold));
            assert!((0.25..=2.0).contains(&c.revolution_s) && (30.0..=75.0).contains(&c.fov_deg) && c.roll_deg.abs() <= 10.0);
            assert!(c.distance >= MIN_DISTANCE && c.offset[0].hypot(c.offset[1]) <= 0.25 + 1e-12);
            // The render steps per revolution stay in range whatever the period.
            assert!((500.0..=1250.0).contains(&(c.render_hz * c.revolution_s)), "{} steps", c.render_hz * c.revolution_s);
            assert!(m.parts.iter().all(|p| (0.45..=0.95).contains(&p.albedo)));
            assert!(c.shading.light[2] > 0.0, "the light is on the camera's side");
            sensors.insert((c.width, c.height));
            smooth += usize::from(c.shading.smooth);
            assert_eq!(m.voxelize(8), mesh.voxelize(8), "appearance never changes the geometry");
        }
        assert!(sensors.len() >= 5, "{sensors:?}");
        assert!((60..140).contains(&smooth), "{smooth}");
        let bad = Appearance { threshold: Range(0.4, 0.2), ..Appearance::default() };
        assert!(bad.validate().unwrap_err().contains("threshold"));
    }

    #[test]
    fn a_quarter_turn_later_in_the_scan_sees_the_object_turned_back_a_quarter() {
        // What the quarter-turn augmentation (training::data::turn_sample) rests on: lights turn
        // with the camera, so the view k quarter turns later equals the object turned by -k
        // quarters, seen now; and its label is the grid turned the same way.
        let mesh = Category::Chair.generate(&mut Rng::new(5));
        let mut r = Renderer::new(96, 96, 40.0);
        r.shading.smooth = true;
        r.shading.light = mesh::norm([0.6, -0.2, 0.7]);
        let el = 25f64.to_radians();
        for t in [0.0, 0.13, 0.61] {
            let az = t * std::f64::consts::TAU;
            let later = r.render(&mesh, &Camera::orbit(az + std::f64::consts::FRAC_PI_2, el, 2.2));
            let turned = r.render(&mesh.turned_about_y(-1), &Camera::orbit(az, el, 2.2));
            let now = r.render(&mesh, &Camera::orbit(az, el, 2.2));
            let differ = |a: &[f32], b: &[f32]| a.iter().zip(b).filter(|(x, y)| (*x - *y).abs() > 1e-4).count();
            assert!(differ(&later, &turned) <= 10, "{} pixels differ at t = {t}", differ(&later, &turned));
            assert!(differ(&later, &now) > 300, "the chair looks different from another side");
        }
        let (grid, turned) = (mesh.voxelize(32), mesh.turned_about_y(-1).voxelize(32));
        assert_eq!(turned, mesh::turn_grid_about_y(&grid, 32, -1));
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
