//! Revelles, Ureña and Lastra (2000), "An Efficient Parametric Algorithm for Octree
//! Traversal", on the exact ESVO child descriptors (spec §2, §3).
//!
//! A top-down traversal: each node carries the ray's entry and exit t per axis (`t0`, `t1`)
//! and their midpoints `tm`; the first child is chosen from the entry plane, the next one
//! from the axis of the smallest exit t ([`NEXT`]). Negative direction components are
//! mirrored about the cube's centre and recorded in the mask `a`, so that every direction is
//! positive; the real child is `c ^ a`. The recursion of the paper is an explicit stack of at
//! most 23 frames. Arithmetic is f32, as in the ESVO loop, so that the two traversal
//! families are compared on equal terms.
//!
//! Child indices use the ESVO convention `c = x | y<<1 | z<<2` (the paper numbers x as bit
//! 2 and z as bit 0). The paper's published tables of first and next nodes contain errors
//! (noted in later errata); here both are derived from the rule they encode and the next-node
//! table is checked against that rule in a unit test.

use super::{epsilon_fix, Hit, StructureError};
use crate::abi::descriptor::{child_ptr, is_far, non_leaf_mask, valid_mask};
use crate::constants::{MAX_RAYCAST_ITERATIONS, S_MAX};
use crate::format::descriptor::rank;
use crate::format::raycast::Ray;
use crate::format::Octree;

/// "Exit the parent": the value 8 of the paper's tables.
const EXIT: u8 = 8;

/// The next child after child `c` (mirrored index) when the ray leaves it through the far
/// plane of axis `a` (column 0 = x, 1 = y, 2 = z): `c | bit(a)` while that bit is clear,
/// else [`EXIT`].
pub const NEXT: [[u8; 3]; 8] = [
    [1, 2, 4],
    [EXIT, 3, 5],
    [3, EXIT, 6],
    [EXIT, EXIT, 7],
    [5, 6, EXIT],
    [EXIT, 7, EXIT],
    [7, EXIT, EXIT],
    [EXIT, EXIT, EXIT],
];

/// Result of [`cast_revelles`]: the shared [`Hit`] plus the ESVO terms of the hit leaf.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RevellesHit {
    /// The hit in the terms every structure reports.
    pub hit: Hit,
    /// Dword of the hit leaf's parent descriptor (as [`crate::format::raycast::CastResult::node`]).
    pub node: u32,
    /// Real child index of the leaf within `node`.
    pub child: u32,
    /// Scale of the leaf (`23 - level`); 23 on a miss.
    pub scale: u32,
    /// Deepest stack the traversal used (frames, the root's included).
    pub max_stack: u32,
    /// Frames written (descents into a child node, the root's frame included).
    pub pushes: u32,
}

/// One node on the traversal stack.
#[derive(Clone, Copy, Debug, Default)]
struct Frame {
    t0: [f32; 3],
    tm: [f32; 3],
    t1: [f32; 3],
    /// Dword of the node's descriptor, and its word x.
    node: u32,
    x: u32,
    /// Mirrored index of the next child to visit, or [`EXIT`].
    next: u8,
    /// Real integer coordinates of the node at its level.
    coords: [u32; 3],
}

fn max3(v: [f32; 3]) -> f32 {
    v[0].max(v[1]).max(v[2])
}

fn min3(v: [f32; 3]) -> f32 {
    v[0].min(v[1]).min(v[2])
}

/// Index of the smallest component; ties go to the lowest axis, as in the paper.
fn argmin3(v: [f32; 3]) -> usize {
    if v[0] <= v[1] {
        if v[0] <= v[2] {
            0
        } else {
            2
        }
    } else if v[1] <= v[2] {
        1
    } else {
        2
    }
}

/// The paper's first-node rule: the entry plane is the axis of the largest `t0`; a child
/// bit of another axis is set when the ray crosses that axis' mid plane before entering.
fn first_node(t0: [f32; 3], tm: [f32; 3]) -> u8 {
    let entry = if t0[0] > t0[1] {
        if t0[0] > t0[2] {
            0
        } else {
            2
        }
    } else if t0[1] > t0[2] {
        1
    } else {
        2
    };
    let mut c = 0u8;
    for (b, &mid) in tm.iter().enumerate() {
        if b != entry && mid < t0[entry] {
            c |= 1 << b;
        }
    }
    c
}

fn word(words: &[u32], index: u32) -> Result<u32, StructureError> {
    words.get(index as usize).copied().ok_or(StructureError::OutOfBounds {
        what: "octree word",
        index: index as u64,
        len: words.len(),
    })
}

/// Frame of a node whose box spans `t0..t1`.
fn frame(t0: [f32; 3], t1: [f32; 3], node: u32, x: u32, coords: [u32; 3]) -> Frame {
    let tm = std::array::from_fn(|a| 0.5 * (t0[a] + t1[a]));
    Frame { t0, tm, t1, node, x, next: first_node(t0, tm), coords }
}

/// Cast an octree-space ray (t in `[0, 1]`) through `octree`'s descriptors with the
/// parametric traversal; contours and LOD are not used (leaves are the octree's leaves).
pub fn cast_revelles(octree: &Octree, ray: &Ray) -> Result<RevellesHit, StructureError> {
    cast_words(&octree.words, octree.root, ray, MAX_RAYCAST_ITERATIONS)
}

/// [`cast_revelles`] on raw words with an explicit iteration cap.
pub fn cast_words(
    words: &[u32],
    root: u32,
    ray: &Ray,
    max_iterations: u32,
) -> Result<RevellesHit, StructureError> {
    if ray.o.iter().chain(ray.d.iter()).any(|v| !v.is_finite()) {
        return Err(StructureError::BadRay("origin and direction must be finite"));
    }
    // Mirror negative axes about the centre 1.5: o' = 3 - o, d' = -d.
    let mut o = ray.o;
    let mut d: [f32; 3] = std::array::from_fn(|a| epsilon_fix(ray.d[a]));
    let mut mirror = 0u8;
    for a in 0..3 {
        if d[a] < 0.0 {
            o[a] = 3.0 - o[a];
            d[a] = -d[a];
            mirror |= 1 << a;
        }
    }
    let t0: [f32; 3] = std::array::from_fn(|a| (1.0 - o[a]) / d[a]);
    let t1: [f32; 3] = std::array::from_fn(|a| (2.0 - o[a]) / d[a]);
    let miss = |iterations, max_stack, pushes| RevellesHit {
        hit: Hit::miss(iterations),
        node: 0,
        child: 0,
        scale: S_MAX,
        max_stack,
        pushes,
    };
    if !(max3(t0) <= min3(t1) && min3(t1) >= 0.0 && max3(t0) <= 1.0) {
        return Ok(miss(0, 0, 0));
    }
    let mut stack = [Frame::default(); S_MAX as usize];
    stack[0] = frame(t0, t1, root, word(words, root)?, [0; 3]);
    let mut depth = 1usize;
    let mut max_stack = 1u32;
    let mut pushes = 1u32;
    let mut iterations = 0u32;
    while depth > 0 {
        iterations += 1;
        if iterations > max_iterations {
            return Ok(miss(iterations, max_stack, pushes));
        }
        let top = &mut stack[depth - 1];
        let ci = top.next;
        if ci == EXIT {
            depth -= 1;
            continue;
        }
        let pick = |a: usize, lo: &[f32; 3], hi: &[f32; 3]| if ci >> a & 1 == 0 { lo[a] } else { hi[a] };
        let ct0: [f32; 3] = std::array::from_fn(|a| pick(a, &top.t0, &top.tm));
        let ct1: [f32; 3] = std::array::from_fn(|a| pick(a, &top.tm, &top.t1));
        top.next = NEXT[ci as usize][argmin3(ct1)];
        let (entry, exit) = (max3(ct0), min3(ct1));
        if entry > 1.0 {
            // Children come in t order: nothing later lies inside the ray's [0, 1].
            return Ok(miss(iterations, max_stack, pushes));
        }
        let c = (ci ^ mirror) as u32;
        if exit < 0.0 || entry > exit || valid_mask(top.x) >> c & 1 == 0 {
            continue;
        }
        let coords: [u32; 3] = std::array::from_fn(|a| top.coords[a] << 1 | (c >> a & 1));
        let (parent, x) = (top.node, top.x);
        if non_leaf_mask(x) >> c & 1 == 0 {
            let level = depth as u32;
            return Ok(RevellesHit {
                hit: Hit { hit: true, t: entry.max(0.0), voxel: coords, level, iterations },
                node: parent,
                child: c,
                scale: S_MAX - level,
                max_stack,
                pushes,
            });
        }
        if depth >= S_MAX as usize {
            return Err(StructureError::TooDeep { node: parent });
        }
        // Child addressing of spec §3: qwords from the descriptor (or its far slot).
        let mut ofs = child_ptr(x);
        if is_far(x) {
            ofs = word(words, parent.wrapping_add(ofs.wrapping_mul(2)))?;
        }
        let child = parent.wrapping_add(ofs.wrapping_add(rank(x as u8, c)).wrapping_mul(2));
        stack[depth] = frame(ct0, ct1, child, word(words, child)?, coords);
        depth += 1;
        pushes += 1;
        max_stack = max_stack.max(depth as u32);
    }
    Ok(miss(iterations, max_stack, pushes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn next_table_is_the_rule_it_encodes() {
        for c in 0..8u8 {
            for (a, &next) in NEXT[c as usize].iter().enumerate() {
                let want = if c >> a & 1 == 0 { c | 1 << a } else { EXIT };
                assert_eq!(next, want, "child {c} axis {a}");
            }
        }
    }

    #[test]
    fn first_node_follows_the_entry_plane() {
        // Entering through x = lo (tx0 largest) after crossing y's mid plane but not z's.
        assert_eq!(first_node([0.5, 0.1, 0.2], [0.9, 0.3, 0.7]), 0b010);
        // Entering through z with both mid planes of x and y already crossed.
        assert_eq!(first_node([0.1, 0.2, 0.6], [0.3, 0.4, 0.9]), 0b011);
        assert_eq!(first_node([0.0, 0.0, 0.0], [0.5, 0.5, 0.5]), 0);
    }
}
