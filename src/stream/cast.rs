//! The CPU twin of `glsl/paged_trace.comp`: the ray cast of spec §7 over a partly
//! resident pool of blocks. Words are read at physical dwords of the pool; a far pointer
//! is followed in virtual dwords (the file's) and resolved through the page table, and a
//! pointer into an absent block ends the ray on the current voxel and names the block.
//! With every block resident it equals [`crate::format::raycast::cast_ray`] bit for bit,
//! the hit's `node` read back through [`PagedMemory::virtual_of`].

use crate::abi::descriptor::{child_ptr, contour_ptr, is_far};
use crate::constants::{CAST_STACK_SIZE, PAGE_ABSENT_BIT, PAGE_DWORDS, S_MAX};
use crate::format::raycast::{CastCounters, CastOptions, CastResult, Ray, RaycastError};

const EPSILON: f32 = 1.0 / 8_388_608.0;
const PAGE_SHIFT: u32 = PAGE_DWORDS.trailing_zeros();

/// The memory a paged cast reads.
#[derive(Clone, Copy, Debug)]
pub struct PagedMemory<'a> {
    /// The physical pool: resident blocks, each at a page-aligned dword.
    pub pool: &'a [u32],
    /// Per virtual page: the physical page, or `PAGE_ABSENT_BIT | block id`.
    pub table: &'a [u32],
    /// Per physical page: its virtual page (`PAGE_ABSENT_BIT` when free).
    pub reverse: &'a [u32],
}

/// Where a virtual dword is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Translation {
    /// At this physical dword.
    Resident(u32),
    /// In this block, which is not resident.
    Absent(u32),
    /// Outside the page table or the pool (hostile words).
    Fault,
}

impl PagedMemory<'_> {
    /// The physical dword of virtual dword `v`.
    pub fn translate(&self, v: u32) -> Translation {
        match self.table.get((v >> PAGE_SHIFT) as usize) {
            None => Translation::Fault,
            Some(&e) if e & PAGE_ABSENT_BIT != 0 => Translation::Absent(e & !PAGE_ABSENT_BIT),
            Some(&e) if (e as u64) < self.reverse.len() as u64 => {
                Translation::Resident((e << PAGE_SHIFT) | (v & (PAGE_DWORDS - 1)))
            }
            Some(_) => Translation::Fault,
        }
    }

    /// The virtual dword of physical dword `p` (`None` on a free page or outside the pool).
    pub fn virtual_of(&self, p: u32) -> Option<u32> {
        let e = *self.reverse.get((p >> PAGE_SHIFT) as usize)?;
        (e & PAGE_ABSENT_BIT == 0).then_some((e << PAGE_SHIFT) | (p & (PAGE_DWORDS - 1)))
    }

    /// Follow a pointer of `qwords` from the descriptor at physical dword `parent`.
    pub fn follow(&self, parent: u32, qwords: u32) -> Translation {
        match self.virtual_of(parent) {
            Some(v) => self.translate(v.wrapping_add(qwords.wrapping_mul(2))),
            None => Translation::Fault,
        }
    }
}

/// A paged cast: the result of spec §7.5 (`node` is a physical dword) and the absent
/// block that stopped the ray, if one did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PagedHit {
    /// The cast; on a stop, a hit on the deepest resident voxel of the ray's path.
    pub cast: CastResult,
    /// The block that was needed and not resident.
    pub absent: Option<u32>,
}

fn miss() -> CastResult {
    CastResult {
        hit: false,
        t: 2.0,
        pos: [0.0; 3],
        node: 0,
        child: 0,
        scale: S_MAX,
        iterations: 0,
        counters: CastCounters::default(),
    }
}

#[inline(always)]
fn word(words: &[u32], index: u32) -> Result<u32, RaycastError> {
    words
        .get(index as usize)
        .copied()
        .ok_or(RaycastError::OutOfBounds { index: index as u64, len: words.len() })
}

fn min3(a: f32, b: f32, c: f32) -> f32 {
    a.min(b).min(c)
}

fn max3(a: f32, b: f32, c: f32) -> f32 {
    a.max(b).max(c)
}

/// Cast `ray` (octree space) from the root at virtual dword `root` through `mem`.
pub fn cast_paged(
    mem: &PagedMemory<'_>,
    root: u32,
    ray: &Ray,
    options: &CastOptions,
) -> Result<PagedHit, RaycastError> {
    let words = mem.pool;
    let mut stack = [(0u32, 2.0f32); CAST_STACK_SIZE as usize];
    let o = ray.o;
    let mut d = ray.d;
    let mut counters = CastCounters::default();

    // S1: ε fix with the sign kept; -0.0 becomes -ε and that axis is not mirrored.
    for da in d.iter_mut() {
        if da.abs() < EPSILON {
            *da = EPSILON.copysign(*da);
        }
    }
    // S2.
    let mut coef = [0.0f32; 3];
    let mut bias = [0.0f32; 3];
    for a in 0..3 {
        coef[a] = 1.0 / -d[a].abs();
        bias[a] = coef[a] * o[a];
    }
    // S3: mirror every axis with a positive direction.
    let mut octant_mask: u32 = 7;
    for a in 0..3 {
        if d[a] > 0.0 {
            octant_mask ^= 1 << a;
            bias[a] = 3.0 * coef[a] - bias[a];
        }
    }
    // S4.
    let mut t_min = max3(2.0 * coef[0] - bias[0], 2.0 * coef[1] - bias[1], 2.0 * coef[2] - bias[2]);
    let mut t_max = min3(coef[0] - bias[0], coef[1] - bias[1], coef[2] - bias[2]);
    // S5: h keeps the unclamped exit (§9 rule 12).
    let mut h = t_max;
    t_min = t_min.max(0.0);
    t_max = t_max.min(1.0);
    // S6.
    let mut parent = match mem.translate(root) {
        Translation::Resident(p) => p,
        Translation::Absent(block) => return Ok(PagedHit { cast: miss(), absent: Some(block) }),
        Translation::Fault => {
            return Err(RaycastError::OutOfBounds { index: root as u64, len: mem.pool.len() })
        }
    };
    let mut absent = None;
    let mut cached_x: u32 = 0;
    let mut cached_y: u32 = 0;
    let mut idx: u32 = 0;
    let mut pos = [1.0f32; 3];
    let mut scale: u32 = S_MAX - 1;
    let mut scale_exp2: f32 = 0.5;
    // S7.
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
        // L2: x = 0 means "not fetched" (§2.2 rule 3).
        if cached_x == 0 {
            cached_x = word(words, parent)?;
            cached_y = word(words, parent.wrapping_add(1))?;
        }
        // L3.
        let tcorner = [pos[0] * coef[0] - bias[0], pos[1] * coef[1] - bias[1], pos[2] * coef[2] - bias[2]];
        let tc_max = min3(tcorner[0], tcorner[1], tcorner[2]);

        // L4.
        let shift = idx ^ octant_mask;
        let m = cached_x << shift;
        if (m & 0x8000) != 0 && t_min <= t_max {
            // L4a: LOD cut-off, before the voxel's contour.
            if tc_max * ray.dir_sz + ray.orig_sz >= scale_exp2 {
                break;
            }
            // L4b: INTERSECT.
            let mut tv_max = t_max.min(tc_max);
            let half = scale_exp2 * 0.5;
            let tcenter =
                [half * coef[0] + tcorner[0], half * coef[1] + tcorner[1], half * coef[2] + tcorner[2]];
            // L4c: contour of child c, from the parent's y (§6.6).
            if options.contours && ((cached_y << shift) & 0x80) != 0 {
                let index = parent
                    .wrapping_add(contour_ptr(cached_y))
                    .wrapping_add(((cached_y << shift) & 0x7F).count_ones());
                let w = word(words, index)?;
                let cthick = w as f32 * scale_exp2 * 0.75;
                let cpos = ((w << 7) as i32) as f32 * scale_exp2 * 1.5;
                let cdx = ((w << 14) as i32) as f32 * d[0];
                let cdy = ((w << 20) as i32) as f32 * d[1];
                let cdz = ((w << 26) as i32) as f32 * d[2];
                let tcoef = 1.0 / (cdx + cdy + cdz);
                let tavg = tcenter[0] * cdx + tcenter[1] * cdy + tcenter[2] * cdz + cpos;
                let tdiff = cthick * tcoef;
                t_min = t_min.max(tcoef * tavg - tdiff.abs());
                tv_max = tv_max.min(tcoef * tavg + tdiff.abs());
            }
            // L4d.
            if t_min <= tv_max {
                // L4d.1: leaf hit.
                if (m & 0x80) == 0 {
                    break;
                }
                if scale == 0 {
                    return Err(RaycastError::TooDeep { node: parent });
                }
                // Paging: a far pointer may lead into another block, resolved through the
                // page table; an absent one ends the ray here, on the current voxel, with
                // its filtered attributes (as the LOD cut-off does).
                let mut next = None;
                if is_far(cached_x) {
                    let f = word(words, parent.wrapping_add(child_ptr(cached_x).wrapping_mul(2)))?;
                    let ofs = f.wrapping_add((m & 0x7F).count_ones());
                    match mem.follow(parent, ofs) {
                        Translation::Resident(p) => next = Some(p),
                        Translation::Absent(block) => {
                            absent = Some(block);
                            break;
                        }
                        Translation::Fault => {
                            return Err(RaycastError::OutOfBounds { index: parent as u64, len: words.len() })
                        }
                    }
                }
                // L4d.2: PUSH.
                counters.push += 1;
                if !options.push_optimisation || tc_max < h {
                    stack[scale as usize] = (parent, t_max);
                    counters.stack_writes += 1;
                }
                h = tc_max;
                // L4d.3: child pointer (qwords; a far value is relative to this node).
                parent = match next {
                    Some(p) => p,
                    None => parent.wrapping_add(
                        child_ptr(cached_x).wrapping_add((m & 0x7F).count_ones()).wrapping_mul(2),
                    ),
                };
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
                // L4d.5.
                t_max = tv_max;
                cached_x = 0;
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

        // L6: POP when a bit flipped against the ray direction.
        if (idx & step) != 0 {
            counters.pop += 1;
            let mut diff: u32 = 0;
            for (a, p) in pos.iter().enumerate() {
                if (step & (1 << a)) != 0 {
                    diff |= p.to_bits() ^ (p + scale_exp2).to_bits();
                }
            }
            // findMSB; diff is never 0 here (pos_a + edge differs from pos_a on a stepped
            // axis) and never above bit 23, which `min` keeps true for odd inputs.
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
            cached_x = 0;
        }
        // L7.
    }

    // E1.
    let hit = scale < S_MAX && iter <= max_iterations;
    if !hit {
        t_min = 2.0;
    }
    // E2: unmirror where the octant bit is 0.
    for (a, p) in pos.iter_mut().enumerate() {
        if (octant_mask & (1 << a)) == 0 {
            *p = 3.0 - scale_exp2 - *p;
        }
    }
    // E3.
    let hit_pos: [f32; 3] = std::array::from_fn(|a| {
        (o[a] + t_min * d[a]).max(pos[a] + EPSILON).min(pos[a] + scale_exp2 - EPSILON)
    });
    Ok(PagedHit {
        cast: CastResult {
            hit,
            t: t_min,
            pos: hit_pos,
            node: parent,
            child: idx ^ octant_mask ^ 7,
            scale,
            iterations: iter,
            counters,
        },
        absent,
    })
}
