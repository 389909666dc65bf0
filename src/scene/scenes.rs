//! The built-in scenes.

use super::descent::Union;
use super::shape::{Cuboid, HeightBounds, HeightField, Pyramid, Shape, Smooth, Sphere, Terraces, V3};
use super::{Camera, Scene};
use crate::format::{morton_encode, Attributes, BuildError, Cube, LeafVoxel, VoxelSource};
use glam::Vec3;

type Sink<'a> = dyn FnMut(LeafVoxel) -> Result<(), BuildError> + 'a;

fn threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get()).min(8)
}

/// A scene made of a union of shapes.
pub struct SurfaceScene {
    name: &'static str,
    cube: Cube,
    camera: Option<Camera>,
    union: Union,
}

impl VoxelSource for SurfaceScene {
    fn depth(&self) -> u32 {
        self.union.depth
    }
    fn visit(&self, sink: &mut Sink<'_>) -> Result<(), BuildError> {
        self.union.visit(threads(), sink)
    }
}

impl Scene for SurfaceScene {
    fn name(&self) -> &str {
        self.name
    }
    fn cube(&self) -> Cube {
        self.cube
    }
    fn camera(&self) -> Camera {
        self.camera.unwrap_or_else(|| Camera::overview(self.cube))
    }
    fn mesh(&self) -> Option<crate::voxelize::Mesh> {
        let mut tris = Vec::new();
        for s in &self.union.shapes {
            s.tessellate(&mut tris);
        }
        Some(super::tessellate::to_world(tris, self.cube))
    }
}

// ---------------------------------------------------------------------------------------
// default

/// Height of the plateau in grid units: world y = 0.
const PLATEAU: f64 = 0.25;
/// Where the hills start along x.
const HILLS_X: f64 = 0.55;
const HILL_AMP: f64 = 0.035;
const HILL_KX: f64 = std::f64::consts::TAU * 3.0;
const HILL_KZ: f64 = std::f64::consts::TAU * 4.0;

/// Flat for x < HILLS_X, rolling hills beyond (C¹ at the seam).
fn terrain(x: f64, z: f64) -> (f64, f64, f64) {
    if x < HILLS_X {
        return (PLATEAU, 0.0, 0.0);
    }
    let u = HILL_KX * (x - HILLS_X);
    let (sz, cz) = (HILL_KZ * z).sin_cos();
    let w = 0.5 + 0.5 * sz;
    let h = PLATEAU + HILL_AMP * (1.0 - u.cos()) * w;
    let dx = HILL_AMP * HILL_KX * u.sin() * w;
    let dz = HILL_AMP * (1.0 - u.cos()) * 0.5 * HILL_KZ * cz;
    (h, dx, dz)
}

/// The terrain's bounds: exact on the plateau, sampled bounds over the hills, and never
/// below the plateau (the hills only rise).
struct Terrain(Smooth);

impl HeightBounds for Terrain {
    fn bounds(&self, x0: f64, x1: f64, z0: f64, z1: f64) -> (f64, f64) {
        if x1 <= HILLS_X {
            return (PLATEAU, PLATEAU);
        }
        let (lo, hi) = self.0.bounds(x0, x1, z0, z1);
        (lo.max(PLATEAU), hi.clamp(PLATEAU, PLATEAU + 2.0 * HILL_AMP))
    }
    fn eval(&self, x: f64, z: f64) -> (f64, f64, f64) {
        terrain(x, z)
    }
}

fn shade(rgb: [f64; 3], k: f64) -> [u8; 4] {
    let c = |v: f64| (v * k).clamp(0.0, 255.0) as u8;
    [c(rgb[0]), c(rgb[1]), c(rgb[2]), 255]
}

fn paint_terrain(p: V3, n: [f32; 3]) -> [u8; 4] {
    if p[0] < HILLS_X {
        // Stone tiles, 1/32 of the grid, two tones.
        let tile = ((p[0] * 32.0).floor() as i64 + (p[2] * 32.0).floor() as i64) & 1;
        if tile == 0 {
            shade([178.0, 170.0, 152.0], 1.0)
        } else {
            shade([140.0, 134.0, 122.0], 1.0)
        }
    } else {
        // Grass, darker in the hollows and on steep slopes.
        let t = ((p[1] - PLATEAU) / (2.0 * HILL_AMP)).clamp(0.0, 1.0);
        shade([70.0 + 60.0 * t, 130.0 + 50.0 * t, 50.0], 0.7 + 0.3 * n[1] as f64)
    }
}

fn paint_red(_p: V3, _n: [f32; 3]) -> [u8; 4] {
    [200, 40, 35, 255]
}
fn paint_blue(p: V3, _n: [f32; 3]) -> [u8; 4] {
    // Latitude bands, to show colour variation on a curved surface.
    let band = ((p[1] * 80.0).floor() as i64) & 1;
    if band == 0 {
        [40, 90, 210, 255]
    } else {
        [230, 235, 245, 255]
    }
}
fn paint_gold(_p: V3, _n: [f32; 3]) -> [u8; 4] {
    [225, 180, 60, 255]
}
fn paint_green(_p: V3, _n: [f32; 3]) -> [u8; 4] {
    [60, 190, 90, 255]
}
fn paint_sandstone(p: V3, _n: [f32; 3]) -> [u8; 4] {
    let step = ((p[1] - PLATEAU) / 0.025).floor().clamp(0.0, 6.0);
    shade([210.0, 170.0, 120.0], 0.75 + 0.05 * step)
}
fn paint_white(_p: V3, _n: [f32; 3]) -> [u8; 4] {
    [235, 235, 230, 255]
}
fn paint_dark(_p: V3, _n: [f32; 3]) -> [u8; 4] {
    [50, 50, 60, 255]
}

/// Material ids of the default scene.
pub mod material {
    /// The ground.
    pub const TERRAIN: u8 = 1;
    /// The stepped pyramid.
    pub const PYRAMID: u8 = 2;
    /// The sphere.
    pub const SPHERE: u8 = 3;
    /// The wall.
    pub const WALL: u8 = 4;
    /// The poles.
    pub const POLE: u8 = 5;
    /// The roof.
    pub const ROOF: u8 = 6;
}

/// Placement of the one-voxel features in grid units at `depth`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ThinFeatures {
    /// Voxel x index of the wall (one voxel thick in x).
    pub wall_x: u32,
    /// Voxel (x, z) of every pole (one voxel across in x and z).
    pub poles: [(u32, u32); 6],
    /// Voxel y index of the roof on the poles (one voxel thick in y).
    pub roof_y: u32,
}

impl ThinFeatures {
    fn new(depth: u32) -> Self {
        let n = (1u64 << depth) as f64;
        let at = |u: f64| ((u * n).floor() as u32).min((1u32 << depth) - 1);
        Self {
            wall_x: at(0.45),
            poles: std::array::from_fn(|i| (at(0.10), at(0.10 + 0.06 * i as f64))),
            roof_y: at(0.44),
        }
    }
}

/// The default scene: a tiled plateau (large flat area) with rolling hills, spheres on
/// the ground and in the air (curved surfaces, colour bands), a stepped pyramid (flat
/// terraces, sharp edges), a wall, poles and a roof one voxel thick at every depth, and
/// the empty sky above (large empty space). World: a 20 m cube, ground at y = 0.
pub struct DefaultScene {
    inner: SurfaceScene,
    thin: ThinFeatures,
}

impl DefaultScene {
    /// The scene at `depth` levels.
    pub fn new(depth: u32) -> Self {
        let n = (1u64 << depth) as f64;
        let v = |i: u32| i as f64 / n;
        let thin = ThinFeatures::new(depth);
        let terrain = Terrain(Smooth {
            f: terrain,
            slope: HILL_AMP * (HILL_KX.powi(2) + HILL_KZ.powi(2)).sqrt(),
            curvature: HILL_AMP * HILL_KX.max(HILL_KZ).powi(2),
        });
        let sphere = |c: [f64; 3], r: f64, paint, material| {
            Box::new(Sphere { centre: c.into(), radius: r, paint, material })
        };
        let cuboid = |lo: [f64; 3], hi: [f64; 3], paint, material| {
            Box::new(Cuboid { lo: lo.into(), hi: hi.into(), paint, material })
        };
        let mut shapes: Vec<Box<dyn Shape>> = vec![
            Box::new(HeightField { height: terrain, paint: paint_terrain, material: material::TERRAIN }),
            Box::new(Pyramid {
                terraces: Terraces {
                    cx: 0.30,
                    cz: 0.72,
                    base: PLATEAU,
                    step_w: 0.03,
                    step_h: 0.025,
                    steps: 5,
                },
                paint: paint_sandstone,
                material: material::PYRAMID,
            }),
            sphere([0.30, PLATEAU + 0.10, 0.32], 0.10, paint_red, material::SPHERE),
            sphere([0.76, PLATEAU + 0.01, 0.70], 0.08, paint_blue, material::SPHERE),
            sphere([0.55, 0.60, 0.45], 0.05, paint_gold, material::SPHERE),
            sphere([0.18, PLATEAU + 0.04, 0.55], 0.04, paint_green, material::SPHERE),
            // The wall: x one voxel, z 0.10..0.40, up from the plateau.
            cuboid(
                [v(thin.wall_x), PLATEAU, 0.10],
                [v(thin.wall_x + 1), PLATEAU + 0.17, 0.40],
                paint_white,
                material::WALL,
            ),
        ];
        for &(px, pz) in &thin.poles {
            shapes.push(cuboid(
                [v(px), PLATEAU, v(pz)],
                [v(px + 1), v(thin.roof_y), v(pz + 1)],
                paint_dark,
                material::POLE,
            ));
        }
        let (first, last) = (thin.poles[0], thin.poles[5]);
        shapes.push(cuboid(
            [v(first.0) - 0.03, v(thin.roof_y), v(first.1) - 0.02],
            [v(first.0 + 1) + 0.03, v(thin.roof_y + 1), v(last.1 + 1) + 0.02],
            paint_white,
            material::ROOF,
        ));
        let cube = Cube { origin: [-10.0, -5.0, -10.0], size: 20.0 };
        let camera = Camera::new(Vec3::new(1.0, 7.0, 15.0), Vec3::new(-1.5, 0.5, -2.0));
        Self {
            inner: SurfaceScene {
                name: "default",
                cube,
                camera: Some(camera),
                union: Union::new(depth, shapes),
            },
            thin,
        }
    }

    /// Visit on exactly `threads` threads (the output does not depend on it).
    pub fn visit_with_threads(&self, threads: usize, sink: &mut Sink<'_>) -> Result<(), BuildError> {
        self.inner.union.visit(threads, sink)
    }

    /// Where the one-voxel-thick features are, in voxel indices.
    pub fn thin_features(&self) -> ThinFeatures {
        self.thin
    }

    /// Voxel y index of the plateau's surface layer (the voxel just below y = 0.25).
    pub fn plateau_y(&self) -> u32 {
        ((PLATEAU * (1u64 << self.inner.union.depth) as f64).ceil() as u32).saturating_sub(1)
    }
}

impl VoxelSource for DefaultScene {
    fn depth(&self) -> u32 {
        self.inner.depth()
    }
    fn visit(&self, sink: &mut Sink<'_>) -> Result<(), BuildError> {
        self.inner.visit(sink)
    }
}

impl Scene for DefaultScene {
    fn name(&self) -> &str {
        "default"
    }
    fn cube(&self) -> Cube {
        self.inner.cube
    }
    fn camera(&self) -> Camera {
        self.inner.camera()
    }
    fn mesh(&self) -> Option<crate::voxelize::Mesh> {
        self.inner.mesh()
    }
}

// ---------------------------------------------------------------------------------------
// small test scenes

/// The unit cube as a world cube for the test scenes.
const UNIT: Cube = Cube { origin: [0.0, 0.0, 0.0], size: 1.0 };

fn plain(material: u8) -> Attributes {
    Attributes { rgba: [255, 255, 255, 255], normal: [0.0, 1.0, 0.0], material }
}

/// A scene that walks a Morton range and keeps the codes a predicate accepts.
pub struct CodeScene {
    name: &'static str,
    depth: u32,
    /// Half-open Morton ranges, ascending and disjoint.
    ranges: Vec<(u64, u64)>,
    keep: fn(u64) -> bool,
}

impl VoxelSource for CodeScene {
    fn depth(&self) -> u32 {
        self.depth
    }
    fn visit(&self, sink: &mut Sink<'_>) -> Result<(), BuildError> {
        for &(a, b) in &self.ranges {
            for code in (a..b).filter(|&c| (self.keep)(c)) {
                let xyz = crate::format::morton_decode(code);
                let shade = (xyz[0] * 37 + xyz[1] * 91 + xyz[2] * 53) as u8;
                let attr = Attributes { rgba: [shade, 255 - shade, 128, 255], ..plain(1) };
                sink(LeafVoxel { morton: code, attr })?;
            }
        }
        Ok(())
    }
}

impl Scene for CodeScene {
    fn name(&self) -> &str {
        self.name
    }
    fn cube(&self) -> Cube {
        UNIT
    }
}

/// One voxel at (n/2, n/2, n/2).
pub struct OneVoxel {
    depth: u32,
}

impl OneVoxel {
    /// One voxel in a depth-`depth` grid.
    pub fn new(depth: u32) -> Self {
        Self { depth }
    }
}

impl VoxelSource for OneVoxel {
    fn depth(&self) -> u32 {
        self.depth
    }
    fn visit(&self, sink: &mut Sink<'_>) -> Result<(), BuildError> {
        let h = 1u32 << (self.depth - 1);
        sink(LeafVoxel { morton: morton_encode(h, h, h), attr: plain(1) })
    }
}

impl Scene for OneVoxel {
    fn name(&self) -> &str {
        "one-voxel"
    }
    fn cube(&self) -> Cube {
        UNIT
    }
}

/// Every voxel.
pub fn full_cube(depth: u32) -> CodeScene {
    CodeScene { name: "full-cube", depth, ranges: vec![(0, 1u64 << (3 * depth))], keep: |_| true }
}

/// Voxels with an even x+y+z: that parity is the parity of the low bits of x, y and z,
/// i.e. of the code's lowest three bits.
pub fn checkerboard(depth: u32) -> CodeScene {
    CodeScene {
        name: "checkerboard",
        depth,
        ranges: vec![(0, 1u64 << (3 * depth))],
        keep: |c| (c & 7).count_ones() % 2 == 0,
    }
}

/// Voxel range of the wall scene on y and z: `[n/4, 3n/4)`.
pub fn wall_span(depth: u32) -> (u32, u32) {
    let n = 1u32 << depth;
    (n / 4, 3 * n / 4)
}

/// A wall one voxel thick at x = n/2.
pub fn wall(depth: u32) -> SurfaceScene {
    let n = (1u64 << depth) as f64;
    let (a, b) = wall_span(depth);
    let k = (1u32 << depth) / 2;
    let (a, b, k) = (a as f64 / n, b as f64 / n, k as f64 / n);
    let shape =
        Cuboid { lo: V3::new(k, a, a), hi: V3::new(k + 1.0 / n, b, b), paint: paint_white, material: 1 };
    SurfaceScene { name: "wall", cube: UNIT, camera: None, union: Union::new(depth, vec![Box::new(shape)]) }
}

/// A sphere shell of radius 0.4 at the centre; world cube [-1,1]³.
pub fn sphere(depth: u32) -> SurfaceScene {
    let shape = Sphere { centre: V3::splat(0.5), radius: 0.4, paint: paint_red, material: 1 };
    let cube = Cube { origin: [-1.0; 3], size: 2.0 };
    SurfaceScene { name: "sphere", cube, camera: None, union: Union::new(depth, vec![Box::new(shape)]) }
}

/// Edge of the far-pointers scene's dense block at `depth`: 64, or half the grid.
pub fn far_block_edge(depth: u32) -> u32 {
    64u32.min(1 << (depth - 1))
}

/// A dense block in the lowest corner and a 2³ cluster in the highest. The block's
/// subtree holds ~37 000 descriptors at depth >= 7, more than the 15-bit near pointer of
/// the root's last child can skip (spec §3.3), so the builder must emit far pointers.
pub fn far_pointers(depth: u32) -> CodeScene {
    let dense = far_block_edge(depth) as u64;
    let cluster = 2u64.min(1 << (depth - 1));
    let total = 1u64 << (3 * depth);
    // An aligned cube of edge 2^k is one contiguous Morton range from its corner.
    CodeScene {
        name: "far-pointers",
        depth,
        ranges: vec![(0, dense.pow(3)), (total - cluster.pow(3), total)],
        keep: |_| true,
    }
}
