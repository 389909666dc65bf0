//! Collision and proximity queries on the voxel set of an octree, in world coordinates
//! (the octree's [`Cube`]): point occupancy at a level, the nearest occupied voxel within a
//! radius, segment and ray casts, box overlap (any voxel, and the count) and sphere sweeps.
//!
//! Every query walks the descriptors from the root and prunes on the child masks (spec
//! §2): a subtree is only entered when its cube can still change the answer. Nothing is
//! allocated per query; the traversal stacks are fixed arrays. The voxel set is the set of
//! leaf cubes, half-open `[lo, lo + edge)` per axis as in spec §1 (contours are not
//! applied). Malformed words give [`QueryError::Words`], never an out-of-range read.
//!
//! The point lookup itself is [`crate::format::query`]'s descent (re-exported here).
//! Results carry the hit voxel as a [`VoxelRef`] (level, integer coordinates, parent
//! descriptor and child index).

mod batch;
mod boxes;
pub mod dag;
#[cfg(feature = "vulkan")]
pub mod gpu;
mod nearest;
pub mod ops;
mod sweep;
pub mod top;
mod walk;

pub use crate::format::query::{locate, occupied, voxel_at, Lookup, VoxelRef};
pub use top::TopLevels;

use crate::constants::S_MAX;
use crate::format::raycast::{cast_ray, voxel_coords, CastOptions, Ray, RaycastError};
use crate::format::{Cube, Octree};
use glam::{DVec3, Vec3};

/// Errors of a query: unusable input, or words that cannot be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum QueryError {
    /// A coordinate, radius or distance is NaN or infinite, a radius is negative, a box
    /// has `min > max`, or a level is out of range.
    #[error("bad query: {0}")]
    BadInput(String),
    /// The words are malformed (a pointer outside the buffer, a tree too deep).
    #[error(transparent)]
    Words(#[from] RaycastError),
    /// The GPU kernel's descent read outside the words (malformed words).
    #[error("the query kernel read outside the octree words (malformed tree)")]
    Fault,
    /// The GPU kernel's search stopped at its cap of descriptor reads (the count given):
    /// it has no answer (the CPU query has no cap).
    #[error("the query kernel stopped at its cap of {0} descriptor reads")]
    Capped(u32),
}

/// The nearest occupied voxel found by [`Query::nearest`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Nearest {
    /// World distance from the query point to the voxel (0 inside it).
    pub distance: f32,
    /// The leaf voxel.
    pub voxel: VoxelRef,
    /// The voxel's closest point to the query point (world space; the point itself inside).
    pub point: [f32; 3],
    /// Unit surface normal: from the closest point towards the query point, or, for a
    /// point inside the voxel, the outward normal of the voxel face nearest to it.
    pub normal: [f32; 3],
}

/// The first voxel a segment meets ([`Query::segment`], [`Query::ray`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SegmentHit {
    /// World distance from the segment's start to the hit.
    pub distance: f32,
    /// Fraction of the segment, in `[0, 1]`.
    pub t: f32,
    /// World hit point (inside the hit voxel).
    pub point: [f32; 3],
    /// The leaf voxel.
    pub voxel: VoxelRef,
    /// Outward normal of the entered face; `None` when the segment starts inside the voxel.
    pub normal: Option<[f32; 3]>,
}

/// The first contact of a sphere moving along a segment ([`Query::sweep`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SweepHit {
    /// Fraction of the path, in `[0, 1]`, at first contact.
    pub t: f32,
    /// World distance travelled by the centre until contact.
    pub distance: f32,
    /// World position of the centre at contact.
    pub center: [f32; 3],
    /// The leaf voxel touched.
    pub voxel: VoxelRef,
    /// Unit normal at the contact: from the voxel's closest point towards the centre (the
    /// path direction reversed when the sphere starts with its centre inside the voxel).
    pub normal: [f32; 3],
}

/// The queries on one octree: the descriptor words, the root and the world cube, and
/// optionally a dense table of an upper level ([`Query::with_top`]).
#[derive(Clone, Copy, Debug)]
pub struct Query<'a> {
    words: &'a [u32],
    root: u32,
    cube: Cube,
    top: Option<&'a TopLevels>,
}

impl<'a> Query<'a> {
    /// The queries on `octree`.
    pub fn new(octree: &'a Octree) -> Self {
        Query { words: &octree.words, root: octree.root, cube: octree.cube, top: None }
    }

    /// The queries on raw words (root descriptor at dword `root`) mapped onto `cube`.
    pub fn from_parts(words: &'a [u32], root: u32, cube: Cube) -> Self {
        Query { words, root, cube, top: None }
    }

    /// These queries with the table `top` ([`TopLevels::new`] of the same tree): point
    /// descents (occupancy, and the start of `nearest`) begin at its level. The answers do
    /// not change. A table of another tree is refused.
    pub fn with_top(self, top: &'a TopLevels) -> Result<Self, QueryError> {
        if !top.fits(self.words, self.root) {
            return Err(QueryError::BadInput("the top-level table was built on another tree".into()));
        }
        Ok(Query { top: Some(top), ..self })
    }

    /// The top-level table in use, if any.
    pub fn top(&self) -> Option<&'a TopLevels> {
        self.top
    }

    /// The world cube the octree maps onto.
    pub fn cube(&self) -> Cube {
        self.cube
    }

    /// The descriptor words.
    pub fn words(&self) -> &'a [u32] {
        self.words
    }

    /// Dword index of the root descriptor.
    pub fn root(&self) -> u32 {
        self.root
    }

    /// The occupied voxel that makes the world point occupied at `level` (1..=23; `None`:
    /// the leaves): the voxel at `level` on the point's path when the tree has one there,
    /// or a leaf above `level` that contains the point. `None` for an empty cell or a
    /// point outside the cube. At the leaves, this is "the point lies in a leaf".
    pub fn occupancy(&self, p: [f32; 3], level: Option<u32>) -> Result<Option<VoxelRef>, QueryError> {
        finite(&p, "point")?;
        let level = occupancy_level(level)?;
        let o = self.cube.to_octree(p);
        if let Some(t) = self.top.filter(|t| level > t.level()) {
            let Some(m) = top::mantissas(o) else { return Ok(None) };
            return Ok(match t.start(m) {
                top::Start::Empty => None,
                top::Start::Leaf(v) => Some(v),
                top::Start::Node(node) => top::descend(self.words, node, t.level() + 1, m, level)?,
            });
        }
        Ok(match locate(self.words, self.root, o, level)? {
            Lookup::Voxel(v) => Some(v),
            _ => None,
        })
    }

    /// Is the world point occupied at `level` (see [`Query::occupancy`])?
    pub fn occupied(&self, p: [f32; 3], level: Option<u32>) -> Result<bool, QueryError> {
        Ok(self.occupancy(p, level)?.is_some())
    }

    /// The nearest leaf voxel within world distance `radius` of `p` (inclusive), with the
    /// distance to it (0 inside), its closest point and a normal. `None` when no voxel is
    /// that close. Ties go to the leaf with the smallest minimum corner (x, then y, then z),
    /// whatever the order of the search. [`Query::nearest_batch`] answers many at once.
    pub fn nearest(&self, p: [f32; 3], radius: f32) -> Result<Option<Nearest>, QueryError> {
        finite(&p, "point")?;
        let r = self.local_length(radius, "radius")?;
        let q = self.local(p);
        Ok(nearest::nearest(self.words, self.root, self.top, q, r)?.map(|f| self.nearest_world(f)))
    }

    /// The world view of a nearest leaf found in local units.
    fn nearest_world(&self, found: nearest::Found) -> Nearest {
        Nearest {
            distance: found.distance * self.cube.size,
            voxel: found.voxel,
            point: self.world(found.point),
            normal: found.normal,
        }
    }

    /// The first leaf voxel the segment from `a` to `b` meets (the exact ray cast of
    /// spec §7 with no footprint, contours off).
    pub fn segment(&self, a: [f32; 3], b: [f32; 3]) -> Result<Option<SegmentHit>, QueryError> {
        finite(&a, "segment start")?;
        finite(&b, "segment end")?;
        let Some(ray) = self.segment_ray(a, b) else {
            // A point: it hits what contains it, at once.
            return Ok(self.occupancy(a, None)?.map(|voxel| SegmentHit {
                distance: 0.0,
                t: 0.0,
                point: a,
                voxel,
                normal: None,
            }));
        };
        let options = CastOptions { contours: false, ..CastOptions::default() };
        let r = cast_ray(self.words, self.root, &ray, &options)?;
        Ok(self.segment_hit(a, b, &ray, r.hit, r.t, r.pos, r.scale, r.node, r.child))
    }

    /// The octree ray of a segment (`None` when it has no length in octree space): t in
    /// `[0, 1]` spans the segment exactly, so the cast's own range is the segment.
    pub fn segment_ray(&self, a: [f32; 3], b: [f32; 3]) -> Option<Ray> {
        let o = self.cube.to_octree(a);
        let e = self.cube.to_octree(b);
        let d: [f32; 3] = std::array::from_fn(|k| e[k] - o[k]);
        (d != [0.0; 3] && d.iter().all(|v| v.is_finite())).then(|| Ray::new(o, d))
    }

    /// The world view of a cast of [`Query::segment_ray`] (shared with the GPU batch).
    #[allow(clippy::too_many_arguments)]
    pub fn segment_hit(
        &self,
        a: [f32; 3],
        b: [f32; 3],
        ray: &Ray,
        hit: bool,
        t: f32,
        pos: [f32; 3],
        scale: u32,
        node: u32,
        child: u32,
    ) -> Option<SegmentHit> {
        if !hit || scale >= S_MAX {
            return None;
        }
        let level = S_MAX - scale;
        let coords = voxel_coords(pos, scale);
        let leaf = true;
        let voxel = VoxelRef { level, coords, node, child, leaf };
        let length = path_length(a, b);
        Some(SegmentHit {
            distance: (t as f64 * length) as f32,
            t,
            point: self.cube.to_world(pos),
            voxel,
            normal: entered_normal(ray, &voxel),
        })
    }

    /// The first leaf voxel along the ray from `origin` in direction `dir` (any non-zero
    /// length) within world distance `max_distance`.
    pub fn ray(
        &self,
        origin: [f32; 3],
        dir: [f32; 3],
        max_distance: f32,
    ) -> Result<Option<SegmentHit>, QueryError> {
        let (a, b) = self.ray_segment(origin, dir, max_distance)?;
        self.segment(a, b)
    }

    /// The segment of [`Query::ray`]: the distance is cut where the ray has left the cube
    /// for good, so that far ends stay finite.
    pub fn ray_segment(
        &self,
        origin: [f32; 3],
        dir: [f32; 3],
        max_distance: f32,
    ) -> Result<([f32; 3], [f32; 3]), QueryError> {
        finite(&origin, "origin")?;
        finite(&dir, "direction")?;
        if !(max_distance.is_finite() && max_distance >= 0.0) {
            return Err(QueryError::BadInput(format!("max distance {max_distance} is not finite and >= 0")));
        }
        let len = dvec(dir).length();
        if len == 0.0 {
            return Err(QueryError::BadInput("direction is zero".into()));
        }
        let c = self.cube;
        let centre = dvec(c.origin) + DVec3::splat(0.5 * c.size as f64);
        let o = dvec(origin);
        let far = o.distance(centre) + c.size as f64 * 3f64.sqrt();
        let s = (max_distance as f64).min(far) / len;
        Ok((origin, (o + dvec(dir) * s).as_vec3().to_array()))
    }

    /// Does any leaf voxel meet the closed world box `[min, max]`?
    pub fn overlaps(&self, min: [f32; 3], max: [f32; 3]) -> Result<bool, QueryError> {
        let b = self.grid_box(min, max)?;
        Ok(boxes::overlap(self.words, self.root, &b, true)? > 0)
    }

    /// How many leaf voxels meet the closed world box `[min, max]`?
    pub fn overlap_count(&self, min: [f32; 3], max: [f32; 3]) -> Result<u64, QueryError> {
        let b = self.grid_box(min, max)?;
        Ok(boxes::overlap(self.words, self.root, &b, false)?)
    }

    /// The closed box in finest-grid cells (2^-23 octree units): see [`GridBox`].
    pub fn grid_box(&self, min: [f32; 3], max: [f32; 3]) -> Result<GridBox, QueryError> {
        finite(&min, "box min")?;
        finite(&max, "box max")?;
        if (0..3).any(|k| min[k] > max[k]) {
            return Err(QueryError::BadInput(format!("box min {min:?} is above max {max:?}")));
        }
        let (lo, hi) = (self.cube.to_octree(min), self.cube.to_octree(max));
        Ok(GridBox { min: lo.map(grid_cell), max: hi.map(grid_cell) })
    }

    /// The first contact of a sphere of world radius `radius` whose centre moves from `a`
    /// to `b` with the leaf voxels (touching counts). `None` when it reaches `b` without one.
    pub fn sweep(&self, a: [f32; 3], b: [f32; 3], radius: f32) -> Result<Option<SweepHit>, QueryError> {
        finite(&a, "path start")?;
        finite(&b, "path end")?;
        let r = self.local_length(radius, "radius")?;
        let (qa, qb) = (self.local(a), self.local(b));
        let Some(found) = sweep::sweep(self.words, self.root, qa, qb, r)? else {
            return Ok(None);
        };
        Ok(Some(self.sweep_world(a, b, found)))
    }

    /// The world hit of a local sweep contact on the path `a -> b` (world).
    pub(crate) fn sweep_world(&self, a: [f32; 3], b: [f32; 3], found: sweep::Found) -> SweepHit {
        let (da, db) = (dvec(a), dvec(b));
        let length = path_length(a, b);
        SweepHit {
            t: found.t as f32,
            distance: (found.t * length) as f32,
            center: (da + found.t * (db - da)).as_vec3().to_array(),
            voxel: found.voxel,
            normal: found.normal,
        }
    }

    /// World point to local octree coordinates (`[0, 1)^3` is the cube), through the same
    /// rounding as the point lookup (`Cube::to_octree`).
    pub fn local(&self, p: [f32; 3]) -> [f32; 3] {
        self.cube.to_octree(p).map(|v| v - 1.0)
    }

    fn world(&self, q: [f32; 3]) -> [f32; 3] {
        self.cube.to_world(q.map(|v| v + 1.0))
    }

    fn local_length(&self, r: f32, what: &str) -> Result<f32, QueryError> {
        if !(r.is_finite() && r >= 0.0) {
            return Err(QueryError::BadInput(format!("{what} {r} is not finite and >= 0")));
        }
        Ok(r / self.cube.size)
    }

    /// The world cube `[lo, hi]` of a voxel.
    pub fn voxel_box(&self, v: &VoxelRef) -> ([f32; 3], [f32; 3]) {
        let (lo, hi) = walk::cell_bounds(v.level, v.coords);
        (self.world(lo), self.world(hi))
    }
}

/// A closed box in finest-grid cells: cell `i` is `[1 + i·2^-23, 1 + (i+1)·2^-23)` in
/// octree space; a box meets a voxel `[lo, hi)` (in cells) when, on every axis,
/// `lo <= max` and `hi > min`. Cells outside the cube are -1 and 2^23.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GridBox {
    /// First cell on each axis.
    pub min: [i64; 3],
    /// Last cell on each axis (inclusive).
    pub max: [i64; 3],
}

/// The finest-grid cell of an octree coordinate, clamped to one cell beyond either side.
fn grid_cell(x: f32) -> i64 {
    let cells = ((x as f64 - 1.0) * (1u64 << S_MAX) as f64).floor();
    cells.clamp(-1.0, (1u64 << S_MAX) as f64) as i64
}

/// The deepest level of an occupancy query: `level` (1..=23), or the leaves.
fn occupancy_level(level: Option<u32>) -> Result<u32, QueryError> {
    match level {
        None => Ok(S_MAX),
        Some(l) if (1..=S_MAX).contains(&l) => Ok(l),
        Some(l) => Err(QueryError::BadInput(format!("level {l} is out of range (1..=23)"))),
    }
}

/// A world point or vector in double precision.
fn dvec(v: [f32; 3]) -> DVec3 {
    DVec3::from(v.map(f64::from))
}

/// World length of the path from `a` to `b` (the difference in single precision, as the
/// octree ray's direction is).
fn path_length(a: [f32; 3], b: [f32; 3]) -> f64 {
    (Vec3::from(b) - Vec3::from(a)).as_dvec3().length()
}

fn finite(v: &[f32; 3], what: &str) -> Result<(), QueryError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(QueryError::BadInput(format!("{what} {v:?} is not finite")))
    }
}

/// The outward normal of the face through which the ray enters the voxel, or `None` when
/// the ray starts inside it.
fn entered_normal(ray: &Ray, v: &VoxelRef) -> Option<[f32; 3]> {
    let (lo, hi) = walk::cell_bounds(v.level, v.coords);
    let (mut best, mut axis) = (f64::NEG_INFINITY, 3);
    for k in 0..3 {
        let d = ray.d[k] as f64;
        if d == 0.0 {
            continue;
        }
        let plane = if d > 0.0 { lo[k] } else { hi[k] } as f64 + 1.0;
        let t = (plane - ray.o[k] as f64) / d;
        if t > best {
            (best, axis) = (t, k);
        }
    }
    if axis == 3 || best < 0.0 {
        return None;
    }
    let mut n = [0.0f32; 3];
    n[axis] = if ray.d[axis] > 0.0 { -1.0 } else { 1.0 };
    Some(n)
}
