//! Batched point occupancy. One descent is a chain of dependent loads (each descriptor's
//! address comes from its parent), so a single query waits on memory once per level; a
//! batch walks [`LANES`] descents in lockstep, one level at a time, so that the loads of
//! independent queries are in flight together. The answers are those of
//! [`super::Query::occupancy`], point for point.

use super::{finite, occupancy_level, Query, QueryError, VoxelRef};
use crate::abi::descriptor::{child_ptr, is_far, non_leaf_mask, valid_mask};
use crate::constants::S_MAX;
use crate::format::raycast::RaycastError;

/// Descents walked together.
pub const LANES: usize = 16;

#[inline(always)]
fn word(words: &[u32], index: u32) -> Result<u32, RaycastError> {
    words
        .get(index as usize)
        .copied()
        .ok_or(RaycastError::OutOfBounds { index: index as u64, len: words.len() })
}

impl Query<'_> {
    /// [`Query::occupancy`] of every point at `level`, into `out` (one entry per point; it
    /// is cleared first). A non-finite point fails the whole batch, naming its index.
    pub fn occupancy_batch(
        &self,
        points: &[[f32; 3]],
        level: Option<u32>,
        out: &mut Vec<Option<VoxelRef>>,
    ) -> Result<(), QueryError> {
        let max_level = occupancy_level(level)?;
        for (i, p) in points.iter().enumerate() {
            finite(p, &format!("point {i}"))?;
        }
        out.clear();
        out.resize(points.len(), None);
        for (chunk, answers) in points.chunks(LANES).zip(out.chunks_mut(LANES)) {
            self.lanes(chunk, max_level, answers)?;
        }
        Ok(())
    }

    /// One group of at most [`LANES`] descents (the steps of `format::query::locate`).
    fn lanes(
        &self,
        points: &[[f32; 3]],
        max_level: u32,
        out: &mut [Option<VoxelRef>],
    ) -> Result<(), QueryError> {
        let words = self.words;
        let mut node = [self.root; LANES];
        let mut m = [[0u32; 3]; LANES];
        let mut live = 0u32;
        for (i, p) in points.iter().enumerate() {
            let o = self.cube.to_octree(*p);
            if o.iter().all(|&v| (1.0..2.0).contains(&v)) {
                m[i] = o.map(|v| v.to_bits() - 0x3F80_0000);
                live |= 1 << i;
            }
        }
        let mut level = 1;
        while live != 0 && level <= max_level {
            let s = S_MAX - level;
            let mut lanes = live;
            while lanes != 0 {
                let i = lanes.trailing_zeros() as usize;
                lanes &= lanes - 1;
                let mi = m[i];
                let c = ((mi[0] >> s) & 1) | ((mi[1] >> s) & 1) << 1 | ((mi[2] >> s) & 1) << 2;
                let x = word(words, node[i])?;
                if (valid_mask(x) >> c) & 1 == 0 {
                    live &= !(1 << i);
                    continue;
                }
                let leaf = (non_leaf_mask(x) >> c) & 1 == 0;
                if leaf || level == max_level {
                    out[i] =
                        Some(VoxelRef { level, coords: mi.map(|v| v >> s), node: node[i], child: c, leaf });
                    live &= !(1 << i);
                    continue;
                }
                let mut ofs = child_ptr(x);
                if is_far(x) {
                    ofs = word(words, node[i].wrapping_add(ofs.wrapping_mul(2)))?;
                }
                let rank = (non_leaf_mask(x) & ((1 << c) - 1)).count_ones();
                node[i] = node[i].wrapping_add(ofs.wrapping_add(rank).wrapping_mul(2));
            }
            level += 1;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use crate::format::{build, BuildOptions};
    use crate::query::Query;

    #[test]
    fn batches_answer_as_single_queries() {
        let scene = crate::scene::by_name("default", 6).expect("scene");
        let o =
            build(scene.as_ref(), &BuildOptions { cube: scene.cube(), ..Default::default() }).expect("build");
        let q = Query::new(&o);
        let c = o.cube;
        // A grid through the cube and a margin around it, in an order no lane pattern favours.
        let mut points = Vec::new();
        for i in 0..4000u32 {
            let h = i.wrapping_mul(2_654_435_761);
            let f = |k: u32| ((h >> (k * 10)) & 1023) as f32 / 1023.0 * 1.2 - 0.1;
            points.push([0, 1, 2].map(|k| c.origin[k as usize] + c.size * f(k)));
        }
        let mut out = Vec::new();
        for level in [None, Some(1), Some(3), Some(6), Some(23)] {
            q.occupancy_batch(&points, level, &mut out).expect("batch");
            assert_eq!(out.len(), points.len());
            let mut hits = 0;
            for (p, got) in points.iter().zip(&out) {
                assert_eq!(*got, q.occupancy(*p, level).expect("single"), "{p:?} at {level:?}");
                hits += usize::from(got.is_some());
            }
            assert!(hits > 50, "{level:?}: {hits} occupied");
        }
        assert!(q.occupancy_batch(&[[0.0; 3], [f32::NAN; 3]], None, &mut out).is_err());
        assert!(q.occupancy_batch(&[[0.0; 3]], Some(0), &mut out).is_err());
    }
}
