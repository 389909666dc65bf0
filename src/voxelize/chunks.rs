//! Out-of-core voxelisation: triangles binned into octree cells ("chunks") of the upper
//! levels; chunks are voxelised independently (in parallel) and emitted in Morton order.
//!
//! A chunk is the octree cell at level `depth - chunk_log2`, so its voxels form one
//! contiguous Morton range and concatenating the sorted chunks in chunk Morton order is
//! the globally sorted stream: no merge. Memory is the mesh, the bins (one entry per
//! triangle/chunk overlap) and at most `2 × threads` voxelised chunks in flight, so it
//! does not grow with the final resolution beyond the bins.

use super::mesh::{Mesh, Tri};
use super::raster::raster;
use super::texture::linear_to_srgb;
use crate::format::{morton_decode, morton_encode, Attributes, BuildError, Cube, LeafVoxel, VoxelSource};
use glam::{DVec3, Vec3, Vec4};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU32, AtomicUsize, Ordering};
use std::sync::{Condvar, Mutex};

/// Options of [`MeshVoxels::new`].
#[derive(Clone, Debug)]
pub struct VoxelizeOptions {
    /// Levels below the root (voxels per axis: `2^depth`).
    pub depth: u32,
    /// Chunk side is `2^chunk_log2` voxels (clamped to `depth`).
    pub chunk_log2: u32,
    /// Worker threads; 0 = all available cores.
    pub threads: usize,
    /// The first [`VoxelSource::visit`] yields default attributes: the builder's first
    /// pass reads only the structure, so the attribute work is done once.
    pub structure_first: bool,
    /// Progress display (hidden by default).
    pub progress: Option<crate::progress::ProgressRef>,
    /// Bounds for untrusted input (the memory estimate of [`super::build_mesh`]).
    pub limits: super::Limits,
}

impl Default for VoxelizeOptions {
    fn default() -> Self {
        Self {
            depth: 8,
            chunk_log2: 7,
            threads: 0,
            structure_first: false,
            progress: None,
            limits: super::Limits::default(),
        }
    }
}

/// Largest chunk side (log2): a chunk's occupancy bitmap is `8^chunk_log2` bits (16 MiB
/// at 9), and up to `2 × threads` chunks are in flight.
pub const MAX_CHUNK_LOG2: u32 = 9;

/// A triangle in grid units (one voxel = 1) with its face data.
#[derive(Clone, Copy, Debug)]
pub(crate) struct GridTri {
    pub(crate) v: [DVec3; 3],
    /// Unit face normal, zero for a degenerate triangle.
    pub(crate) face: Vec3,
    /// Area in voxel faces.
    pub(crate) area: f64,
}

struct Chunk {
    code: u64,
    tris: std::ops::Range<usize>,
}

/// A mesh seen as a Morton-ordered voxel source (see the module notes).
pub struct MeshVoxels<'a> {
    mesh: &'a Mesh,
    cube: Cube,
    depth: u32,
    shift: u32,
    grid: Vec<GridTri>,
    chunks: Vec<Chunk>,
    bins: Vec<u32>,
    threads: usize,
    structure_first: bool,
    visits: AtomicU32,
    progress: Option<crate::progress::ProgressRef>,
}

impl<'a> MeshVoxels<'a> {
    /// Bin the mesh's triangles into chunks of the given cube at `options.depth`.
    pub fn new(mesh: &'a Mesh, cube: Cube, options: &VoxelizeOptions) -> Self {
        let depth = options.depth;
        // At least 8 chunks per axis (when the depth allows) so both cores get work at small depths.
        let shift = options.chunk_log2.min(MAX_CHUNK_LOG2).min(depth.saturating_sub(3));
        let scale = (1u64 << depth) as f64 / cube.size as f64;
        let origin = DVec3::from(cube.origin.map(|o| o as f64));
        let grid: Vec<GridTri> = mesh.tris.iter().map(|t| grid_tri(t, origin, scale)).collect();

        // Bin: raster each triangle at chunk resolution (scaling by 2^-shift is exact).
        let k = depth - shift;
        let inv = 1.0 / (1u64 << shift) as f64;
        let n = 1i64 << k;
        let mut pairs: Vec<(u64, u32)> = Vec::with_capacity(grid.len());
        for (i, g) in grid.iter().enumerate() {
            let v = g.v.map(|p| p * inv);
            raster(&v, [0; 3], [n; 3], &mut |c| {
                pairs.push((morton_encode(c[0] as u32, c[1] as u32, c[2] as u32), i as u32))
            });
        }
        pairs.sort_unstable();
        let mut chunks = Vec::new();
        let mut start = 0;
        while start < pairs.len() {
            let code = pairs[start].0;
            let mut end = start;
            while end < pairs.len() && pairs[end].0 == code {
                end += 1;
            }
            chunks.push(Chunk { code, tris: start..end });
            start = end;
        }
        let bins = pairs.into_iter().map(|p| p.1).collect();
        let threads = super::worker_threads(options.threads);
        Self {
            mesh,
            cube,
            depth,
            shift,
            grid,
            chunks,
            bins,
            threads,
            structure_first: options.structure_first,
            visits: AtomicU32::new(0),
            progress: options.progress.clone(),
        }
    }

    /// The world cube the voxels lie in.
    pub fn cube(&self) -> Cube {
        self.cube
    }

    /// Number of non-empty chunks.
    pub fn chunk_count(&self) -> usize {
        self.chunks.len()
    }

    /// Triangle/chunk overlaps held in the bins.
    pub fn bin_entries(&self) -> usize {
        self.bins.len()
    }

    /// Voxelise one chunk: its voxels in increasing Morton order.
    ///
    /// Occupancy goes into a bitmap indexed by the chunk-local Morton code (at most
    /// `8^chunk_log2` bits), so the structure pass needs no sort. With attributes, the
    /// (local code, triangle) pairs are sorted as single `u64` keys and reduced per voxel.
    fn chunk_voxels(&self, index: usize, attributes: bool) -> Vec<LeafVoxel> {
        let chunk = &self.chunks[index];
        let side = 1i64 << self.shift;
        let base = morton_decode(chunk.code).map(|c| c as i64 * side);
        let hi = base.map(|b| b + side);
        let high = chunk.code << (3 * self.shift);
        let local = |c: [i64; 3]| {
            morton_encode((c[0] - base[0]) as u32, (c[1] - base[1]) as u32, (c[2] - base[2]) as u32)
        };
        let mut out = Vec::new();
        if !attributes {
            let mut bits = vec![0u64; (1usize << (3 * self.shift)).div_ceil(64)];
            for &t in &self.bins[chunk.tris.clone()] {
                raster(&self.grid[t as usize].v, base, hi, &mut |c| {
                    let m = local(c) as usize;
                    bits[m >> 6] |= 1 << (m & 63);
                });
            }
            for (w, &word) in bits.iter().enumerate() {
                let mut word = word;
                while word != 0 {
                    let b = word.trailing_zeros() as u64;
                    word &= word - 1;
                    out.push(LeafVoxel { morton: high | ((w as u64) << 6 | b), attr: Attributes::default() });
                }
            }
            return out;
        }
        let mut keys: Vec<u64> = Vec::new();
        for &t in &self.bins[chunk.tris.clone()] {
            raster(&self.grid[t as usize].v, base, hi, &mut |c| keys.push(local(c) << 32 | t as u64));
        }
        keys.sort_unstable();
        let mut i = 0;
        while i < keys.len() {
            let code = keys[i] >> 32;
            let mut j = i;
            while j < keys.len() && keys[j] >> 32 == code {
                j += 1;
            }
            let morton = high | code;
            out.push(LeafVoxel {
                morton,
                attr: blend_attributes(
                    self.mesh,
                    &self.grid,
                    keys[i..j].iter().map(|&k| k as u32),
                    DVec3::from(morton_decode(morton).map(|v| v as f64 + 0.5)),
                    1.0,
                ),
            });
            i = j;
        }
        out
    }
}

/// Area-weighted attributes of one voxel from the triangles that overlap it.
///
/// `grid` holds the triangles in the units of some grid, `centre` is the voxel centre in
/// those units and `area_scale` converts an area of that grid to faces of the voxel's
/// own level (1 when the grid is the voxel's level). Each triangle contributes with weight
/// `min(area, 1)` in voxel faces (its area, capped at what one triangle can cover of one
/// voxel's cross-section; the area clipped to the voxel would be exact). Its colour and
/// normal are taken at the point of the triangle nearest to the voxel centre's projection
/// on its plane (barycentric coordinates clamped). The material is that of the heaviest
/// contributor.
pub(crate) fn blend_attributes(
    mesh: &Mesh,
    grid: &[GridTri],
    tris: impl IntoIterator<Item = u32>,
    centre: DVec3,
    area_scale: f64,
) -> Attributes {
    let mut rgba = Vec4::ZERO;
    let mut normal = Vec3::ZERO;
    let mut wsum = 0.0f32;
    let (mut best, mut best_w) = (0u32, -1.0f32);
    for t in tris {
        let g = &grid[t as usize];
        let tri = &mesh.tris[t as usize];
        let w = (g.area * area_scale).clamp(1e-12, 1.0) as f32;
        let b = barycentric(&g.v, centre);
        rgba += Vec4::from(surface_colour(mesh, tri, b)) * w;
        let n = tri.n.iter().zip(b).fold(Vec3::ZERO, |n, (corner, bk)| n + Vec3::from(*corner) * bk);
        normal += unit_or(n, g.face) * w;
        wsum += w;
        if w > best_w {
            best_w = w;
            best = tri.material;
        }
    }
    let rgba = rgba / wsum;
    Attributes {
        rgba: [
            linear_to_srgb(rgba.x),
            linear_to_srgb(rgba.y),
            linear_to_srgb(rgba.z),
            (rgba.w.clamp(0.0, 1.0) * 255.0 + 0.5) as u8,
        ],
        normal: unit_or(normal, Vec3::ZERO).to_array(),
        material: best.min(255) as u8,
    }
}

/// `v` normalised, or `fallback` when `v` is (nearly) zero or not finite.
fn unit_or(v: Vec3, fallback: Vec3) -> Vec3 {
    let len = v.length();
    if len > 1e-12 && len.is_finite() {
        v / len
    } else {
        fallback
    }
}

/// Base colour of a triangle at barycentric `b`: material factor × texture × vertex colour
/// (all linear).
pub fn surface_colour(mesh: &Mesh, tri: &Tri, b: [f32; 3]) -> [f32; 4] {
    let mut col = [0.0f32; 4];
    let mut uv = [0.0f32; 2];
    for k in 0..3 {
        for a in 0..4 {
            col[a] += tri.color[k][a] * b[k];
        }
        uv[0] += tri.uv[k][0] * b[k];
        uv[1] += tri.uv[k][1] * b[k];
    }
    if let Some(m) = mesh.materials.get(tri.material as usize) {
        let tex = m.texture.as_ref().map(|t| t.sample(uv)).unwrap_or([1.0; 4]);
        for a in 0..4 {
            col[a] *= m.base_color[a] * tex[a];
        }
    }
    col
}

pub(crate) fn grid_tri(t: &Tri, origin: DVec3, scale: f64) -> GridTri {
    let v = t.p.map(|p| (DVec3::from(p.map(f64::from)) - origin) * scale);
    let n = (v[1] - v[0]).cross(v[2] - v[0]);
    let len = n.length();
    let face = if len > 0.0 && len.is_finite() { (n / len).as_vec3() } else { Vec3::ZERO };
    GridTri { v, face, area: 0.5 * len }
}

/// Barycentric coordinates of the projection of `p` onto the triangle's plane, clamped
/// into the triangle (negative weights zeroed, renormalised); the centroid for a
/// degenerate triangle.
fn barycentric(v: &[DVec3; 3], p: DVec3) -> [f32; 3] {
    let e0 = v[1] - v[0];
    let e1 = v[2] - v[0];
    let ep = p - v[0];
    let (d00, d01, d11) = (e0.dot(e0), e0.dot(e1), e1.dot(e1));
    let (d20, d21) = (ep.dot(e0), ep.dot(e1));
    let den = d00 * d11 - d01 * d01;
    if den.abs() <= 1e-18 * (d00 * d11).max(1e-300) || !den.is_finite() {
        return [1.0 / 3.0; 3];
    }
    let b1 = ((d11 * d20 - d01 * d21) / den).max(0.0);
    let b2 = ((d00 * d21 - d01 * d20) / den).max(0.0);
    let b0 = (1.0 - b1 - b2).max(0.0);
    let s = b0 + b1 + b2;
    [(b0 / s) as f32, (b1 / s) as f32, (b2 / s) as f32]
}

impl VoxelSource for MeshVoxels<'_> {
    fn depth(&self) -> u32 {
        self.depth
    }

    fn visit(&self, sink: &mut dyn FnMut(LeafVoxel) -> Result<(), BuildError>) -> Result<(), BuildError> {
        let pass = self.visits.fetch_add(1, Ordering::Relaxed);
        let attributes = !(self.structure_first && pass == 0);
        let n = self.chunks.len();
        if let Some(bar) = &self.progress {
            bar.start(
                if attributes { "voxelising (attributes)" } else { "voxelising (structure)" },
                n as u64,
            );
        }
        // Chunks are emitted in order, one step each.
        let tick = |_: usize| {
            if let Some(bar) = &self.progress {
                bar.advance(1);
            }
        };
        if self.threads <= 1 || n <= 1 {
            for i in 0..n {
                for v in self.chunk_voxels(i, attributes) {
                    sink(v)?;
                }
                tick(i);
            }
            return Ok(());
        }

        struct Shared {
            next_emit: usize,
            done: BTreeMap<usize, Vec<LeafVoxel>>,
            abort: bool,
        }
        let window = self.threads * 2;
        let state = Mutex::new(Shared { next_emit: 0, done: BTreeMap::new(), abort: false });
        let cv = Condvar::new();
        let next_take = AtomicUsize::new(0);
        let lock = || state.lock().unwrap_or_else(|e| e.into_inner());
        std::thread::scope(|s| {
            for _ in 0..self.threads {
                s.spawn(|| loop {
                    let i = next_take.fetch_add(1, Ordering::Relaxed);
                    if i >= n {
                        break;
                    }
                    {
                        let mut g = lock();
                        while !g.abort && i >= g.next_emit + window {
                            g = cv.wait(g).unwrap_or_else(|e| e.into_inner());
                        }
                        if g.abort {
                            break;
                        }
                    }
                    let r = self.chunk_voxels(i, attributes);
                    lock().done.insert(i, r);
                    cv.notify_all();
                });
            }
            let mut result = Ok(());
            for i in 0..n {
                let voxels = {
                    let mut g = lock();
                    loop {
                        if let Some(r) = g.done.remove(&i) {
                            break r;
                        }
                        g = cv.wait(g).unwrap_or_else(|e| e.into_inner());
                    }
                };
                for v in voxels {
                    if let Err(e) = sink(v) {
                        result = Err(e);
                        break;
                    }
                }
                let mut g = lock();
                g.next_emit = i + 1;
                g.abort = result.is_err();
                drop(g);
                cv.notify_all();
                tick(i);
                if result.is_err() {
                    break;
                }
            }
            result
        })
    }
}
