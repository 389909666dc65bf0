//! Voxelising a union of shapes by a pruned octree descent, in Morton order.
//!
//! A cell is entered only while some shape's surface may pass through it: shapes whose
//! inside the cell misses are dropped for the whole subtree, and a cell inside any shape
//! holds no surface of the union and is skipped. Children are visited in ascending child
//! index `c = x | y<<1 | z<<2`, so leaves come out in strictly increasing Morton order.
//!
//! Large grids are cut into the cells of one level, voxelised by worker threads into
//! buffers and handed to the sink in order; at most a few cells are buffered at once.

use super::shape::Shape;
use crate::format::{BuildError, LeafVoxel};
use glam::UVec3;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Condvar, Mutex};

/// Most shapes one union may hold (the active list lives on the stack).
pub const MAX_SHAPES: usize = 64;

/// A union of shapes at a fixed depth.
pub struct Union {
    /// Levels below the root.
    pub depth: u32,
    /// The shapes; a point is inside when it is inside any of them.
    pub shapes: Vec<Box<dyn Shape>>,
}

type Sink<'a> = dyn FnMut(LeafVoxel) -> Result<(), BuildError> + 'a;

#[derive(Clone, Copy)]
struct Active {
    ids: [u8; MAX_SHAPES],
    len: usize,
}

impl Union {
    /// A union of `shapes` (at most [`MAX_SHAPES`]).
    pub fn new(depth: u32, shapes: Vec<Box<dyn Shape>>) -> Self {
        assert!(shapes.len() <= MAX_SHAPES, "a union holds at most {MAX_SHAPES} shapes");
        Self { depth, shapes }
    }

    /// Visit the surface voxels in Morton order, on up to `threads` threads.
    pub fn visit(&self, threads: usize, sink: &mut Sink<'_>) -> Result<(), BuildError> {
        // Below ~2^18 voxels of surface threads do not pay.
        if threads <= 1 || self.depth < 6 {
            return self.cell(0, [0; 3], 0, self.all(), sink);
        }
        // Cells small enough that one holds at most ~4^8 surface voxels: bounded buffers.
        self.visit_parallel(threads, self.depth.saturating_sub(8).max(3), sink)
    }

    fn all(&self) -> Active {
        let mut a = Active { ids: [0; MAX_SHAPES], len: self.shapes.len() };
        for (i, id) in a.ids.iter_mut().take(self.shapes.len()).enumerate() {
            *id = i as u8;
        }
        a
    }

    /// The cell at `level` with integer position `pos` and Morton prefix `code`.
    fn cell(
        &self,
        level: u32,
        pos: [u32; 3],
        code: u64,
        active: Active,
        sink: &mut Sink<'_>,
    ) -> Result<(), BuildError> {
        let scale = 1.0 / (1u64 << level) as f64;
        let lo = UVec3::from(pos).as_dvec3() * scale;
        let hi = (UVec3::from(pos) + 1).as_dvec3() * scale;
        let mut next = Active { ids: [0; MAX_SHAPES], len: 0 };
        for &id in &active.ids[..active.len] {
            let (meets_in, meets_out) = self.shapes[id as usize].classify(lo, hi);
            if !meets_out {
                return Ok(()); // inside this shape, hence inside the union
            }
            if meets_in {
                next.ids[next.len] = id;
                next.len += 1;
            }
        }
        if next.len == 0 {
            return Ok(());
        }
        if level == self.depth {
            let p = (lo + hi) * 0.5;
            let attr = self.shapes[next.ids[0] as usize].attributes(p, scale);
            return sink(LeafVoxel { morton: code, attr });
        }
        for c in 0..8u32 {
            let child = [pos[0] * 2 + (c & 1), pos[1] * 2 + (c >> 1 & 1), pos[2] * 2 + (c >> 2 & 1)];
            self.cell(level + 1, child, code << 3 | c as u64, next, sink)?;
        }
        Ok(())
    }

    fn visit_parallel(&self, threads: usize, split: u32, sink: &mut Sink<'_>) -> Result<(), BuildError> {
        let tasks = 1usize << (3 * split);
        let window = 2 * threads;
        let next_task = AtomicUsize::new(0);
        let stop = AtomicBool::new(false);
        // Finished cells waiting for the sink, and the index the sink needs next.
        let state = Mutex::new((BTreeMap::<usize, Vec<LeafVoxel>>::new(), 0usize));
        let cv = Condvar::new();
        let work = || loop {
            let t = next_task.fetch_add(1, Ordering::SeqCst);
            if t >= tasks {
                return;
            }
            {
                // Wait until the sink is within `window` cells, so memory stays bounded.
                let mut g = state.lock().unwrap_or_else(|e| e.into_inner());
                while t >= g.1 + window && !stop.load(Ordering::SeqCst) {
                    g = cv.wait(g).unwrap_or_else(|e| e.into_inner());
                }
            }
            if stop.load(Ordering::SeqCst) {
                return;
            }
            let pos = crate::format::morton_decode(t as u64);
            let mut buf = Vec::new();
            let _ = self.cell(split, pos, t as u64, self.all(), &mut |v| {
                buf.push(v);
                Ok(())
            });
            let mut g = state.lock().unwrap_or_else(|e| e.into_inner());
            g.0.insert(t, buf);
            cv.notify_all();
        };
        std::thread::scope(|s| {
            for _ in 0..threads {
                s.spawn(work);
            }
            let mut result = Ok(());
            for t in 0..tasks {
                let buf = {
                    let mut g = state.lock().unwrap_or_else(|e| e.into_inner());
                    loop {
                        if let Some(b) = g.0.remove(&t) {
                            g.1 = t + 1;
                            cv.notify_all();
                            break b;
                        }
                        g = cv.wait(g).unwrap_or_else(|e| e.into_inner());
                    }
                };
                if let Err(e) = buf.into_iter().try_for_each(&mut *sink) {
                    result = Err(e);
                    break;
                }
            }
            if result.is_err() {
                stop.store(true, Ordering::SeqCst);
                cv.notify_all();
            }
            result
        })
    }
}
