//! Triangle rasteriser with a z-buffer, flat Lambertian shading, an optional procedural surface
//! texture and a pinhole camera.
//!
//! Camera: looks at the origin from `distance` at azimuth `az` (about +y, from +z towards +x) and
//! elevation `el`; focal length f = (W/2) / tan(fov/2) pixels, principal point at the image centre,
//! pixel centres sampled. Light: directional, fixed to the camera (from above-left of the view), as on
//! a turntable where the object turns under fixed lights: I = albedo * texture * (0.1 + 0.9 max(0, n.l)).
//! Background: constant grey (fires no events), or a world-fixed checker on the view sphere, which
//! moves with the orbit and fires events.

use super::mesh::{Mesh, V3, cross, dot, norm, sub};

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

/// Image value where no object is.
pub const BACKGROUND: f32 = 0.25;

/// Renders meshes into grey-level images in [0, 1].
#[derive(Debug, Clone)]
pub struct Renderer {
    width: u32,
    height: u32,
    focal: f64,
    /// Checker texture contrast on surfaces (0 = plain).
    pub texture: f64,
    /// World-fixed checker background (fires events) instead of a constant one.
    pub textured_background: bool,
    depth: Vec<f32>,
}

/// A 3-D checker of period 1/`f`, in {-1, +1}.
fn checker(p: V3, f: f64) -> f64 {
    let s = (p[0] * f).floor() + (p[1] * f).floor() + (p[2] * f).floor();
    if s.rem_euclid(2.0) < 1.0 { 1.0 } else { -1.0 }
}

impl Renderer {
    pub fn new(width: u32, height: u32, fov_deg: f64) -> Self {
        Self {
            width,
            height,
            focal: f64::from(width) / 2.0 / (fov_deg.to_radians() / 2.0).tan(),
            texture: 0.0,
            textured_background: false,
            depth: Vec::new(),
        }
    }

    /// The image, intensities in [0, 1].
    pub fn render(&mut self, mesh: &Mesh, cam: &Camera) -> Vec<f32> {
        let mut img = vec![0.0; (self.width * self.height) as usize];
        self.render_into(mesh, cam, &mut img, |v| v as f32);
        img
    }

    /// Renders into `img`, storing `map(intensity)` per pixel. Shading is flat, so `map` runs per
    /// triangle (and texture phase), not per pixel: the simulator maps straight to log intensity.
    pub fn render_into(&mut self, mesh: &Mesh, cam: &Camera, img: &mut [f32], map: impl Fn(f64) -> f32) {
        let (w, h) = (self.width as usize, self.height as usize);
        let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
        let bg = [map(f64::from(BACKGROUND) * 1.4), map(f64::from(BACKGROUND) * 0.6)];
        if self.textured_background {
            for y in 0..h {
                for x in 0..w {
                    let (dx, dy) = ((x as f64 + 0.5 - cx) / self.focal, (cy - y as f64 - 0.5) / self.focal);
                    let d = norm([cam.fwd[0] + dx * cam.right[0] + dy * cam.up[0], cam.fwd[1] + dx * cam.right[1] + dy * cam.up[1], cam.fwd[2] + dx * cam.right[2] + dy * cam.up[2]]);
                    img[y * w + x] = if checker(d, 6.0) > 0.0 { bg[0] } else { bg[1] };
                }
            }
        } else {
            img.fill(map(f64::from(BACKGROUND)));
        }
        self.depth.clear();
        self.depth.resize(w * h, f32::INFINITY);
        let l = [-cam.fwd[0] + 0.5 * cam.up[0] - 0.4 * cam.right[0], -cam.fwd[1] + 0.5 * cam.up[1] - 0.4 * cam.right[1], -cam.fwd[2] + 0.5 * cam.up[2] - 0.4 * cam.right[2]];
        let light = norm(l);
        for part in &mesh.parts {
            'tri: for tri in &part.triangles {
                let n = norm(cross(sub(tri[1], tri[0]), sub(tri[2], tri[0])));
                if dot(n, sub(cam.pos, tri[0])) <= 0.0 {
                    continue; // back face
                }
                let shade = part.albedo * (0.1 + 0.9 * dot(n, light).max(0.0));
                // Stored values: plain, and the two checker phases when textured.
                let tex = self.texture;
                let vals = [map(shade.clamp(0.0, 1.0)), map((shade * (1.0 + tex)).clamp(0.0, 1.0)), map((shade * (1.0 - tex)).clamp(0.0, 1.0))];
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
                let x1 = (s.iter().map(|p| p[0]).fold(f64::NEG_INFINITY, f64::max).ceil().max(0.0) as usize).min(w);
                let y0 = s.iter().map(|p| p[1]).fold(f64::INFINITY, f64::min).floor().max(0.0) as usize;
                let y1 = (s.iter().map(|p| p[1]).fold(f64::NEG_INFINITY, f64::max).ceil().max(0.0) as usize).min(h);
                // Edge functions, normalised by the area: barycentric weight k = a*x + b*y + c, so
                // each step along a row adds `a`.
                let inv = 1.0 / area;
                let edge = |p: [f64; 3], q: [f64; 3]| (-(q[1] - p[1]) * inv, (q[0] - p[0]) * inv, ((q[1] - p[1]) * p[0] - (q[0] - p[0]) * p[1]) * inv);
                let (e0, e1, e2) = (edge(s[1], s[2]), edge(s[2], s[0]), edge(s[0], s[1]));
                for y in y0..y1 {
                    let py = y as f64 + 0.5;
                    let px0 = x0 as f64 + 0.5;
                    let (mut w0, mut w1, mut w2) = (e0.0 * px0 + e0.1 * py + e0.2, e1.0 * px0 + e1.1 * py + e1.2, e2.0 * px0 + e2.1 * py + e2.2);
                    for x in x0..x1 {
                        let inside = w0 >= 0.0 && w1 >= 0.0 && w2 >= 0.0;
                        let (b0, b1, b2) = (w0, w1, w2);
                        w0 += e0.0;
                        w1 += e1.0;
                        w2 += e2.0;
                        if !inside {
                            continue;
                        }
                        let (w0, w1, w2) = (b0, b1, b2);
                        let inv_z = w0 * s[0][2] + w1 * s[1][2] + w2 * s[2][2];
                        let z = 1.0 / inv_z;
                        let i = y * w + x;
                        if (z as f32) < self.depth[i] {
                            self.depth[i] = z as f32;
                            img[i] = if tex > 0.0 {
                                // Perspective-correct world position of the pixel.
                                let p = [0, 1, 2].map(|a| (w0 * s[0][2] * tri[0][a] + w1 * s[1][2] * tri[1][a] + w2 * s[2][2] * tri[2][a]) * z);
                                if checker(p, 10.0) > 0.0 { vals[1] } else { vals[2] }
                            } else {
                                vals[0]
                            };
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::mesh::IDENTITY;

    #[test]
    fn silhouette_is_where_expected_and_texture_varies_the_surface() {
        let mut m = Mesh::default();
        m.cuboid([0.0; 3], [0.25; 3], IDENTITY, 1.0);
        let mut r = Renderer::new(64, 64, 40.0);
        let cam = Camera::orbit(0.3, 0.4, 2.4);
        let img = r.render(&m, &cam);
        assert_ne!(img[32 * 64 + 32], BACKGROUND);
        assert_eq!(img[0], BACKGROUND);
        r.texture = 0.3;
        let tex = r.render(&m, &cam);
        let distinct: std::collections::BTreeSet<u32> = tex.iter().map(|v| v.to_bits()).collect();
        let plain: std::collections::BTreeSet<u32> = img.iter().map(|v| v.to_bits()).collect();
        assert!(distinct.len() > plain.len());
    }
}
