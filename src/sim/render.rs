//! Triangle rasteriser with a z-buffer, Lambertian shading (flat, or smooth with per-vertex normals),
//! an optional procedural surface texture and a pinhole camera.
//!
//! Camera: looks at the origin from `distance` at azimuth `az` (about +y, from +z towards +x) and
//! elevation `el`; focal length f = (H/2) / tan(fov/2) pixels (fov is vertical, so a wide sensor
//! sees more to the sides, not a smaller object), principal point at the image centre or offset from
//! it, an optional roll about the view axis, pixel centres sampled. Light: directional and fixed to the camera, as on a turntable where the object turns
//! under fixed lights (which is what makes a quarter-turn shift of a scan the same as the object
//! turned by 90 degrees): I = albedo * texture * (ambient + (1 - ambient) * intensity * max(0, n.l)).
//! Background: a constant level, or a checker fixed to the camera: on a turntable the camera and the
//! scene behind the object stand still, so neither fires events of its own (the object passing over
//! the checker does). The orbiting camera is how the object's turn is rendered, not a moving camera.

use super::mesh::{Mesh, V3, cross, dot, norm, sub};
use std::collections::HashMap;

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

    /// The same camera turned by `roll` radians about its view axis (clockwise in the image).
    pub fn rolled(self, roll: f64) -> Self {
        let (s, c) = roll.sin_cos();
        let right = [0, 1, 2].map(|a| c * self.right[a] - s * self.up[a]);
        let up = [0, 1, 2].map(|a| s * self.right[a] + c * self.up[a]);
        Self { right, up, ..self }
    }
}

/// Image value where no object is (the default background level).
pub const BACKGROUND: f32 = 0.25;

/// How a scene looks: lights, surface and background. Everything here changes appearance only,
/// never geometry, so it can be randomised per sample without touching the ground truth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shading {
    /// Direction towards the light in the camera frame: (right, up, back towards the camera).
    pub light: V3,
    /// Scale of the diffuse term.
    pub intensity: f64,
    /// Ambient share in [0, 1).
    pub ambient: f64,
    /// Smooth (per-vertex normals, creases above 60 degrees kept sharp) instead of flat shading.
    pub smooth: bool,
    /// Checker texture contrast on surfaces (0 = plain).
    pub texture: f64,
    /// Level of a plain background, or the mean of a textured one.
    pub background: f64,
    /// A checker background fixed to the camera instead of a constant one.
    pub textured_background: bool,
    /// Draw back faces too (with flipped normals): meshes whose winding is inconsistent render
    /// whole. Closed, outward-wound meshes look the same either way.
    pub two_sided: bool,
}

impl Default for Shading {
    /// Light from above-left of the view, 10% ambient, flat, plain, grey background.
    fn default() -> Self {
        Self {
            light: norm([-0.4, 0.5, 1.0]),
            intensity: 1.0,
            ambient: 0.1,
            smooth: false,
            texture: 0.0,
            background: f64::from(BACKGROUND),
            textured_background: false,
            two_sided: false,
        }
    }
}

/// Per-triangle corner normals of every part, for smooth shading.
#[derive(Debug, Clone, Default)]
pub struct VertexNormals(Vec<Vec<[V3; 3]>>);

impl VertexNormals {
    /// Area-weighted normals of the faces that meet at each corner, within 60 degrees of the
    /// corner's own face (so a box keeps its edges and a sphere turns smooth).
    pub fn of(mesh: &Mesh) -> Self {
        Self(
            mesh.parts
                .iter()
                .map(|part| {
                    let face: Vec<V3> = part.triangles.iter().map(|t| cross(sub(t[1], t[0]), sub(t[2], t[0]))).collect();
                    let mut at: HashMap<[u64; 3], Vec<usize>> = HashMap::new();
                    for (k, t) in part.triangles.iter().enumerate() {
                        for v in t {
                            at.entry(v.map(f64::to_bits)).or_default().push(k);
                        }
                    }
                    part.triangles
                        .iter()
                        .enumerate()
                        .map(|(k, t)| {
                            let own = norm(face[k]);
                            t.map(|v| {
                                let mut sum = [0.0; 3];
                                for &j in &at[&v.map(f64::to_bits)] {
                                    if dot(norm(face[j]), own) > 0.5 {
                                        sum = [sum[0] + face[j][0], sum[1] + face[j][1], sum[2] + face[j][2]];
                                    }
                                }
                                norm(sum)
                            })
                        })
                        .collect()
                })
                .collect(),
        )
    }
}

/// Renders meshes into grey-level images in [0, 1].
#[derive(Debug, Clone)]
pub struct Renderer {
    width: u32,
    height: u32,
    focal: f64,
    pub shading: Shading,
    /// Principal point's offset from the image centre, pixels (right, down): a camera whose
    /// optical axis misses the object, so the object sits off centre in the frame.
    offset: (f64, f64),
    depth: Vec<f32>,
    normals: VertexNormals,
    /// Identity of the mesh `normals` belong to (address and triangle count).
    normals_of: (usize, usize),
    /// The background as the last [`Self::render_into`] painted it, and the pixels the last
    /// render drew over it: [`Self::render_next`] repaints only those.
    background: Vec<f32>,
    drawn: Option<PixelBox>,
    /// The pixels the last render may have changed: those drawn now and those drawn before.
    changed: Option<PixelBox>,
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
            focal: f64::from(height) / 2.0 / (fov_deg.to_radians() / 2.0).tan(),
            shading: Shading::default(),
            offset: (0.0, 0.0),
            depth: Vec::new(),
            normals: VertexNormals::default(),
            normals_of: (0, 0),
            background: Vec::new(),
            drawn: None,
            changed: None,
        }
    }

    /// The object `dx`, `dy` pixels right of and below the image centre.
    pub fn with_offset(mut self, dx: f64, dy: f64) -> Self {
        self.offset = (dx, dy);
        self
    }

    /// The image, intensities in [0, 1].
    pub fn render(&mut self, mesh: &Mesh, cam: &Camera) -> Vec<f32> {
        let mut img = vec![0.0; (self.width * self.height) as usize];
        self.render_into(mesh, cam, &mut img, |v| v as f32);
        img
    }

    /// Renders into `img`, storing `map(intensity)` per pixel. With flat shading `map` runs per
    /// triangle (and texture phase), not per pixel: the simulator maps straight to log intensity.
    pub fn render_into(&mut self, mesh: &Mesh, cam: &Camera, img: &mut [f32], map: impl Fn(f64) -> f32) {
        let (w, h) = (self.width as usize, self.height as usize);
        let mut background = std::mem::take(&mut self.background);
        background.resize(w * h, 0.0);
        self.background(&mut background, &map);
        img.copy_from_slice(&background);
        self.background = background;
        self.depth.clear();
        self.depth.resize(w * h, f32::INFINITY);
        self.drawn = None;
        self.draw(mesh, cam, img, &map);
        self.changed = Some(PixelBox { x0: 0, x1: w, y0: 0, y1: h });
    }

    /// [`Self::render_into`] for an `img` that holds this renderer's last render with the same
    /// `map`: only the pixels that render drew are painted back to the background first, so a
    /// small object on a large sensor costs its own pixels, not the sensor's. The same image.
    pub fn render_next(&mut self, mesh: &Mesh, cam: &Camera, img: &mut [f32], map: impl Fn(f64) -> f32) {
        let w = self.width as usize;
        if self.background.len() != img.len() {
            return self.render_into(mesh, cam, img, map);
        }
        let before = self.drawn.take();
        if let Some(b) = before {
            for y in b.y0..b.y1 {
                let row = y * w + b.x0..y * w + b.x1;
                img[row.clone()].copy_from_slice(&self.background[row.clone()]);
                self.depth[row].fill(f32::INFINITY);
            }
        }
        self.draw(mesh, cam, img, &map);
        self.changed = match (before, self.drawn) {
            (Some(a), Some(b)) => Some(a.union(b)),
            (a, b) => a.or(b),
        };
    }

    /// The pixels the last render may have changed (`x0, x1, y0, y1`, ends exclusive); None when
    /// it changed none. Outside them the image is as before.
    pub fn changed(&self) -> Option<(usize, usize, usize, usize)> {
        self.changed.map(|b| (b.x0, b.x1, b.y0, b.y1))
    }

    /// The mesh's faces over the image, through the depth buffer; `drawn` grows to cover them.
    fn draw(&mut self, mesh: &Mesh, cam: &Camera, img: &mut [f32], map: &impl Fn(f64) -> f32) {
        let sh = self.shading;
        if sh.smooth {
            let id = (std::ptr::from_ref(mesh) as usize, mesh.parts.iter().map(|p| p.triangles.len()).sum());
            if self.normals_of != id || self.normals.0.len() != mesh.parts.len() {
                self.normals = VertexNormals::of(mesh);
                self.normals_of = id;
            }
        }
        let (w, h) = (self.width as usize, self.height as usize);
        let (cx, cy) = self.centre();
        let l = sh.light;
        let light = norm([0, 1, 2].map(|a| l[0] * cam.right[a] + l[1] * cam.up[a] - l[2] * cam.fwd[a]));
        let tex = sh.texture;
        for (pi, part) in mesh.parts.iter().enumerate() {
            let lit = |n: V3| part.albedo * (sh.ambient + (1.0 - sh.ambient) * sh.intensity * dot(n, light).max(0.0));
            // A closed part hides its back faces, whatever the shading says.
            let cull = part.closed || !sh.two_sided;
            'tri: for (ti, tri) in part.triangles.iter().enumerate() {
                let raw = cross(sub(tri[1], tri[0]), sub(tri[2], tri[0]));
                let front = dot(raw, sub(cam.pos, tri[0])) > 0.0;
                if cull && !front {
                    continue; // back face
                }
                // Projected before shading: most faces of a large mesh cover no pixel centre.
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
                let Some(pixels) = PixelBox::of(&s, w, h) else { continue };
                self.drawn = Some(self.drawn.map_or(pixels, |d| d.union(pixels)));
                let facing = if front { 1.0 } else { -1.0 };
                let shade = lit(norm(raw).map(|c| c * facing));
                // Smooth: the corners' intensities, interpolated per pixel (Gouraud).
                let corner = if sh.smooth { self.normals.0[pi][ti].map(|vn| lit(vn.map(|c| c * facing))) } else { [shade; 3] };
                let gouraud = corner[0] != corner[1] || corner[1] != corner[2];
                // Stored values: plain, and the two checker phases when textured; mapped only
                // when used (the simulator's map is a logarithm).
                let vals = match (gouraud, tex > 0.0) {
                    (true, _) => [0.0; 3],
                    (false, false) => [map(shade.clamp(0.0, 1.0)), 0.0, 0.0],
                    (false, true) => [map(shade.clamp(0.0, 1.0)), map((shade * (1.0 + tex)).clamp(0.0, 1.0)), map((shade * (1.0 - tex)).clamp(0.0, 1.0))],
                };
                self.fill_triangle(Triangle { screen: &s, pixels, world: tri, area }, Shades { vals, corner, gouraud, tex }, img, map);
            }
        }
    }

    /// The principal point, pixels.
    fn centre(&self) -> (f64, f64) {
        (f64::from(self.width) / 2.0 + self.offset.0, f64::from(self.height) / 2.0 + self.offset.1)
    }

    /// The background: flat, or a checkerboard fixed to the camera (the same image at every pose).
    fn background(&self, img: &mut [f32], map: &impl Fn(f64) -> f32) {
        let sh = self.shading;
        let (w, h) = (self.width as usize, self.height as usize);
        let (cx, cy) = self.centre();
        let bg = [map((sh.background * 1.4).min(1.0)), map(sh.background * 0.6)];
        if sh.textured_background {
            for y in 0..h {
                for x in 0..w {
                    // The view ray in the camera's frame: the same for every pose of the orbit.
                    let (dx, dy) = ((x as f64 + 0.5 - cx) / self.focal, (cy - y as f64 - 0.5) / self.focal);
                    img[y * w + x] = if checker(norm([dx, dy, 1.0]), 6.0) > 0.0 { bg[0] } else { bg[1] };
                }
            }
        } else {
            img.fill(map(sh.background));
        }
    }

    /// Rasterises one projected triangle into the depth buffer and `img`.
    fn fill_triangle(&mut self, triangle: Triangle, shades: Shades, img: &mut [f32], map: &impl Fn(f64) -> f32) {
        let w = self.width as usize;
        let Triangle { screen: s, pixels, world: tri, area } = triangle;
        let Shades { vals, corner, gouraud, tex } = shades;
        let PixelBox { x0, x1, y0, y1 } = pixels;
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
                    let phase = if tex > 0.0 {
                        // Perspective-correct world position of the pixel.
                        let p = [0, 1, 2].map(|a| (w0 * s[0][2] * tri[0][a] + w1 * s[1][2] * tri[1][a] + w2 * s[2][2] * tri[2][a]) * z);
                        if checker(p, 10.0) > 0.0 { 1 } else { 2 }
                    } else {
                        0
                    };
                    img[i] = if gouraud {
                        let g = (w0 * s[0][2] * corner[0] + w1 * s[1][2] * corner[1] + w2 * s[2][2] * corner[2]) * z;
                        let t = [1.0, 1.0 + tex, 1.0 - tex][phase];
                        map((g * t).clamp(0.0, 1.0))
                    } else {
                        vals[phase]
                    };
                }
            }
        }
    }
}

/// The pixels whose centres lie in a projected triangle's bounding box: the only ones it can cover.
#[derive(Debug, Clone, Copy)]
struct PixelBox {
    x0: usize,
    x1: usize,
    y0: usize,
    y1: usize,
}

impl PixelBox {
    fn union(self, o: Self) -> Self {
        Self { x0: self.x0.min(o.x0), x1: self.x1.max(o.x1), y0: self.y0.min(o.y0), y1: self.y1.max(o.y1) }
    }

    /// None when no pixel centre of the `w` x `h` image is inside the box (a face smaller than a
    /// pixel, or off the image).
    fn of(s: &[[f64; 3]; 3], w: usize, h: usize) -> Option<Self> {
        // Pixel k's centre is k + 0.5: the first and one past the last centre in [lo, hi].
        let span = |a: usize, n: usize| {
            let (lo, hi) = s.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| (lo.min(p[a]), hi.max(p[a])));
            let first = (lo - 0.5).ceil().max(0.0);
            let end = ((hi - 0.5).floor() + 1.0).clamp(0.0, n as f64);
            (first < end).then_some((first as usize, end as usize))
        };
        let ((x0, x1), (y0, y1)) = (span(0, w)?, span(1, h)?);
        Some(Self { x0, x1, y0, y1 })
    }
}

/// A face as the rasteriser takes it: `screen` is pixel x, y and 1/z per corner, `pixels` the
/// pixel centres it may cover, `world` its corners for the texture, `area` its signed screen area.
struct Triangle<'a> {
    screen: &'a [[f64; 3]; 3],
    pixels: PixelBox,
    world: &'a [V3; 3],
    area: f64,
}

/// How one triangle's pixels are shaded: flat values (plain and the two checker phases), or the
/// corners' intensities interpolated (Gouraud).
struct Shades {
    vals: [f32; 3],
    corner: [f64; 3],
    gouraud: bool,
    tex: f64,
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
        r.shading.texture = 0.3;
        let tex = r.render(&m, &cam);
        let distinct: std::collections::BTreeSet<u32> = tex.iter().map(|v| v.to_bits()).collect();
        let plain: std::collections::BTreeSet<u32> = img.iter().map(|v| v.to_bits()).collect();
        assert!(distinct.len() > plain.len());
    }

    #[test]
    fn smooth_shading_keeps_box_edges_and_rounds_spheres() {
        let (mut cube, mut ball) = (Mesh::default(), Mesh::default());
        cube.cuboid([0.0; 3], [0.25; 3], IDENTITY, 1.0);
        ball.ellipsoid([0.0; 3], [0.4; 3], IDENTITY, 1.0);
        let cam = Camera::orbit(0.3, 0.4, 2.4);
        let render = |m: &Mesh, smooth: bool| {
            let mut r = Renderer::new(64, 64, 40.0);
            r.shading.smooth = smooth;
            r.render(m, &cam)
        };
        let levels = |img: &[f32]| img.iter().map(|v| v.to_bits()).collect::<std::collections::BTreeSet<u32>>().len();
        // Neighbouring object pixels with the very same value: most of them when flat.
        let equal_neighbours = |img: &[f32]| img.windows(2).filter(|w| w[0] != BACKGROUND && w[1] != BACKGROUND && w[0] == w[1]).count();
        // A box has three visible faces (plus background) either way; a sphere turns smooth.
        assert_eq!(render(&cube, true), render(&cube, false));
        assert_eq!(levels(&render(&cube, true)), 4);
        let (flat, smooth) = (equal_neighbours(&render(&ball, false)), equal_neighbours(&render(&ball, true)));
        assert!(flat > 5 * smooth, "{flat} vs {smooth}");
    }

    #[test]
    fn two_sided_faces_render_a_mesh_with_flipped_winding_whole() {
        let mut m = Mesh::default();
        m.cuboid([0.0; 3], [0.25; 3], IDENTITY, 1.0);
        let mut flipped = m.clone();
        for t in &mut flipped.parts[0].triangles {
            t.swap(1, 2);
        }
        // Wound inward, as a loaded mesh may be: not a closed part.
        flipped.parts[0].closed = false;
        let cam = Camera::orbit(0.3, 0.4, 2.4);
        let mut r = Renderer::new(64, 64, 40.0);
        let object = |img: &[f32]| img.iter().filter(|&&v| v != BACKGROUND).count();
        let want = object(&r.render(&m, &cam));
        let one_sided = r.render(&flipped, &cam);
        // One-sided, the flipped box shows its far faces from inside, shaded wrongly.
        assert!(one_sided.iter().zip(&r.render(&m, &cam)).filter(|(x, y)| x != y).count() > want / 4);
        r.shading.two_sided = true;
        let (a, b) = (r.render(&flipped, &cam), r.render(&m, &cam));
        assert!(want > 300);
        assert_eq!(object(&a), want);
        // Only pixels on the silhouette, where a back face ties with a front one, may differ.
        assert!(a.iter().zip(&b).filter(|(x, y)| x != y).count() < want / 50);
    }
}
