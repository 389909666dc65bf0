//! The nearest leaf voxel within a radius: a depth-first search, nearest child first, that
//! skips every cube farther than the best distance so far (initially the radius).
//!
//! With a top-level table, the search starts at the table's cells that the search box
//! `q ± r` meets (one lookup each, at most 8 when the box is no wider than a cell): a box
//! inside an empty cell (or a leaf above the table's level) is answered there, and the
//! descriptors of the cells are read like any other node's (in [`batch`], together with
//! the other searches' reads). Without a table, or for a wider box, it starts at the root.
//!
//! Ties (leaves at the same squared distance in f32) go to the leaf with the smallest
//! minimum corner (in finest-grid cells, compared x, then y, then z), so that the answer
//! does not depend on the order of the search: with or without a table, on an octree or
//! its DAG view, one query or a batch. A point strictly inside a leaf ends the search
//! there (no other leaf is at distance 0).
//!
//! [`batch`] keeps [`LANES`] searches in flight: each round pops the next node of every
//! search and reads all their descriptors before it expands any (independent loads, so
//! that their cache misses overlap, as in the occupancy batch), then expands each.

use super::top::{self, TopLevels};
use super::walk::{self, Children, Node, STACK};
use super::VoxelRef;
use crate::constants::S_MAX;
use crate::format::raycast::RaycastError;

/// Searches in flight in [`batch`].
pub const LANES: usize = 32;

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
    // One search state per thread, reused: its stack is 4 KiB, not worth filling per query.
    thread_local! {
        static SEARCH: std::cell::RefCell<Search> = std::cell::RefCell::new(Search::new());
    }
    SEARCH.with(|cell| {
        let mut fresh;
        let mut held = cell.try_borrow_mut();
        let s: &mut Search = match held.as_deref_mut() {
            Ok(s) => s,
            Err(_) => {
                fresh = Search::new();
                &mut fresh
            }
        };
        s.start(root, top, q, r);
        while let Some(node) = s.next() {
            let x = walk::word(words, node.desc)?;
            s.expand(words, &node, x)?;
        }
        Ok(s.found())
    })
}

/// [`nearest`] of `count` points (`local(i)`: point `i` in local units), every one within
/// `r`, with [`LANES`] searches in flight; `emit(i, found)` for each point that has one.
pub fn batch(
    words: &[u32],
    root: u32,
    top: Option<&TopLevels>,
    count: usize,
    local: impl Fn(usize) -> [f32; 3],
    r: f32,
    mut emit: impl FnMut(usize, Found),
) -> Result<(), RaycastError> {
    let mut lanes: Vec<Search> = (0..LANES).map(|_| Search::new()).collect();
    // Active lanes first: `slot[i]` is the lane of position `i`, `point[lane]` its query.
    let mut slot: [usize; LANES] = std::array::from_fn(|i| i);
    let mut point = [0usize; LANES];
    let mut node = [Node::default(); LANES];
    let mut x = [0u32; LANES];
    let (mut n, mut next) = (LANES, 0);
    loop {
        // Every active lane's next node; a finished search hands its lane to the next point.
        let mut i = 0;
        while i < n {
            let lane = slot[i];
            let s = &mut lanes[lane];
            if let Some(nd) = s.next() {
                node[i] = nd;
                i += 1;
                continue;
            }
            if let Some(f) = s.found() {
                emit(point[lane], f);
            }
            if next < count {
                point[lane] = next;
                s.start(root, top, local(next), r);
                next += 1;
            } else {
                n -= 1;
                slot.swap(i, n);
            }
        }
        if n == 0 {
            return Ok(());
        }
        for (x, nd) in x.iter_mut().zip(&node[..n]) {
            *x = walk::word(words, nd.desc)?;
        }
        for i in 0..n {
            lanes[slot[i]].expand(words, &node[i], x[i])?;
        }
    }
}

/// One search in progress: the best leaf so far and the nodes still to visit.
pub struct Search {
    q: [f32; 3],
    best2: f32,
    best: Option<VoxelRef>,
    /// Minimum corner of `best` in finest-grid cells (the tie-break).
    corner: [u32; 3],
    /// `q` lies strictly inside `best`: no other leaf can be as near.
    inside: bool,
    len: usize,
    stack: [Node; STACK],
}

impl Search {
    /// A search with nothing to do (its [`Search::next`] is `None`).
    pub fn new() -> Self {
        Search {
            q: [0.0; 3],
            best2: 0.0,
            best: None,
            corner: [0; 3],
            inside: false,
            len: 0,
            stack: [Node::default(); STACK],
        }
    }

    /// Begin the search for the nearest leaf to `q` within `r` (local units), dropping
    /// the previous one.
    pub fn start(&mut self, root: u32, top: Option<&TopLevels>, q: [f32; 3], r: f32) {
        self.q = q;
        self.best2 = r * r;
        self.best = None;
        self.inside = false;
        self.len = 0;
        let (lo, hi) = walk::cell_bounds(0, [0; 3]);
        let key = box_distance2(q, lo, hi);
        if key > self.best2 {
            return;
        }
        if let Some(t) = top {
            if self.seed_cells(t, r) {
                return;
            }
        }
        self.stack[0] = Node { key: key as f64, ..walk::root(root) };
        self.len = 1;
    }

    /// Seed the stack with the table's cells that the search box meets, nearest last;
    /// `false` (nothing done) when the box spans more than two cells on an axis.
    fn seed_cells(&mut self, t: &TopLevels, r: f32) -> bool {
        let (lo, hi) = search_box(self.q, r);
        let level = t.level();
        let cells = (1u64 << level) as f64;
        let (mut a, mut b) = ([0u32; 3], [0u32; 3]);
        for k in 0..3 {
            let (x, y) = ((lo[k] * cells).floor().max(0.0), (hi[k] * cells).floor().min(cells - 1.0));
            if x > y {
                // The box misses the cube.
                return true;
            }
            if y - x > 1.0 {
                return false;
            }
            (a[k], b[k]) = (x as u32, y as u32);
        }
        let mut near = [(0f32, [0u32; 3], 0u32); 8];
        let mut n = 0;
        for z in a[2]..=b[2] {
            for y in a[1]..=b[1] {
                for x in a[0]..=b[0] {
                    let cell = [x, y, z];
                    let (clo, chi) = walk::cell_bounds(level, cell);
                    let d2 = box_distance2(self.q, clo, chi);
                    if d2 > self.best2 {
                        continue;
                    }
                    match t.start_cell(cell) {
                        top::Start::Empty => {}
                        top::Start::Leaf(voxel) => self.offer_leaf(voxel),
                        top::Start::Node(desc) => {
                            let mut i = n;
                            while i > 0 && near[i - 1].0 < d2 {
                                near[i] = near[i - 1];
                                i -= 1;
                            }
                            near[i] = (d2, cell, desc);
                            n += 1;
                        }
                    }
                }
            }
        }
        for &(d2, coords, desc) in &near[..n] {
            if d2 <= self.best2 {
                self.stack[self.len] = Node { desc, level, coords, key: d2 as f64 };
                self.len += 1;
            }
        }
        true
    }

    /// Offer a leaf (at any distance).
    fn offer_leaf(&mut self, voxel: VoxelRef) {
        let (lo, hi) = walk::cell_bounds(voxel.level, voxel.coords);
        let d2 = box_distance2(self.q, lo, hi);
        if d2 <= self.best2 {
            self.offer(voxel, d2);
        }
    }

    /// Offer a leaf at squared distance `d2 <= best2`: it wins when nearer, or as near
    /// with a smaller corner.
    #[inline(always)]
    fn offer(&mut self, voxel: VoxelRef, d2: f32) {
        let corner = voxel.coords.map(|v| v << (S_MAX - voxel.level));
        if self.best.is_none() || d2 < self.best2 || corner < self.corner {
            self.best2 = d2;
            self.best = Some(voxel);
            self.corner = corner;
            self.inside = d2 == 0.0 && {
                let (lo, hi) = walk::cell_bounds(voxel.level, voxel.coords);
                (0..3).all(|k| lo[k] < self.q[k] && self.q[k] < hi[k])
            };
        }
    }

    /// The next node to expand: the top of the stack that can still hold a leaf as near
    /// as the best; `None` when the search is over.
    #[inline(always)]
    pub fn next(&mut self) -> Option<Node> {
        if self.inside {
            return None;
        }
        while self.len > 0 {
            self.len -= 1;
            let node = self.stack[self.len];
            if node.key as f32 <= self.best2 {
                return Some(node);
            }
        }
        None
    }

    /// Expand `node` (from [`Search::next`]) with its descriptor word `x`: offer its
    /// leaves, push its internal children within reach, nearest last.
    #[inline(always)]
    pub fn expand(&mut self, words: &[u32], node: &Node, x: u32) -> Result<(), RaycastError> {
        let ch = Children::decode(words, node, x)?;
        let q = self.q;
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
            if d2 > self.best2 {
                continue;
            }
            if ch.is_leaf(c) {
                let coords = walk::child_coords(node.coords, c);
                self.offer(VoxelRef { level, coords, node: node.desc, child: c, leaf: true }, d2);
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
            if d2 > self.best2 {
                continue;
            }
            self.stack[self.len] =
                Node { desc: ch.desc(c), level, coords: walk::child_coords(node.coords, c), key: d2 as f64 };
            self.len += 1;
        }
        Ok(())
    }

    /// The answer, once [`Search::next`] is `None`.
    pub fn found(&self) -> Option<Found> {
        Some(finish(self.q, self.best?))
    }
}

impl Default for Search {
    fn default() -> Self {
        Self::new()
    }
}

/// The answer for the nearest leaf `voxel` to the local point `q`: its distance, closest
/// point and normal.
pub fn finish(q: [f32; 3], voxel: VoxelRef) -> Found {
    let (lo, hi) = walk::cell_bounds(voxel.level, voxel.coords);
    let point: [f32; 3] = std::array::from_fn(|k| q[k].clamp(lo[k], hi[k]));
    let distance = box_distance2(q, lo, hi).sqrt();
    Found { distance, voxel, point, normal: normal(q, point, lo, hi) }
}

/// The search box `q ± r`, widened by a part in 10^6 and 2^-40 so that rounding never
/// drops a voxel at the rim.
fn search_box(q: [f32; 3], r: f32) -> ([f64; 3], [f64; 3]) {
    let pad = r as f64 * 1e-6 + 1.0 / (1u64 << 40) as f64;
    (q.map(|v| v as f64 - r as f64 - pad), q.map(|v| v as f64 + r as f64 + pad))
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
