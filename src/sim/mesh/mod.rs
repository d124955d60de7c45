//! Triangle meshes: primitives, ShapeNet-style normalisation, voxelisation, and loading real meshes
//! (OBJ, OFF, PLY, STL).
//!
//! Voxelisation rule (the ground truth), as ShapeNet's binvox grids and SynthEVox3D are made: the
//! grid covers the unit cube [-0.5, 0.5]^3 with n^3 voxels, and a voxel is occupied when the surface
//! passes through it (triangle/box overlap, Akenine-Moller's separating-axis test; a face that only
//! touches a voxel's boundary does not count) or when its centre is inside the solid (the filled
//! interior). So wings, legs and sails thinner than a voxel still exist in the grid. "Inside" is
//! decided by ray parity along +z for each (x, y) column of voxel centres, so a closed (watertight)
//! mesh fills exactly, holes included; a union of parts is filled part by part and OR-ed (parity
//! would cancel overlaps). Voxel (x, y, z) is at index (x * n + y) * n + z, the order of
//! evox_msgs/msg/VoxelGrid.

mod ply;

use std::path::{Path, PathBuf};

pub type V3 = [f64; 3];

pub(crate) fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
pub(crate) fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
pub(crate) fn cross(a: V3, b: V3) -> V3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
pub(crate) fn norm(a: V3) -> V3 {
    let l = dot(a, a).sqrt().max(1e-12);
    [a[0] / l, a[1] / l, a[2] / l]
}

/// A triangle mesh with one albedo.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Part {
    pub triangles: Vec<[V3; 3]>,
    pub albedo: f64,
    /// The faces enclose a volume and are wound outward (counter-clockwise seen from outside), so
    /// a face seen from behind is hidden and never drawn. The simulator's shapes are; a loaded
    /// mesh's surfaces are where [`Indexed::orient`] finds them so.
    pub closed: bool,
}

/// An object: a union of closed parts.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mesh {
    pub parts: Vec<Part>,
}

/// A rotation as a 3x3 matrix (rows).
pub type Rot = [[f64; 3]; 3];

pub const IDENTITY: Rot = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// Rotation by `a` radians about x, y or z (axis 0, 1, 2).
pub fn rotation(axis: usize, a: f64) -> Rot {
    let (s, c) = a.sin_cos();
    match axis {
        0 => [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]],
        1 => [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]],
        _ => [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]],
    }
}

fn apply(r: &Rot, v: V3) -> V3 {
    [dot(r[0], v), dot(r[1], v), dot(r[2], v)]
}

/// The rotation `a` after `b`.
pub fn compose(a: Rot, b: Rot) -> Rot {
    let col = |j: usize| [b[0][j], b[1][j], b[2][j]];
    a.map(|row| [dot(row, col(0)), dot(row, col(1)), dot(row, col(2))])
}

impl Mesh {
    fn push(&mut self, triangles: Vec<[V3; 3]>, albedo: f64) {
        self.parts.push(Part { triangles, albedo, closed: true });
    }

    /// A box with half extents `half`, rotated by `rot`, at `centre`.
    pub fn cuboid(&mut self, centre: V3, half: V3, rot: Rot, albedo: f64) {
        let c = |sx: f64, sy: f64, sz: f64| {
            let p = apply(&rot, [sx * half[0], sy * half[1], sz * half[2]]);
            [centre[0] + p[0], centre[1] + p[1], centre[2] + p[2]]
        };
        let faces = [
            [c(1., -1., -1.), c(1., 1., -1.), c(1., 1., 1.), c(1., -1., 1.)],
            [c(-1., -1., 1.), c(-1., 1., 1.), c(-1., 1., -1.), c(-1., -1., -1.)],
            [c(-1., 1., -1.), c(-1., 1., 1.), c(1., 1., 1.), c(1., 1., -1.)],
            [c(-1., -1., 1.), c(-1., -1., -1.), c(1., -1., -1.), c(1., -1., 1.)],
            [c(-1., -1., 1.), c(1., -1., 1.), c(1., 1., 1.), c(-1., 1., 1.)],
            [c(1., -1., -1.), c(-1., -1., -1.), c(-1., 1., -1.), c(1., 1., -1.)],
        ];
        let tris = faces.iter().flat_map(|f| [[f[0], f[1], f[2]], [f[0], f[2], f[3]]]).collect();
        self.push(tris, albedo);
    }

    /// A frustum (cylinder when `r0 == r1`) along the local y axis from -h to +h, radius r0 at the
    /// bottom and r1 at the top, rotated by `rot`, at `centre`.
    pub fn frustum(&mut self, centre: V3, r0: f64, r1: f64, h: f64, rot: Rot, albedo: f64) {
        const SEG: usize = 24;
        let at = |r: f64, y: f64, k: usize| {
            let a = std::f64::consts::TAU * k as f64 / SEG as f64;
            let p = apply(&rot, [r * a.cos(), y, -r * a.sin()]);
            [centre[0] + p[0], centre[1] + p[1], centre[2] + p[2]]
        };
        let (bot, top) = (apply(&rot, [0.0, -h, 0.0]), apply(&rot, [0.0, h, 0.0]));
        let (bot, top) = ([centre[0] + bot[0], centre[1] + bot[1], centre[2] + bot[2]], [centre[0] + top[0], centre[1] + top[1], centre[2] + top[2]]);
        let mut t = Vec::with_capacity(SEG * 4);
        for k in 0..SEG {
            let (a0, a1) = (at(r0, -h, k), at(r0, -h, k + 1));
            let (b0, b1) = (at(r1, h, k), at(r1, h, k + 1));
            t.push([a0, a1, b1]);
            t.push([a0, b1, b0]);
            t.push([top, b0, b1]);
            t.push([bot, a1, a0]);
        }
        self.push(t, albedo);
    }

    /// An ellipsoid with semi-axes `r`, rotated by `rot`, at `centre`.
    pub fn ellipsoid(&mut self, centre: V3, r: V3, rot: Rot, albedo: f64) {
        // Fine enough that the inscribed polyhedron loses < 1% of the volume.
        const LAT: usize = 32;
        const LON: usize = 64;
        let at = |i: usize, k: usize| {
            let th = std::f64::consts::PI * i as f64 / LAT as f64;
            let ph = std::f64::consts::TAU * k as f64 / LON as f64;
            let p = apply(&rot, [r[0] * th.sin() * ph.cos(), r[1] * th.cos(), -r[2] * th.sin() * ph.sin()]);
            [centre[0] + p[0], centre[1] + p[1], centre[2] + p[2]]
        };
        let mut t = Vec::new();
        for i in 0..LAT {
            for k in 0..LON {
                let (a, b, c, d) = (at(i, k), at(i + 1, k), at(i + 1, k + 1), at(i, k + 1));
                if i != 0 {
                    t.push([a, b, d]);
                }
                if i != LAT - 1 {
                    t.push([d, b, c]);
                }
            }
        }
        self.push(t, albedo);
    }

    /// A torus about the local y axis (ring radius `ring`, tube radius `tube`), rotated by `rot`,
    /// at `centre`: a solid with a hole through it.
    pub fn torus(&mut self, centre: V3, ring: f64, tube: f64, rot: Rot, albedo: f64) {
        const U: usize = 48;
        const V: usize = 16;
        let at = |i: usize, k: usize| {
            // Indices wrap exactly, so the seams share their vertices bit for bit.
            let (u, v) = (std::f64::consts::TAU * (i % U) as f64 / U as f64, std::f64::consts::TAU * (k % V) as f64 / V as f64);
            let rr = ring + tube * v.cos();
            let p = apply(&rot, [rr * u.cos(), tube * v.sin(), -rr * u.sin()]);
            [centre[0] + p[0], centre[1] + p[1], centre[2] + p[2]]
        };
        let mut t = Vec::with_capacity(U * V * 2);
        for i in 0..U {
            // The tube's axis at this ring angle: faces point away from it.
            let u = std::f64::consts::TAU * (i as f64 + 0.5) / U as f64;
            let axis = apply(&rot, [ring * u.cos(), 0.0, -ring * u.sin()]);
            let axis = [centre[0] + axis[0], centre[1] + axis[1], centre[2] + axis[2]];
            for k in 0..V {
                for mut tri in [[at(i, k), at(i + 1, k), at(i + 1, k + 1)], [at(i, k), at(i + 1, k + 1), at(i, k + 1)]] {
                    let n = cross(sub(tri[1], tri[0]), sub(tri[2], tri[0]));
                    let mid = [0, 1, 2].map(|a| (tri[0][a] + tri[1][a] + tri[2][a]) / 3.0);
                    if dot(n, sub(mid, axis)) < 0.0 {
                        tri.swap(1, 2);
                    }
                    t.push(tri);
                }
            }
        }
        self.push(t, albedo);
    }

    /// Axis-aligned bounds (min, max) of all vertices.
    pub fn bounds(&self) -> (V3, V3) {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for v in self.parts.iter().flat_map(|p| p.triangles.iter().flatten()) {
            for a in 0..3 {
                lo[a] = lo[a].min(v[a]);
                hi[a] = hi[a].max(v[a]);
            }
        }
        (lo, hi)
    }

    /// ShapeNet-style normalisation: bounding box centred at the origin, largest extent 1, so the
    /// object fits the unit cube [-0.5, 0.5]^3.
    pub fn normalise(&mut self) {
        let (lo, hi) = self.bounds();
        let centre = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0, (lo[2] + hi[2]) / 2.0];
        let extent = (0..3).map(|a| hi[a] - lo[a]).fold(0.0, f64::max).max(1e-12);
        for v in self.parts.iter_mut().flat_map(|p| p.triangles.iter_mut().flatten()) {
            for a in 0..3 {
                v[a] = (v[a] - centre[a]) / extent;
            }
        }
    }

    /// n^3 occupancy (see the module doc for the rule and the order).
    pub fn voxelize(&self, n: usize) -> Vec<u8> {
        let mut grid = vec![0u8; n * n * n];
        for part in &self.parts {
            fill_interior(&part.triangles, n, &mut grid);
            mark_surface(&part.triangles, n, &mut grid);
        }
        grid
    }

    /// The mesh turned by `quarter_turns` x 90 degrees about +y (right-handed: +z towards +x).
    pub fn turned_about_y(&self, quarter_turns: i32) -> Self {
        self.rotated(rotation(1, f64::from(quarter_turns) * std::f64::consts::FRAC_PI_2))
    }

    /// The mirror image (x -> -x), its faces wound again so that they still face outward.
    pub fn mirrored_x(&self) -> Self {
        let mut m = self.clone();
        let flip = |v: V3| [-v[0], v[1], v[2]];
        for t in m.parts.iter_mut().flat_map(|p| p.triangles.iter_mut()) {
            *t = [flip(t[0]), flip(t[2]), flip(t[1])];
        }
        m
    }

    /// The mesh rotated by `r` about the origin.
    pub fn rotated(&self, r: Rot) -> Self {
        let mut m = self.clone();
        for v in m.parts.iter_mut().flat_map(|p| p.triangles.iter_mut().flatten()) {
            *v = apply(&r, *v);
        }
        m
    }
}

/// An n^3 grid (index (x * n + y) * n + z) mirrored in x (x -> n - 1 - x), as [`Mesh::mirrored_x`]
/// mirrors the object: the label of a mirrored scan ([`crate::model::mirror_input`]).
pub fn mirror_grid_x<T: Copy>(grid: &[T], n: usize) -> Vec<T> {
    grid.chunks_exact(n * n).rev().flatten().copied().collect()
}

/// An n^3 grid (index (x * n + y) * n + z) turned by `quarter_turns` x 90 degrees about +y, the
/// same turn as [`Mesh::turned_about_y`]: exact, since the grid is centred on the axis.
pub fn turn_grid_about_y<T: Copy>(grid: &[T], n: usize, quarter_turns: i32) -> Vec<T> {
    let k = quarter_turns.rem_euclid(4);
    let last = n - 1;
    let mut out = grid.to_vec();
    for x in 0..n {
        for y in 0..n {
            for z in 0..n {
                // Rotation about y by +90: (x, z) -> (z, -x) in centred coordinates.
                let (tx, tz) = match k {
                    0 => (x, z),
                    1 => (z, last - x),
                    2 => (last - x, last - z),
                    _ => (last - z, x),
                };
                out[(tx * n + y) * n + tz] = grid[(x * n + y) * n + z];
            }
        }
    }
    out
}

/// Marks every voxel whose box the triangles pass through (see the module doc).
fn mark_surface(tris: &[[V3; 3]], n: usize, grid: &mut [u8]) {
    let size = 1.0 / n as f64;
    let half = size / 2.0;
    let cell = |c: f64| ((c + 0.5) * n as f64).floor().clamp(0.0, n as f64 - 1.0) as usize;
    for t in tris {
        let lo: [usize; 3] = std::array::from_fn(|a| cell(t[0][a].min(t[1][a]).min(t[2][a])));
        let hi: [usize; 3] = std::array::from_fn(|a| cell(t[0][a].max(t[1][a]).max(t[2][a])));
        for x in lo[0]..=hi[0] {
            for y in lo[1]..=hi[1] {
                for z in lo[2]..=hi[2] {
                    let i = (x * n + y) * n + z;
                    if grid[i] == 0 {
                        let c = [x, y, z].map(|k| -0.5 + (k as f64 + 0.5) * size);
                        if triangle_overlaps_box(t, c, half) {
                            grid[i] = 1;
                        }
                    }
                }
            }
        }
    }
}

/// Akenine-Moller's separating-axis test of a triangle against the cube of centre `c` and half edge
/// `h`. Touching (a separation of exactly zero) counts as apart.
fn triangle_overlaps_box(t: &[V3; 3], c: V3, h: f64) -> bool {
    let v = [sub(t[0], c), sub(t[1], c), sub(t[2], c)];
    let apart = |axis: V3| {
        let p = v.map(|q| dot(q, axis));
        let r = h * (axis[0].abs() + axis[1].abs() + axis[2].abs());
        let (min, max) = (p[0].min(p[1]).min(p[2]), p[0].max(p[1]).max(p[2]));
        min >= r || max <= -r
    };
    let edges = [sub(v[1], v[0]), sub(v[2], v[1]), sub(v[0], v[2])];
    let unit = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for a in unit {
        if apart(a) {
            return false;
        }
    }
    let normal = cross(edges[0], edges[1]);
    if dot(normal, normal) > 0.0 && apart(normal) {
        return false;
    }
    for e in edges {
        for a in unit {
            let axis = cross(a, e);
            if dot(axis, axis) > 1e-30 && apart(axis) {
                return false;
            }
        }
    }
    true
}

/// ORs the parity fill (voxel centres inside) of one closed triangle set into `grid`.
fn fill_interior(tris: &[[V3; 3]], n: usize, grid: &mut [u8]) {
    let centre = |i: usize| -0.5 + (i as f64 + 0.5) / n as f64;
    let index = |c: f64| ((c + 0.5) * n as f64 - 0.5).round() as i64;
    let mut hits: Vec<Vec<f64>> = vec![Vec::new(); n * n];
    // The ray origin is nudged off the voxel-centre lattice so it never passes exactly through an
    // edge or vertex of axis-aligned geometry (which would count a crossing twice or not at all).
    const NUDGE: [f64; 2] = [1.3e-7, 0.7e-7];
    for t in tris {
        let (xs, ys) = ([t[0][0], t[1][0], t[2][0]], [t[0][1], t[1][1], t[2][1]]);
        let x0 = index(xs.iter().cloned().fold(f64::INFINITY, f64::min)).max(0);
        let x1 = index(xs.iter().cloned().fold(f64::NEG_INFINITY, f64::max)).min(n as i64 - 1);
        let y0 = index(ys.iter().cloned().fold(f64::INFINITY, f64::min)).max(0);
        let y1 = index(ys.iter().cloned().fold(f64::NEG_INFINITY, f64::max)).min(n as i64 - 1);
        let det = (t[1][0] - t[0][0]) * (t[2][1] - t[0][1]) - (t[2][0] - t[0][0]) * (t[1][1] - t[0][1]);
        if det.abs() < 1e-15 {
            continue; // edge-on to the ray: no crossing
        }
        for ix in x0..=x1 {
            for iy in y0..=y1 {
                let (px, py) = (centre(ix as usize) + NUDGE[0], centre(iy as usize) + NUDGE[1]);
                let l1 = ((px - t[0][0]) * (t[2][1] - t[0][1]) - (t[2][0] - t[0][0]) * (py - t[0][1])) / det;
                let l2 = ((t[1][0] - t[0][0]) * (py - t[0][1]) - (px - t[0][0]) * (t[1][1] - t[0][1])) / det;
                let l0 = 1.0 - l1 - l2;
                if l0 < 0.0 || l1 < 0.0 || l2 < 0.0 {
                    continue;
                }
                hits[ix as usize * n + iy as usize].push(l0 * t[0][2] + l1 * t[1][2] + l2 * t[2][2]);
            }
        }
    }
    for (col, zs) in hits.iter_mut().enumerate() {
        if zs.len() < 2 {
            continue;
        }
        zs.sort_by(f64::total_cmp);
        for pair in zs.chunks_exact(2) {
            for iz in 0..n {
                let z = centre(iz);
                if z > pair[0] && z < pair[1] {
                    grid[col * n + iz] = 1;
                }
            }
        }
    }
}

/// Why a mesh file could not be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MeshError {
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: unknown mesh format (use .obj, .off, .ply or .stl)")]
    Format { path: PathBuf },
    #[error("{path}: the mesh has no triangles")]
    Empty { path: PathBuf },
    #[error("{path}: {size} bytes, over the limit of {MAX_MESH_BYTES} bytes for a mesh file")]
    TooLarge { path: PathBuf, size: u64 },
    #[error("{path}: the faces' area is {ratio:.0} times that of the mesh's bounding box (at most {MAX_AREA_RATIO}): a soup of overlapping faces, whose every view would draw each pixel that many times")]
    Soup { path: PathBuf, ratio: f64 },
}

/// The most surface a mesh may have, in multiples of its bounding box's surface: a solid has
/// less than one, a detailed scan a few, foliage tens. Rendering costs the area drawn, so a soup of
/// large overlapping faces (say 100,000 random triangles across the box) would take hours a scan.
pub const MAX_AREA_RATIO: f64 = 200.0;

/// The up axis of a mesh file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum UpAxis {
    X,
    Y,
    Z,
}

/// Loads a mesh file whose `up` axis points up, turned so that up is +y (the object convention)
/// and normalised; with what loading did to its faces.
pub fn load_upright(path: &Path, up: UpAxis) -> Result<(Mesh, LoadReport), MeshError> {
    let (m, report) = load_reporting(path)?;
    let mut m = match up {
        UpAxis::Y => m,
        UpAxis::Z => m.rotated(rotation(0, -std::f64::consts::FRAC_PI_2)),
        UpAxis::X => m.rotated(rotation(2, std::f64::consts::FRAC_PI_2)),
    };
    m.normalise();
    Ok((m, report))
}

/// The most faces a mesh is rendered with. Larger meshes are simplified to this at load, by
/// vertex clustering: render time grows with the faces, and at this size neither the 32^3 ground
/// truth nor a 256-pixel view sees the difference.
pub const MAX_FACES: usize = 100_000;

/// The largest mesh file read, bytes; larger ones are refused before reading (memory grows with
/// the file: under 1 GiB resident for a 100 MB OBJ).
pub const MAX_MESH_BYTES: u64 = 256 << 20;

/// The most border edges of a hole in a closed surface, and the share of its face edges that may
/// be shared by more than two faces: see [`Indexed::orient`].
pub const MAX_HOLE_EDGES: u32 = 12;
pub const SEAM_EDGES: f64 = 0.01;

/// The borders of a mesh's holes (edges of one face), joined where they share a vertex.
struct Holes {
    parent: Vec<u32>,
    /// Border edges per joined border, at its root.
    edges: Vec<u32>,
}

impl Holes {
    fn new(vertices: usize) -> Self {
        Self { parent: (0..vertices as u32).collect(), edges: vec![0; vertices] }
    }

    fn root(&mut self, mut v: u32) -> u32 {
        while self.parent[v as usize] != v {
            let up = self.parent[self.parent[v as usize] as usize];
            self.parent[v as usize] = up;
            v = up;
        }
        v
    }

    fn edge(&mut self, a: u32, b: u32) {
        let (ra, rb) = (self.root(a), self.root(b));
        if ra != rb {
            self.parent[rb as usize] = ra;
            self.edges[ra as usize] += self.edges[rb as usize];
        }
        self.edges[ra as usize] += 1;
    }

    /// The border edges joined with vertex `v`'s.
    fn size(&mut self, v: u32) -> u32 {
        let r = self.root(v);
        self.edges[r as usize]
    }
}

/// A mesh as files hold it: shared vertices, and faces that index them.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct Indexed {
    pub positions: Vec<V3>,
    pub faces: Vec<[u32; 3]>,
}

/// What loading did to a mesh file's faces.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LoadReport {
    pub faces_in_file: usize,
    /// Faces that repeat a vertex or have no area.
    pub degenerate: usize,
    /// Faces with the same three vertices as another (in any order).
    pub duplicate: usize,
    /// Faces after simplification to [`MAX_FACES`] (the same as before when it was not needed).
    pub faces: usize,
    /// Of those, the faces of closed surfaces ([`Indexed::orient`]): drawn from the front only.
    pub closed: usize,
}

impl Indexed {
    /// Drops degenerate and duplicate faces; returns (degenerate, duplicate).
    pub fn clean(&mut self) -> (usize, usize) {
        let p = &self.positions;
        let before = self.faces.len();
        self.faces.retain(|f| {
            let (a, b, c) = (p[f[0] as usize], p[f[1] as usize], p[f[2] as usize]);
            let (e1, e2) = (sub(b, a), sub(c, a));
            let n = cross(e1, e2);
            // sin^2 of the angle at `a` over 1e-20: a line, not a triangle.
            three_corners(f) && dot(n, n) > 1e-20 * dot(e1, e1) * dot(e2, e2)
        });
        let degenerate = before - self.faces.len();
        let duplicate = dedup_faces(&mut self.faces);
        (degenerate, duplicate)
    }

    /// Vertex clustering on ever coarser grids (1024 cells across the largest extent, then 0.7
    /// times that, ...) until at most `budget` faces are left: the vertices of a cell merge at their mean, and
    /// faces that lose a corner or repeat another go.
    pub fn simplify(&mut self, budget: usize) {
        if self.faces.len() <= budget || self.positions.is_empty() {
            return;
        }
        let (lo, hi) = self.positions.iter().fold(([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]), |(lo, hi), v| (std::array::from_fn(|a| lo[a].min(v[a])), std::array::from_fn(|a| hi[a].max(v[a]))));
        let extent = (0..3).map(|a| hi[a] - lo[a]).fold(0.0, f64::max).max(1e-12);
        let mut cells = 1024u64;
        loop {
            let coarse = self.clustered(lo, extent, cells);
            if coarse.faces.len() <= budget || cells <= 4 {
                *self = coarse;
                return;
            }
            cells = cells * 7 / 10;
        }
    }

    /// The mesh with its vertices merged per cell of a `cells`^3 grid over the bounds.
    fn clustered(&self, lo: V3, extent: f64, cells: u64) -> Self {
        let q = |x: f64, a: usize| (((x - lo[a]) / extent * cells as f64) as u64).min(cells - 1);
        let mut index: std::collections::HashMap<u64, u32> = std::collections::HashMap::new();
        let mut sums: Vec<(V3, u32)> = Vec::new();
        let remap: Vec<u32> = self
            .positions
            .iter()
            .map(|v| {
                let key = q(v[0], 0) + cells * (q(v[1], 1) + cells * q(v[2], 2));
                let i = *index.entry(key).or_insert_with(|| {
                    sums.push(([0.0; 3], 0));
                    (sums.len() - 1) as u32
                });
                let s = &mut sums[i as usize];
                s.0 = [s.0[0] + v[0], s.0[1] + v[1], s.0[2] + v[2]];
                s.1 += 1;
                i
            })
            .collect();
        let mut faces: Vec<[u32; 3]> = self.faces.iter().map(|f| f.map(|i| remap[i as usize])).filter(three_corners).collect();
        dedup_faces(&mut faces);
        let positions = sums.into_iter().map(|(s, n)| s.map(|c| c / f64::from(n))).collect();
        Self { positions, faces }
    }

    /// A UV sphere of radius `r` about the origin, of `lat` x `lon` quads (two triangles each; the
    /// poles' rings of collapsed triangles are left in): a mesh of a chosen size, for tests and
    /// benches.
    pub fn uv_sphere(lat: u32, lon: u32, r: f64) -> Self {
        let mut m = Self::default();
        for i in 0..=lat {
            for k in 0..lon {
                let (th, ph) = (std::f64::consts::PI * f64::from(i) / f64::from(lat), std::f64::consts::TAU * f64::from(k) / f64::from(lon));
                m.positions.push([r * th.sin() * ph.cos(), r * th.cos(), r * th.sin() * ph.sin()]);
            }
        }
        let at = |i: u32, k: u32| i * lon + k % lon;
        for i in 0..lat {
            for k in 0..lon {
                m.faces.push([at(i, k), at(i + 1, k), at(i + 1, k + 1)]);
                m.faces.push([at(i, k), at(i + 1, k + 1), at(i, k + 1)]);
            }
        }
        m
    }

    /// The faces' total area over the surface of their bounding box.
    pub fn area_ratio(&self) -> f64 {
        let (lo, hi) = self.positions.iter().fold(([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]), |(lo, hi), v| (std::array::from_fn(|a| lo[a].min(v[a])), std::array::from_fn(|a| hi[a].max(v[a]))));
        let e: [f64; 3] = std::array::from_fn(|a| (hi[a] - lo[a]).max(0.0));
        let box_area = 2.0 * (e[0] * e[1] + e[1] * e[2] + e[2] * e[0]);
        let p = |i: u32| self.positions[i as usize];
        let area: f64 = self.faces.iter().map(|&[a, b, c]| cross(sub(p(b), p(a)), sub(p(c), p(a)))).map(|n| dot(n, n).sqrt() / 2.0).sum();
        if area == 0.0 { 0.0 } else { area / box_area.max(1e-300) }
    }

    pub fn triangles(&self) -> Vec<[V3; 3]> {
        self.faces.iter().map(|f| f.map(|i| self.positions[i as usize])).collect()
    }

    /// As parts of `albedo`: the closed surfaces ([`Self::orient`]), wound outward, and the rest.
    pub fn to_mesh(&self, albedo: f64) -> Mesh {
        let mut oriented = self.clone();
        let closed = oriented.orient();
        let part = |want: bool| {
            let triangles: Vec<[V3; 3]> = oriented.faces.iter().zip(&closed).filter(|f| *f.1 == want).map(|(f, _)| f.map(|i| oriented.positions[i as usize])).collect();
            (!triangles.is_empty()).then_some(Part { triangles, albedo, closed: want })
        };
        Mesh { parts: [part(true), part(false)].into_iter().flatten().collect() }
    }

    /// Winds the faces of each connected surface consistently (faces connect through edges that
    /// exactly two faces share), and those of each closed surface outward (a positive signed
    /// volume). A surface is closed when it is orientable, no hole in it is bordered by more than
    /// [`MAX_HOLE_EDGES`] edges, and at most [`SEAM_EDGES`] of its face edges are shared by
    /// more than two faces: vertex clustering leaves such pinholes and seams in a closed mesh,
    /// too small to see through, while an open sheet, tube or bowl has a long border. Returns,
    /// per face, whether its surface is closed.
    pub fn orient(&mut self) -> Vec<bool> {
        let n = self.faces.len();
        // Vertices at one position (to a billionth of the mesh's size) are one: files split
        // vertices along texture seams, STL never shares them.
        let size = self.positions.iter().flatten().fold(0.0f64, |m, c| m.max(c.abs())).max(1e-300);
        let mut first: std::collections::HashMap<[i64; 3], u32> = std::collections::HashMap::with_capacity(self.positions.len());
        let weld: Vec<u32> = self.positions.iter().enumerate().map(|(i, p)| *first.entry(p.map(|c| (c / size * 1e9).round() as i64)).or_insert(i as u32)).collect();
        // Every edge as (low vertex, high vertex, face, whether the face runs low -> high).
        let mut edges: Vec<(u32, u32, u32, bool)> = Vec::with_capacity(3 * n);
        for (fi, f) in self.faces.iter().enumerate() {
            for k in 0..3 {
                let (a, b) = (weld[f[k] as usize], weld[f[(k + 1) % 3] as usize]);
                edges.push((a.min(b), a.max(b), fi as u32, a < b));
            }
        }
        edges.sort_unstable();
        // Links between the two faces of a manifold edge: (other face, same direction), per face.
        let mut links: Vec<Vec<(u32, bool)>> = vec![Vec::new(); n];
        let mut seams = vec![0u32; n];
        let mut holes = Holes::new(self.positions.len());
        // Each border edge's vertex and face, for the size of its hole once all are joined.
        let mut borders = Vec::new();
        for group in edges.chunk_by(|a, b| (a.0, a.1) == (b.0, b.1)) {
            match group {
                [a, b] => {
                    links[a.2 as usize].push((b.2, a.3 == b.3));
                    links[b.2 as usize].push((a.2, a.3 == b.3));
                }
                [a] => {
                    holes.edge(a.0, a.1);
                    borders.push((a.0, a.2));
                }
                _ => group.iter().for_each(|e| seams[e.2 as usize] += 1),
            }
        }
        // Per face, the longest hole its edges border (0: none).
        let mut hole = vec![0u32; n];
        for (v, f) in borders {
            hole[f as usize] = hole[f as usize].max(holes.size(v));
        }
        let mut flip: Vec<Option<bool>> = vec![None; n];
        let mut closed = vec![false; n];
        let mut queue = Vec::new();
        for start in 0..n {
            if flip[start].is_some() {
                continue;
            }
            // One surface, breadth first: a neighbour running an edge the same way is flipped
            // relative to this face.
            let (mut members, mut orientable, mut seam_edges, mut widest_hole) = (vec![start], true, 0u64, 0u32);
            flip[start] = Some(false);
            queue.push(start);
            while let Some(f) = queue.pop() {
                seam_edges += u64::from(seams[f]);
                widest_hole = widest_hole.max(hole[f]);
                for &(g, same) in &links[f] {
                    let want = flip[f] != Some(same);
                    match flip[g as usize] {
                        None => {
                            flip[g as usize] = Some(want);
                            members.push(g as usize);
                            queue.push(g as usize);
                        }
                        Some(had) => orientable &= had == want,
                    }
                }
            }
            let wound: Vec<[u32; 3]> = members
                .iter()
                .map(|&f| {
                    let [a, b, c] = self.faces[f];
                    if flip[f] == Some(true) { [a, c, b] } else { [a, b, c] }
                })
                .collect();
            let volume: f64 = wound.iter().map(|f| f.map(|i| self.positions[i as usize])).map(|[a, b, c]| dot(a, cross(b, c))).sum();
            let is_closed = orientable && widest_hole <= MAX_HOLE_EDGES && seam_edges as f64 <= SEAM_EDGES * (3 * members.len()) as f64 && volume != 0.0;
            for (&f, w) in members.iter().zip(wound) {
                // An open surface keeps the winding it has: which side is out is unknown.
                if is_closed {
                    self.faces[f] = if volume < 0.0 { [w[0], w[2], w[1]] } else { w };
                }
                closed[f] = is_closed;
            }
        }
        closed
    }

    fn check_indices(&self) -> Result<(), String> {
        match self.faces.iter().flatten().find(|&&i| i as usize >= self.positions.len()) {
            Some(bad) => Err(format!("face refers to vertex {bad} of {}", self.positions.len())),
            None => Ok(()),
        }
    }
}

/// Whether a face names three different vertices.
fn three_corners(f: &[u32; 3]) -> bool {
    f[0] != f[1] && f[1] != f[2] && f[0] != f[2]
}

/// Sorts faces by their vertex set and drops repeats (keeping each one's winding); how many went.
fn dedup_faces(faces: &mut Vec<[u32; 3]>) -> usize {
    let key = |f: &[u32; 3]| {
        let mut k = *f;
        k.sort_unstable();
        k
    };
    let before = faces.len();
    faces.sort_unstable_by_key(key);
    faces.dedup_by(|a, b| key(a) == key(b));
    before - faces.len()
}

/// Loads a mesh file (OBJ, OFF, PLY, STL) as one part, normalised like ShapeNet's model_normalized.
pub fn load(path: &Path) -> Result<Mesh, MeshError> {
    load_reporting(path).map(|(m, _)| m)
}

/// [`load`], and what it did to the faces: degenerate and duplicate faces dropped, then simplified
/// to at most [`MAX_FACES`].
pub fn load_reporting(path: &Path) -> Result<(Mesh, LoadReport), MeshError> {
    let parse = |message: String| MeshError::Parse { path: path.into(), message };
    let io = |source| MeshError::Io { path: path.into(), source };
    let size = std::fs::metadata(path).map_err(io)?.len();
    if size > MAX_MESH_BYTES {
        return Err(MeshError::TooLarge { path: path.into(), size });
    }
    let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).unwrap_or_default();
    let mut mesh: Indexed = match ext.as_str() {
        "obj" => load_obj(path).map_err(parse)?,
        "stl" => {
            let mut f = std::fs::File::open(path).map_err(io)?;
            let s = stl_io::read_stl(&mut f).map_err(|e| parse(e.to_string()))?;
            let positions = s.vertices.iter().map(|p| [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])]).collect();
            Indexed { positions, faces: s.faces.iter().map(|t| t.vertices.map(|i| i as u32)).collect() }
        }
        "ply" => ply::load(path).map_err(parse)?,
        "off" => {
            let text = std::fs::read_to_string(path).map_err(io)?;
            parse_off(&text).map_err(parse)?
        }
        _ => return Err(MeshError::Format { path: path.into() }),
    };
    mesh.check_indices().map_err(parse)?;
    let faces_in_file = mesh.faces.len();
    let (degenerate, duplicate) = mesh.clean();
    // Before simplifying, which would only take long to leave a soup a soup.
    let ratio = mesh.area_ratio();
    if ratio > MAX_AREA_RATIO {
        return Err(MeshError::Soup { path: path.into(), ratio });
    }
    mesh.simplify(MAX_FACES);
    if mesh.faces.is_empty() {
        return Err(MeshError::Empty { path: path.into() });
    }
    let mut mesh = mesh.to_mesh(0.8);
    let closed = mesh.parts.iter().filter(|p| p.closed).map(|p| p.triangles.len()).sum();
    let report = LoadReport { faces_in_file, degenerate, duplicate, faces: mesh.parts.iter().map(|p| p.triangles.len()).sum(), closed };
    mesh.normalise();
    Ok((mesh, report))
}

/// Wavefront OBJ, read a line at a time into shared vertices and faces (`v` and `f` lines; `f`
/// corners as `v`, `v/vt`, `v//vn` or `v/vt/vn`, negative indices counting back; polygons as fans;
/// everything else ignored). Memory is that of the mesh, 24 bytes a vertex and 12 a triangle:
/// tobj, which this replaces, held about 145 bytes a face while it parsed, so that a 24 MB file of
/// 3 M faces needed 436 MB at once.
fn load_obj(path: &Path) -> Result<Indexed, String> {
    use std::io::BufRead;
    let mut f = std::io::BufReader::new(std::fs::File::open(path).map_err(|e| e.to_string())?);
    let (mut m, mut line, mut corners) = (Indexed::default(), String::new(), Vec::with_capacity(8));
    for n in 1.. {
        line.clear();
        if f.read_line(&mut line).map_err(|e| format!("line {n}: {e}"))? == 0 {
            break;
        }
        let mut tokens = line.split_whitespace();
        match tokens.next() {
            Some("v") => {
                let mut xyz = tokens.map(str::parse::<f64>);
                let mut c = || xyz.next().and_then(Result::ok).ok_or_else(|| format!("line {n}: a vertex needs x, y and z"));
                m.positions.push([c()?, c()?, c()?]);
            }
            Some("f") => {
                corners.clear();
                for t in tokens {
                    let i: i64 = t.split('/').next().and_then(|v| v.parse().ok()).ok_or_else(|| format!("line {n}: bad face corner {t:?}"))?;
                    let resolved = if i > 0 { i - 1 } else { m.positions.len() as i64 + i };
                    if i == 0 || resolved < 0 {
                        return Err(format!("line {n}: face corner {t:?} names no vertex"));
                    }
                    corners.push(resolved as usize);
                }
                // Vertices may come after the faces that use them: indices are checked at the end.
                fan(&corners, u32::MAX as usize, &mut m.faces).map_err(|e| format!("line {n}: {e}"))?;
            }
            _ => {}
        }
    }
    Ok(m)
}

/// Triangulates a polygon (as a fan) into `out`, checking its indices.
fn fan(idx: &[usize], vertices: usize, out: &mut Vec<[u32; 3]>) -> Result<(), String> {
    if let Some(&bad) = idx.iter().find(|&&i| i >= vertices || i > u32::MAX as usize) {
        return Err(format!("face refers to vertex {bad} of {vertices}"));
    }
    for k in 1..idx.len().saturating_sub(1) {
        out.push([idx[0] as u32, idx[k] as u32, idx[k + 1] as u32]);
    }
    Ok(())
}

/// Object File Format: `OFF`, then `V F E`, V vertex lines, F face lines `n i0 i1 ...`.
pub fn parse_off(text: &str) -> Result<Indexed, String> {
    let mut tokens = text.lines().map(|l| l.split('#').next().unwrap_or("")).flat_map(str::split_whitespace);
    let head = tokens.next().ok_or("empty file")?;
    let mut rest: Vec<&str> = Vec::new();
    if head != "OFF" {
        // Some writers glue the counts to the keyword: "OFF8 6 0".
        let counts = head.strip_prefix("OFF").ok_or("does not start with OFF")?;
        if !counts.is_empty() {
            rest.push(counts);
        }
    }
    let mut next = || -> Result<&str, String> { if rest.is_empty() { tokens.next().ok_or_else(|| "unexpected end of file".to_string()) } else { Ok(rest.remove(0)) } };
    let num = |s: &str| s.parse::<f64>().map_err(|_| format!("bad number {s:?}"));
    let int = |s: &str| s.parse::<usize>().map_err(|_| format!("bad count {s:?}"));
    let nv = int(next()?)?;
    let nf = int(next()?)?;
    let _ne = next()?;
    let mut positions = Vec::with_capacity(nv.min(text.len() / 6));
    for _ in 0..nv {
        positions.push([num(next()?)?, num(next()?)?, num(next()?)?]);
    }
    let mut faces = Vec::new();
    for _ in 0..nf {
        let k = int(next()?)?;
        let idx = (0..k).map(|_| next().and_then(&int)).collect::<Result<Vec<_>, _>>()?;
        fan(&idx, positions.len(), &mut faces)?;
    }
    Ok(Indexed { positions, faces })
}

#[cfg(test)]
mod tests {

    /// A cleaned UV sphere with every third face's winding flipped, and its faces' outward
    /// winding: (normal . centroid) > 0.
    fn scrambled_sphere() -> Indexed {
        let mut m = Indexed::uv_sphere(12, 24, 0.5);
        m.clean();
        for f in m.faces.iter_mut().step_by(3) {
            f.swap(1, 2);
        }
        m
    }

    fn outward(m: &Indexed) -> usize {
        m.triangles().iter().filter(|[a, b, c]| dot(cross(sub(*b, *a), sub(*c, *a)), [0, 1, 2].map(|k| a[k] + b[k] + c[k])) > 0.0).count()
    }

    #[test]
    fn orient_winds_a_closed_surface_outward_even_with_a_pinhole() {
        let mut m = scrambled_sphere();
        assert!(outward(&m) < m.faces.len());
        assert!(m.orient().iter().all(|&c| c));
        assert_eq!(outward(&m), m.faces.len());
        // One face gone: a hole of three edges, still closed; turned inside out, wound outward again.
        let mut holed = scrambled_sphere();
        holed.faces.remove(40);
        for f in &mut holed.faces {
            f.swap(1, 2);
        }
        assert!(holed.orient().iter().all(|&c| c));
        assert_eq!(outward(&holed), holed.faces.len());
    }

    #[test]
    fn orient_leaves_bowls_sheets_and_tubes_open() {
        let open = |mut m: Indexed| m.orient().iter().all(|&c| !c);
        // A bowl: the sphere without its top rings.
        let mut bowl = scrambled_sphere();
        bowl.faces.retain(|f| f.iter().all(|&i| bowl.positions[i as usize][1] < 0.3));
        assert!(open(bowl));
        // A 20 x 20 sheet, and a tube of 24 x 10 quads.
        let grid = |wrap: bool| {
            let mut m = Indexed::default();
            let (nu, nv) = (24u32, 10u32);
            for v in 0..=nv {
                for u in 0..nu {
                    let a = std::f64::consts::TAU * f64::from(u) / f64::from(nu);
                    m.positions.push(if wrap { [a.cos(), f64::from(v) * 0.1, a.sin()] } else { [f64::from(u), 0.0, f64::from(v)] });
                }
            }
            let cols = if wrap { nu } else { nu - 1 };
            for v in 0..nv {
                for u in 0..cols {
                    let at = |u: u32, v: u32| v * nu + u % nu;
                    m.faces.push([at(u, v), at(u + 1, v), at(u + 1, v + 1)]);
                    m.faces.push([at(u, v), at(u + 1, v + 1), at(u, v + 1)]);
                }
            }
            m
        };
        assert!(open(grid(false)));
        assert!(open(grid(true)));
    }

    #[test]
    fn a_soup_of_large_faces_is_refused_by_name_and_real_surfaces_are_not() {
        let dir = tempfile::tempdir().unwrap();
        let mut rng = crate::sim::Rng::new(4);
        let mut soup = String::new();
        for _ in 0..300 {
            soup += &format!("v {} {} {}\n", rng.uniform(), rng.uniform(), rng.uniform());
        }
        for _ in 0..20_000 {
            let mut i = || 1 + (rng.uniform() * 300.0) as usize % 300;
            soup += &format!("f {} {} {}\n", i(), i(), i());
        }
        let path = dir.path().join("soup.obj");
        std::fs::write(&path, soup).unwrap();
        let e = load(&path).unwrap_err();
        assert!(matches!(e, MeshError::Soup { ratio, .. } if ratio > MAX_AREA_RATIO), "{e}");
        assert!(e.to_string().contains("soup.obj") && e.to_string().contains("a soup of overlapping faces"), "{e}");
        let sphere = Indexed::uv_sphere(40, 80, 0.5).area_ratio();
        assert!((0.5..0.55).contains(&sphere), "{sphere}");
    }

    #[test]
    fn a_mesh_of_a_closed_and_an_open_surface_is_two_parts() {
        let mut m = scrambled_sphere();
        let base = m.positions.len() as u32;
        m.positions.extend([[2.0, 0.0, 0.0], [3.0, 0.0, 0.0], [2.0, 1.0, 0.0]]);
        m.faces.push([base, base + 1, base + 2]);
        let mesh = m.to_mesh(0.5);
        let parts: Vec<(usize, bool)> = mesh.parts.iter().map(|p| (p.triangles.len(), p.closed)).collect();
        assert_eq!(parts, [(m.faces.len() - 1, true), (1, false)]);
    }

    use super::*;

    #[test]
    fn degenerate_and_repeated_faces_are_dropped_and_the_rest_kept_with_its_winding() {
        let mut m = Indexed { positions: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [2.0, 0.0, 0.0]], faces: vec![[0, 1, 2]; 1000] };
        m.faces.extend([[2, 0, 1], [1, 0, 2], [0, 0, 1], [0, 1, 3]]);
        assert_eq!(m.clean(), (2, 1001));
        assert_eq!(m.faces, [[0, 1, 2]]);
    }

    #[test]
    fn a_mesh_over_the_budget_is_simplified_to_it_and_keeps_its_shape() {
        let mut m = Indexed::uv_sphere(200, 400, 0.4);
        assert_eq!(m.clean(), (800, 0), "the poles' collapsed triangles");
        let full = m.to_mesh(1.0).voxelize(32);
        let faces = m.faces.len();
        m.simplify(20_000);
        assert!(m.faces.len() <= 20_000 && m.faces.len() > 2_000, "{faces} -> {} faces", m.faces.len());
        let simple = m.to_mesh(1.0).voxelize(32);
        let (both, either) = full.iter().zip(&simple).fold((0, 0), |(b, e), (&x, &y)| (b + usize::from(x & y), e + usize::from(x | y)));
        assert!(both as f64 / either as f64 > 0.95, "IoU of the 32^3 grids {both} / {either}");
        let mut small = Indexed::uv_sphere(10, 20, 0.4);
        let before = small.clone();
        small.simplify(20_000);
        assert_eq!(small, before, "under the budget nothing changes");
    }

    /// Voxels whose closed box holds a point of the solid `inside`, by 9^3 samples per voxel
    /// (boundary included): the rule's exact answer for a smooth solid, up to sampling.
    pub(crate) fn reference_count(n: usize, inside: impl Fn(V3) -> bool) -> usize {
        let s = 1.0 / n as f64;
        (0..n * n * n)
            .filter(|&i| {
                let (x, y, z) = (i / (n * n), i / n % n, i % n);
                (0..9 * 9 * 9).any(|k| {
                    let f = |j: usize, o: usize| -0.5 + (o as f64 + j as f64 / 8.0) * s;
                    inside([f(k / 81, x), f(k / 9 % 9, y), f(k % 9, z)])
                })
            })
            .count()
    }

    #[test]
    fn sphere_fills_every_voxel_it_touches() {
        let mut m = Mesh::default();
        m.ellipsoid([0.0; 3], [0.45; 3], IDENTITY, 1.0);
        let got = m.voxelize(32).iter().filter(|&&v| v == 1).count() as f64;
        let want = reference_count(32, |p| dot(p, p) <= 0.45 * 0.45) as f64;
        // The inscribed polyhedron is a hair smaller than the sphere.
        assert!((got - want).abs() / want < 0.02, "{got} vs {want}");
        // The old rule (centres inside) would give the ball's volume, ~12,500: the shell counts.
        assert!(got > 14_000.0, "{got}");
    }

    #[test]
    fn box_voxelises_exactly_and_overlapping_parts_union() {
        let mut m = Mesh::default();
        // Faces on voxel boundaries touch the next voxels only at their faces: not occupied.
        m.cuboid([0.0; 3], [0.25; 3], IDENTITY, 1.0);
        assert_eq!(m.voxelize(32).iter().filter(|&&v| v == 1).count(), 16 * 16 * 16);
        m.cuboid([0.125, 0.0, 0.0], [0.25; 3], IDENTITY, 1.0);
        // Union: x in [-0.25, 0.375] -> 20 voxels wide.
        assert_eq!(m.voxelize(32).iter().filter(|&&v| v == 1).count(), 20 * 16 * 16);
    }

    #[test]
    fn a_sheet_thinner_than_a_voxel_still_occupies_its_layer() {
        // A wing: 0.8 x 0.01 x 0.3, inside one layer of voxels in y. Centres-inside gives nothing.
        let mut m = Mesh::default();
        m.cuboid([0.0, 0.01, 0.0], [0.4, 0.005, 0.15], IDENTITY, 1.0);
        let g = m.voxelize(32);
        let filled = g.iter().filter(|&&v| v == 1).count();
        // x in [-0.4, 0.4] and z in [-0.15, 0.15] cover 26 x 10 voxels (partly), y one layer.
        assert_eq!(filled, 26 * 10, "{filled}");
        assert!((0..32 * 32 * 32).filter(|&i| g[i] == 1).all(|i| i / 32 % 32 == 16));
    }

    #[test]
    fn torus_fills_what_it_touches_with_its_hole_empty() {
        // A torus (genus 1) as an OFF file: R = 0.3, r = 0.12, in the xz plane.
        let (big, small, nu, nv) = (0.3f64, 0.12f64, 96usize, 48usize);
        let mut text = format!("OFF\n{} {} 0\n", nu * nv, nu * nv);
        for i in 0..nu {
            for j in 0..nv {
                let (u, v) = (std::f64::consts::TAU * i as f64 / nu as f64, std::f64::consts::TAU * j as f64 / nv as f64);
                let rr = big + small * v.cos();
                text += &format!("{} {} {}\n", rr * u.cos(), small * v.sin(), rr * u.sin());
            }
        }
        for i in 0..nu {
            for j in 0..nv {
                let (a, b) = (i * nv + j, ((i + 1) % nu) * nv + j);
                let (c, d) = (((i + 1) % nu) * nv + (j + 1) % nv, i * nv + (j + 1) % nv);
                text += &format!("4 {a} {d} {c} {b}\n");
            }
        }
        let mut m = parse_off(&text).unwrap().to_mesh(1.0);
        m.normalise();
        let g = m.voxelize(32);
        // Normalised to extent 1: R = 0.3 / 0.84, r = 0.12 / 0.84.
        let s = 2.0 * (big + small);
        let (rb, rs) = (big / s, small / s);
        let want = reference_count(32, |p| {
            let ring = (p[0] * p[0] + p[2] * p[2]).sqrt() - rb;
            ring * ring + p[1] * p[1] <= rs * rs
        }) as f64;
        let got = g.iter().filter(|&&v| v == 1).count() as f64;
        assert!((got - want).abs() / want < 0.03, "{got} vs {want}");
        // The hole: the column through the centre is empty.
        for y in 0..32 {
            assert_eq!(g[(16 * 32 + y) * 32 + 16], 0);
        }
    }

    #[test]
    fn turning_the_mesh_turns_its_grid() {
        let mut m = Mesh::default();
        m.cuboid([0.21, -0.1, 0.05], [0.2, 0.15, 0.05], rotation(0, 0.3), 1.0);
        m.ellipsoid([-0.2, 0.2, -0.25], [0.1, 0.2, 0.15], IDENTITY, 1.0);
        let g = m.voxelize(32);
        for k in 0..4 {
            assert_eq!(m.turned_about_y(k).voxelize(32), turn_grid_about_y(&g, 32, k), "{k} quarter turns");
        }
        assert_ne!(turn_grid_about_y(&g, 32, 1), g);
    }

    #[test]
    fn mirroring_the_mesh_mirrors_its_grid() {
        let mut m = Mesh::default();
        m.cuboid([0.21, -0.1, 0.05], [0.2, 0.15, 0.05], rotation(1, 0.4), 1.0);
        m.ellipsoid([-0.2, 0.2, -0.25], [0.1, 0.2, 0.15], rotation(2, 0.2), 1.0);
        let (g, mirrored) = (m.voxelize(32), m.mirrored_x());
        assert_eq!(mirrored.voxelize(32), mirror_grid_x(&g, 32));
        assert_ne!(mirror_grid_x(&g, 32), g);
        // Still closed and wound outward: every face's normal points away from its part's centre.
        for p in &mirrored.parts {
            let c = p.triangles.iter().flatten().fold([0.0; 3], |a, v| [a[0] + v[0], a[1] + v[1], a[2] + v[2]]);
            let c = c.map(|x| x / (3 * p.triangles.len()) as f64);
            assert!(p.triangles.iter().all(|t| dot(cross(sub(t[1], t[0]), sub(t[2], t[0])), sub(t[0], c)) > -1e-12));
        }
    }

    #[test]
    fn normalise_centres_and_fits_unit_cube() {
        let mut m = Mesh::default();
        m.cuboid([3.0, 1.0, 0.0], [2.0, 0.5, 1.0], IDENTITY, 1.0);
        m.normalise();
        let (lo, hi) = m.bounds();
        assert!((hi[0] - lo[0] - 1.0).abs() < 1e-12);
        for a in 0..3 {
            assert!((lo[a] + hi[a]).abs() < 1e-12);
        }
    }
}
