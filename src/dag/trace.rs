//! The CPU ray cast on an SVDAG (spec §11): the ESVO loop of [`crate::format::raycast`]
//! with the descriptor fetch replaced by DAG node fetches.
//!
//! Every float operation, the t_min/t_max/h logic, the stack, ADVANCE, POP, the LOD cut-off
//! and the iteration cap are the ESVO cast's, in the same order, so a DAG and an ESVO
//! octree (without contours) of the same voxels give bit-identical t, position, scale,
//! child and iteration count on every ray. Only what a node *is* differs:
//!
//! - the parent of the voxels at scale `s` sits at level `22 − s`; interior nodes (levels
//!   `0..=D-3`) give their child mask, every present child being a node;
//! - the leaf brick (level `D-2`, scale `24 − D`) gives the 2³ mask of its level-`D-1`
//!   children (a byte of the 64-bit mask is non-zero);
//! - a level-`D-1` voxel is never fetched: its child mask is byte `c₁` of the brick, taken
//!   when the ray descends into it, and its children are the leaves.
//!
//! The leaf index of a hit is found afterwards by one descent from the root along the hit
//! voxel's coordinates ([`leaf_index`]): the prefix leaf count of the child taken at every
//! interior level (stored with the node, spec §11.1: one read and one add per level) plus
//! the brick's popcount below the hit bit. That costs one path per ray instead of an add
//! at every PUSH of the traversal and a stack of partial sums. GLSL twin:
//! `glsl/include/dag_raycast.glsl`.

use super::{prefix_word, Svdag, INTERIOR_HEADER_WORDS, MIN_DEPTH};
use crate::constants::{CAST_STACK_SIZE, S_MAX};
use crate::format::raycast::{voxel_coords, CastCounters, CastOptions, Ray};

/// `2^-23`: the direction ε of S1 and the position clamp of E3.
const EPSILON: f32 = 1.0 / 8_388_608.0;

/// Errors of the DAG ray cast: words that do not describe a DAG of the given depth.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DagTraceError {
    /// A node word lies outside the array.
    #[error("DAG word {index} is outside the array of {len} words")]
    OutOfBounds {
        /// The word index read.
        index: u64,
        /// Words in the array.
        len: usize,
    },
    /// The depth is outside `MIN_DEPTH..=23`.
    #[error("DAG depth {0} is out of range ({MIN_DEPTH}..=23)")]
    BadDepth(u32),
    /// The path to a hit voxel meets a node without the child the cast went through.
    #[error("DAG node at word {node} has no child {child} on the path of a hit")]
    MissingChild {
        /// Word index of the node.
        node: u32,
        /// The child index (a brick bit for a leaf brick).
        child: u32,
    },
    /// More leaves than a 32-bit leaf index can address.
    #[error("{0} leaves: the trace addresses at most 2^32 - 1")]
    TooManyLeaves(u64),
}

/// Result of [`cast_dag`]: the fields of [`crate::format::raycast::CastResult`] with the
/// leaf index in place of the parent descriptor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DagCastResult {
    /// False on a miss: the ray left the root, or hit the iteration cap.
    pub hit: bool,
    /// `t_min` at exit; exactly 2.0 on a miss.
    pub t: f32,
    /// Hit point clamped strictly inside the hit voxel (octree space).
    pub pos: [f32; 3],
    /// Index of the hit voxel's leaf in the attribute arrays; for a voxel above the leaves
    /// (LOD cut-off) the index of its first leaf. 0 on a miss.
    pub leaf: u32,
    /// Real child index `c` of the hit voxel within its parent.
    pub child: u32,
    /// Scale of the hit voxel (edge `2^(scale-23)`); 23 when the ray left the root.
    pub scale: u32,
    /// Executions of L1. A ray stopped by the cap reports `max_iterations + 1`.
    pub iterations: u32,
    /// Step counts, as the ESVO cast counts them.
    pub counters: CastCounters,
}

#[inline(always)]
fn word(words: &[u32], index: u32) -> Result<u32, DagTraceError> {
    words
        .get(index as usize)
        .copied()
        .ok_or(DagTraceError::OutOfBounds { index: index as u64, len: words.len() })
}

/// The 64-bit mask of the leaf brick at `node`.
#[inline(always)]
fn brick_mask(words: &[u32], node: u32) -> Result<u64, DagTraceError> {
    Ok(word(words, node)? as u64 | (word(words, node.wrapping_add(1))? as u64) << 32)
}

/// The 2³ mask of the brick's level-`D-1` voxels: bit `c₁` when byte `c₁` is non-zero.
#[inline(always)]
fn brick_children(mask: u64) -> u32 {
    (0..8).filter(|c| (mask >> (8 * c)) & 0xFF != 0).fold(0, |m, c| m | 1 << c)
}

#[inline(always)]
fn min3(a: f32, b: f32, c: f32) -> f32 {
    a.min(b).min(c)
}

#[inline(always)]
fn max3(a: f32, b: f32, c: f32) -> f32 {
    a.max(b).max(c)
}

impl Svdag {
    /// [`cast_dag`] on this DAG.
    pub fn cast(&self, ray: &Ray, options: &CastOptions) -> Result<DagCastResult, DagTraceError> {
        if self.leaf_count > u32::MAX as u64 {
            return Err(DagTraceError::TooManyLeaves(self.leaf_count));
        }
        cast_dag(&self.words, self.root, self.depth, ray, options)
    }
}

/// Cast one ray in octree space through the DAG in `words` (root node at word `root`,
/// `depth` levels). `options.contours` is ignored (an SVDAG has no contours); the push
/// optimisation only skips stack writes, as in the ESVO cast.
pub fn cast_dag(
    words: &[u32],
    root: u32,
    depth: u32,
    ray: &Ray,
    options: &CastOptions,
) -> Result<DagCastResult, DagTraceError> {
    if !(MIN_DEPTH..=S_MAX).contains(&depth) {
        return Err(DagTraceError::BadDepth(depth));
    }
    // Scale of the voxels whose parent is a leaf brick (level D-2).
    let brick_scale = S_MAX + 1 - depth;
    let o = ray.o;
    let mut d = ray.d;
    let mut counters = CastCounters::default();
    let mut stack = [(0u32, 2.0f32); CAST_STACK_SIZE as usize];

    // S1..S7 exactly as the ESVO cast.
    for da in d.iter_mut() {
        if da.abs() < EPSILON {
            *da = EPSILON.copysign(*da);
        }
    }
    let mut coef = [0.0f32; 3];
    let mut bias = [0.0f32; 3];
    for a in 0..3 {
        coef[a] = 1.0 / -d[a].abs();
        bias[a] = coef[a] * o[a];
    }
    let mut octant_mask: u32 = 7;
    for a in 0..3 {
        if d[a] > 0.0 {
            octant_mask ^= 1 << a;
            bias[a] = 3.0 * coef[a] - bias[a];
        }
    }
    let mut t_min = max3(2.0 * coef[0] - bias[0], 2.0 * coef[1] - bias[1], 2.0 * coef[2] - bias[2]);
    let mut t_max = min3(coef[0] - bias[0], coef[1] - bias[1], coef[2] - bias[2]);
    let mut h = t_max;
    t_min = t_min.max(0.0);
    t_max = t_max.min(1.0);
    let mut parent = root;
    // The parent's masks in the ESVO bit positions (valid << 8 | non-leaf), so that the
    // shifted tests below are the ESVO cast's; `fetched` replaces "x = 0".
    let mut cached: u32 = 0;
    let mut fetched = false;
    let mut brick: u64 = 0;
    let mut idx: u32 = 0;
    let mut pos = [1.0f32; 3];
    let mut scale: u32 = S_MAX - 1;
    let mut scale_exp2: f32 = 0.5;
    for a in 0..3 {
        if 1.5 * coef[a] - bias[a] > t_min {
            idx ^= 1 << a;
            pos[a] = 1.5;
        }
    }

    let max_iterations = options.max_iterations;
    let mut iter: u32 = 0;
    while scale < S_MAX {
        // L1.
        iter += 1;
        if iter > max_iterations {
            break;
        }
        // L2: the node fetch. A level-D-1 parent was set at its PUSH and is never popped
        // to (POPs go up), so only interior nodes and bricks are fetched.
        if !fetched {
            if scale > brick_scale {
                let m = word(words, parent)? & 0xFF;
                cached = m << 8 | m;
            } else {
                brick = brick_mask(words, parent)?;
                let m = brick_children(brick);
                cached = m << 8 | m;
            }
            fetched = true;
        }
        // L3.
        let tcorner = [pos[0] * coef[0] - bias[0], pos[1] * coef[1] - bias[1], pos[2] * coef[2] - bias[2]];
        let tc_max = min3(tcorner[0], tcorner[1], tcorner[2]);

        // L4.
        let shift = idx ^ octant_mask;
        let m = cached << shift;
        if (m & 0x8000) != 0 && t_min <= t_max {
            // L4a: LOD cut-off.
            if tc_max * ray.dir_sz + ray.orig_sz >= scale_exp2 {
                break;
            }
            // L4b: INTERSECT (no contours in a DAG).
            let tv_max = t_max.min(tc_max);
            let half = scale_exp2 * 0.5;
            let tcenter =
                [half * coef[0] + tcorner[0], half * coef[1] + tcorner[1], half * coef[2] + tcorner[2]];
            // L4d.
            if t_min <= tv_max {
                if (m & 0x80) == 0 {
                    break;
                }
                // L4d.2: PUSH.
                counters.push += 1;
                if !options.push_optimisation || tc_max < h {
                    stack[scale as usize] = (parent, t_max);
                    counters.stack_writes += 1;
                }
                h = tc_max;
                // L4d.3: the child node. Real child index c = shift ^ 7.
                let c = shift ^ 7;
                if scale > brick_scale {
                    let k = (cached & ((1 << c) - 1)).count_ones();
                    parent = word(words, parent.wrapping_add(INTERIOR_HEADER_WORDS + k))?;
                    fetched = false;
                } else {
                    // Into a level-D-1 voxel: its children are byte c of the brick, all leaves.
                    cached = (((brick >> (8 * c)) & 0xFF) as u32) << 8;
                }
                // L4d.4: descend.
                idx = 0;
                scale -= 1;
                scale_exp2 = half;
                for a in 0..3 {
                    if tcenter[a] > t_min {
                        idx ^= 1 << a;
                        pos[a] += scale_exp2;
                    }
                }
                t_max = tv_max;
                continue;
            }
        }

        // L5: ADVANCE.
        counters.advance += 1;
        let mut step: u32 = 0;
        for a in 0..3 {
            if tcorner[a] <= tc_max {
                step ^= 1 << a;
                pos[a] -= scale_exp2;
            }
        }
        t_min = tc_max;
        idx ^= step;

        // L6: POP.
        if (idx & step) != 0 {
            counters.pop += 1;
            let mut diff: u32 = 0;
            for (a, p) in pos.iter().enumerate() {
                if (step & (1 << a)) != 0 {
                    diff |= p.to_bits() ^ (p + scale_exp2).to_bits();
                }
            }
            scale = (31 - diff.leading_zeros().min(31)).min(S_MAX);
            scale_exp2 = f32::from_bits((scale + 127 - S_MAX) << 23);
            (parent, t_max) = stack[scale as usize];
            let mut sh = [0i32; 3];
            for a in 0..3 {
                sh[a] = (pos[a].to_bits() as i32) >> scale;
                pos[a] = f32::from_bits((sh[a] << scale) as u32);
            }
            idx = (sh[0] & 1) as u32 | ((sh[1] & 1) as u32) << 1 | ((sh[2] & 1) as u32) << 2;
            h = 0.0;
            fetched = false;
        }
    }

    // E1.
    let hit = scale < S_MAX && iter <= max_iterations;
    if !hit {
        t_min = 2.0;
    }
    // E2.
    for (a, p) in pos.iter_mut().enumerate() {
        if (octant_mask & (1 << a)) == 0 {
            *p = 3.0 - scale_exp2 - *p;
        }
    }
    // E3.
    let hit_pos: [f32; 3] = std::array::from_fn(|a| {
        (o[a] + t_min * d[a]).max(pos[a] + EPSILON).min(pos[a] + scale_exp2 - EPSILON)
    });
    let leaf = if hit { leaf_index(words, root, depth, voxel_coords(pos, scale), S_MAX - scale)? } else { 0 };
    Ok(DagCastResult {
        hit,
        t: t_min,
        pos: hit_pos,
        leaf,
        child: idx ^ octant_mask ^ 7,
        scale,
        iterations: iter,
        counters,
    })
}

/// The leaf index of the voxel at integer coordinates `coords` on `level` (`1..=depth`):
/// the prefix leaf counts of the children taken on every interior level of the path (one
/// add per level), plus the brick's popcount below the voxel's bit. For a voxel above the
/// leaves, the index of its first leaf. Sums wrap at 2^32 (the trace's index width).
pub fn leaf_index(
    words: &[u32],
    root: u32,
    depth: u32,
    coords: [u32; 3],
    level: u32,
) -> Result<u32, DagTraceError> {
    let child_at = |l: u32| -> u32 {
        // Child index on level l + 1 (coordinate bit level - 1 - l).
        let s = level - 1 - l;
        (coords[0] >> s & 1) | (coords[1] >> s & 1) << 1 | (coords[2] >> s & 1) << 2
    };
    let mut node = root;
    let mut base: u32 = 0;
    for l in 0..level.min(depth) {
        let c = child_at(l);
        if l + 2 < depth {
            // Interior node: the pointer to c, and c's prefix count unless it comes first.
            let mask = word(words, node)? & 0xFF;
            if mask & (1 << c) == 0 {
                return Err(DagTraceError::MissingChild { node, child: c });
            }
            let rank = (mask & ((1 << c) - 1)).count_ones();
            let child = word(words, node.wrapping_add(INTERIOR_HEADER_WORDS + rank))?;
            if rank > 0 {
                base = base.wrapping_add(word(words, prefix_word(node, mask.count_ones(), rank))?);
            }
            node = child;
        } else {
            // The brick: bit c₁ << 3 | c₂, or the first bit of byte c₁ for a level-D-1 voxel.
            let mask = brick_mask(words, node)?;
            let bit = if l + 1 == level { c << 3 } else { c << 3 | child_at(l + 1) };
            if l + 1 < level && mask >> bit & 1 == 0 {
                return Err(DagTraceError::MissingChild { node, child: bit });
            }
            return Ok(base.wrapping_add((mask & ((1u64 << bit) - 1)).count_ones()));
        }
    }
    Ok(base)
}
