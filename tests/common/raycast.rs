//! Shared helpers of the ray-cast tests and benchmark: a dense occupancy grid and a
//! minimal ESVO word writer for it (depth-first, near pointers where they reach, far
//! pointers otherwise), independent of the crate's builder.
#![allow(dead_code)]

/// A dense occupancy grid of `n = 2^depth` cells per axis, with an "any occupied" pyramid.
pub struct Grid {
    pub depth: u32,
    pub n: u32,
    /// `levels[l]` has `(2^l)^3` cells; `levels[depth]` is the occupancy itself.
    pub levels: Vec<Vec<bool>>,
}

impl Grid {
    pub fn new(depth: u32, occupied: impl Fn([u32; 3]) -> bool) -> Self {
        let n = 1u32 << depth;
        let mut leaf = vec![false; (n as usize).pow(3)];
        for z in 0..n {
            for y in 0..n {
                for x in 0..n {
                    leaf[Self::index(n, [x, y, z])] = occupied([x, y, z]);
                }
            }
        }
        let mut levels = vec![leaf];
        for l in (0..depth).rev() {
            let m = 1u32 << l;
            let finer = levels.last().expect("at least the leaf level");
            let mut coarse = vec![false; (m as usize).pow(3)];
            for z in 0..m {
                for y in 0..m {
                    for x in 0..m {
                        let any = (0..8).any(|c| {
                            let cc = [2 * x + (c & 1), 2 * y + ((c >> 1) & 1), 2 * z + ((c >> 2) & 1)];
                            finer[Self::index(2 * m, cc)]
                        });
                        coarse[Self::index(m, [x, y, z])] = any;
                    }
                }
            }
            levels.push(coarse);
        }
        levels.reverse();
        Self { depth, n, levels }
    }

    fn index(n: u32, [x, y, z]: [u32; 3]) -> usize {
        (x as usize) + (n as usize) * ((y as usize) + (n as usize) * (z as usize))
    }

    /// Is the leaf cell occupied (false outside the grid)?
    pub fn occupied(&self, c: [i64; 3]) -> bool {
        let n = self.n as i64;
        if c.iter().any(|&v| v < 0 || v >= n) {
            return false;
        }
        self.levels[self.depth as usize][Self::index(self.n, [c[0] as u32, c[1] as u32, c[2] as u32])]
    }

    /// Does the cell at `level` contain an occupied leaf?
    pub fn any(&self, level: u32, c: [u32; 3]) -> bool {
        self.levels[level as usize][Self::index(1 << level, c)]
    }

    pub fn count(&self) -> usize {
        self.levels[self.depth as usize].iter().filter(|&&b| b).count()
    }
}

/// ESVO words for a tree of `depth` levels whose cells are described by `any(level,
/// coords)` ("the cell holds an occupied leaf"; at `level == depth`, "is occupied").
/// The root descriptor is at dword 0 and its far slot at dword 2. A sibling group
/// reserves one far slot per member right after itself (spec §3.4) unless its members
/// are within 4 levels of the leaves (their subtrees are then too small for a far
/// pointer ever to be needed); `force_far` reserves them everywhere and uses them for
/// every pointer, otherwise they are used only where a near pointer does not reach.
pub fn write_tree(depth: u32, any: &dyn Fn(u32, [u32; 3]) -> bool, force_far: bool) -> Vec<u32> {
    write_tree_with_contours(depth, any, force_far, &|_, _| None)
}

/// [`write_tree`] where the voxel at `(level, coords)` gets the contour word
/// `contour(level, coords)` when that is `Some`: stored with its parent (y word, spec
/// §2.3), the words of a sibling set in ascending c right after the parent's child group
/// (padded to an even length so descriptors stay 8-byte aligned).
pub fn write_tree_with_contours(
    depth: u32,
    any: &dyn Fn(u32, [u32; 3]) -> bool,
    force_far: bool,
    contour: &dyn Fn(u32, [u32; 3]) -> Option<u32>,
) -> Vec<u32> {
    let mut words = vec![0u32; 4];
    if any(0, [0, 0, 0]) {
        let ctx = Ctx { depth, any, force_far, contour };
        fill(&mut words, 0, 2, 0, [0, 0, 0], &ctx);
    }
    words
}

struct Ctx<'a> {
    depth: u32,
    any: &'a dyn Fn(u32, [u32; 3]) -> bool,
    force_far: bool,
    contour: &'a dyn Fn(u32, [u32; 3]) -> Option<u32>,
}

fn fill(words: &mut Vec<u32>, node: usize, far_slot: usize, level: u32, coords: [u32; 3], ctx: &Ctx) {
    let Ctx { depth, any, force_far, contour } = *ctx;
    let child =
        |c: u32| [2 * coords[0] + (c & 1), 2 * coords[1] + ((c >> 1) & 1), 2 * coords[2] + ((c >> 2) & 1)];
    let mut valid = 0u32;
    let mut non_leaf = 0u32;
    for c in 0..8 {
        if any(level + 1, child(c)) {
            valid |= 1 << c;
            if level + 1 < depth {
                non_leaf |= 1 << c;
            }
        }
    }
    // Contours of the valid children, in ascending c.
    let contours: Vec<(u32, u32)> = (0..8)
        .filter(|c| valid & (1 << c) != 0)
        .filter_map(|c| contour(level + 1, child(c)).map(|w| (c, w)))
        .collect();
    let put_contours = |words: &mut Vec<u32>| {
        if contours.is_empty() {
            return;
        }
        let at = words.len();
        let rel = (at - node) as u32;
        assert!(rel < 1 << 24, "contour pointer out of reach");
        let mask = contours.iter().fold(0u32, |m, &(c, _)| m | 1 << c);
        words.extend(contours.iter().map(|&(_, w)| w));
        if !words.len().is_multiple_of(2) {
            words.push(0);
        }
        words[node + 1] = rel << 8 | mask;
    };
    if non_leaf == 0 {
        words[node] = valid << 8;
        put_contours(words);
        return;
    }
    let num = non_leaf.count_ones() as usize;
    let group = words.len();
    // Members at level l have subtrees of at most 16·(8^(depth-l-1) - 1)/7 words when no
    // group below reserves slots: 1168 words at depth - l = 4, so 8 members stay far
    // below the near reach of 65534 dwords.
    let slots = force_far || depth - (level + 1) > 4;
    words.resize(group + if slots { 4 } else { 2 } * num, 0);
    let dist = group - node;
    if !force_far && dist / 2 <= 0x7FFF {
        words[node] = ((dist as u32 / 2) << 17) | (valid << 8) | non_leaf;
    } else {
        assert!(far_slot != usize::MAX, "a far pointer is needed where no slot was reserved");
        words[far_slot] = (dist / 2) as u32;
        words[node] = (((far_slot - node) as u32 / 2) << 17) | 0x1_0000 | (valid << 8) | non_leaf;
    }
    put_contours(words);
    let mut k = 0;
    for c in 0..8 {
        if non_leaf & (1 << c) != 0 {
            let slot = if slots { group + 2 * num + 2 * k } else { usize::MAX };
            fill(words, group + 2 * k, slot, level + 1, child(c), ctx);
            k += 1;
        }
    }
}

/// Octree-space box of a leaf cell: `[1 + c/n, 1 + (c+1)/n]`.
pub fn cell_box(n: u32, c: [i64; 3]) -> ([f64; 3], [f64; 3]) {
    let e = 1.0 / n as f64;
    (std::array::from_fn(|a| 1.0 + c[a] as f64 * e), std::array::from_fn(|a| 1.0 + (c[a] + 1) as f64 * e))
}

/// Entry t of the segment `o + t·d`, t in [t0, t1], into the closed box [lo, hi]
/// (slab test in f64); None when they do not meet.
pub fn segment_box(o: [f64; 3], d: [f64; 3], lo: [f64; 3], hi: [f64; 3], t0: f64, t1: f64) -> Option<f64> {
    let (mut a, mut b) = (t0, t1);
    for k in 0..3 {
        if d[k] == 0.0 {
            if o[k] < lo[k] || o[k] > hi[k] {
                return None;
            }
        } else {
            let ta = (lo[k] - o[k]) / d[k];
            let tb = (hi[k] - o[k]) / d[k];
            a = a.max(ta.min(tb));
            b = b.min(ta.max(tb));
        }
    }
    (a <= b).then_some(a)
}

/// First hit of an Amanatides–Woo walk over the leaf grid in [1,2]^3 (f64).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DdaHit {
    pub cell: [i64; 3],
    /// Entry t into the cell.
    pub t: f64,
    /// Axis whose plane the ray crossed to enter the cell (None: the origin's cell).
    pub axis: Option<usize>,
}

/// Walk the cells of `grid` along `o + t·d`, t in [0, 1], in order; `stop(cell, t_entry,
/// entry_axis)` ends the walk by returning true, and that cell is returned. The entry axis
/// is the one whose plane the ray crossed into the cell (None: the origin's own cell).
pub fn dda_walk(
    grid: &Grid,
    o: [f64; 3],
    d: [f64; 3],
    stop: &mut dyn FnMut([i64; 3], f64, Option<usize>) -> bool,
) -> Option<DdaHit> {
    let n = grid.n as f64;
    let last = grid.n as i64 - 1;
    // Clip to the cube; remember which slab set the entry.
    let (mut t_enter, mut t_exit) = (0.0f64, 1.0f64);
    let mut axis = None;
    for k in 0..3 {
        if d[k] == 0.0 {
            if o[k] < 1.0 || o[k] >= 2.0 {
                return None;
            }
        } else {
            let ta = (1.0 - o[k]) / d[k];
            let tb = (2.0 - o[k]) / d[k];
            if ta.min(tb) > t_enter {
                t_enter = ta.min(tb);
                axis = Some(k);
            }
            t_exit = t_exit.min(ta.max(tb));
        }
    }
    if t_enter > t_exit {
        return None;
    }
    let mut cell = [0i64; 3];
    let mut step = [0i64; 3];
    let mut t_next = [f64::INFINITY; 3];
    let mut t_delta = [f64::INFINITY; 3];
    for k in 0..3 {
        let p = o[k] + t_enter * d[k];
        let mut c = ((p - 1.0) * n).floor() as i64;
        // Entering through a face: the cell is the one on the inside of that face.
        if axis == Some(k) {
            c = if d[k] > 0.0 { 0 } else { last };
        }
        cell[k] = c.clamp(0, last);
        if d[k] > 0.0 {
            step[k] = 1;
            t_next[k] = (1.0 + (cell[k] + 1) as f64 / n - o[k]) / d[k];
            t_delta[k] = 1.0 / (n * d[k]);
        } else if d[k] < 0.0 {
            step[k] = -1;
            t_next[k] = (1.0 + cell[k] as f64 / n - o[k]) / d[k];
            t_delta[k] = -1.0 / (n * d[k]);
        }
    }
    let mut t = t_enter;
    loop {
        if stop(cell, t, axis) {
            return Some(DdaHit { cell, t, axis });
        }
        let k = if t_next[0] <= t_next[1] && t_next[0] <= t_next[2] {
            0
        } else if t_next[1] <= t_next[2] {
            1
        } else {
            2
        };
        if t_next[k] > t_exit {
            return None;
        }
        t = t_next[k];
        axis = Some(k);
        cell[k] += step[k];
        if cell[k] < 0 || cell[k] > last {
            return None;
        }
        t_next[k] += t_delta[k];
    }
}

/// The first occupied cell along the segment.
pub fn dda(grid: &Grid, o: [f64; 3], d: [f64; 3]) -> Option<DdaHit> {
    dda_walk(grid, o, d, &mut |c, _, _| grid.occupied(c))
}
