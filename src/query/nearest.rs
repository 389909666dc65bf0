//! The nearest leaf voxel within a radius: a depth-first descent, nearest child first,
//! that skips every cube farther than the best distance so far (initially the radius).
//! It starts at the smallest node whose cube holds the whole search box: the levels above
//! are one point descent, and a box inside an empty cell (or a leaf) is answered there.

use super::top::{self, TopLevels};
use super::walk::{self, Children, Node, STACK};
use super::VoxelRef;
use crate::format::raycast::RaycastError;

/// The result in local octree units.
pub struct Found {
    pub distance: f32,
    pub voxel: VoxelRef,
    pub point: [f32; 3],
    pub normal: [f32; 3],
}

/// Squared distance from `q` to the closed cube `[lo, hi]`.
#[inline(always)]
pub fn box_distance2(q: [f32; 3], lo: [f32; 3], hi: [f32; 3]) -> f32 {
    let mut d2 = 0.0;
    for k in 0..3 {
        let d = (lo[k] - q[k]).max(q[k] - hi[k]).max(0.0);
        d2 += d * d;
    }
    d2
}

/// Nearest leaf to local point `q` within local distance `r` (inclusive).
pub fn nearest(
    words: &[u32],
    root: u32,
    top: Option<&TopLevels>,
    q: [f32; 3],
    r: f32,
) -> Result<Option<Found>, RaycastError> {
    let mut best2 = r * r;
    let mut best: Option<(VoxelRef, [f32; 3], [f32; 3])> = None;
    let (lo, hi) = walk::cell_bounds(0, [0; 3]);
    if box_distance2(q, lo, hi) > best2 {
        return Ok(None);
    }
    let start = match enclosing(words, walk::root(root), top, q, r)? {
        Start::Node(node) => node,
        Start::Empty => return Ok(None),
        Start::Leaf(voxel) => {
            let (lo, hi) = walk::cell_bounds(voxel.level, voxel.coords);
            return Ok(Some(Found { distance: 0.0, voxel, point: q, normal: normal(q, q, lo, hi) }));
        }
    };
    let mut stack = [Node::default(); STACK];
    stack[0] = start;
    let mut len = 1;
    while len > 0 {
        if best2 == 0.0 && best.is_some() {
            // Nothing is nearer than a voxel at distance 0 (ties keep the first).
            break;
        }
        len -= 1;
        let node = stack[len];
        if node.key as f32 > best2 {
            continue;
        }
        let ch = Children::read(words, &node)?;
        let level = node.level + 1;
        // A child's squared distance is a sum of one term per axis, and each axis has only
        // two child slabs: six terms serve all eight children (the same sums, in the same
        // order, as `box_distance2` of the child's cube).
        let e = walk::edge(level);
        let mut axis = [[0f32; 2]; 3];
        for (k, slabs) in axis.iter_mut().enumerate() {
            for (b, term) in slabs.iter_mut().enumerate() {
                let lo = (node.coords[k] * 2 + b as u32) as f32 * e;
                let d = (lo - q[k]).max(q[k] - (lo + e)).max(0.0);
                *term = d * d;
            }
        }
        // The children within reach, nearest first.
        let mut near = [(0f32, 0u32); 8];
        let mut n = 0;
        let mut valid = ch.valid;
        while valid != 0 {
            let c = valid.trailing_zeros();
            valid &= valid - 1;
            let d2 =
                axis[0][(c & 1) as usize] + axis[1][((c >> 1) & 1) as usize] + axis[2][(c >> 2) as usize];
            if d2 > best2 {
                continue;
            }
            if ch.is_leaf(c) {
                if best.is_none() || d2 < best2 {
                    best2 = d2;
                    let coords = walk::child_coords(node.coords, c);
                    let (lo, hi) = walk::cell_bounds(level, coords);
                    best = Some((VoxelRef { level, coords, node: node.desc, child: c, leaf: true }, lo, hi));
                }
                continue;
            }
            // Insertion sort, farthest first, so that the nearest is pushed last.
            let mut i = n;
            while i > 0 && near[i - 1].0 < d2 {
                near[i] = near[i - 1];
                i -= 1;
            }
            near[i] = (d2, c);
            n += 1;
        }
        for &(d2, c) in &near[..n] {
            if d2 > best2 {
                continue;
            }
            stack[len] =
                Node { desc: ch.desc(c), level, coords: walk::child_coords(node.coords, c), key: d2 as f64 };
            len += 1;
        }
    }
    Ok(best.map(|(voxel, lo, hi)| {
        let point: [f32; 3] = std::array::from_fn(|k| q[k].clamp(lo[k], hi[k]));
        let distance = box_distance2(q, lo, hi).sqrt();
        Found { distance, voxel, point, normal: normal(q, point, lo, hi) }
    }))
}

/// Where the search starts.
enum Start {
    /// The smallest node whose cube holds the search box.
    Node(Node),
    /// The box lies in an empty cell: nothing is within reach.
    Empty,
    /// The box lies in this leaf, which holds `q`: distance 0.
    Leaf(VoxelRef),
}

/// Descend from `node` towards `q` while one child cube holds the whole box `q ± r`
/// (widened by a part in 10^6 and 2^-40 so that rounding never drops a voxel at the rim).
/// With a table, the levels down to its own are one lookup when the box lies in one of its
/// cells (it then lies in one cell of every level above, too).
fn enclosing(
    words: &[u32],
    mut node: Node,
    top: Option<&TopLevels>,
    q: [f32; 3],
    r: f32,
) -> Result<Start, RaycastError> {
    let pad = r as f64 * 1e-6 + 1.0 / (1u64 << 40) as f64;
    let lo = q.map(|v| v as f64 - r as f64 - pad);
    let hi = q.map(|v| v as f64 + r as f64 + pad);
    if let Some(t) = top {
        let cells = (1u64 << t.level()) as f64;
        let (a, b) = (lo.map(|v| (v * cells).floor()), hi.map(|v| (v * cells).floor()));
        if (0..3).all(|k| a[k] == b[k] && a[k] >= 0.0 && b[k] < cells) {
            let cell = a.map(|v| v as u32);
            match t.start_cell(cell) {
                top::Start::Empty => return Ok(Start::Empty),
                top::Start::Leaf(voxel) => return Ok(Start::Leaf(voxel)),
                top::Start::Node(desc) => node = Node { desc, level: t.level(), coords: cell, key: 0.0 },
            }
        }
    }
    while node.level + 1 < crate::constants::S_MAX {
        let level = node.level + 1;
        let cells = (1u64 << level) as f64;
        let mut coords = [0u32; 3];
        for k in 0..3 {
            let (a, b) = ((lo[k] * cells).floor(), (hi[k] * cells).floor());
            if a != b || a < 0.0 || b >= cells {
                return Ok(Start::Node(node));
            }
            coords[k] = a as u32;
        }
        let c = (coords[0] & 1) | (coords[1] & 1) << 1 | (coords[2] & 1) << 2;
        let ch = Children::read(words, &node)?;
        if (ch.valid >> c) & 1 == 0 {
            return Ok(Start::Empty);
        }
        if ch.is_leaf(c) {
            return Ok(Start::Leaf(VoxelRef { level, coords, node: node.desc, child: c, leaf: true }));
        }
        node = Node { desc: ch.desc(c), level, coords, key: 0.0 };
    }
    Ok(Start::Node(node))
}

/// From the closest point towards `q`; inside the cube, the outward normal of its nearest face.
fn normal(q: [f32; 3], point: [f32; 3], lo: [f32; 3], hi: [f32; 3]) -> [f32; 3] {
    let d: [f32; 3] = std::array::from_fn(|k| q[k] - point[k]);
    let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    if len > 0.0 {
        return d.map(|v| v / len);
    }
    let (mut gap, mut n) = (f32::INFINITY, [0.0f32; 3]);
    for k in 0..3 {
        for (g, s) in [(q[k] - lo[k], -1.0), (hi[k] - q[k], 1.0)] {
            if g < gap {
                gap = g;
                n = [0.0; 3];
                n[k] = s;
            }
        }
    }
    n
}
