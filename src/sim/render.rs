//! Triangle rasteriser with a z-buffer, flat Lambertian shading and a pinhole camera.
//!
//! Camera: looks at the origin from `distance` at azimuth `az` (about +y) and elevation `el`;
//! focal length f = (W/2) / tan(fov/2) pixels, principal point at the image centre, pixel centres
//! sampled. Light: a directional light fixed to the camera (from above-left of the view), as on a
//! turntable where the object turns under fixed lights. Background: constant grey, so it fires no
//! events.

use super::Rng;

type V3 = [f64; 3];

fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn cross(a: V3, b: V3) -> V3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
fn norm(a: V3) -> V3 {
    let l = dot(a, a).sqrt().max(1e-12);
    [a[0] / l, a[1] / l, a[2] / l]
}

/// An axis-aligned box: centre and half extents, in object coordinates (y up).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cuboid {
    pub centre: V3,
    pub half: V3,
}

/// A closed triangle mesh with per-triangle albedo; also keeps the boxes it was built from, for
/// exact voxelisation.
#[derive(Debug, Clone, Default)]
pub struct Mesh {
    pub triangles: Vec<[V3; 3]>,
    pub albedo: Vec<f64>,
    pub boxes: Vec<Cuboid>,
}

impl Mesh {
    /// Adds a box (12 triangles, outward winding).
    pub fn add_box(&mut self, b: Cuboid, albedo: f64) {
        let [cx, cy, cz] = b.centre;
        let [hx, hy, hz] = b.half;
        let c = |sx: f64, sy: f64, sz: f64| [cx + sx * hx, cy + sy * hy, cz + sz * hz];
        // Each face as 4 corners counter-clockwise seen from outside.
        let faces = [
            [c(1., -1., -1.), c(1., 1., -1.), c(1., 1., 1.), c(1., -1., 1.)],
            [c(-1., -1., 1.), c(-1., 1., 1.), c(-1., 1., -1.), c(-1., -1., -1.)],
            [c(-1., 1., -1.), c(-1., 1., 1.), c(1., 1., 1.), c(1., 1., -1.)],
            [c(-1., -1., 1.), c(-1., -1., -1.), c(1., -1., -1.), c(1., -1., 1.)],
            [c(-1., -1., 1.), c(1., -1., 1.), c(1., 1., 1.), c(-1., 1., 1.)],
            [c(1., -1., -1.), c(-1., -1., -1.), c(-1., 1., -1.), c(1., 1., -1.)],
        ];
        for f in faces {
            self.triangles.push([f[0], f[1], f[2]]);
            self.triangles.push([f[0], f[2], f[3]]);
            self.albedo.extend([albedo, albedo]);
        }
        self.boxes.push(b);
    }

    /// A chair: seat, four legs, a back, optional arm rests; proportions from `rng`.
    pub fn chair(rng: &mut Rng) -> Self {
        let mut m = Self::default();
        let (w, d) = (rng.range(0.6, 0.9), rng.range(0.6, 0.9));
        let seat_y = rng.range(-0.15, 0.0);
        let t = rng.range(0.05, 0.09);
        let leg = rng.range(0.04, 0.07);
        m.add_box(Cuboid { centre: [0.0, seat_y, 0.0], half: [w / 2.0, t / 2.0, d / 2.0] }, 0.8);
        let leg_h = seat_y - t / 2.0 + 0.5;
        for (sx, sz) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
            m.add_box(
                Cuboid { centre: [sx * (w / 2.0 - leg), -0.5 + leg_h / 2.0, sz * (d / 2.0 - leg)], half: [leg, leg_h / 2.0, leg] },
                0.6,
            );
        }
        let back_top = 0.5;
        let back_h = back_top - (seat_y + t / 2.0);
        m.add_box(Cuboid { centre: [0.0, seat_y + t / 2.0 + back_h / 2.0, -d / 2.0 + t / 2.0], half: [w / 2.0, back_h / 2.0, t / 2.0] }, 0.7);
        if rng.uniform() < 0.5 {
            for sx in [-1.0, 1.0] {
                m.add_box(Cuboid { centre: [sx * (w / 2.0 - t / 2.0), seat_y + 0.15, 0.0], half: [t / 2.0, t / 2.0, d / 2.0] }, 0.75);
            }
        }
        m
    }

    /// 32^3 (or n^3) occupancy of the unit cube [-0.5, 0.5]^3: a voxel is occupied when its centre
    /// lies inside a box. Index = (x * n + y) * n + z, as in evox_msgs/msg/VoxelGrid.
    pub fn voxelize(&self, n: usize) -> Vec<u8> {
        let mut g = vec![0u8; n * n * n];
        let c = |i: usize| -0.5 + (i as f64 + 0.5) / n as f64;
        for x in 0..n {
            for y in 0..n {
                for z in 0..n {
                    let p = [c(x), c(y), c(z)];
                    if self.boxes.iter().any(|b| (0..3).all(|a| (p[a] - b.centre[a]).abs() <= b.half[a])) {
                        g[(x * n + y) * n + z] = 1;
                    }
                }
            }
        }
        g
    }
}

/// A pinhole camera looking at the origin.
#[derive(Debug, Clone, Copy)]
pub struct Camera {
    pub pos: V3,
    right: V3,
    up: V3,
    fwd: V3,
}

impl Camera {
    pub fn orbit(az: f64, el: f64, distance: f64) -> Self {
        let pos = [distance * el.cos() * az.sin(), distance * el.sin(), distance * el.cos() * az.cos()];
        let fwd = norm(sub([0.0; 3], pos));
        let right = norm(cross(fwd, [0.0, 1.0, 0.0]));
        let up = cross(right, fwd);
        Self { pos, right, up, fwd }
    }
}

/// Renders meshes into grey-level images in [0, 1].
pub struct Renderer {
    width: u32,
    height: u32,
    focal: f64,
}

/// Image value where no object is.
pub const BACKGROUND: f32 = 0.25;

impl Renderer {
    pub fn new(width: u32, height: u32, fov_deg: f64) -> Self {
        Self { width, height, focal: f64::from(width) / 2.0 / (fov_deg.to_radians() / 2.0).tan() }
    }

    pub fn render(&self, mesh: &Mesh, cam: &Camera) -> Vec<f32> {
        let mut img = vec![0.0; (self.width * self.height) as usize];
        self.render_into(mesh, cam, &mut img);
        img
    }

    pub fn render_into(&self, mesh: &Mesh, cam: &Camera, img: &mut [f32]) {
        let (w, h) = (self.width as usize, self.height as usize);
        img.fill(BACKGROUND);
        let mut depth = vec![f64::INFINITY; w * h];
        let light = norm([-cam.fwd[0] + 0.5 * cam.up[0] - 0.4 * cam.right[0], -cam.fwd[1] + 0.5 * cam.up[1] - 0.4 * cam.right[1], -cam.fwd[2] + 0.5 * cam.up[2] - 0.4 * cam.right[2]]);
        let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
        'tri: for (tri, &albedo) in mesh.triangles.iter().zip(&mesh.albedo) {
            let n = norm(cross(sub(tri[1], tri[0]), sub(tri[2], tri[0])));
            if dot(n, sub(cam.pos, tri[0])) <= 0.0 {
                continue; // back face
            }
            let shade = (0.1 + 0.9 * albedo * dot(n, light).max(0.0)) as f32;
            let mut s = [[0.0f64; 3]; 3];
            for (k, v) in tri.iter().enumerate() {
                let d = sub(*v, cam.pos);
                let z = dot(d, cam.fwd);
                if z <= 1e-3 {
                    continue 'tri; // behind the camera (never for the orbits evox uses)
                }
                s[k] = [cx + self.focal * dot(d, cam.right) / z, cy - self.focal * dot(d, cam.up) / z, 1.0 / z];
            }
            let area = (s[1][0] - s[0][0]) * (s[2][1] - s[0][1]) - (s[2][0] - s[0][0]) * (s[1][1] - s[0][1]);
            if area.abs() < 1e-12 {
                continue;
            }
            let x0 = s.iter().map(|p| p[0]).fold(f64::INFINITY, f64::min).floor().max(0.0) as usize;
            let x1 = (s.iter().map(|p| p[0]).fold(f64::NEG_INFINITY, f64::max).ceil() as usize).min(w);
            let y0 = s.iter().map(|p| p[1]).fold(f64::INFINITY, f64::min).floor().max(0.0) as usize;
            let y1 = (s.iter().map(|p| p[1]).fold(f64::NEG_INFINITY, f64::max).ceil() as usize).min(h);
            for y in y0..y1 {
                let py = y as f64 + 0.5;
                for x in x0..x1 {
                    let px = x as f64 + 0.5;
                    let e = |a: [f64; 3], b: [f64; 3]| (b[0] - a[0]) * (py - a[1]) - (b[1] - a[1]) * (px - a[0]);
                    let (w0, w1, w2) = (e(s[1], s[2]) / area, e(s[2], s[0]) / area, e(s[0], s[1]) / area);
                    if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                        continue;
                    }
                    let inv_z = w0 * s[0][2] + w1 * s[1][2] + w2 * s[2][2];
                    let z = 1.0 / inv_z;
                    let i = y * w + x;
                    if z < depth[i] {
                        depth[i] = z;
                        img[i] = shade;
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_voxels_and_silhouette_are_where_expected() {
        let mut m = Mesh::default();
        m.add_box(Cuboid { centre: [0.0; 3], half: [0.25; 3] }, 1.0);
        let g = m.voxelize(32);
        // Centres within |c| <= 0.25: indices 8..=23 on each axis -> 16^3 voxels.
        assert_eq!(g.iter().filter(|&&v| v == 1).count(), 16 * 16 * 16);
        assert_eq!(g[(8 * 32 + 8) * 32 + 8], 1);
        assert_eq!(g[(7 * 32 + 8) * 32 + 8], 0);
        let img = Renderer::new(64, 64, 40.0).render(&m, &Camera::orbit(0.3, 0.4, 2.4));
        assert_ne!(img[32 * 64 + 32], BACKGROUND);
        assert_eq!(img[0], BACKGROUND);
    }
}
