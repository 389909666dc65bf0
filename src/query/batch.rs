//! Batched point occupancy (and the entry of the batched nearest search, whose lanes live
//! in `nearest`). One descent is a chain of dependent loads (each descriptor's
//! address comes from its parent), so a single query waits on memory once per level. A
//! batch keeps [`LANES`] descents in flight: each round first loads the current
//! descriptor of every lane (independent loads, with no branch on their values between
//! them, so that their cache misses overlap), then steps every lane one level; a lane
//! whose descent ends takes the next point at once, so the loads in flight stay
//! [`LANES`] until the batch runs dry. With a [`super::TopLevels`] table the descents
//! start at its level. The answers are those of [`super::Query::occupancy`], point for
//! point.

use super::top::{mantissas, Start};
use super::{finite, nearest, occupancy_level, Nearest, Query, QueryError, VoxelRef};
use crate::abi::descriptor::{child_ptr, is_far, non_leaf_mask, valid_mask};
use crate::constants::S_MAX;

/// Descents in flight.
pub const LANES: usize = 16;

/// One descent in flight.
#[derive(Clone, Copy, Default)]
struct Lane {
    /// The descriptor read this round (the voxel at `level - 1` on the path).
    node: u32,
    level: u32,
    m: [u32; 3],
    /// The point's index in the batch.
    point: usize,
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
        self.lanes(points, max_level, out)
    }

    /// [`Query::nearest`] of every point within `radius`, into `out` (one entry per point;
    /// it is cleared first), with `nearest::LANES` searches in flight so that their
    /// descriptor reads overlap. The answers are those of [`Query::nearest`], point for
    /// point. A non-finite point fails the whole batch, naming its index.
    pub fn nearest_batch(
        &self,
        points: &[[f32; 3]],
        radius: f32,
        out: &mut Vec<Option<Nearest>>,
    ) -> Result<(), QueryError> {
        for (i, p) in points.iter().enumerate() {
            finite(p, &format!("point {i}"))?;
        }
        let r = self.local_length(radius, "radius")?;
        out.clear();
        out.resize(points.len(), None);
        let local = |i: usize| self.local(points[i]);
        nearest::batch(self.words, self.root, self.top, points.len(), local, r, |i, f| {
            out[i] = Some(self.nearest_world(f))
        })?;
        Ok(())
    }

    fn lanes(
        &self,
        points: &[[f32; 3]],
        max_level: u32,
        out: &mut [Option<VoxelRef>],
    ) -> Result<(), QueryError> {
        let words = self.words;
        let top = self.top.filter(|t| max_level > t.level());
        let mut lanes = [Lane::default(); LANES];
        let mut x = [0u32; LANES];
        let (mut n, mut next) = (0, 0);
        loop {
            // Refill: points answered by the table (or outside the cube) need no lane.
            while n < LANES && next < points.len() {
                let point = next;
                next += 1;
                let Some(m) = mantissas(self.cube.to_octree(points[point])) else { continue };
                let (node, level) = match top {
                    None => (self.root, 1),
                    Some(t) => match t.start(m) {
                        Start::Empty => continue,
                        Start::Leaf(v) => {
                            out[point] = Some(v);
                            continue;
                        }
                        Start::Node(d) => (d, t.level() + 1),
                    },
                };
                lanes[n] = Lane { node, level, m, point };
                n += 1;
            }
            if n == 0 {
                return Ok(());
            }
            for (x, lane) in x.iter_mut().zip(&lanes[..n]) {
                *x = super::walk::word(words, lane.node)?;
            }
            let mut i = 0;
            while i < n {
                let Lane { node, level, m, point } = lanes[i];
                let s = S_MAX - level;
                let c = ((m[0] >> s) & 1) | ((m[1] >> s) & 1) << 1 | ((m[2] >> s) & 1) << 2;
                let xi = x[i];
                let mut done = (valid_mask(xi) >> c) & 1 == 0;
                if !done {
                    let leaf = (non_leaf_mask(xi) >> c) & 1 == 0;
                    if leaf || level == max_level {
                        out[point] =
                            Some(VoxelRef { level, coords: m.map(|v| v >> s), node, child: c, leaf });
                        done = true;
                    } else {
                        let mut ofs = child_ptr(xi);
                        if is_far(xi) {
                            ofs = super::walk::word(words, node.wrapping_add(ofs.wrapping_mul(2)))?;
                        }
                        let rank = (non_leaf_mask(xi) & ((1 << c) - 1)).count_ones();
                        lanes[i].node = node.wrapping_add(ofs.wrapping_add(rank).wrapping_mul(2));
                        lanes[i].level = level + 1;
                    }
                }
                if done {
                    // The last lane takes this one's place (its word is read already).
                    n -= 1;
                    lanes[i] = lanes[n];
                    x[i] = x[n];
                } else {
                    i += 1;
                }
            }
        }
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
        // Nearest batches, with and without a table, answer as single queries.
        let table = crate::query::TopLevels::new(&q, 3).expect("table");
        let mut near = Vec::new();
        for q in [q, q.with_top(&table).expect("same tree")] {
            for radius in [0.0, c.size / 64.0, c.size / 8.0] {
                q.nearest_batch(&points, radius, &mut near).expect("batch");
                assert_eq!(near.len(), points.len());
                let mut hits = 0;
                for (p, got) in points.iter().zip(&near) {
                    assert_eq!(*got, q.nearest(*p, radius).expect("single"), "{p:?} r {radius}");
                    hits += usize::from(got.is_some());
                }
                assert!(radius == 0.0 || hits > 50, "r {radius}: {hits} found");
            }
        }
        assert!(q.nearest_batch(&[[0.0; 3], [f32::NAN; 3]], 1.0, &mut near).is_err());
        assert!(q.nearest_batch(&[[0.0; 3]], -1.0, &mut near).is_err());
        assert!(q.occupancy_batch(&[[0.0; 3]], Some(0), &mut out).is_err());
    }
}
