//! A VDB-style 5-4-3 tree (the layout idea of NanoVDB, implemented here): a dense root
//! table of upper nodes of 32³ children, lower nodes of 16³ children and leaves of 8³ voxels
//! (a 512-bit mask). Each internal node stores a dense table of child indices (`EMPTY` where
//! absent, which doubles as its child mask). Rays descend with a hierarchical DDA: a DDA
//! over the children of each node, recursing into the present ones.

use super::grid::{Dda, MAX_GRID_DEPTH};
use super::{Hit, Memory, StructureError, Traversal, MAX_DDA_ITERATIONS};
use crate::format::raycast::Ray;
use crate::format::{morton_decode, Cube, VoxelSource};
use glam::{DVec3, I64Vec3};

/// log2 of the children per axis of an upper node, a lower node and a leaf.
pub const LOG2: [u32; 3] = [5, 4, 3];
const EMPTY: u32 = u32::MAX;
/// Voxels per axis spanned by a child of each level: 128, 8, 1 (and a root cell: 4096).
const CHILD_SPAN_LOG2: [u32; 3] = [LOG2[1] + LOG2[2], LOG2[2], 0];
const ROOT_SPAN_LOG2: u32 = LOG2[0] + LOG2[1] + LOG2[2];

type Leaf = [u64; 8];

/// A VDB-style 5-4-3 tree: root table, 32³ upper and 16³ lower nodes, 8³ bitmask leaves.
#[derive(Clone, Debug)]
pub struct Vdb {
    depth: u32,
    n: u32,
    root_n: u32,
    root: Vec<u32>,
    upper: Vec<u32>,
    lower: Vec<u32>,
    leaves: Vec<Leaf>,
    voxels: u64,
    cube: Cube,
}

fn local(c: [u32; 3], level: usize) -> usize {
    let bits = LOG2[level];
    let m = (1 << bits) - 1;
    let l = c.map(|v| (v >> CHILD_SPAN_LOG2[level]) & m);
    (l[0] | l[1] << bits | l[2] << (2 * bits)) as usize
}

fn table_len(level: usize) -> usize {
    1 << (3 * LOG2[level])
}

fn get(table: &[u32], i: usize, what: &'static str) -> Result<u32, StructureError> {
    table.get(i).copied().ok_or(StructureError::OutOfBounds { what, index: i as u64, len: table.len() })
}

impl Vdb {
    /// The tree of every voxel of `source` (its full-depth view), refused as soon as it
    /// would need more than `limit` bytes.
    pub fn build(source: &dyn VoxelSource, cube: Cube, limit: u64) -> Result<Self, StructureError> {
        let depth = source.depth();
        if !(1..=MAX_GRID_DEPTH).contains(&depth) {
            return Err(StructureError::BadDepth { structure: "vdb", depth, max: MAX_GRID_DEPTH });
        }
        let n = 1u32 << depth;
        let root_n = (n >> ROOT_SPAN_LOG2).max(1);
        let mut t = Self {
            depth,
            n,
            root_n,
            root: vec![EMPTY; (root_n as usize).pow(3)],
            upper: Vec::new(),
            lower: Vec::new(),
            leaves: Vec::new(),
            voxels: 0,
            cube,
        };
        let mut bad = None;
        let mut over = None;
        source.visit(&mut |v| {
            let c = morton_decode(v.morton);
            if c.iter().any(|&a| a >= n) {
                bad = bad.or(Some(c));
                return Ok(());
            }
            if over.is_some() {
                return Ok(());
            }
            let r = c.map(|a| a >> ROOT_SPAN_LOG2);
            let ri = (r[0] + root_n * (r[1] + root_n * r[2])) as usize;
            let mut alloc = |slot: &mut u32, table: &mut Vec<u32>, len: usize, bytes: u64| {
                if *slot == EMPTY {
                    if bytes > limit {
                        over = Some(bytes);
                        return false;
                    }
                    *slot = (table.len() / len) as u32;
                    table.resize(table.len() + len, EMPTY);
                }
                true
            };
            let bytes = t.memory().bytes;
            let (u_len, l_len) = (table_len(0), table_len(1));
            if !alloc(&mut t.root[ri], &mut t.upper, u_len, bytes + u_len as u64 * 4) {
                return Ok(());
            }
            let ui = t.root[ri] as usize * u_len + local(c, 0);
            let mut slot = t.upper[ui];
            if !alloc(&mut slot, &mut t.lower, l_len, bytes + l_len as u64 * 4) {
                return Ok(());
            }
            t.upper[ui] = slot;
            let li = slot as usize * l_len + local(c, 1);
            if t.lower[li] == EMPTY {
                if bytes + 64 > limit {
                    over = Some(bytes + 64);
                    return Ok(());
                }
                t.lower[li] = t.leaves.len() as u32;
                t.leaves.push([0; 8]);
            }
            let bit = local(c, 2);
            let leaf = &mut t.leaves[t.lower[li] as usize];
            if leaf[bit / 64] >> (bit % 64) & 1 == 0 {
                t.voxels += 1;
            }
            leaf[bit / 64] |= 1 << (bit % 64);
            Ok(())
        })?;
        if let Some(bytes) = over {
            return Err(StructureError::TooLarge { structure: "vdb", depth, bytes, limit });
        }
        match bad {
            Some(coords) => Err(StructureError::OutOfGrid { coords, n }),
            None => Ok(t),
        }
    }

    /// Levels of the voxel grid (leaves per side: `2^depth`).
    pub fn depth(&self) -> u32 {
        self.depth
    }

    /// The child tables as a GPU reads them: the root table and the upper and lower nodes'
    /// tables (`u32::MAX` for an absent child).
    pub fn tables(&self) -> [&[u32]; 3] {
        [&self.root, &self.upper, &self.lower]
    }

    /// The leaves' bit words: bit `x | y << 3 | z << 6` of leaf `f` is bit `i % 64` of word
    /// `8·f + i / 64`.
    pub fn leaf_words(&self) -> &[u64] {
        self.leaves.as_flattened()
    }

    /// Children per axis that lie inside the grid for a node of `level` (small grids use
    /// only the low corner of their nodes).
    fn dims(&self, level: usize) -> i64 {
        ((self.n >> CHILD_SPAN_LOG2[level]).max(1)).min(1 << LOG2[level]) as i64
    }
}

impl Vdb {
    /// Occupy (`on`) or empty the leaf at `c` in place: setting appends the upper node,
    /// lower node and leaf it lacks; emptying keeps them (nodes are never moved).
    pub fn set(&mut self, c: [u32; 3], on: bool) -> Result<(), StructureError> {
        if c.iter().any(|&a| a >= self.n) {
            return Err(StructureError::OutOfGrid { coords: c, n: self.n });
        }
        let r = c.map(|a| a >> ROOT_SPAN_LOG2);
        let ri = (r[0] + self.root_n * (r[1] + self.root_n * r[2])) as usize;
        let (u_len, l_len) = (table_len(0), table_len(1));
        let mut u = get(&self.root, ri, "root")?;
        if u == EMPTY {
            if !on {
                return Ok(());
            }
            u = (self.upper.len() / u_len) as u32;
            self.upper.resize(self.upper.len() + u_len, EMPTY);
            self.root[ri] = u;
        }
        let ui = u as usize * u_len + local(c, 0);
        let mut l = get(&self.upper, ui, "upper node")?;
        if l == EMPTY {
            if !on {
                return Ok(());
            }
            l = (self.lower.len() / l_len) as u32;
            self.lower.resize(self.lower.len() + l_len, EMPTY);
            self.upper[ui] = l;
        }
        let li = l as usize * l_len + local(c, 1);
        let mut f = get(&self.lower, li, "lower node")?;
        if f == EMPTY {
            if !on {
                return Ok(());
            }
            f = self.leaves.len() as u32;
            self.leaves.push([0; 8]);
            self.lower[li] = f;
        }
        let len = self.leaves.len();
        let leaf = self.leaves.get_mut(f as usize).ok_or(StructureError::OutOfBounds {
            what: "leaf",
            index: f as u64,
            len,
        })?;
        let bit = local(c, 2);
        let was = leaf[bit / 64] >> (bit % 64) & 1 != 0;
        if on {
            leaf[bit / 64] |= 1 << (bit % 64);
        } else {
            leaf[bit / 64] &= !(1 << (bit % 64));
        }
        self.voxels = self.voxels + u64::from(on && !was) - u64::from(!on && was);
        Ok(())
    }

    /// Whether the leaf at `c` is occupied (false outside the grid).
    pub fn occupied(&self, c: [u32; 3]) -> bool {
        if c.iter().any(|&a| a >= self.n) {
            return false;
        }
        let r = c.map(|a| a >> ROOT_SPAN_LOG2);
        let ri = (r[0] + self.root_n * (r[1] + self.root_n * r[2])) as usize;
        let leaf = (|| {
            let u = self.root.get(ri).copied().filter(|&u| u != EMPTY)?;
            let l =
                self.upper.get(u as usize * table_len(0) + local(c, 0)).copied().filter(|&l| l != EMPTY)?;
            let f =
                self.lower.get(l as usize * table_len(1) + local(c, 1)).copied().filter(|&f| f != EMPTY)?;
            self.leaves.get(f as usize)
        })();
        let bit = local(c, 2);
        leaf.is_some_and(|leaf| leaf[bit / 64] >> (bit % 64) & 1 != 0)
    }
}

impl Traversal for Vdb {
    fn cube(&self) -> Cube {
        self.cube
    }

    fn memory(&self) -> Memory {
        let words = self.root.len() + self.upper.len() + self.lower.len();
        Memory { bytes: words as u64 * 4 + self.leaves.len() as u64 * 64, voxels: self.voxels }
    }

    fn cast(&self, ray: &Ray) -> Result<Hit, StructureError> {
        let Some(super::Clipped { o, d, t0, t1 }) = super::clip_ray(ray)? else { return Ok(Hit::miss(0)) };
        let h = 1.0 / self.n as f64;
        let span = |log2: u32| h * (1u64 << log2) as f64;
        let corner = |cell: I64Vec3, lo: DVec3, edge: f64| lo + cell.as_dvec3() * edge;
        let mut iterations = 0u32;
        let mut tick = || {
            iterations += 1;
            iterations > MAX_DDA_ITERATIONS
        };
        let mut root = Dda::new(o, d, t0, DVec3::ONE, span(ROOT_SPAN_LOG2), self.root_n as i64);
        'root: while root.t <= t1 {
            if tick() {
                break;
            }
            let ri = (root.cell[0] + self.root_n as i64 * (root.cell[1] + self.root_n as i64 * root.cell[2]))
                as usize;
            let u = get(&self.root, ri, "root")?;
            if u != EMPTY {
                let lo_u = corner(root.cell, DVec3::ONE, span(ROOT_SPAN_LOG2));
                let mut upper = Dda::new(o, d, root.t, lo_u, span(CHILD_SPAN_LOG2[0]), self.dims(0));
                while upper.t <= t1 {
                    if tick() {
                        break 'root;
                    }
                    let ui = u as usize * table_len(0) + index(upper.cell, LOG2[0]);
                    let l = get(&self.upper, ui, "upper node")?;
                    if l != EMPTY {
                        let lo_l = corner(upper.cell, lo_u, span(CHILD_SPAN_LOG2[0]));
                        let mut lower = Dda::new(o, d, upper.t, lo_l, span(CHILD_SPAN_LOG2[1]), self.dims(1));
                        while lower.t <= t1 {
                            if tick() {
                                break 'root;
                            }
                            let li = l as usize * table_len(1) + index(lower.cell, LOG2[1]);
                            let f = get(&self.lower, li, "lower node")?;
                            if f != EMPTY {
                                let leaf =
                                    self.leaves.get(f as usize).ok_or(StructureError::OutOfBounds {
                                        what: "leaf",
                                        index: f as u64,
                                        len: self.leaves.len(),
                                    })?;
                                let lo_f = corner(lower.cell, lo_l, span(CHILD_SPAN_LOG2[1]));
                                let mut vox = Dda::new(o, d, lower.t, lo_f, h, self.dims(2));
                                while vox.t <= t1 {
                                    if tick() {
                                        break 'root;
                                    }
                                    let bit = index(vox.cell, LOG2[2]);
                                    if leaf[bit / 64] >> (bit % 64) & 1 != 0 {
                                        let voxel = ((root.cell << ROOT_SPAN_LOG2 as i64)
                                            | (upper.cell << CHILD_SPAN_LOG2[0] as i64)
                                            | (lower.cell << CHILD_SPAN_LOG2[1] as i64)
                                            | vox.cell)
                                            .as_uvec3()
                                            .to_array();
                                        let t = vox.t as f32;
                                        return Ok(Hit {
                                            hit: true,
                                            t,
                                            voxel,
                                            level: self.depth,
                                            iterations,
                                        });
                                    }
                                    if !vox.advance() {
                                        break;
                                    }
                                }
                            }
                            if !lower.advance() {
                                break;
                            }
                        }
                    }
                    if !upper.advance() {
                        break;
                    }
                }
            }
            if !root.advance() {
                break;
            }
        }
        Ok(Hit::miss(iterations))
    }
}

/// Table index of a child cell inside a node with `2^bits` children per axis.
fn index(c: I64Vec3, bits: u32) -> usize {
    (c.x | c.y << bits | c.z << (2 * bits)) as usize
}
