//! Contour construction from triangles (spec §6.7): an adaptive, in-memory node source.
//!
//! The octree is built top-down from the eight children of the root, depth-first, children
//! in ascending child index. A voxel holds the triangles that overlap its **closed** cube
//! (the voxelizer's rule, [`tri_box_overlap`]) and the constraint half-spaces its
//! ancestors' contours left (in its voxel-local frame, §6.3). For each voxel:
//!
//! 1. the polyhedron P is the cube [−½,½]³ cut by the ancestor half-spaces; an empty P
//!    drops the voxel (the ray cast intersects all ancestor slabs, so it can never be hit);
//! 2. candidate planes are the geometric normals of every `step`-th triangle
//!    (`step = max(n >> 4, 1)`, weight 1) and `normal × edge` for their mesh-boundary edges
//!    that touch the cube (weight ½), de-duplicated at `|cos| ≥ 0.98`;
//! 3. each candidate is measured with its *decoded* normal: the bounds are the extremes of
//!    `n·x` over all triangles clipped to the cube; the score is how much of P the slab
//!    cuts away on its worse side (per unit normal, times the weight); the best wins (later
//!    wins ties) unless it cuts nothing;
//! 4. P is cut by both planes of the decoded slab, exactly what the ray cast applies;
//! 5. the voxel is subdivided iff it is above full depth and some vertex of P lies farther
//!    than the deviation from every triangle of the voxel; otherwise it is a leaf;
//! 6. the children receive the planes that still bound a face of P (cube faces excluded).
//!
//! Internal nodes are emitted only when they carry a contour (the others are implied by
//! their descendants, see [`SourceNode`]). A voxel whose children are all dropped becomes a
//! leaf. The root itself never gets a contour (contours are stored with the parent).
//!
//! Work is split at level 2 (level 3 with more than 8 threads): the levels above are done
//! on the calling thread, the subtrees below are built by the workers and concatenated in
//! order.

use super::chunks::{blend_attributes, grid_tri, GridTri};
use super::mesh::Mesh;
use super::overlap::tri_box_overlap;
use crate::format::contour::{decode_contour, encode_contour_bounds, encode_contour_normal};
use crate::format::{morton_encode, BuildError, Cube, LeafVoxel, SourceNode, VoxelSource, MAX_DEPTH};
use glam::{DVec3, UVec3, Vec3};
use std::ops::Range;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

mod candidates;
mod polyhedron;

use candidates::*;
use polyhedron::*;

/// Options of [`ContourNodes::build`].
#[derive(Clone, Debug)]
pub struct ContourOptions {
    /// Levels below the root (full depth: `2^depth` voxels per axis).
    pub depth: u32,
    /// Tolerance as a level: a voxel stops refining once its polyhedron lies within the
    /// diagonal of a voxel of this level from the surface (see [`deviation`]).
    pub error_level: f32,
    /// Worker threads; 0 = all available cores.
    pub threads: usize,
    /// Progress display (hidden by default): one step per parallel subtree.
    pub progress: Option<crate::progress::ProgressRef>,
    /// Bounds for untrusted input (the memory estimate of [`super::build_contours`]).
    pub limits: super::Limits,
}

impl Default for ContourOptions {
    fn default() -> Self {
        Self { depth: 10, error_level: 15.0, threads: 0, progress: None, limits: super::Limits::default() }
    }
}

/// What a build produced.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ContourStats {
    /// Nodes emitted (internal nodes with a contour plus leaves).
    pub nodes: usize,
    /// Leaves per level, indexed by level (`0..=depth`; level 0 is always 0).
    pub leaves: Vec<usize>,
    /// Nodes with a contour (internal nodes and leaves).
    pub contours: usize,
    /// Leaves above full depth: voxels that stopped refining early.
    pub early_leaves: usize,
    /// Voxels with triangles that were dropped because the ancestors' slabs left nothing
    /// of them.
    pub dropped: usize,
}

/// An adaptive node source with contours, built from a mesh (see the module notes).
#[derive(Clone, Debug)]
pub struct ContourNodes {
    depth: u32,
    nodes: Vec<SourceNode>,
    stats: ContourStats,
}

/// The refinement tolerance of an error level, in octree-cube units (cube size 1):
/// `√3·2^−L`, the diagonal of a level-L voxel.
pub fn deviation(error_level: f32) -> f64 {
    3f64.sqrt() * 2f64.powf(-(error_level as f64))
}

impl ContourNodes {
    /// Build the nodes of `mesh` in `cube` (see the module notes).
    ///
    /// Fails with [`BuildError::BadDepth`] for a depth outside `1..=MAX_DEPTH` and with
    /// [`BuildError::Source`] for a non-finite error level or a degenerate cube. A mesh
    /// that misses the cube gives an empty node list (the builder then reports
    /// [`BuildError::Empty`]).
    pub fn build(mesh: &Mesh, cube: Cube, options: &ContourOptions) -> Result<Self, BuildError> {
        let depth = options.depth;
        if !(1..=MAX_DEPTH).contains(&depth) {
            return Err(BuildError::BadDepth(depth));
        }
        if !options.error_level.is_finite() {
            return Err(BuildError::Source(format!(
                "contour error level {} is not finite",
                options.error_level
            )));
        }
        if !(cube.size.is_finite() && cube.size > 0.0) || cube.origin.iter().any(|o| !o.is_finite()) {
            return Err(BuildError::Source(format!("invalid octree cube {cube:?}")));
        }
        if mesh.tris.len() > u32::MAX as usize {
            return Err(BuildError::Limit(format!(
                "{} triangles exceed the u32 index range",
                mesh.tris.len()
            )));
        }
        let threads = super::worker_threads(options.threads);
        let scale = (1u64 << depth) as f64 / cube.size as f64;
        let origin = DVec3::from(cube.origin.map(|o| o as f64));
        let ctx = Ctx {
            mesh,
            grid: mesh.tris.iter().map(|t| grid_tri(t, origin, scale)).collect(),
            boundary: boundary_edges(mesh),
            depth,
            dev: deviation(options.error_level),
            split: if threads <= 1 {
                u32::MAX
            } else if threads > 8 {
                depth.min(3)
            } else {
                depth.min(2)
            },
        };

        // Levels above the split, on this thread; subtrees at the split become tasks.
        let mut s = Scratch::default();
        let mut tasks = Vec::new();
        let mut top = Vec::new();
        let all: Vec<u32> = (0..mesh.tris.len() as u32).collect();
        let root_size = (1u64 << depth) as f64;
        for c in 0..8u32 {
            let xyz = [c & 1, (c >> 1) & 1, (c >> 2) & 1];
            let centre = cell_centre(xyz, root_size * 0.5);
            let start = s.tris.len();
            for &t in &all {
                if tri_box_overlap(&ctx.grid[t as usize].v, centre, root_size * 0.25) {
                    s.tris.push(t);
                }
            }
            let end = s.tris.len();
            if end > start {
                ctx.voxel(&mut s, 1, xyz, start..end, 0..0, &mut top, Some(&mut tasks));
            }
            s.tris.truncate(start);
        }
        drop(all);
        let mut dropped = s.dropped;

        // The subtrees, in parallel.
        let mut results: Vec<Vec<SourceNode>> = Vec::new();
        if !tasks.is_empty() {
            if let Some(bar) = &options.progress {
                bar.start("contours", tasks.len() as u64);
            }
            let next = AtomicUsize::new(0);
            let done: Mutex<Vec<(usize, Vec<SourceNode>)>> = Mutex::new(Vec::with_capacity(tasks.len()));
            let dropped_total = AtomicUsize::new(0);
            let workers = threads.min(tasks.len()).max(1);
            std::thread::scope(|scope| {
                for _ in 0..workers {
                    scope.spawn(|| {
                        let mut s = Scratch::default();
                        loop {
                            let i = next.fetch_add(1, Ordering::Relaxed);
                            let Some(task) = tasks.get(i) else { break };
                            s.tris.clear();
                            s.planes.clear();
                            s.tris.extend_from_slice(&task.tris);
                            s.planes.extend_from_slice(&task.planes);
                            let mut out = Vec::new();
                            let (nt, np) = (s.tris.len(), s.planes.len());
                            ctx.voxel(&mut s, ctx.split, task.xyz, 0..nt, 0..np, &mut out, None);
                            done.lock().unwrap_or_else(|e| e.into_inner()).push((i, out));
                            if let Some(bar) = &options.progress {
                                bar.advance(1);
                            }
                        }
                        dropped_total.fetch_add(s.dropped, Ordering::Relaxed);
                    });
                }
            });
            dropped += dropped_total.into_inner();
            let mut done = done.into_inner().unwrap_or_else(|e| e.into_inner());
            done.sort_unstable_by_key(|d| d.0);
            results = done.into_iter().map(|d| d.1).collect();
        }

        // Concatenate: each task marker is replaced by its subtree.
        let total = top.len() + results.iter().map(Vec::len).sum::<usize>();
        let mut nodes = Vec::with_capacity(total);
        for n in top {
            if n.level == TASK_MARK {
                // Take the task's buffer so that it is freed once copied.
                nodes.append(&mut std::mem::take(&mut results[n.code as usize]));
            } else {
                nodes.push(n);
            }
        }

        let mut stats = ContourStats { leaves: vec![0; depth as usize + 1], dropped, ..Default::default() };
        stats.nodes = nodes.len();
        for n in &nodes {
            if n.leaf.is_some() {
                stats.leaves[n.level as usize] += 1;
                if n.level < depth {
                    stats.early_leaves += 1;
                }
            }
            if n.contour.is_some() {
                stats.contours += 1;
            }
        }
        Ok(Self { depth, nodes, stats })
    }

    /// The nodes in pre-order (see [`SourceNode`]).
    pub fn nodes(&self) -> &[SourceNode] {
        &self.nodes
    }

    /// What the contour construction did (counts for reports).
    pub fn stats(&self) -> &ContourStats {
        &self.stats
    }
}

impl VoxelSource for ContourNodes {
    fn depth(&self) -> u32 {
        self.depth
    }

    fn visit(&self, _sink: &mut dyn FnMut(LeafVoxel) -> Result<(), BuildError>) -> Result<(), BuildError> {
        Err(BuildError::Source("an adaptive source has no fixed-depth view; read it with visit_nodes".into()))
    }

    fn visit_nodes(
        &self,
        sink: &mut dyn FnMut(SourceNode) -> Result<(), BuildError>,
    ) -> Result<(), BuildError> {
        self.nodes.iter().try_for_each(|n| sink(*n))
    }
}

/// Level of the placeholder that stands for a parallel subtree (its code is the task).
const TASK_MARK: u32 = u32::MAX;

/// Tolerance of the polyhedron clipper (voxel-local units).
const EPS: f64 = 1e-9;

/// A polyhedron of less volume than this is empty.
const MIN_VOLUME: f64 = 1e-15;

/// A best score at or below this cuts nothing: no contour.
const MIN_SCORE: f64 = 1e-6;

struct Ctx<'a> {
    mesh: &'a Mesh,
    /// Triangles in full-depth grid units (the voxelizer's grid).
    grid: Vec<GridTri>,
    /// Bit e: edge (v_e, v_{e+1}) is used by this triangle only.
    boundary: Vec<u8>,
    depth: u32,
    /// Deviation in octree-cube units.
    dev: f64,
    /// Level whose voxels become parallel tasks.
    split: u32,
}

/// A subtree at the split level.
struct Task {
    xyz: [u32; 3],
    tris: Vec<u32>,
    planes: Vec<Plane>,
}

/// Per-thread buffers, reused from voxel to voxel.
/// Centre of grid cell `xyz` of edge `size`.
fn cell_centre(xyz: [u32; 3], size: f64) -> DVec3 {
    (UVec3::from(xyz).as_dvec3() + 0.5) * size
}

#[derive(Default)]
struct Scratch {
    /// Stack of triangle lists (a voxel's list, then its current child's, ...).
    tris: Vec<u32>,
    /// Stack of constraint lists.
    planes: Vec<Plane>,
    poly: Polyhedron,
    local: Vec<[DVec3; 3]>,
    pts: Vec<DVec3>,
    clip_a: Vec<DVec3>,
    clip_b: Vec<DVec3>,
    cands: Vec<Cand>,
    pverts: Vec<DVec3>,
    /// Stack of per-triangle masks: the children a triangle's bounding box reaches.
    octants: Vec<u8>,
    dropped: usize,
}

impl Ctx<'_> {
    /// Build voxel `xyz` at `level` with the triangles `s.tris[tris]` and the constraints
    /// `s.planes[cons]`; returns whether anything was emitted.
    #[allow(clippy::too_many_arguments)]
    fn voxel(
        &self,
        s: &mut Scratch,
        level: u32,
        xyz: [u32; 3],
        tris: Range<usize>,
        cons: Range<usize>,
        out: &mut Vec<SourceNode>,
        mut tasks: Option<&mut Vec<Task>>,
    ) -> bool {
        // 1. P = cube ∩ ancestor half-spaces.
        s.poly.reset_cube();
        for i in cons.clone() {
            let p = s.planes[i];
            s.poly.clip(p);
        }
        if s.poly.is_empty() || s.poly.volume() <= MIN_VOLUME {
            s.dropped += 1;
            return false;
        }
        if level == self.split {
            if let Some(tasks) = tasks {
                out.push(SourceNode {
                    level: TASK_MARK,
                    code: tasks.len() as u64,
                    leaf: None,
                    contour: None,
                });
                tasks.push(Task { xyz, tris: s.tris[tris].to_vec(), planes: s.planes[cons].to_vec() });
                return true;
            }
        }
        let size = (1u64 << (self.depth - level)) as f64;
        let inv = 1.0 / size;
        let centre = cell_centre(xyz, size);
        let code = morton_encode(xyz[0], xyz[1], xyz[2]);

        // Triangles in voxel-local coordinates, and their parts inside the cube.
        s.local.clear();
        s.pts.clear();
        for i in tris.clone() {
            let g = &self.grid[s.tris[i] as usize];
            let l = g.v.map(|p| (p - centre) * inv);
            s.local.push(l);
            clip_to_cube(&l, &mut s.pts, &mut s.clip_a, &mut s.clip_b);
        }

        // 2–3. Candidate planes.
        let n = tris.len();
        let step = (n >> 4).max(1);
        s.cands.clear();
        for k in (0..n).step_by(step) {
            let t = s.tris[tris.start + k] as usize;
            let f = self.grid[t].face.as_dvec3();
            if f == DVec3::ZERO {
                continue;
            }
            add_candidate(&mut s.cands, f, 1.0);
            let mask = self.boundary[t];
            for e in 0..3 {
                if mask & (1 << e) == 0 {
                    continue;
                }
                let (p, q) = (s.local[k][e], s.local[k][(e + 1) % 3]);
                if segment_touches_cube(p, q) {
                    add_candidate(&mut s.cands, f.cross(q - p), 0.5);
                }
            }
        }

        // 4–5. Bounds with the decoded normal, scores against P; cut P by the winner.
        s.poly.vertices(&mut s.pverts);
        let mut best: Option<(f64, u32, f64, f64)> = None;
        if !s.pts.is_empty() {
            for cand in &s.cands {
                let w0 = encode_contour_normal(cand.n.as_vec3().to_array());
                let nd = Vec3::from(decode_contour(w0).normal).as_dvec3();
                let (lo, hi) = extent(&s.pts, nd);
                let (lo, hi) = (lo.clamp(-48.0, 48.0), hi.clamp(-48.0, 48.0));
                let (plo, phi) = extent(&s.pverts, nd);
                let score = (phi - hi).max(lo - plo) / nd.length() * cand.weight;
                let better = match best {
                    None => true,
                    Some(b) => score >= b.0,
                };
                if better {
                    best = Some((score, w0, lo, hi));
                }
            }
        }
        let contour = match best {
            Some((score, w0, lo, hi)) if score > MIN_SCORE => {
                // Round outwards to f32 so the encoder's ceiling covers the f64 bounds.
                let lo32 = (lo as f32 - 1e-5).max(-48.0);
                let hi32 = (hi as f32 + 1e-5).min(48.0);
                Some(encode_contour_bounds(w0, lo32, hi32))
            }
            _ => None,
        };
        if let Some(w) = contour {
            for p in slab_planes(w) {
                s.poly.clip(p);
            }
        }

        // 6. Refinement.
        let refine = level < self.depth && {
            s.poly.vertices(&mut s.pverts);
            let dev = self.dev * (1u64 << level) as f64;
            needs_refine(&s.pverts, &s.local, dev)
        };
        let leaf = |s: &Scratch| {
            let ids = s.tris[tris.clone()].iter().copied();
            blend_attributes(self.mesh, &self.grid, ids, centre, inv * inv)
        };
        if !refine {
            out.push(SourceNode { level, code, leaf: Some(leaf(s)), contour });
            return true;
        }

        // 7. Children with the planes that still bound a face of P.
        let cons_start = s.planes.len();
        s.poly.bounding_planes(&mut s.planes);
        let cons_end = s.planes.len();
        let index = out.len();
        if contour.is_some() {
            out.push(SourceNode { level, code, leaf: None, contour });
        }
        let child_size = size * 0.5;
        // Which children each triangle's bounding box reaches (a little generously: the
        // exact test decides).
        let oct = s.octants.len();
        for i in tris.clone() {
            let v = &self.grid[s.tris[i] as usize].v;
            let mut lower = 0u32;
            let mut upper = 0u32;
            for a in 0..3 {
                let mid = centre[a];
                let slack = (mid.abs() + size) * 1e-11;
                if v[0][a].min(v[1][a]).min(v[2][a]) <= mid + slack {
                    lower |= 1 << a;
                }
                if v[0][a].max(v[1][a]).max(v[2][a]) >= mid - slack {
                    upper |= 1 << a;
                }
            }
            let mut mask = 0u8;
            for c in 0..8u32 {
                if (0..3).all(|a| if (c >> a) & 1 == 1 { upper >> a & 1 == 1 } else { lower >> a & 1 == 1 }) {
                    mask |= 1 << c;
                }
            }
            s.octants.push(mask);
        }
        let mut any = false;
        for c in 0..8u32 {
            let bits = [c & 1, (c >> 1) & 1, (c >> 2) & 1];
            let cxyz: [u32; 3] = std::array::from_fn(|a| 2 * xyz[a] + bits[a]);
            let ccentre = cell_centre(cxyz, child_size);
            let ts = s.tris.len();
            for (k, i) in tris.clone().enumerate() {
                let t = s.tris[i];
                if s.octants[oct + k] & (1 << c) != 0
                    && tri_box_overlap(&self.grid[t as usize].v, ccentre, child_size * 0.5)
                {
                    s.tris.push(t);
                }
            }
            let te = s.tris.len();
            if te > ts {
                let ps = s.planes.len();
                for i in cons_start..cons_end {
                    let p = s.planes[i].to_child(c);
                    s.planes.push(p);
                }
                let pe = s.planes.len();
                any |= self.voxel(s, level + 1, cxyz, ts..te, ps..pe, out, tasks.as_deref_mut());
                s.planes.truncate(ps);
            }
            s.tris.truncate(ts);
        }
        s.planes.truncate(cons_start);
        s.octants.truncate(oct);
        if !any {
            let attr = leaf(s);
            if contour.is_some() {
                out[index].leaf = Some(attr);
            } else {
                out.push(SourceNode { level, code, leaf: Some(attr), contour });
            }
        }
        true
    }
}

/// Per triangle, bit e set when edge (v_e, v_{e+1}) is a mesh-boundary edge: used by this
/// triangle only, matched by exact endpoint positions (−0 = +0). Zero-length edges are
/// never boundary edges.
fn boundary_edges(mesh: &Mesh) -> Vec<u8> {
    let key = |p: [f32; 3]| p.map(|c| (c + 0.0).to_bits());
    let edge = |t: usize, e: usize| {
        let tri = &mesh.tris[t];
        let (a, b) = (key(tri.p[e]), key(tri.p[(e + 1) % 3]));
        if a <= b {
            (a, b)
        } else {
            (b, a)
        }
    };
    let hash = |(a, b): ([u32; 3], [u32; 3])| {
        let mut h = 0x9E37_79B9_7F4A_7C15u64;
        for w in a.iter().chain(b.iter()) {
            h = (h ^ *w as u64).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            h ^= h >> 31;
        }
        h
    };
    let mut edges: Vec<(u64, u64)> = Vec::with_capacity(mesh.tris.len() * 3);
    for t in 0..mesh.tris.len() {
        for e in 0..3 {
            let k = edge(t, e);
            if k.0 != k.1 {
                edges.push((hash(k), (t * 3 + e) as u64));
            }
        }
    }
    // Sort by hash, then by the exact endpoints, so that equal edges form one run:
    // O(n log n) however many triangles share an edge.
    let exact = |o: &(u64, u64)| edge((o.1 / 3) as usize, (o.1 % 3) as usize);
    edges.sort_unstable_by(|x, y| x.0.cmp(&y.0).then_with(|| exact(x).cmp(&exact(y))));
    let mut mask = vec![0u8; mesh.tris.len()];
    let mut i = 0;
    while i < edges.len() {
        let me = exact(&edges[i]);
        let mut j = i + 1;
        while j < edges.len() && edges[j].0 == edges[i].0 && exact(&edges[j]) == me {
            j += 1;
        }
        if j == i + 1 {
            let (t, e) = ((edges[i].1 / 3) as usize, (edges[i].1 % 3) as usize);
            mask[t] |= 1 << e;
        }
        i = j;
    }
    mask
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::format::{morton_decode, Attributes};
    use crate::voxelize::chunks::{MeshVoxels, VoxelizeOptions};
    use crate::voxelize::mesh::Tri;
    use std::collections::{BTreeMap, HashMap};

    const UNIT: Cube = Cube { origin: [0.0; 3], size: 1.0 };

    fn mesh(tris: Vec<[[f32; 3]; 3]>) -> Mesh {
        Mesh { tris: tris.into_iter().map(Tri::flat).collect(), materials: vec![Default::default()] }
    }

    fn options(depth: u32, error_level: f32) -> ContourOptions {
        ContourOptions { depth, error_level, threads: 2, progress: None, ..Default::default() }
    }

    /// Is `b` strictly inside `a`?
    fn inside(a: &SourceNode, b: &SourceNode) -> bool {
        b.level > a.level && b.code >> (3 * (b.level - a.level)) == a.code
    }

    /// Strict pre-order by `(code << 3·(depth − level), level)`, nothing inside a leaf,
    /// every internal node carries a contour and is followed by a descendant.
    fn check_order(nodes: &[SourceNode], depth: u32) {
        let key = |n: &SourceNode| (n.code << (3 * (depth - n.level)), n.level);
        for (i, n) in nodes.iter().enumerate() {
            assert!((1..=depth).contains(&n.level), "node {i}: {n:?}");
            assert!(n.code < 1u64 << (3 * n.level), "node {i}: {n:?}");
            let next = nodes.get(i + 1);
            if let Some(m) = next {
                assert!(key(n) < key(m), "node {i}: {n:?} then {m:?}");
            }
            if n.leaf.is_some() {
                assert!(!next.is_some_and(|m| inside(n, m)), "node {i}: something inside a leaf");
            } else {
                assert!(n.contour.is_some(), "node {i}: internal node without contour");
                assert!(next.is_some_and(|m| inside(n, m)), "node {i}: internal node without descendants");
            }
        }
    }

    /// The corners of all mesh triangles clipped to a node's cube, in its local frame.
    fn voxel_points(grid: &[GridTri], depth: u32, n: &SourceNode) -> Vec<DVec3> {
        let size = (1u64 << (depth - n.level)) as f64;
        let centre = cell_centre(morton_decode(n.code), size);
        let (mut pts, mut a, mut b) = (Vec::new(), Vec::new(), Vec::new());
        for g in grid {
            if tri_box_overlap(&g.v, centre, size * 0.5) {
                let l = g.v.map(|p| (p - centre) / size);
                clip_to_cube(&l, &mut pts, &mut a, &mut b);
            }
        }
        pts
    }

    /// Every leaf with its polyhedron as the ray cast sees it: its cube cut by the slabs
    /// of all its ancestors' contours (moved into its frame) and its own.
    fn leaf_polyhedra(nodes: &[SourceNode], mut f: impl FnMut(&SourceNode, &Polyhedron)) {
        let mut stack: Vec<&SourceNode> = Vec::new();
        for n in nodes {
            while stack.last().is_some_and(|top| !inside(top, n)) {
                stack.pop();
            }
            if n.leaf.is_none() {
                stack.push(n);
                continue;
            }
            let mut p = Polyhedron::cube();
            for a in &stack {
                for mut pl in slab_planes(a.contour.unwrap_or(0)) {
                    for j in a.level + 1..=n.level {
                        pl = pl.to_child(((n.code >> (3 * (n.level - j))) & 7) as u32);
                    }
                    p.clip(pl);
                }
            }
            if let Some(w) = n.contour {
                for pl in slab_planes(w) {
                    p.clip(pl);
                }
            }
            f(n, &p);
        }
    }

    fn grid(mesh: &Mesh, depth: u32) -> Vec<GridTri> {
        mesh.tris.iter().map(|t| grid_tri(t, DVec3::ZERO, (1u64 << depth) as f64)).collect()
    }

    /// A quad of the plane z = 0.45 + 0.2x + 0.1y over x, y ∈ [lo, hi].
    fn tilted_quad(lo: f32, hi: f32) -> Mesh {
        let z = |x: f32, y: f32| 0.45 + 0.2 * x + 0.1 * y;
        let c = [[lo, lo], [hi, lo], [hi, hi], [lo, hi]].map(|[x, y]| [x, y, z(x, y)]);
        mesh(vec![[c[0], c[1], c[2]], [c[0], c[2], c[3]]])
    }

    fn plane_distance(p: DVec3) -> f64 {
        (p[2] - 0.45 - 0.2 * p[0] - 0.1 * p[1]).abs() / (1.0f64 + 0.04 + 0.01).sqrt()
    }

    /// Checks (a)–(d) on the quad over x, y ∈ [lo, hi] (within or beyond the cube).
    fn check_planar_quad(depth: u32, error_level: f32, lo: f32, hi: f32) -> ContourStats {
        let m = tilted_quad(lo, hi);
        let built = ContourNodes::build(&m, UNIT, &options(depth, error_level)).expect("build");
        let nodes = built.nodes();
        // (a) order.
        check_order(nodes, depth);
        // (b) every slab covers its voxel's clipped triangle points (decoded normal).
        let g = grid(&m, depth);
        let mut checked = 0;
        for n in nodes {
            let Some(w) = n.contour else { continue };
            let d = decode_contour(w);
            let nd = Vec3::from(d.normal).as_dvec3();
            let (lo, hi) = ((d.pos - d.thick / 2.0) as f64, (d.pos + d.thick / 2.0) as f64);
            let pts = voxel_points(&g, depth, n);
            assert!(!pts.is_empty());
            for p in pts {
                let x = nd.dot(p);
                assert!(x >= lo - 1e-4 && x <= hi + 1e-4, "{n:?}: {x} outside [{lo}, {hi}]");
            }
            checked += 1;
        }
        assert!(checked > 0);
        // (c) early stops, far fewer nodes than the fixed-depth voxels: the quad covers
        // every grid column over its square, so a fixed-depth voxelisation has at least
        // one voxel per column.
        let stats = built.stats();
        let side = ((hi.min(1.0) - lo.max(0.0)) as f64 * (1u64 << depth) as f64).floor() as usize;
        assert!(stats.early_leaves > 0, "{stats:?}");
        assert!(stats.nodes * 8 < side * side, "{stats:?} vs {side}² columns");
        assert_eq!(stats.nodes, nodes.len());
        // (d) an early leaf's polyhedron lies within the deviation of the plane.
        let dev = deviation(error_level);
        let mut early = 0;
        leaf_polyhedra(nodes, |n, p| {
            if n.level == depth {
                return;
            }
            early += 1;
            assert!(!p.is_empty(), "{n:?}");
            let size = 1.0 / (1u64 << n.level) as f64;
            let centre = cell_centre(morton_decode(n.code), size);
            let mut verts = Vec::new();
            p.vertices(&mut verts);
            for v in verts {
                let world = centre + v * size;
                let dist = plane_distance(world);
                assert!(dist <= dev * (1.0 + 1e-6), "{n:?}: vertex {v:?} at {dist} > {dev}");
            }
        });
        assert_eq!(early, stats.early_leaves);
        stats.clone()
    }

    /// A quad spanning the cube. With error level 11 at depth 8 the tree stops at levels
    /// 4–6. (At the default level 15 a plane cannot stop above level 9: the thinnest slab
    /// is 0.75/31 of a voxel, while the deviation is √3·2^(ℓ−15) voxels at level ℓ; see
    /// the next test.)
    #[test]
    fn planar_quad_stops_early() {
        let stats = check_planar_quad(8, 11.0, -0.1, 1.1);
        assert_eq!(stats.contours, stats.nodes, "{stats:?}");
        assert!(stats.leaves[..4].iter().all(|&n| n == 0) && stats.leaves[8] == 0, "{stats:?}");
    }

    /// The default error level at depth 12 on a patch of the plane (its boundary edges
    /// inside the cube): the interior stops at levels 9–10, only voxels along the rim go
    /// deeper.
    #[test]
    fn planar_patch_default_error() {
        let stats = check_planar_quad(12, ContourOptions::default().error_level, 0.3, 0.4);
        assert!(stats.leaves[9] + stats.leaves[10] > 0, "{stats:?}");
        assert!((stats.leaves[11] + stats.leaves[12]) * 8 < stats.leaves[10], "{stats:?}");
    }

    /// An icosphere: the icosahedron subdivided `subdiv` times, vertices shared exactly.
    fn icosphere(subdiv: u32, centre: DVec3, r: f64) -> Mesh {
        let t = (1.0 + 5f64.sqrt()) / 2.0;
        let mut v: Vec<DVec3> = [
            [-1.0, t, 0.0],
            [1.0, t, 0.0],
            [-1.0, -t, 0.0],
            [1.0, -t, 0.0],
            [0.0, -1.0, t],
            [0.0, 1.0, t],
            [0.0, -1.0, -t],
            [0.0, 1.0, -t],
            [t, 0.0, -1.0],
            [t, 0.0, 1.0],
            [-t, 0.0, -1.0],
            [-t, 0.0, 1.0],
        ]
        .map(|p| {
            let p = DVec3::from(p);
            p / p.length()
        })
        .to_vec();
        let mut f: Vec<[usize; 3]> = vec![
            [0, 11, 5],
            [0, 5, 1],
            [0, 1, 7],
            [0, 7, 10],
            [0, 10, 11],
            [1, 5, 9],
            [5, 11, 4],
            [11, 10, 2],
            [10, 7, 6],
            [7, 1, 8],
            [3, 9, 4],
            [3, 4, 2],
            [3, 2, 6],
            [3, 6, 8],
            [3, 8, 9],
            [4, 9, 5],
            [2, 4, 11],
            [6, 2, 10],
            [8, 6, 7],
            [9, 8, 1],
        ];
        for _ in 0..subdiv {
            let mut mid: HashMap<(usize, usize), usize> = HashMap::new();
            let mut m = |a: usize, b: usize, v: &mut Vec<DVec3>| {
                *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                    let p = v[a] + v[b];
                    v.push(p / p.length());
                    v.len() - 1
                })
            };
            let mut next = Vec::with_capacity(f.len() * 4);
            for [a, b, c] in f {
                let (ab, bc, ca) = (m(a, b, &mut v), m(b, c, &mut v), m(c, a, &mut v));
                next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
            }
            f = next;
        }
        let p = |i: usize| (centre + r * v[i]).as_vec3().to_array();
        mesh(f.iter().map(|t| t.map(p)).collect())
    }

    fn sphere() -> Mesh {
        icosphere(4, DVec3::new(0.5, 0.49, 0.51), 0.4)
    }

    /// The fixed-depth voxelizer's voxels of the unit cube.
    fn voxelized(m: &Mesh, depth: u32) -> BTreeMap<u64, Attributes> {
        let src = MeshVoxels::new(m, UNIT, &VoxelizeOptions { depth, threads: 2, ..Default::default() });
        let mut out = BTreeMap::new();
        src.visit(&mut |v| {
            out.insert(v.morton, v.attr);
            Ok(())
        })
        .expect("voxelize");
        out
    }

    #[test]
    fn sphere_default_error() {
        let m = sphere();
        assert_eq!(m.tris.len(), 5120);
        assert!(boundary_edges(&m).iter().all(|&b| b == 0), "a closed mesh has no boundary edges");
        let depth = 7;
        let built = ContourNodes::build(&m, UNIT, &options(depth, 15.0)).expect("build");
        check_order(built.nodes(), depth);
        let fixed = voxelized(&m, depth);
        let leaves: Vec<&SourceNode> = built.nodes().iter().filter(|n| n.leaf.is_some()).collect();
        let full = leaves.iter().filter(|n| n.level == depth).count();
        assert!(full * 10 >= fixed.len() * 9, "{full} of {} voxels", fixed.len());
        for n in leaves.iter().filter(|n| n.level == depth) {
            assert!(fixed.contains_key(&n.code), "{n:?} is not a voxel of the voxelizer");
        }
        let with = leaves.iter().filter(|n| n.contour.is_some()).count();
        assert!(with * 10 >= leaves.len() * 9, "{with} of {} leaves with contours", leaves.len());
        // Slabs cover their voxels' triangles.
        let g = grid(&m, depth);
        for n in built.nodes().iter().step_by(7) {
            let Some(w) = n.contour else { continue };
            let d = decode_contour(w);
            let nd = Vec3::from(d.normal).as_dvec3();
            for p in voxel_points(&g, depth, n) {
                let x = nd.dot(p) as f32;
                assert!((x - d.pos).abs() <= d.thick / 2.0 + 1e-4, "{n:?}: {x} vs {d:?}");
            }
        }
    }

    /// Without early stops (error level 40) the leaves are exactly the voxelizer's voxels,
    /// with the same attributes.
    #[test]
    fn sphere_full_depth_equals_voxelizer() {
        let m = sphere();
        let depth = 7;
        let built = ContourNodes::build(&m, UNIT, &options(depth, 40.0)).expect("build");
        check_order(built.nodes(), depth);
        let stats = built.stats();
        assert_eq!(stats.early_leaves, 0, "{stats:?}");
        let fixed = voxelized(&m, depth);
        let leaves: BTreeMap<u64, Attributes> =
            built.nodes().iter().filter_map(|n| Some((n.code, n.leaf?))).collect();
        assert_eq!(leaves.len(), fixed.len());
        assert!(leaves.keys().eq(fixed.keys()), "occupied sets differ");
        assert!(leaves == fixed, "attributes differ");
        // The same with one thread (no parallel split).
        let single = ContourNodes::build(&m, UNIT, &ContourOptions { threads: 1, ..options(depth, 40.0) });
        assert_eq!(single.expect("build").nodes(), built.nodes());
    }

    /// A single triangle: all three edges are mesh-boundary edges, and along them an edge
    /// plane (normal × edge, perpendicular to the face) wins over the face plane.
    #[test]
    fn open_edge_candidate_wins() {
        let m = mesh(vec![[[0.2, 0.3, 0.4], [0.8, 0.35, 0.5], [0.4, 0.8, 0.6]]]);
        assert_eq!(boundary_edges(&m), vec![0b111]);
        let depth = 7;
        let built = ContourNodes::build(&m, UNIT, &options(depth, 15.0)).expect("build");
        check_order(built.nodes(), depth);
        let g = grid(&m, depth);
        let face = g[0].face.as_dvec3();
        let mut edge_wins = 0;
        for n in built.nodes() {
            let Some(w) = n.contour else { continue };
            let nd = Vec3::from(decode_contour(w).normal).as_dvec3();
            let cos = nd.dot(face).abs() / nd.length();
            if cos < 0.05 {
                edge_wins += 1;
            }
        }
        assert!(edge_wins > 0, "no edge plane won");
        // Face planes win in the other voxels.
        assert!(edge_wins < built.stats().contours);
    }

    #[test]
    fn source_interface_and_errors() {
        let m = tilted_quad(0.2, 0.7);
        let built = ContourNodes::build(&m, UNIT, &options(5, 12.0)).expect("build");
        assert_eq!(built.depth(), 5);
        assert!(matches!(built.visit(&mut |_| Ok(())), Err(BuildError::Source(_))));
        let mut seen = Vec::new();
        built
            .visit_nodes(&mut |n| {
                seen.push(n);
                Ok(())
            })
            .expect("visit_nodes");
        assert_eq!(seen, built.nodes());
        assert!(!seen.is_empty());
        for depth in [0, MAX_DEPTH + 1] {
            assert!(matches!(
                ContourNodes::build(&m, UNIT, &options(depth, 15.0)),
                Err(BuildError::BadDepth(d)) if d == depth
            ));
        }
        assert!(matches!(ContourNodes::build(&m, UNIT, &options(5, f32::NAN)), Err(BuildError::Source(_))));
        let bad = Cube { origin: [0.0; 3], size: 0.0 };
        assert!(matches!(ContourNodes::build(&m, bad, &options(5, 15.0)), Err(BuildError::Source(_))));
        // A mesh outside the cube: no nodes.
        let away = Cube { origin: [5.0; 3], size: 1.0 };
        let none = ContourNodes::build(&m, away, &options(5, 15.0)).expect("build");
        assert!(none.nodes().is_empty() && none.stats().nodes == 0);
        assert!((deviation(15.0) - 3f64.sqrt() / 32768.0).abs() < 1e-18);
    }

    #[test]
    fn polyhedron_cube_and_cuts() {
        let count = |p: &Polyhedron| {
            let mut v = Vec::new();
            p.vertices(&mut v);
            v.len()
        };
        let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
        let p = Polyhedron::cube();
        assert!(close(p.volume(), 1.0) && count(&p) == 8);
        // Half-space through the centre along an axis: a box.
        let mut p = Polyhedron::cube();
        p.clip(Plane::new([1.0, 0.0, 0.0], 0.0).expect("plane"));
        assert!(close(p.volume(), 0.5) && count(&p) == 8 && p.faces.len() == 6);
        let mut planes = Vec::new();
        p.bounding_planes(&mut planes);
        assert_eq!(planes.len(), 1);
        // Through the centre along the diagonal: 4 corners and a hexagon.
        let mut p = Polyhedron::cube();
        p.clip(Plane::new([1.0, 1.0, 1.0], 0.0).expect("plane"));
        assert!(close(p.volume(), 0.5) && count(&p) == 10 && p.faces.len() == 7, "{}", p.volume());
        // Cutting off one corner: a tetrahedron of legs ½.
        let mut p = Polyhedron::cube();
        p.clip(Plane::new([1.0, 1.0, 1.0], 1.0).expect("plane"));
        assert!(close(p.volume(), 1.0 - 1.0 / 48.0) && count(&p) == 10);
        // A slab: two planes.
        let mut p = Polyhedron::cube();
        p.clip(Plane::new([0.0, 1.0, 0.0], 0.1).expect("plane"));
        p.clip(Plane::new([0.0, -1.0, 0.0], 0.1).expect("plane"));
        assert!(close(p.volume(), 0.2) && count(&p) == 8);
        let mut planes = Vec::new();
        p.bounding_planes(&mut planes);
        assert_eq!(planes.len(), 2);
        // A plane that cuts nothing changes nothing.
        p.clip(Plane::new([1.0, 0.0, 0.0], 0.7).expect("plane"));
        assert!(close(p.volume(), 0.2) && p.planes.len() == 8);
    }

    #[test]
    fn polyhedron_cut_to_empty() {
        for (n, d) in [([1.0, 0.0, 0.0], -0.6), ([1.0, 0.0, 0.0], -0.5), ([1.0, 1.0, 1.0], -1.5)] {
            let mut p = Polyhedron::cube();
            p.clip(Plane::new(n, d * DVec3::from(n).length()).expect("plane"));
            assert!(p.is_empty() && p.volume() == 0.0, "{n:?} {d}");
        }
        // Two disjoint half-spaces.
        let mut p = Polyhedron::cube();
        p.clip(Plane::new([0.0, 0.0, 1.0], 0.1).expect("plane"));
        assert!(!p.is_empty());
        p.clip(Plane::new([0.0, 0.0, -1.0], -0.2).expect("plane"));
        assert!(p.is_empty());
        // The child transform: x ≤ 0 leaves nothing of the upper child, all of the lower.
        let pl = Plane::new([1.0, 0.0, 0.0], 0.0).expect("plane");
        let mut upper = Polyhedron::cube();
        upper.clip(pl.to_child(1));
        assert!(upper.is_empty());
        let mut lower = Polyhedron::cube();
        lower.clip(pl.to_child(6));
        assert!((lower.volume() - 1.0).abs() < 1e-12);
    }

    /// Timing on a large closed mesh (about 1.3M triangles): `cargo test --lib
    /// voxelize::contours::tests::large_sphere -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn large_sphere_timing() {
        let small = [
            ("quad, depth 8, error 11", tilted_quad(-0.1, 1.1), 8, 11.0),
            ("patch, depth 12, error 15", tilted_quad(0.3, 0.4), 12, 15.0),
            ("sphere 5120, depth 7, error 15", sphere(), 7, 15.0),
            ("sphere 5120, depth 7, error 40", sphere(), 7, 40.0),
        ];
        for (name, m, depth, error_level) in small {
            let t = std::time::Instant::now();
            let built = ContourNodes::build(&m, UNIT, &options(depth, error_level)).expect("build");
            eprintln!("{name}: {} nodes in {:?}", built.stats().nodes, t.elapsed());
        }
        let t = std::time::Instant::now();
        let m = icosphere(8, DVec3::new(0.5, 0.49, 0.51), 0.4);
        eprintln!("{} triangles in {:?}", m.tris.len(), t.elapsed());
        for depth in [11, 12] {
            let t = std::time::Instant::now();
            let built = ContourNodes::build(&m, UNIT, &options(depth, 15.0)).expect("build");
            eprintln!("depth {depth}: {:?} in {:?}", built.stats(), t.elapsed());
            check_order(built.nodes(), depth);
        }
    }
}
