//! Brushes: what an edit covers, in world coordinates, rasterised onto the voxel grid.
//!
//! A voxel `v` (integer coordinates) belongs to a brush when its **centre** `v + ½` (in
//! voxel units, `q = (p − origin)/size · 2^depth`) lies inside the brush's shape:
//!
//! - sphere: `|v + ½ − c|² ≤ r²` (evaluated in f64);
//! - box: `min ≤ v + ½ ≤ max` on every axis (inclusive);
//! - voxel: the one voxel that contains the point (`floor(q)`);
//! - stamp: stamp voxel `s` lands on `floor(q_at) + s`.
//!
//! Voxels of a brush outside `0..2^depth` are clipped: they are not applied and are
//! counted in [`super::EditReport::clipped`].

use super::EditError;
use crate::format::{Attributes, Cube, VoxelSet};
use glam::DVec3;
use std::sync::Arc;

/// Most grid rows (`y`, `z` pairs) one brush may span, clipped rows included: bounds the
/// work of one edit (a sphere of radius 2048 voxels spans about 13 million).
pub const MAX_BRUSH_ROWS: u64 = 1 << 24;

/// Most voxels a stamp may hold.
pub const MAX_STAMP_VOXELS: usize = 1 << 26;

/// What an edit does to the voxels its brush covers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Op {
    /// Set: the voxels become occupied with the brush's attributes (CSG union, "fill").
    Union,
    /// Clear: the voxels become empty (CSG subtract, "carve").
    Subtract,
    /// Recolour the occupied voxels (colour only; normal and material are kept); empty
    /// voxels stay empty.
    Paint,
}

/// A voxel model placed into the grid voxel for voxel (one stamp voxel = one voxel of the
/// edited octree).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Stamp {
    voxels: Vec<([u32; 3], Attributes)>,
}

impl Stamp {
    /// A stamp of integer coordinates (relative to the stamp's origin) and attributes.
    pub fn new(voxels: Vec<([u32; 3], Attributes)>) -> Result<Self, EditError> {
        if voxels.len() > MAX_STAMP_VOXELS {
            return Err(EditError::Stamp(format!(
                "{} voxels, more than the {MAX_STAMP_VOXELS} a stamp may hold",
                voxels.len()
            )));
        }
        Ok(Self { voxels })
    }

    /// The voxels of a voxel set (its Morton codes decoded).
    pub fn from_voxel_set(set: &VoxelSet) -> Result<Self, EditError> {
        Self::new(set.voxels().iter().map(|v| (crate::format::morton_decode(v.morton), v.attr)).collect())
    }

    /// The leaves of an octree at its full depth; a leaf above full depth (a contour
    /// build) becomes all the voxels it covers. Attributes as stored, decoded.
    pub fn from_octree(octree: &crate::format::ValidOctree) -> Result<Self, EditError> {
        let depth = octree.depth;
        let mut voxels = Vec::new();
        let mut too_many = false;
        octree.for_each_leaf(|v| {
            let attr = v.attr.map(|a| super::exact::base_attributes(&a)).unwrap_or_default();
            let extra = 3 * (depth.saturating_sub(v.level));
            let n = 1u64.checked_shl(extra).unwrap_or(u64::MAX);
            if too_many || voxels.len() as u64 + n > MAX_STAMP_VOXELS as u64 {
                too_many = true;
                return;
            }
            for i in 0..n {
                let m = v.morton << extra | i;
                voxels.push((crate::format::morton_decode(m), attr));
            }
        })?;
        if too_many {
            return Err(EditError::Stamp(format!("more than {MAX_STAMP_VOXELS} voxels")));
        }
        Self::new(voxels)
    }

    /// The voxels: coordinates relative to the stamp's origin and attributes.
    pub fn voxels(&self) -> &[([u32; 3], Attributes)] {
        &self.voxels
    }
}

/// The region an edit covers, in world coordinates.
#[derive(Clone, Debug, PartialEq)]
pub enum Shape {
    /// The one voxel that contains a point.
    Voxel([f32; 3]),
    /// A ball: centre and radius (≥ 0).
    Sphere {
        /// Centre.
        center: [f32; 3],
        /// Radius (finite, ≥ 0).
        radius: f32,
    },
    /// An axis-aligned box, `min ≤ max` on every axis.
    Box {
        /// Minimum corner.
        min: [f32; 3],
        /// Maximum corner.
        max: [f32; 3],
    },
    /// A stamp whose origin voxel lands on the voxel containing `at`.
    Stamp {
        /// The voxels.
        stamp: Arc<Stamp>,
        /// World position of the stamp's origin.
        at: [f32; 3],
    },
}

/// One edit: a shape, an operation and the attributes it writes (for a stamp, each
/// voxel's own attributes are used instead).
#[derive(Clone, Debug, PartialEq)]
pub struct Edit {
    /// Where.
    pub shape: Shape,
    /// What.
    pub op: Op,
    /// Colour (and for union, material) written; the normal of union voxels comes from
    /// the shape (sphere: radial; box: the nearest face) unless the shape is a stamp.
    pub attr: Attributes,
}

impl Edit {
    /// A union edit.
    pub fn fill(shape: Shape, attr: Attributes) -> Self {
        Self { shape, op: Op::Union, attr }
    }
    /// A subtract edit.
    pub fn carve(shape: Shape) -> Self {
        Self { shape, op: Op::Subtract, attr: Attributes::default() }
    }
    /// A paint edit with a colour.
    pub fn paint(shape: Shape, rgba: [u8; 4]) -> Self {
        Self { shape, op: Op::Paint, attr: Attributes { rgba, ..Attributes::default() } }
    }
}

fn finite(what: &'static str, v: &[f32]) -> Result<(), EditError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(EditError::NonFinite(what))
    }
}

impl Edit {
    /// Check the edit's numbers (what [`super::Overlay::apply`] checks before it applies
    /// a batch).
    pub fn validate(&self) -> Result<(), EditError> {
        validate(self)
    }
}

/// Check an edit's numbers before anything is applied.
pub(crate) fn validate(edit: &Edit) -> Result<(), EditError> {
    finite("normal", &edit.attr.normal)?;
    match &edit.shape {
        Shape::Voxel(p) => finite("voxel position", p),
        Shape::Sphere { center, radius } => {
            finite("sphere centre", center)?;
            finite("sphere radius", &[*radius])?;
            if *radius < 0.0 {
                return Err(EditError::NegativeRadius(*radius));
            }
            Ok(())
        }
        Shape::Box { min, max } => {
            finite("box corner", min)?;
            finite("box corner", max)?;
            match (0..3).find(|&a| min[a] > max[a]) {
                Some(axis) => Err(EditError::InvertedBox(axis)),
                None => Ok(()),
            }
        }
        Shape::Stamp { at, .. } => finite("stamp position", at),
    }
}

/// The grid a brush is rasterised onto.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Grid {
    /// World → voxel units: `q = (p − origin) · scale`.
    pub origin: DVec3,
    pub scale: f64,
    /// Voxels per axis, `2^depth`.
    pub n: i64,
}

impl Grid {
    pub fn new(cube: &Cube, depth: u32) -> Self {
        let n = 1i64 << depth;
        Self { origin: DVec3::from(cube.origin.map(f64::from)), scale: n as f64 / cube.size as f64, n }
    }
    fn to_voxel(self, p: [f32; 3]) -> DVec3 {
        (DVec3::from(p.map(f64::from)) - self.origin) * self.scale
    }
    fn inside(self, v: [i64; 3]) -> bool {
        v.iter().all(|&c| (0..self.n).contains(&c))
    }
}

/// A voxel a brush covers, inside the grid: its coordinates and the brush's normal there.
pub(crate) struct Covered {
    pub v: [u32; 3],
    pub normal: [f32; 3],
    /// For stamps: the stamp voxel's attributes.
    pub attr: Option<Attributes>,
}

fn check_rows(rows: f64) -> Result<(), EditError> {
    if rows > MAX_BRUSH_ROWS as f64 {
        Err(EditError::TooLarge(rows))
    } else {
        Ok(())
    }
}

/// Integer range of voxels whose centre `v + ½` lies in `[lo, hi]`.
fn centre_range(lo: f64, hi: f64) -> (i64, i64) {
    ((lo - 0.5).ceil() as i64, (hi - 0.5).floor() as i64)
}

/// Check that a brush's work is bounded ([`MAX_BRUSH_ROWS`], a stamp position that fits).
pub(crate) fn check_size(edit: &Edit, grid: Grid) -> Result<(), EditError> {
    match &edit.shape {
        Shape::Voxel(_) => Ok(()),
        Shape::Sphere { radius, .. } => check_rows((2.0 * *radius as f64 * grid.scale + 1.0).powi(2)),
        // A box visits only its rows inside the grid and counts the rest.
        Shape::Box { .. } => Ok(()),
        Shape::Stamp { at, .. } => {
            let o = grid.to_voxel(*at).to_array();
            let far = o.iter().fold(0.0f64, |m, c| m.max(c.abs()));
            if far > 1e15 {
                Err(EditError::TooLarge(far))
            } else {
                Ok(())
            }
        }
    }
}

/// Visit every covered voxel inside the grid; returns the number of clipped voxels.
pub(crate) fn rasterise(edit: &Edit, grid: Grid, f: &mut dyn FnMut(Covered)) -> Result<u64, EditError> {
    check_size(edit, grid)?;
    let mut clipped = 0u64;
    match &edit.shape {
        Shape::Voxel(p) => {
            let q = grid.to_voxel(*p);
            let v = q.to_array().map(|c| c.floor() as i64);
            if grid.inside(v) {
                f(Covered { v: v.map(|c| c as u32), normal: edit.attr.normal, attr: None });
            } else {
                clipped += 1;
            }
        }
        Shape::Sphere { center, radius } => {
            let c = grid.to_voxel(*center);
            let r = *radius as f64 * grid.scale;
            let r2 = r * r;
            let d2 = |v: i64, a: usize| {
                let d = v as f64 + 0.5 - c[a];
                d * d
            };
            let (z0, z1) = centre_range(c[2] - r, c[2] + r);
            let (y0, y1) = centre_range(c[1] - r, c[1] + r);
            for z in z0..=z1 {
                let dz = d2(z, 2);
                for y in y0..=y1 {
                    let rem = r2 - dz - d2(y, 1);
                    if rem < 0.0 {
                        continue;
                    }
                    let w = rem.sqrt();
                    let (mut x0, mut x1) = centre_range(c[0] - w, c[0] + w);
                    // The span from the square root, corrected so that it is exactly the
                    // set of x with d² ≤ r² (the predicate of the module comment).
                    let ins = |x: i64| d2(x, 0) + d2(y, 1) + dz <= r2;
                    while x0 <= x1 && !ins(x0) {
                        x0 += 1;
                    }
                    while ins(x0 - 1) {
                        x0 -= 1;
                    }
                    while x1 >= x0 && !ins(x1) {
                        x1 -= 1;
                    }
                    while x1 >= x0 && ins(x1 + 1) {
                        x1 += 1;
                    }
                    if x0 > x1 {
                        continue;
                    }
                    let (lo, hi) = (x0.max(0), x1.min(grid.n - 1));
                    let row_in = (0..grid.n).contains(&y) && (0..grid.n).contains(&z);
                    let inside = if row_in && lo <= hi { (hi - lo + 1) as u64 } else { 0 };
                    clipped += (x1 - x0 + 1) as u64 - inside;
                    if inside == 0 {
                        continue;
                    }
                    for x in lo..=hi {
                        let d = [x as f64 + 0.5 - c[0], y as f64 + 0.5 - c[1], z as f64 + 0.5 - c[2]];
                        let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                        let normal = if l > 0.0 { d.map(|v| (v / l) as f32) } else { [0.0, 0.0, 1.0] };
                        f(Covered { v: [x as u32, y as u32, z as u32], normal, attr: None });
                    }
                }
            }
        }
        Shape::Box { min, max } => {
            let (qa, qb) = (grid.to_voxel(*min), grid.to_voxel(*max));
            let ranges: [(i64, i64); 3] = std::array::from_fn(|a| centre_range(qa[a], qb[a]));
            if ranges.iter().any(|&(a, b)| a > b) {
                return Ok(0);
            }
            let len = |a: usize| (ranges[a].1 - ranges[a].0 + 1) as f64;
            let clamp = |a: usize| (ranges[a].0.max(0), ranges[a].1.min(grid.n - 1));
            let total = len(0) * len(1) * len(2);
            let [cx, cy, cz] = [clamp(0), clamp(1), clamp(2)];
            let span = |(a, b): (i64, i64)| if a <= b { (b - a + 1) as f64 } else { 0.0 };
            let inside = span(cx) * span(cy) * span(cz);
            clipped += (total - inside) as u64;
            let centre = (qa + qb) * 0.5;
            let half = ((qb - qa) * 0.5).max(DVec3::splat(1e-9));
            for z in cz.0..=cz.1 {
                for y in cy.0..=cy.1 {
                    for x in cx.0..=cx.1 {
                        let p = DVec3::new(x as f64, y as f64, z as f64) + 0.5;
                        // Normal of the face the voxel is nearest to (relative to the half size).
                        let rel = (p - centre) / half;
                        let axis = (0..3).max_by(|&a, &b| rel[a].abs().total_cmp(&rel[b].abs())).unwrap_or(0);
                        let mut normal = [0.0; 3];
                        normal[axis] = if rel[axis] < 0.0 { -1.0 } else { 1.0 };
                        f(Covered { v: [x as u32, y as u32, z as u32], normal, attr: None });
                    }
                }
            }
        }
        Shape::Stamp { stamp, at } => {
            let o = grid.to_voxel(*at).to_array().map(|c| c.floor() as i64);
            for (s, attr) in stamp.voxels() {
                let v: [i64; 3] = std::array::from_fn(|a| o[a] + s[a] as i64);
                if grid.inside(v) {
                    f(Covered { v: v.map(|c| c as u32), normal: attr.normal, attr: Some(*attr) });
                } else {
                    clipped += 1;
                }
            }
        }
    }
    Ok(clipped)
}
