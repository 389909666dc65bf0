//! The pieces of a structure comparison (docs/COMPARE.md) that need no GPU: the voxel set
//! every structure is built from, the SVDAG as a [`Traversal`], the agreement rule against
//! the ESVO reference, SIMD efficiency from per-ray iterations, and the random edits that
//! measure edit cost.

use super::{Hit, Memory, StructureError, Traversal};
use crate::constants::S_MAX;
use crate::dag::Svdag;
use crate::format::raycast::{voxel_coords, CastOptions, Ray};
use crate::format::{
    morton_decode, morton_encode, Attributes, Cube, LeafVoxel, Octree, VoxelSet, VoxelSource,
};

/// Tolerance on t (octree units) of the agreement rule: a few f32 ulps of a coordinate in
/// [1,2) along an octree direction of length up to about 5.
pub const T_TOL: f64 = 1e-5;

/// Most voxels a leaf above full depth may expand to in [`voxel_set_of`].
const MAX_EXPANSION: u64 = 1 << 24;

/// Every leaf of `octree` at full depth, with its stored attributes, as a voxel set (what
/// every structure of a comparison is built from). A leaf above full depth expands into
/// its full-depth voxels.
pub fn voxel_set_of(octree: &Octree) -> Result<VoxelSet, StructureError> {
    let depth = octree.depth;
    let bad_word = |_| StructureError::OutOfBounds { what: "octree word", index: 0, len: octree.words.len() };
    // Counted first so that the set is allocated once at its size (a growing vector may
    // hold twice the voxels, and a deep set is the largest buffer of a comparison).
    let mut total = 0u64;
    octree
        .for_each_leaf(|v| {
            let below = depth.saturating_sub(v.level).min(21);
            total = total.saturating_add((1u64 << (3 * below)).min(MAX_EXPANSION));
        })
        .map_err(bad_word)?;
    let mut voxels = Vec::with_capacity(usize::try_from(total).unwrap_or(0));
    let mut too_many = None;
    octree
        .for_each_leaf(|v| {
            let attr = v.attr.map(|a| a.decode()).unwrap_or_default();
            let below = depth.saturating_sub(v.level);
            let count = 1u64 << (3 * below.min(21));
            if count > MAX_EXPANSION {
                too_many = Some(v.node);
                return;
            }
            let base = v.morton << (3 * below);
            voxels.extend((0..count).map(|k| LeafVoxel { morton: base | k, attr }));
        })
        .map_err(bad_word)?;
    if let Some(node) = too_many {
        return Err(StructureError::TooDeep { node });
    }
    Ok(VoxelSet::new(depth, voxels))
}

/// The SVDAG trace ([`crate::dag::trace::cast_dag`]) as a [`Traversal`]: no LOD cut-off,
/// the default iteration cap. Memory counts the node words (attributes aside, as for the
/// octree).
#[derive(Clone, Copy, Debug)]
pub struct SvdagTrace<'a>(pub &'a Svdag);

impl Traversal for SvdagTrace<'_> {
    fn cube(&self) -> Cube {
        self.0.cube
    }

    fn memory(&self) -> Memory {
        Memory { bytes: self.0.words.len() as u64 * 4, voxels: self.0.leaf_count }
    }

    fn cast(&self, ray: &Ray) -> Result<Hit, StructureError> {
        let options = CastOptions { contours: false, ..CastOptions::default() };
        let r = self.0.cast(ray, &options).map_err(|_| StructureError::OutOfBounds {
            what: "dag word",
            index: 0,
            len: self.0.words.len(),
        })?;
        if !r.hit {
            return Ok(Hit::miss(r.iterations));
        }
        Ok(Hit {
            hit: true,
            t: r.t,
            voxel: voxel_coords(r.pos, r.scale),
            level: S_MAX - r.scale,
            iterations: r.iterations,
        })
    }
}

/// How a structure's answer compares with the reference's on one ray.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// Both miss, or both hit the same leaf with t within [`T_TOL`].
    Identical,
    /// Different leaves touched at the same point (entry t within [`T_TOL`]), or the earlier
    /// leaf is crossed over a t span of at most [`T_TOL`] (a graze one traversal stepped past).
    Tie,
    /// Anything else.
    Differs,
}

/// The t span over which the octree ray crosses the leaf of `hit` (0 when it misses it).
pub fn crossing(ray: &Ray, hit: &Hit) -> f64 {
    let e = 1.0 / (1u64 << hit.level.min(S_MAX)) as f64;
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for a in 0..3 {
        let d = super::epsilon_fix(ray.d[a]) as f64;
        let lo = 1.0 + hit.voxel[a] as f64 * e;
        let (mut ta, mut tb) = ((lo - ray.o[a] as f64) / d, (lo + e - ray.o[a] as f64) / d);
        if ta > tb {
            std::mem::swap(&mut ta, &mut tb);
        }
        t0 = t0.max(ta);
        t1 = t1.min(tb);
    }
    (t1 - t0).max(0.0)
}

/// The agreement rule of docs/COMPARE.md: `got` against `reference` on `ray`.
pub fn judge(ray: &Ray, reference: &Hit, got: &Hit) -> Verdict {
    let t = |h: &Hit| if h.hit { h.t as f64 } else { f64::INFINITY };
    let dt = if reference.hit || got.hit { (t(reference) - t(got)).abs() } else { 0.0 };
    let same = reference.hit == got.hit
        && (!reference.hit || (reference.voxel == got.voxel && reference.level == got.level));
    if same {
        return if dt <= T_TOL { Verdict::Identical } else { Verdict::Differs };
    }
    let earlier = if t(reference) <= t(got) { reference } else { got };
    if dt <= T_TOL || crossing(ray, earlier) <= T_TOL {
        Verdict::Tie
    } else {
        Verdict::Differs
    }
}

/// SIMD efficiency of rays traced in groups of `width` consecutive rays in the given
/// order: `Σ iterations / (width · Σ_groups max iterations)`, the fraction of lane-steps
/// doing work when every group runs as long as its longest ray (a last partial group counts
/// its missing lanes as idle). 1 when no ray iterates.
pub fn simd_efficiency(iterations: &[u32], width: usize) -> f64 {
    let width = width.max(1);
    let total: u64 = iterations.iter().map(|&i| i as u64).sum();
    let busiest: u64 = iterations.chunks(width).map(|g| g.iter().copied().max().unwrap_or(0) as u64).sum();
    if busiest == 0 {
        1.0
    } else {
        total as f64 / (width as u64 * busiest) as f64
    }
}

/// One voxel edit: occupy (`on`) or empty the leaf at `coords`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Edit {
    /// Leaf coordinates at full depth.
    pub coords: [u32; 3],
    /// Occupy (true) or empty (false).
    pub on: bool,
}

/// SplitMix64: a small, fixed generator, so that every run and every structure gets the
/// same edits.
fn splitmix(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// `count` edits on a `2^depth`³ grid, alternating: occupy a random leaf anywhere, empty a
/// random occupied leaf of `set` (so that both kinds of edit do work).
pub fn random_edits(set: &VoxelSet, count: usize, seed: u64) -> Vec<Edit> {
    let mut state = seed;
    let n = 1u64 << VoxelSource::depth(set).min(21);
    let voxels = set.voxels();
    (0..count)
        .map(|k| {
            if k % 2 == 1 && !voxels.is_empty() {
                let v = voxels[(splitmix(&mut state) % voxels.len() as u64) as usize];
                Edit { coords: morton_decode(v.morton), on: false }
            } else {
                let c = [0; 3].map(|_: u32| (splitmix(&mut state) % n) as u32);
                Edit { coords: c, on: true }
            }
        })
        .collect()
}

/// `set` with `edits` applied in order (a later edit of a leaf wins); new leaves get
/// default attributes. What a structure without in-place edits rebuilds from.
pub fn apply_edits(set: VoxelSet, edits: &[Edit]) -> VoxelSet {
    apply_edits_undoable(set, edits).0
}

/// What [`undo_edits`] needs to turn an edited set back into the set it came from: every
/// edited code and the leaves the edits emptied or replaced.
#[derive(Clone, Debug, Default)]
pub struct EditUndo {
    edited: std::collections::HashSet<u64>,
    originals: Vec<LeafVoxel>,
}

/// [`apply_edits`], in place (a deep set is the largest buffer of a comparison, and a copy
/// would double it), keeping what [`undo_edits`] needs to restore `set`.
pub fn apply_edits_undoable(set: VoxelSet, edits: &[Edit]) -> (VoxelSet, EditUndo) {
    let mut state: std::collections::HashMap<u64, bool> = std::collections::HashMap::new();
    for e in edits {
        state.insert(morton_encode(e.coords[0], e.coords[1], e.coords[2]), e.on);
    }
    let depth = VoxelSource::depth(&set);
    let mut originals = Vec::new();
    let mut voxels = set.into_voxels();
    voxels.retain(|v| match state.get(&v.morton) {
        Some(&on) => {
            originals.push(*v);
            on
        }
        None => true,
    });
    voxels.extend(
        state
            .iter()
            .filter(|(_, &on)| on)
            .map(|(&morton, _)| LeafVoxel { morton, attr: Attributes::default() }),
    );
    // VoxelSet::new keeps the last of equal codes: existing leaves keep their attributes
    // only when not re-set, which is what an edit means.
    let undo = EditUndo { edited: state.into_keys().collect(), originals };
    (VoxelSet::new(depth, voxels), undo)
}

/// The set that [`apply_edits_undoable`] edited into `set`, exactly (attributes included).
pub fn undo_edits(set: VoxelSet, undo: EditUndo) -> VoxelSet {
    let depth = VoxelSource::depth(&set);
    let mut voxels = set.into_voxels();
    voxels.retain(|v| !undo.edited.contains(&v.morton));
    voxels.extend(undo.originals);
    VoxelSet::new(depth, voxels)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn simd_efficiency_counts_idle_lanes() {
        assert_eq!(simd_efficiency(&[4, 4, 4, 4], 4), 1.0);
        assert_eq!(simd_efficiency(&[4, 0, 0, 0], 4), 0.25);
        // Two groups of 2: (1,3) -> max 3, (2,2) -> max 2; 8 / (2·5).
        assert!((simd_efficiency(&[1, 3, 2, 2], 2) - 0.8).abs() < 1e-12);
        // A partial last group counts its missing lanes as idle: 6 / (4·(3 + 3)).
        assert!((simd_efficiency(&[3, 3, 3, 3, 3], 4) - 15.0 / 24.0).abs() < 1e-12);
        assert_eq!(simd_efficiency(&[], 8), 1.0);
    }

    #[test]
    fn edits_alternate_and_apply_in_order() {
        let set = VoxelSet::from_coords(4, [[1, 2, 3], [4, 5, 6]], Attributes::default());
        let edits = random_edits(&set, 10, 7);
        assert_eq!(edits.len(), 10);
        assert!(edits.iter().step_by(2).all(|e| e.on) && edits.iter().skip(1).step_by(2).all(|e| !e.on));
        assert!(edits.iter().all(|e| e.coords.iter().all(|&c| c < 16)));
        assert_eq!(edits, random_edits(&set, 10, 7), "deterministic");
        let done = apply_edits(
            set,
            &[
                Edit { coords: [1, 2, 3], on: false },
                Edit { coords: [0, 0, 0], on: true },
                Edit { coords: [0, 0, 0], on: false },
                Edit { coords: [9, 9, 9], on: true },
            ],
        );
        let coords: Vec<[u32; 3]> = done.voxels().iter().map(|v| morton_decode(v.morton)).collect();
        assert_eq!(coords, vec![[4, 5, 6], [9, 9, 9]]);
    }

    #[test]
    fn undone_edits_restore_the_set_exactly() {
        let red = Attributes { rgba: [255, 0, 0, 255], ..Attributes::default() };
        let set = VoxelSet::from_coords(5, (0..20).map(|k| [k, (k * 7) % 32, (k * 13) % 32]), red);
        let edits = random_edits(&set, 400, 11);
        let (edited, undo) = apply_edits_undoable(set.clone(), &edits);
        assert_ne!(edited.voxels(), set.voxels(), "the edits change the set");
        assert_eq!(edited.voxels(), apply_edits(set.clone(), &edits).voxels());
        let restored = undo_edits(edited, undo);
        assert_eq!(restored.voxels(), set.voxels());
    }
}
