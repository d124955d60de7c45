//! Procedural objects for the 13 ShapeNet categories SynthEVox3D uses: each family is built from
//! boxes, frustums and ellipsoids with randomised proportions and optional parts, and has the
//! variants real objects of its kind show (open shelves, bar and pedestal tables, stools, slatted
//! benches, thin-armed lamps ...), so objects of one category differ visibly. Beside them,
//! [`Category::Composite`]: random compositions of primitives that belong to no category, so a
//! model learns to reconstruct what it sees rather than the nearest family. A seed fixes
//! everything. Objects are normalised like ShapeNet's model_normalized (centred, fitting the unit
//! cube, y up).

use super::Rng;
use super::mesh::{IDENTITY, Mesh, Rot, compose, rotation};
use std::f64::consts::FRAC_PI_2;

/// A ShapeNet category, with the synset id SynthEVox3D uses for its directory.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, clap::ValueEnum)]
pub enum Category {
    Airplane,
    Bench,
    Cabinet,
    Car,
    Chair,
    Display,
    Lamp,
    Speaker,
    Rifle,
    Sofa,
    Table,
    Telephone,
    Watercraft,
    /// No category: a random composition of primitives (not a ShapeNet synset).
    Composite,
}

impl Category {
    /// The 13 ShapeNet categories ([`Self::Composite`] is not one).
    pub const ALL: [Category; 13] = [
        Self::Airplane,
        Self::Bench,
        Self::Cabinet,
        Self::Car,
        Self::Chair,
        Self::Display,
        Self::Lamp,
        Self::Speaker,
        Self::Rifle,
        Self::Sofa,
        Self::Table,
        Self::Telephone,
        Self::Watercraft,
    ];

    pub fn synset(self) -> &'static str {
        match self {
            Self::Airplane => "02691156",
            Self::Bench => "02828884",
            Self::Cabinet => "02933112",
            Self::Car => "02958343",
            Self::Chair => "03001627",
            Self::Display => "03211117",
            Self::Lamp => "03636649",
            Self::Speaker => "03691459",
            Self::Rifle => "04090263",
            Self::Sofa => "04256520",
            Self::Table => "04379243",
            Self::Telephone => "04401088",
            Self::Watercraft => "04530566",
            Self::Composite => "composite",
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Airplane => "airplane",
            Self::Bench => "bench",
            Self::Cabinet => "cabinet",
            Self::Car => "car",
            Self::Chair => "chair",
            Self::Display => "display",
            Self::Lamp => "lamp",
            Self::Speaker => "speaker",
            Self::Rifle => "rifle",
            Self::Sofa => "sofa",
            Self::Table => "table",
            Self::Telephone => "telephone",
            Self::Watercraft => "watercraft",
            Self::Composite => "composite",
        }
    }

    pub fn from_synset(s: &str) -> Option<Self> {
        Self::ALL.into_iter().chain([Self::Composite]).find(|c| c.synset() == s)
    }

    /// A new object of this category, normalised.
    pub fn generate(self, rng: &mut Rng) -> Mesh {
        let mut m = Mesh::default();
        match self {
            Self::Airplane => airplane(&mut m, rng),
            Self::Bench => bench(&mut m, rng),
            Self::Cabinet => cabinet(&mut m, rng),
            Self::Car => car(&mut m, rng),
            Self::Chair => chair(&mut m, rng),
            Self::Display => display(&mut m, rng),
            Self::Lamp => lamp(&mut m, rng),
            Self::Speaker => speaker(&mut m, rng),
            Self::Rifle => rifle(&mut m, rng),
            Self::Sofa => sofa(&mut m, rng),
            Self::Table => table(&mut m, rng),
            Self::Telephone => telephone(&mut m, rng),
            Self::Watercraft => watercraft(&mut m, rng),
            Self::Composite => composite(&mut m, rng),
        }
        m.normalise();
        m
    }
}

/// One airplane: parts and proportions drawn from `rng`.
fn airplane(m: &mut Mesh, rng: &mut Rng) {
    let r = |rng: &mut Rng, a: f64, b: f64| rng.range(a, b);
    let len = r(rng, 1.6, 2.2);
    let fr = r(rng, 0.09, 0.14);
    m.ellipsoid([0.0, 0.0, 0.0], [fr, fr, len / 2.0], IDENTITY, 0.85);
    let span = r(rng, 1.4, 2.2);
    let sweep = r(rng, -0.1, 0.6);
    let chord = r(rng, 0.22, 0.4);
    for s in [-1.0, 1.0] {
        m.cuboid([s * span / 4.0, 0.0, 0.05 + sweep * span / 8.0], [span / 4.0, 0.015, chord / 2.0], rotation(1, s * sweep * 0.5), 0.7);
    }
    let tail_z = len / 2.0 - 0.12;
    m.cuboid([0.0, r(rng, 0.15, 0.25), tail_z], [0.012, r(rng, 0.12, 0.22), 0.1], IDENTITY, 0.75);
    m.cuboid([0.0, 0.02, tail_z], [r(rng, 0.2, 0.35), 0.012, 0.08], IDENTITY, 0.7);
    if rng.uniform() < 0.7 {
        let n = if rng.uniform() < 0.5 { 1 } else { 2 };
        for s in [-1.0, 1.0] {
            for k in 0..n {
                let x = s * span * (0.15 + 0.12 * k as f64);
                m.frustum([x, -0.08, 0.0], 0.05, 0.05, 0.12, rotation(0, FRAC_PI_2), 0.6);
            }
        }
    }
}

/// One bench: parts and proportions drawn from `rng`.
fn bench(m: &mut Mesh, rng: &mut Rng) {
    let r = |rng: &mut Rng, a: f64, b: f64| rng.range(a, b);
    let (w, d) = (r(rng, 1.4, 2.0), r(rng, 0.35, 0.55));
    let seat = r(rng, 0.35, 0.5);
    // Slatted (a park bench): the seat and back are rows of slats with gaps between them.
    let slats = if rng.uniform() < 0.35 { 3 + (rng.uniform() * 4.0) as usize } else { 0 };
    if slats > 0 {
        let pitch = d / slats as f64;
        for k in 0..slats {
            m.cuboid([0.0, seat, -d / 2.0 + pitch * (k as f64 + 0.5)], [w / 2.0, 0.02, pitch * 0.3], IDENTITY, 0.8);
        }
        for s in [-1.0, 1.0] {
            m.cuboid([s * (w / 2.0 - 0.12), seat - 0.04, 0.0], [0.03, 0.02, d / 2.0], IDENTITY, 0.6);
        }
    } else {
        m.cuboid([0.0, seat, 0.0], [w / 2.0, 0.03, d / 2.0], IDENTITY, 0.8);
    }
    if rng.uniform() < 0.5 {
        for s in [-1.0, 1.0] {
            m.cuboid([s * (w / 2.0 - 0.1), seat / 2.0, 0.0], [0.03, seat / 2.0, d / 2.0 - 0.02], IDENTITY, 0.6);
        }
    } else {
        for (sx, sz) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
            m.cuboid([sx * (w / 2.0 - 0.08), seat / 2.0, sz * (d / 2.0 - 0.05)], [0.03, seat / 2.0, 0.03], IDENTITY, 0.6);
        }
    }
    if rng.uniform() < 0.6 {
        let bh = r(rng, 0.25, 0.45);
        if slats > 0 {
            let rows = 2 + (rng.uniform() * 2.0) as usize;
            for k in 0..rows {
                let y = seat + 0.06 + bh * (k as f64 + 0.5) / rows as f64;
                m.cuboid([0.0, y, -d / 2.0 + 0.03 - 0.1 * (y - seat)], [w / 2.0, bh / rows as f64 * 0.3, 0.015], rotation(0, -0.15), 0.75);
            }
            for s in [-1.0, 1.0] {
                m.cuboid([s * (w / 2.0 - 0.12), seat + bh / 2.0 + 0.03, -d / 2.0], [0.025, bh / 2.0 + 0.03, 0.02], rotation(0, -0.15), 0.6);
            }
        } else {
            m.cuboid([0.0, seat + bh / 2.0 + 0.03, -d / 2.0 + 0.03], [w / 2.0, bh / 2.0, 0.025], rotation(0, -0.15), 0.75);
        }
    }
    if rng.uniform() < 0.3 {
        for s in [-1.0, 1.0] {
            m.cuboid([s * (w / 2.0 - 0.03), seat + 0.15, 0.0], [0.03, 0.02, d / 2.0], IDENTITY, 0.7);
        }
    }
}

/// One cabinet: parts and proportions drawn from `rng`; a third are open shelves and bookcases.
fn cabinet(m: &mut Mesh, rng: &mut Rng) {
    let r = |rng: &mut Rng, a: f64, b: f64| rng.range(a, b);
    if rng.uniform() < 0.35 {
        return open_shelf(m, rng);
    }
    let (w, h, d) = (r(rng, 0.6, 1.2), r(rng, 0.6, 1.4), r(rng, 0.4, 0.6));
    let foot = if rng.uniform() < 0.5 { r(rng, 0.05, 0.15) } else { 0.0 };
    m.cuboid([0.0, foot + h / 2.0, 0.0], [w / 2.0, h / 2.0, d / 2.0], IDENTITY, 0.75);
    if foot > 0.0 {
        for (sx, sz) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
            m.cuboid([sx * (w / 2.0 - 0.05), foot / 2.0, sz * (d / 2.0 - 0.05)], [0.03, foot / 2.0, 0.03], IDENTITY, 0.5);
        }
    }
    let drawers = (rng.uniform() * 4.0) as usize;
    for k in 0..drawers {
        let y = foot + h * (k as f64 + 0.5) / drawers.max(1) as f64;
        m.cuboid([0.0, y, d / 2.0 + 0.01], [w / 2.0 - 0.05, h / drawers.max(1) as f64 / 2.0 - 0.03, 0.015], IDENTITY, 0.9);
    }
    if rng.uniform() < 0.4 {
        m.cuboid([0.0, foot + h + 0.02, 0.0], [w / 2.0 + 0.04, 0.02, d / 2.0 + 0.04], IDENTITY, 0.65);
    }
}

/// Side panels, top, bottom and shelves with an open front; a back panel or none (see-through).
fn open_shelf(m: &mut Mesh, rng: &mut Rng) {
    let r = |rng: &mut Rng, a: f64, b: f64| rng.range(a, b);
    let (w, h, d) = (r(rng, 0.5, 1.2), r(rng, 0.5, 1.8), r(rng, 0.25, 0.5));
    let t = r(rng, 0.02, 0.05);
    for s in [-1.0, 1.0] {
        m.cuboid([s * (w / 2.0 - t / 2.0), h / 2.0, 0.0], [t / 2.0, h / 2.0, d / 2.0], IDENTITY, 0.7);
    }
    let shelves = 2 + (rng.uniform() * 4.0) as usize;
    for k in 0..shelves {
        let y = t / 2.0 + (h - t) * k as f64 / (shelves - 1) as f64;
        m.cuboid([0.0, y, 0.0], [w / 2.0 - t, t / 2.0, d / 2.0], IDENTITY, 0.75);
    }
    if rng.uniform() < 0.6 {
        m.cuboid([0.0, h / 2.0, -d / 2.0 + 0.008], [w / 2.0 - t, h / 2.0, 0.008], IDENTITY, 0.6);
    }
}

/// One car: parts and proportions drawn from `rng`.
fn car(m: &mut Mesh, rng: &mut Rng) {
    let r = |rng: &mut Rng, a: f64, b: f64| rng.range(a, b);
    let (l, w) = (r(rng, 1.6, 2.2), r(rng, 0.7, 0.9));
    let body_h = r(rng, 0.2, 0.3);
    let clear = 0.12;
    m.cuboid([0.0, clear + body_h / 2.0, 0.0], [w / 2.0, body_h / 2.0, l / 2.0], IDENTITY, 0.8);
    let cab_l = l * r(rng, 0.35, 0.6);
    let cab_h = r(rng, 0.15, 0.28);
    m.cuboid([0.0, clear + body_h + cab_h / 2.0, r(rng, -0.2, 0.1)], [w / 2.0 - 0.05, cab_h / 2.0, cab_l / 2.0], IDENTITY, 0.6);
    let wr = r(rng, 0.12, 0.17);
    for (sx, sz) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
        m.frustum([sx * (w / 2.0), wr, sz * (l / 2.0 - wr - 0.1)], wr, wr, 0.06, rotation(2, FRAC_PI_2), 0.3);
    }
    if rng.uniform() < 0.3 {
        m.cuboid([0.0, clear + body_h + 0.08, -l / 2.0 + 0.05], [w / 2.0 - 0.05, 0.015, 0.06], IDENTITY, 0.7);
    }
}

/// One chair: parts and proportions drawn from `rng`; some are stools, some have thin legs.
fn chair(m: &mut Mesh, rng: &mut Rng) {
    let r = |rng: &mut Rng, a: f64, b: f64| rng.range(a, b);
    if rng.uniform() < 0.2 {
        return stool(m, rng);
    }
    let (w, d) = (r(rng, 0.6, 0.9), r(rng, 0.6, 0.9));
    let seat = r(rng, 0.35, 0.5);
    let t = r(rng, 0.05, 0.09);
    m.cuboid([0.0, seat, 0.0], [w / 2.0, t / 2.0, d / 2.0], IDENTITY, 0.8);
    if rng.uniform() < 0.75 {
        let leg = if rng.uniform() < 0.35 { r(rng, 0.01, 0.02) } else { r(rng, 0.03, 0.06) };
        for (sx, sz) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
            m.cuboid([sx * (w / 2.0 - leg), seat / 2.0, sz * (d / 2.0 - leg)], [leg, seat / 2.0, leg], IDENTITY, 0.6);
        }
    } else {
        m.frustum([0.0, seat / 2.0, 0.0], 0.04, 0.04, seat / 2.0, IDENTITY, 0.5);
        for k in 0..5 {
            let a = std::f64::consts::TAU * k as f64 / 5.0;
            m.cuboid([0.2 * a.cos(), 0.03, 0.2 * a.sin()], [0.2, 0.025, 0.03], rotation(1, -a), 0.5);
        }
    }
    let bh = r(rng, 0.4, 0.7);
    m.cuboid([0.0, seat + t / 2.0 + bh / 2.0, -d / 2.0 + t / 2.0], [w / 2.0, bh / 2.0, t / 2.0], rotation(0, -r(rng, 0.0, 0.2)), 0.7);
    if rng.uniform() < 0.4 {
        for s in [-1.0, 1.0] {
            m.cuboid([s * (w / 2.0 - t / 2.0), seat + 0.18, 0.0], [t / 2.0, t / 2.0, d / 2.0], IDENTITY, 0.75);
            m.cuboid([s * (w / 2.0 - t / 2.0), seat + 0.09, d / 2.0 - t], [t / 3.0, 0.09, t / 3.0], IDENTITY, 0.75);
        }
    }
}

/// A stool: a round or square seat high on three or four thin, splayed legs, maybe a footrest ring.
fn stool(m: &mut Mesh, rng: &mut Rng) {
    let r = |rng: &mut Rng, a: f64, b: f64| rng.range(a, b);
    let (seat, sr) = (r(rng, 0.45, 0.8), r(rng, 0.15, 0.25));
    if rng.uniform() < 0.5 {
        m.frustum([0.0, seat, 0.0], sr, sr, r(rng, 0.015, 0.04), IDENTITY, 0.8);
    } else {
        m.cuboid([0.0, seat, 0.0], [sr, r(rng, 0.015, 0.04), sr], IDENTITY, 0.8);
    }
    let legs = if rng.uniform() < 0.4 { 3 } else { 4 };
    let (leg, splay) = (r(rng, 0.012, 0.03), r(rng, 0.0, 0.15));
    for k in 0..legs {
        let a = std::f64::consts::TAU * (k as f64 + 0.5) / legs as f64;
        let foot = sr * 0.8 + splay;
        let (x, z) = (0.5 * (sr * 0.8 + foot) * a.cos(), 0.5 * (sr * 0.8 + foot) * a.sin());
        let tilt = (splay / seat).atan();
        m.frustum([x, seat / 2.0, z], leg, leg, seat / 2.0 / tilt.cos(), compose(rotation(1, -a), rotation(2, tilt)), 0.55);
    }
    if rng.uniform() < 0.4 {
        m.torus([0.0, seat * 0.35, 0.0], sr * 0.8 + splay * 0.35, leg, IDENTITY, 0.55);
    }
}

/// One display: parts and proportions drawn from `rng`.
fn display(m: &mut Mesh, rng: &mut Rng) {
    let r = |rng: &mut Rng, a: f64, b: f64| rng.range(a, b);
    let (w, h) = (r(rng, 0.9, 1.6), r(rng, 0.55, 0.9));
    let neck = r(rng, 0.1, 0.35);
    m.cuboid([0.0, neck + h / 2.0, 0.0], [w / 2.0, h / 2.0, r(rng, 0.02, 0.06)], rotation(0, -r(rng, 0.0, 0.15)), 0.35);
    m.cuboid([0.0, neck / 2.0 + 0.02, -0.04], [0.04, neck / 2.0 + 0.02, 0.025], IDENTITY, 0.6);
    if rng.uniform() < 0.6 {
        m.cuboid([0.0, 0.015, 0.0], [r(rng, 0.15, 0.35), 0.015, r(rng, 0.1, 0.2)], IDENTITY, 0.6);
    } else {
        m.frustum([0.0, 0.015, 0.0], 0.2, 0.18, 0.015, IDENTITY, 0.6);
    }
}

/// One lamp: parts and proportions drawn from `rng`.
fn lamp(m: &mut Mesh, rng: &mut Rng) {
    let r = |rng: &mut Rng, a: f64, b: f64| rng.range(a, b);
    let base_r = r(rng, 0.12, 0.25);
    m.frustum([0.0, 0.03, 0.0], base_r, base_r * 0.9, 0.03, IDENTITY, 0.5);
    let pole = r(rng, 0.6, 1.3);
    // Thin: a desk or architect's lamp of wire-thin rods.
    let rod = if rng.uniform() < 0.4 { r(rng, 0.006, 0.012) } else { 0.02 };
    m.frustum([0.0, 0.06 + pole / 2.0, 0.0], rod, rod, pole / 2.0, IDENTITY, 0.6);
    let top = 0.06 + pole;
    let (mut sx, mut sy) = (0.0, top);
    let segments = if rng.uniform() < 0.5 { 0 } else if rng.uniform() < 0.5 { 1 } else { 2 };
    for k in 0..segments {
        let arm = r(rng, 0.25, 0.45);
        let a = if k == 0 { r(rng, 0.4, 1.1) } else { r(rng, 1.6, 2.6) };
        m.frustum([sx + arm / 2.0 * a.sin(), sy + arm / 2.0 * a.cos(), 0.0], rod.min(0.015), rod.min(0.015), arm / 2.0, rotation(2, -a), 0.6);
        (sx, sy) = (sx + arm * a.sin(), sy + arm * a.cos());
    }
    if rng.uniform() < 0.75 {
        let (r0, r1) = (r(rng, 0.15, 0.3), r(rng, 0.06, 0.15));
        m.frustum([sx, sy - 0.05, 0.0], r0, r1, r(rng, 0.08, 0.15), IDENTITY, 0.9);
    } else {
        m.ellipsoid([sx, sy + 0.05, 0.0], [0.1, 0.1, 0.1], IDENTITY, 0.95);
    }
}

/// One speaker: parts and proportions drawn from `rng`.
fn speaker(m: &mut Mesh, rng: &mut Rng) {
    let r = |rng: &mut Rng, a: f64, b: f64| rng.range(a, b);
    let (w, h, d) = (r(rng, 0.35, 0.6), r(rng, 0.6, 1.3), r(rng, 0.3, 0.5));
    m.cuboid([0.0, h / 2.0, 0.0], [w / 2.0, h / 2.0, d / 2.0], IDENTITY, 0.4);
    let drivers = 1 + (rng.uniform() * 3.0) as usize;
    for k in 0..drivers {
        let rr = (w / 2.0 - 0.04) * r(rng, 0.5, 0.95);
        let y = h * (k as f64 + 0.5) / drivers as f64;
        m.frustum([0.0, y, d / 2.0 + 0.01], rr, rr * 0.9, 0.012, rotation(0, FRAC_PI_2), 0.8);
    }
    if rng.uniform() < 0.3 {
        m.cuboid([0.0, -0.02, 0.0], [w / 2.0 + 0.03, 0.02, d / 2.0 + 0.03], IDENTITY, 0.6);
    }
}

/// One rifle: parts and proportions drawn from `rng`.
fn rifle(m: &mut Mesh, rng: &mut Rng) {
    let r = |rng: &mut Rng, a: f64, b: f64| rng.range(a, b);
    let l = r(rng, 1.8, 2.4);
    let barrel = l * r(rng, 0.35, 0.5);
    m.frustum([barrel / 2.0 + 0.3, 0.05, 0.0], 0.025, 0.02, barrel / 2.0, rotation(2, -FRAC_PI_2), 0.3);
    m.cuboid([0.0, 0.04, 0.0], [0.32, r(rng, 0.06, 0.1), 0.04], IDENTITY, 0.35);
    let stock = l * r(rng, 0.25, 0.35);
    m.cuboid([-0.32 - stock / 2.0, -0.02, 0.0], [stock / 2.0, r(rng, 0.06, 0.1), 0.035], rotation(2, r(rng, 0.0, 0.25)), 0.55);
    m.cuboid([-0.15, -0.12, 0.0], [0.04, 0.1, 0.03], rotation(2, -0.3), 0.4);
    if rng.uniform() < 0.6 {
        m.cuboid([0.1, -0.14, 0.0], [0.05, r(rng, 0.08, 0.16), 0.03], rotation(2, 0.15), 0.3);
    }
    if rng.uniform() < 0.5 {
        m.frustum([0.05, 0.2, 0.0], 0.035, 0.035, r(rng, 0.15, 0.25), rotation(2, FRAC_PI_2), 0.25);
    }
}

/// One sofa: parts and proportions drawn from `rng`.
fn sofa(m: &mut Mesh, rng: &mut Rng) {
    let r = |rng: &mut Rng, a: f64, b: f64| rng.range(a, b);
    let (w, d) = (r(rng, 1.5, 2.4), r(rng, 0.7, 1.0));
    let seat = r(rng, 0.3, 0.42);
    m.cuboid([0.0, seat / 2.0, 0.0], [w / 2.0, seat / 2.0, d / 2.0], IDENTITY, 0.7);
    let bh = r(rng, 0.3, 0.55);
    let bt = r(rng, 0.12, 0.22);
    m.cuboid([0.0, seat + bh / 2.0, -d / 2.0 + bt / 2.0], [w / 2.0, bh / 2.0, bt / 2.0], IDENTITY, 0.72);
    if rng.uniform() < 0.85 {
        let ah = r(rng, 0.1, 0.25);
        let at = r(rng, 0.1, 0.2);
        for s in [-1.0, 1.0] {
            m.cuboid([s * (w / 2.0 - at / 2.0), seat + ah / 2.0, 0.0], [at / 2.0, ah / 2.0 + seat / 2.0, d / 2.0], IDENTITY, 0.75);
        }
    }
    let cushions = 1 + (rng.uniform() * 3.0) as usize;
    for k in 0..cushions {
        let cw = (w - 0.3) / cushions as f64;
        m.cuboid([-w / 2.0 + 0.15 + cw * (k as f64 + 0.5), seat + 0.04, bt / 2.0], [cw / 2.0 - 0.02, 0.04, d / 2.0 - bt / 2.0 - 0.02], IDENTITY, 0.85);
    }
}

/// One table: parts and proportions drawn from `rng`. Low coffee tables to tall bar tables,
/// thin or thick tops, four legs or one pedestal.
fn table(m: &mut Mesh, rng: &mut Rng) {
    let r = |rng: &mut Rng, a: f64, b: f64| rng.range(a, b);
    let round = rng.uniform() < 0.35;
    let tall = rng.uniform() < 0.25;
    let (w, d) = if tall { (r(rng, 0.5, 1.0), r(rng, 0.5, 0.9)) } else { (r(rng, 1.0, 2.0), r(rng, 0.6, 1.1)) };
    let h = if tall { r(rng, 0.9, 1.3) } else { r(rng, 0.3, 0.8) };
    let top = if rng.uniform() < 0.3 { r(rng, 0.05, 0.12) } else { 0.03 };
    if round {
        m.frustum([0.0, h, 0.0], w / 2.5, w / 2.5, top * 0.8, IDENTITY, 0.8);
    } else {
        m.cuboid([0.0, h, 0.0], [w / 2.0, top, d / 2.0], IDENTITY, 0.8);
    }
    if round || rng.uniform() < 0.25 {
        m.frustum([0.0, h / 2.0, 0.0], 0.05, 0.05, h / 2.0, IDENTITY, 0.55);
        m.frustum([0.0, 0.02, 0.0], r(rng, 0.2, 0.35), r(rng, 0.15, 0.3), 0.02, IDENTITY, 0.55);
    } else {
        let leg = r(rng, 0.03, 0.06);
        for (sx, sz) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
            m.cuboid([sx * (w / 2.0 - 2.0 * leg), h / 2.0, sz * (d / 2.0 - 2.0 * leg)], [leg, h / 2.0, leg], IDENTITY, 0.6);
        }
        if rng.uniform() < 0.35 {
            m.cuboid([0.0, h * 0.3, 0.0], [w / 2.0 - 2.0 * leg, 0.02, d / 2.0 - 2.0 * leg], IDENTITY, 0.7);
        }
    }
}

/// One telephone: parts and proportions drawn from `rng`.
fn telephone(m: &mut Mesh, rng: &mut Rng) {
    let r = |rng: &mut Rng, a: f64, b: f64| rng.range(a, b);
    let (w, h) = (r(rng, 0.4, 0.55), r(rng, 0.8, 1.0));
    let t = r(rng, 0.04, 0.08);
    m.cuboid([0.0, 0.0, 0.0], [w / 2.0, h / 2.0, t / 2.0], IDENTITY, 0.3);
    m.cuboid([0.0, 0.0, t / 2.0 + 0.004], [w / 2.0 - 0.03, h / 2.0 - 0.06, 0.004], IDENTITY, 0.15);
    if rng.uniform() < 0.6 {
        m.cuboid([w / 4.0, h / 2.0 - 0.12, -t / 2.0 - 0.01], [r(rng, 0.05, 0.1), 0.06, 0.012], IDENTITY, 0.5);
    }
    if rng.uniform() < 0.3 {
        m.frustum([w / 2.0 - 0.06, h / 2.0 + 0.06, 0.0], 0.012, 0.012, 0.06, IDENTITY, 0.4);
    }
}

/// One watercraft: parts and proportions drawn from `rng`.
fn watercraft(m: &mut Mesh, rng: &mut Rng) {
    let r = |rng: &mut Rng, a: f64, b: f64| rng.range(a, b);
    let (l, w) = (r(rng, 1.6, 2.4), r(rng, 0.35, 0.6));
    let hull_h = r(rng, 0.15, 0.3);
    m.cuboid([0.0, hull_h / 2.0, 0.0], [w / 2.0, hull_h / 2.0, l / 2.0 - w / 3.0], IDENTITY, 0.7);
    // The bow: a box turned 45 degrees about y, clipped by nothing: a pointed prow.
    m.cuboid([0.0, hull_h / 2.0, l / 2.0 - w / 3.0], [w / 2.8, hull_h / 2.0, w / 2.8], rotation(1, std::f64::consts::FRAC_PI_4), 0.7);
    if rng.uniform() < 0.6 {
        let cl = l * r(rng, 0.2, 0.4);
        let ch = r(rng, 0.1, 0.25);
        m.cuboid([0.0, hull_h + ch / 2.0, r(rng, -0.3, 0.1)], [w / 2.0 - 0.05, ch / 2.0, cl / 2.0], IDENTITY, 0.85);
        if rng.uniform() < 0.5 {
            m.frustum([0.0, hull_h + ch + 0.1, -0.2], 0.05, 0.04, 0.1, IDENTITY, 0.4);
        }
    }
    if rng.uniform() < 0.5 {
        let mast = r(rng, 0.6, 1.2);
        m.frustum([0.0, hull_h + mast / 2.0, 0.1], 0.015, 0.012, mast / 2.0, IDENTITY, 0.5);
        if rng.uniform() < 0.7 {
            m.cuboid([0.0, hull_h + mast / 2.0 + 0.05, -0.1], [0.008, mast / 2.5, r(rng, 0.15, 0.3)], IDENTITY, 0.95);
        }
    }
}

/// A random rotation: about y, then tipped about x and z (each sometimes none, so upright and
/// axis-aligned pieces stay common).
fn random_rotation(rng: &mut Rng) -> Rot {
    let mut angle = |p: f64| if rng.uniform() < p { rng.range(-std::f64::consts::PI, std::f64::consts::PI) } else { 0.0 };
    let (y, x, z) = (angle(0.7), angle(0.4), angle(0.4));
    compose(rotation(1, y), compose(rotation(0, x), rotation(2, z)))
}

/// An object of no category: 2 to 7 primitives (boxes, thin bars, plates, cylinders and cones,
/// ellipsoids, tori, open frames), each joined to one placed before it, sometimes nested around
/// it, at any height (overhangs), some with holes.
fn composite(m: &mut Mesh, rng: &mut Rng) {
    let r = |rng: &mut Rng, a: f64, b: f64| rng.range(a, b);
    let n = 2 + (rng.uniform() * 6.0) as usize;
    // Centres and rough radii of the pieces so far, to join each new one to one of them.
    let mut placed: Vec<([f64; 3], f64)> = Vec::new();
    for _ in 0..n {
        let rot = random_rotation(rng);
        let albedo = r(rng, 0.4, 0.95);
        let kind = (rng.uniform() * 7.0) as usize;
        let size = match kind {
            0 => [r(rng, 0.08, 0.45), r(rng, 0.08, 0.45), r(rng, 0.08, 0.45)],
            1 => [r(rng, 0.012, 0.04), r(rng, 0.2, 0.6), r(rng, 0.012, 0.04)],
            2 => [r(rng, 0.15, 0.5), r(rng, 0.01, 0.03), r(rng, 0.15, 0.5)],
            _ => [r(rng, 0.05, 0.35), r(rng, 0.05, 0.4), r(rng, 0.05, 0.35)],
        };
        let radius = size.iter().cloned().fold(0.0, f64::max);
        let centre = match placed.get((rng.uniform() * placed.len() as f64) as usize) {
            None => [0.0; 3],
            Some(&(c, pr)) => {
                // Touching or overlapping the other piece: a random direction, a bit nearer
                // than the two radii add up to.
                let (az, el) = (r(rng, 0.0, std::f64::consts::TAU), r(rng, -1.2, 1.2));
                let reach = (pr + radius) * r(rng, 0.35, 0.8);
                [c[0] + reach * el.cos() * az.cos(), c[1] + reach * el.sin(), c[2] + reach * el.cos() * az.sin()]
            }
        };
        match kind {
            0..=2 => m.cuboid(centre, size, rot, albedo),
            3 => m.frustum(centre, size[0], if rng.uniform() < 0.5 { size[0] } else { size[2] * 0.5 }, size[1], rot, albedo),
            4 => m.ellipsoid(centre, size, rot, albedo),
            5 => {
                // Nested: a ring around an earlier piece, or a free one.
                let (c, ring) = match placed.last() {
                    Some(&(c, pr)) if rng.uniform() < 0.5 => (c, pr * r(rng, 0.6, 1.1)),
                    _ => (centre, r(rng, 0.15, 0.4)),
                };
                m.torus(c, ring, ring * r(rng, 0.12, 0.35), rot, albedo);
            }
            _ => {
                // An open frame: four bars around a hole.
                let (a, b, t) = (r(rng, 0.15, 0.45), r(rng, 0.15, 0.45), r(rng, 0.015, 0.05));
                for (off, half) in [([a, 0.0, 0.0], [t, t, b + t]), ([-a, 0.0, 0.0], [t, t, b + t]), ([0.0, 0.0, b], [a, t, t]), ([0.0, 0.0, -b], [a, t, t])] {
                    let o = [0, 1, 2].map(|k| rot[k][0] * off[0] + rot[k][1] * off[1] + rot[k][2] * off[2]);
                    m.cuboid([centre[0] + o[0], centre[1] + o[1], centre[2] + o[2]], half, rot, albedo);
                }
            }
        }
        placed.push((centre, radius));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_category_is_normalised_and_seeded_objects_differ() {
        for c in Category::ALL.into_iter().chain([Category::Composite]) {
            let a = c.generate(&mut Rng::new(1));
            let b = c.generate(&mut Rng::new(2));
            assert_eq!(a, c.generate(&mut Rng::new(1)), "{c:?}: same seed, same object");
            let (lo, hi) = a.bounds();
            let ext = (0..3).map(|k| hi[k] - lo[k]).fold(0.0, f64::max);
            assert!((ext - 1.0).abs() < 1e-9, "{c:?} extent {ext}");
            let (ga, gb) = (a.voxelize(32), b.voxelize(32));
            let filled = ga.iter().filter(|&&v| v == 1).count();
            assert!(filled > 50, "{c:?}: {filled} voxels");
            let diff = ga.iter().zip(&gb).filter(|(x, y)| x != y).count();
            assert!(diff > 20, "{c:?}: seeds 1 and 2 differ in only {diff} voxels");
            assert_eq!(Category::from_synset(c.synset()), Some(c));
        }
    }
}
