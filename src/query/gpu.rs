//! The query batch on the GPU (`glsl/query.comp`): point occupancy, segment casts, box
//! overlap and the nearest leaf, in octree space, one thread per query. [`cpu_answer`] is
//! its CPU twin, record for record; [`decode`] turns records back into the [`Answer`]s of
//! the CPU queries.
//!
//! Overlap and nearest run a depth-first search on a fixed stack of [`walk::STACK`] nodes
//! and make at most `max_steps` descriptor reads ([`QUERY_MAX_STEPS`] by default): a search
//! that needs more answers [`QUERY_CAPPED`] ([`QueryError::Capped`]), never a partial count
//! or a farther leaf. Nearest computes its squared distances in f32 in the CPU's order, so
//! the voxel (and the tie rule) are the CPU's exactly; its distance is the kernel's `sqrt`
//! of that sum (correctly rounded on lavapipe; Vulkan allows a few ulp, the precision of
//! `1 / inversesqrt`: the tests allow 4),
//! and its closest point and normal are derived from the voxel on the host, as the CPU does.
//!
//! Sweep is the search of `sweep::sweep` in f32 (the same walk, slab test and piecewise
//! quadratic first contact; [`sweep_contact`]), capped as overlap and nearest; kernel and
//! twin agree bit for bit where `/` and `sqrt` are correctly rounded (lavapipe). It is not
//! the f64 CPU sweep bit for bit: its contact time is within f32 rounding of it (the tests
//! state the tolerance), and a sweep whose local start, end or radius exceeds
//! [`SWEEP_LIMIT`] stays on the CPU.

use super::nearest;
use super::ops::{Answer, Op};
use super::sweep as cpu_sweep;
use super::walk::{self, Children, Node};
use super::{occupancy_level, Query, QueryError, VoxelRef};
use crate::abi::push::QueryPush;
use crate::abi::query::{
    QueryAnswer, QueryItem, QUERY_ANSWER_BYTES, QUERY_CAPPED, QUERY_FAULT, QUERY_NEAREST, QUERY_OCCUPIED,
    QUERY_OVERLAP, QUERY_SEGMENT, QUERY_SWEEP,
};
use crate::abi::{address_words, Hit, Kernel};
use crate::constants::{FACE_NONE, QUERY_MAX_STEPS, S_MAX};
use crate::format::query::{locate, Lookup};
use crate::format::raycast::{cast_ray, CastOptions, Ray};
use crate::gpu::ash::vk;
use crate::gpu::{ComputeKernel, GpuContext, MemoryKind, Resource};
use crate::render::cpu::entered_face;
use crate::render::trace::trace_groups;
use crate::render::{GpuScene, RenderError, RenderResult};

/// Queries per dispatch: keeps each buffer far below `maxStorageBufferRange`.
pub const BATCH: usize = 1 << 20;

/// The kernel answers this op (every op: a sweep outside [`SWEEP_LIMIT`] still goes to
/// the CPU, through [`item`]).
pub fn on_gpu(_op: &Op) -> bool {
    true
}

/// Largest local start, end coordinate or radius of a kernel sweep (the cube is
/// `[0, 1)^3`): beyond it the kernel answers `QUERY_FAULT` and [`item`] keeps the sweep
/// on the CPU; within it no f32 step overflows.
pub const SWEEP_LIMIT: f32 = 64.0;
/// Path components and radii below this are zero in the kernel sweep (2^-60: keeps the
/// slab divisions finite and the sums clear of subnormals a GPU may flush).
pub const SWEEP_TINY: f32 = 8.673_617e-19;
/// Slack of the kernel sweep (2^-20): the slab test's growth of the radius, relative,
/// and of a root's range on its piece.
const SWEEP_SLACK: f32 = 9.536_743e-7;
/// Absolute growth of the radius in the slab test (2^-22 local units).
const SWEEP_GROW: f32 = 2.384_185_8e-7;

/// The kernel's record of `op`, validated as the CPU query validates it; `None` for an op
/// the kernel does not answer (or a segment without length, which is a point query).
pub fn item(q: &Query, op: &Op) -> Result<Option<QueryItem>, QueryError> {
    Ok(match *op {
        Op::Occupied { p, level } => {
            super::finite(&p, "point")?;
            Some(QueryItem {
                a: q.cube().to_octree(p),
                op: QUERY_OCCUPIED,
                b: [0.0; 3],
                level: occupancy_level(level)?,
            })
        }
        Op::Segment { a, b } => segment_item(q, a, b)?,
        Op::Overlap { min, max, count } => {
            // The closed box in finest-grid cells (-1 ..= 2^23: i32 bits in the float fields).
            let g = q.grid_box(min, max)?;
            let bits = |v: [i64; 3]| v.map(|c| f32::from_bits(c as i32 as u32));
            Some(QueryItem {
                a: bits(g.min),
                op: QUERY_OVERLAP,
                b: bits(g.max),
                level: u32::from(!count.unwrap_or(true)),
            })
        }
        Op::Nearest { p, radius } => {
            super::finite(&p, "point")?;
            let r = q.local_length(radius, "radius")?;
            Some(QueryItem { a: q.local(p), op: QUERY_NEAREST, b: [r, 0.0, 0.0], level: 0 })
        }
        Op::Sweep { a, b, radius } => {
            super::finite(&a, "path start")?;
            super::finite(&b, "path end")?;
            let r = q.local_length(radius, "radius")?;
            let (qa, qb) = (q.local(a), q.local(b));
            let within = qa.iter().chain(&qb).chain([&r]).all(|v| v.abs() <= SWEEP_LIMIT);
            within.then_some(QueryItem { a: qa, op: QUERY_SWEEP, b: qb, level: r.to_bits() })
        }
        Op::Ray { origin, dir, max } => {
            let (a, b) = q.ray_segment(origin, dir, max)?;
            segment_item(q, a, b)?
        }
    })
}

fn segment_item(q: &Query, a: [f32; 3], b: [f32; 3]) -> Result<Option<QueryItem>, QueryError> {
    super::finite(&a, "segment start")?;
    super::finite(&b, "segment end")?;
    Ok(q.segment_ray(a, b).map(|r| QueryItem { a: r.o, op: QUERY_SEGMENT, b: r.d, level: 0 }))
}

/// What `glsl/query.comp` writes for `item` (the CPU twin of the kernel).
pub fn cpu_answer(words: &[u32], root: u32, item: &QueryItem) -> QueryAnswer {
    cpu_answer_capped(words, root, item, QUERY_MAX_STEPS)
}

/// [`cpu_answer`] with `max_steps` descriptor reads per overlap or nearest query.
pub fn cpu_answer_capped(words: &[u32], root: u32, item: &QueryItem, max_steps: u32) -> QueryAnswer {
    let fault = QueryAnswer { a: [QUERY_FAULT, 0, 0, 0], b: [0, 0, 0, QUERY_FAULT] };
    match item.op {
        QUERY_OCCUPIED => match locate(words, root, item.a, item.level) {
            Ok(Lookup::Voxel(v)) => {
                QueryAnswer { a: [1, v.node, v.child | v.level << 3 | u32::from(v.leaf) << 8, 0], b: [0; 4] }
            }
            Ok(_) => QueryAnswer::default(),
            Err(_) => QueryAnswer { a: [QUERY_FAULT, 0, 0, 0], b: [0; 4] },
        },
        QUERY_SEGMENT => {
            let ray = Ray::new(item.a, item.b);
            let options = CastOptions { contours: false, ..CastOptions::default() };
            match cast_ray(words, root, &ray, &options) {
                Ok(r) => {
                    let face = if r.hit { entered_face(&ray, &r) } else { FACE_NONE };
                    let t = if r.hit { r.t } else { 2.0 };
                    let hit = Hit {
                        t,
                        node: r.node,
                        child: r.child,
                        scale: r.scale.min(31),
                        face,
                        iterations: r.iterations,
                    };
                    QueryAnswer {
                        a: hit.pack(),
                        b: [r.pos[0].to_bits(), r.pos[1].to_bits(), r.pos[2].to_bits(), 1],
                    }
                }
                Err(_) => fault,
            }
        }
        QUERY_OVERLAP => {
            let bits = |v: [f32; 3]| v.map(|x| x.to_bits() as i32);
            overlap(words, root, bits(item.a), bits(item.b), item.level != 0, max_steps)
        }
        QUERY_NEAREST => nearest(words, root, item.a, item.b[0], max_steps),
        QUERY_SWEEP => sweep(words, root, item.a, item.b, f32::from_bits(item.level), max_steps),
        _ => fault,
    }
}

/// A record whose second `uvec4` is `[0, 0, 0, status]` (overlap).
fn record(a: [u32; 4], status: u32) -> QueryAnswer {
    QueryAnswer { a, b: [0, 0, 0, status] }
}

/// How the cube at `level`, `coords` lies against the closed cell box: 0 outside, 1 partly
/// inside, 2 inside (`box_relation` of the kernel).
fn relation(bmin: [i32; 3], bmax: [i32; 3], level: u32, coords: [u32; 3]) -> u32 {
    let shift = S_MAX - level;
    let mut inside = true;
    for k in 0..3 {
        let lo = (coords[k] << shift) as i32;
        let hi = lo.wrapping_add(((1u32 << shift) - 1) as i32);
        if lo > bmax[k] || hi < bmin[k] {
            return 0;
        }
        inside &= lo >= bmin[k] && hi <= bmax[k];
    }
    if inside {
        2
    } else {
        1
    }
}

/// The kernel's box overlap (the search of `boxes::overlap`, capped).
fn overlap(
    words: &[u32],
    root: u32,
    bmin: [i32; 3],
    bmax: [i32; 3],
    any: bool,
    max_steps: u32,
) -> QueryAnswer {
    if relation(bmin, bmax, 0, [0; 3]) == 0 {
        return record([0; 4], 1);
    }
    // `key` 1.0 marks a subtree inside the box.
    let mut stack = [Node::default(); walk::STACK];
    stack[0] = walk::root(root);
    let (mut len, mut steps, mut count) = (1usize, 0u32, 0u64);
    let partial =
        |count: u64, steps: u32, status: u32| record([0, count as u32, (count >> 32) as u32, steps], status);
    while len > 0 {
        if steps >= max_steps {
            return partial(count, steps, QUERY_CAPPED);
        }
        steps += 1;
        len -= 1;
        let node = stack[len];
        let inside = node.key != 0.0;
        let Ok(ch) = Children::read(words, &node) else { return partial(count, steps, QUERY_FAULT) };
        let level = node.level + 1;
        let mut valid = ch.valid;
        while valid != 0 {
            let c = valid.trailing_zeros();
            valid &= valid - 1;
            let coords = walk::child_coords(node.coords, c);
            let rel = if inside { 2 } else { relation(bmin, bmax, level, coords) };
            if rel == 0 {
                continue;
            }
            if ch.is_leaf(c) || (any && rel == 2) {
                if any {
                    return record([1, 1, 0, steps], 1);
                }
                count += 1;
                continue;
            }
            if len >= walk::STACK {
                return partial(count, steps, QUERY_FAULT);
            }
            stack[len] = Node { desc: ch.desc(c), level, coords, key: if rel == 2 { 1.0 } else { 0.0 } };
            len += 1;
        }
    }
    record([u32::from(count > 0), count as u32, (count >> 32) as u32, steps], 1)
}

/// The kernel's nearest leaf to the local point `q` within `r` (`nearest::Search` without
/// a top table, capped): `[x, y, z, node]`, `[child | level << 3 | found << 8, distance
/// bits, reads, status]`.
fn nearest(words: &[u32], root: u32, q: [f32; 3], r: f32, max_steps: u32) -> QueryAnswer {
    let mut best = [0u32; 4];
    let fail = |best: [u32; 4], steps: u32, status: u32| QueryAnswer { a: best, b: [0, 0, steps, status] };
    if q.iter().any(|v| !v.is_finite()) || r.is_nan() || r < 0.0 {
        return fail(best, 0, QUERY_FAULT);
    }
    let mut best2 = r * r;
    let (mut found, mut inside, mut best_lc, mut corner, mut steps) = (false, false, 0u32, [0u32; 3], 0u32);
    let key = nearest::box_distance2(q, [0.0; 3], [1.0; 3]);
    let mut stack = [Node::default(); walk::STACK];
    let mut len = 0;
    // No NaN here: q is finite and r is not NaN (checked above).
    if key <= best2 {
        stack[0] = Node { key: key as f64, ..walk::root(root) };
        len = 1;
    }
    while !inside && len > 0 {
        len -= 1;
        let node = stack[len];
        if node.key as f32 > best2 {
            continue;
        }
        if steps >= max_steps {
            return fail(best, steps, QUERY_CAPPED);
        }
        steps += 1;
        let Ok(ch) = Children::read(words, &node) else { return fail(best, steps, QUERY_FAULT) };
        let level = node.level + 1;
        let e = walk::edge(level);
        let mut axis = [[0f32; 2]; 3];
        for (k, slabs) in axis.iter_mut().enumerate() {
            for (b, term) in slabs.iter_mut().enumerate() {
                let lo = (node.coords[k] * 2 + b as u32) as f32 * e;
                let d = (lo - q[k]).max(q[k] - (lo + e)).max(0.0);
                *term = d * d;
            }
        }
        let mut near = [(0f32, 0u32); 8];
        let mut n = 0;
        let mut valid = ch.valid;
        while valid != 0 {
            let c = valid.trailing_zeros();
            valid &= valid - 1;
            let d2 =
                axis[0][(c & 1) as usize] + axis[1][((c >> 1) & 1) as usize] + axis[2][(c >> 2) as usize];
            if d2 > best2 {
                continue;
            }
            if ch.is_leaf(c) {
                let cc = walk::child_coords(node.coords, c);
                let cn = cc.map(|v| v << (S_MAX - level));
                if !found || d2 < best2 || cn < corner {
                    best2 = d2;
                    found = true;
                    best = [cc[0], cc[1], cc[2], node.desc];
                    best_lc = c | level << 3;
                    corner = cn;
                    let (lo, hi) = walk::cell_bounds(level, cc);
                    inside = d2 == 0.0 && (0..3).all(|k| lo[k] < q[k] && q[k] < hi[k]);
                }
                continue;
            }
            insert_descending(&mut near, &mut n, (d2, c));
        }
        for &(d2, c) in &near[..n] {
            if d2 > best2 {
                continue;
            }
            if len >= walk::STACK {
                return fail(best, steps, QUERY_FAULT);
            }
            stack[len] =
                Node { desc: ch.desc(c), level, coords: walk::child_coords(node.coords, c), key: d2 as f64 };
            len += 1;
        }
    }
    let dist = if found { best2.sqrt().to_bits() } else { 0 };
    QueryAnswer { a: best, b: [best_lc | u32::from(found) << 8, dist, steps, 1] }
}

/// The kernel's first contact (`sweep::first_contact` in f32, after the same slab test
/// against the cube grown by `grown`): the smallest t in [0, 1] at which the sphere of
/// radius `r` centred at `c + t·d` meets `[lo, hi]`. Every step is one f32 operation in
/// the kernel's order (`precise` there: no fused multiply-add).
pub fn sweep_contact(
    c: [f32; 3],
    d: [f32; 3],
    lo: [f32; 3],
    hi: [f32; 3],
    r: f32,
    grown: f32,
) -> Option<f32> {
    let (mut t0, mut t1) = (0f32, 1f32);
    for k in 0..3 {
        if d[k] == 0.0 {
            if c[k] < lo[k] - grown || c[k] > hi[k] + grown {
                return None;
            }
            continue;
        }
        let u = (lo[k] - grown - c[k]) / d[k];
        let v = (hi[k] + grown - c[k]) / d[k];
        t0 = t0.max(u.min(v));
        t1 = t1.min(u.max(v));
    }
    if t0 > t1 {
        return None;
    }
    let r2 = r * r;
    // Breakpoints inside (0, 1), sorted by insertion after ts[0] = 0, then 1.
    let mut ts = [0f32; 8];
    let mut n = 1;
    for k in 0..3 {
        if d[k] == 0.0 {
            continue;
        }
        for plane in [lo[k], hi[k]] {
            let t = (plane - c[k]) / d[k];
            if t > 0.0 && t < 1.0 {
                let mut i = n;
                while i > 1 && ts[i - 1] > t {
                    ts[i] = ts[i - 1];
                    i -= 1;
                }
                ts[i] = t;
                n += 1;
            }
        }
    }
    ts[n] = 1.0;
    n += 1;
    for j in 0..n - 1 {
        let (t0, t1) = (ts[j], ts[j + 1]);
        let tm = 0.5 * (t0 + t1);
        let (mut a, mut b, mut cc) = (0f32, 0f32, -r2);
        for k in 0..3 {
            let x = c[k] + tm * d[k];
            let m = if x < lo[k] {
                lo[k] - c[k]
            } else if x > hi[k] {
                hi[k] - c[k]
            } else {
                continue;
            };
            a += d[k] * d[k];
            b -= 2.0 * m * d[k];
            cc += m * m;
        }
        let f0 = (a * t0 + b) * t0 + cc;
        if f0 <= 0.0 {
            return Some(t0);
        }
        let disc = b * b - 4.0 * a * cc;
        if a == 0.0 || disc < 0.0 {
            continue;
        }
        let s = disc.sqrt();
        let q = -0.5 * (b + if b < 0.0 { -s } else { s });
        // Explicit comparisons, not min and max: the same zero sign as the kernel's.
        let (u, v) = (q / a, cc / q);
        let root = if q == 0.0 {
            0.0
        } else if v < u {
            v
        } else {
            u
        };
        if root >= t0 - SWEEP_SLACK && root <= t1 + SWEEP_SLACK {
            return Some(if root < t0 {
                t0
            } else if root > t1 {
                t1
            } else {
                root
            });
        }
    }
    None
}

/// The kernel's sweep of the sphere of local radius `r` from `a` to `b` (local units):
/// `[x, y, z, node]`, `[child | level << 3 | found << 8, t bits, reads, status]`.
fn sweep(words: &[u32], root: u32, a: [f32; 3], b: [f32; 3], r: f32, max_steps: u32) -> QueryAnswer {
    let mut best = [0u32; 4];
    let fail = |best: [u32; 4], steps: u32, status: u32| QueryAnswer { a: best, b: [0, 0, steps, status] };
    let bad = |v: f32| !v.is_finite() || v.abs() > SWEEP_LIMIT;
    if a.iter().chain(&b).any(|&v| bad(v)) || bad(r) || r < 0.0 {
        return fail(best, 0, QUERY_FAULT);
    }
    let tiny = |v: f32| if v.abs() < SWEEP_TINY { 0.0 } else { v };
    let c = a.map(tiny);
    let d: [f32; 3] = std::array::from_fn(|k| tiny(b[k] - c[k]));
    let r = tiny(r);
    let grown = r + r * SWEEP_SLACK + SWEEP_GROW;
    let (mut best_t, mut best_lc, mut found, mut steps) = (f32::INFINITY, 0u32, false, 0u32);
    let Some(t_root) = sweep_contact(c, d, [0.0; 3], [1.0; 3], r, grown) else {
        return QueryAnswer { a: best, b: [0, 0, 0, 1] };
    };
    let mut stack = [Node::default(); walk::STACK];
    stack[0] = Node { key: t_root as f64, ..walk::root(root) };
    let mut len = 1;
    while len > 0 {
        len -= 1;
        let node = stack[len];
        if node.key as f32 >= best_t {
            continue;
        }
        if steps >= max_steps {
            return fail(best, steps, QUERY_CAPPED);
        }
        steps += 1;
        let Ok(ch) = Children::read(words, &node) else { return fail(best, steps, QUERY_FAULT) };
        let level = node.level + 1;
        let e = walk::edge(level);
        let mut order = [(0f32, 0u32); 8];
        let mut n = 0;
        let mut valid = ch.valid;
        while valid != 0 {
            let ci = valid.trailing_zeros();
            valid &= valid - 1;
            let cc = walk::child_coords(node.coords, ci);
            let lo = cc.map(|v| v as f32 * e);
            let hi = lo.map(|v| v + e);
            let Some(t) = sweep_contact(c, d, lo, hi, r, grown) else { continue };
            if t >= best_t {
                continue;
            }
            if ch.is_leaf(ci) {
                best_t = t;
                found = true;
                best = [cc[0], cc[1], cc[2], node.desc];
                best_lc = ci | level << 3;
                continue;
            }
            // Latest first, so that the earliest is popped first.
            insert_descending(&mut order, &mut n, (t, ci));
        }
        for &(t, ci) in &order[..n] {
            if t >= best_t {
                continue;
            }
            if len >= walk::STACK {
                return fail(best, steps, QUERY_FAULT);
            }
            stack[len] =
                Node { desc: ch.desc(ci), level, coords: walk::child_coords(node.coords, ci), key: t as f64 };
            len += 1;
        }
    }
    let t = if found { best_t.to_bits() } else { 0 };
    QueryAnswer { a: best, b: [best_lc | u32::from(found) << 8, t, steps, 1] }
}

/// The answer of `op` from its record (`item` is what was sent).
pub fn decode(q: &Query, op: &Op, item: &QueryItem, ans: &QueryAnswer) -> Result<Answer, QueryError> {
    if ans.a[0] == QUERY_FAULT && item.op == QUERY_OCCUPIED || ans.b[3] == QUERY_FAULT {
        return Err(QueryError::Fault);
    }
    if ans.b[3] == QUERY_CAPPED {
        return Err(QueryError::Capped(if matches!(item.op, QUERY_NEAREST | QUERY_SWEEP) {
            ans.b[2]
        } else {
            ans.a[3]
        }));
    }
    Ok(match item.op {
        QUERY_OVERLAP => {
            let n = u64::from(ans.a[1]) | u64::from(ans.a[2]) << 32;
            if item.level != 0 {
                Answer::Overlap { any: ans.a[0] == 1, count: None }
            } else {
                Answer::Overlap { any: n > 0, count: Some(n) }
            }
        }
        QUERY_NEAREST => Answer::Nearest(((ans.b[0] >> 8) & 1 != 0).then(|| {
            let level = ((ans.b[0] >> 3) & 31).min(S_MAX);
            let voxel = VoxelRef {
                level,
                coords: [ans.a[0], ans.a[1], ans.a[2]],
                node: ans.a[3],
                child: ans.b[0] & 7,
                leaf: true,
            };
            // The closest point and normal follow from the voxel, as on the CPU.
            let found =
                nearest::Found { distance: f32::from_bits(ans.b[1]), ..nearest::finish(item.a, voxel) };
            q.nearest_world(found)
        })),
        QUERY_SWEEP => Answer::Sweep(((ans.b[0] >> 8) & 1 != 0).then(|| {
            let voxel = VoxelRef {
                level: ((ans.b[0] >> 3) & 31).min(S_MAX),
                coords: [ans.a[0], ans.a[1], ans.a[2]],
                node: ans.a[3],
                child: ans.b[0] & 7,
                leaf: true,
            };
            let (wa, wb) = match *op {
                Op::Sweep { a, b, .. } => (a, b),
                _ => (item.a, item.b),
            };
            // The normal follows from the voxel and t, as on the CPU (f64).
            let c = glam::DVec3::from(item.a.map(f64::from));
            let d = glam::DVec3::from(item.b.map(f64::from)) - c;
            let t = f64::from(f32::from_bits(ans.b[1]));
            q.sweep_world(wa, wb, cpu_sweep::finish(c, d, t, voxel))
        })),
        QUERY_OCCUPIED => Answer::Occupied((ans.a[0] == 1).then(|| {
            let level = (ans.a[2] >> 3) & 31;
            let coords = item.a.map(|v| (v.to_bits() - 0x3F80_0000) >> (S_MAX - level.min(S_MAX)));
            VoxelRef { level, coords, node: ans.a[1], child: ans.a[2] & 7, leaf: (ans.a[2] >> 8) & 1 != 0 }
        })),
        _ => {
            let (a, b) = match *op {
                Op::Segment { a, b } => (a, b),
                Op::Ray { origin, dir, max } => q.ray_segment(origin, dir, max)?,
                _ => return Err(QueryError::BadInput(format!("{} is not a GPU query", op.name()))),
            };
            let h = Hit::unpack(ans.a);
            let pos = [f32::from_bits(ans.b[0]), f32::from_bits(ans.b[1]), f32::from_bits(ans.b[2])];
            let ray = Ray::new(item.a, item.b);
            Answer::Segment(q.segment_hit(a, b, &ray, h.hit(), h.t, pos, h.scale, h.node, h.child))
        }
    })
}

/// The query kernel, ready to dispatch batches on one scene.
pub struct GpuQueries {
    kernel: ComputeKernel,
}

impl GpuQueries {
    /// The kernel on `ctx`.
    pub fn new(ctx: &GpuContext) -> RenderResult<Self> {
        Ok(GpuQueries { kernel: ctx.kernel(Kernel::Query)? })
    }

    /// The records of `items`, in order (one submission per [`BATCH`]).
    pub fn run(
        &self,
        ctx: &GpuContext,
        scene: &GpuScene,
        items: &[QueryItem],
    ) -> RenderResult<Vec<QueryAnswer>> {
        self.run_capped(ctx, scene, items, QUERY_MAX_STEPS)
    }

    /// [`GpuQueries::run`] with `max_steps` descriptor reads per overlap or nearest query.
    pub fn run_capped(
        &self,
        ctx: &GpuContext,
        scene: &GpuScene,
        items: &[QueryItem],
        max_steps: u32,
    ) -> RenderResult<Vec<QueryAnswer>> {
        let mut out = Vec::with_capacity(items.len());
        for chunk in items.chunks(BATCH) {
            let count = chunk.len() as u32;
            let input = ctx.upload_buffer("query items", chunk, vk::BufferUsageFlags::STORAGE_BUFFER)?;
            let answers = ctx.create_buffer(
                "query answers",
                count as u64 * QUERY_ANSWER_BYTES,
                vk::BufferUsageFlags::STORAGE_BUFFER,
                MemoryKind::Readback,
            )?;
            let set = self.kernel.descriptor_set_named(&[
                ("Queries", Resource::Buffer(&input)),
                ("Answers", Resource::Buffer(&answers)),
            ])?;
            let push = QueryPush {
                words_addr: address_words(scene.words_address()),
                root: scene.root(),
                count,
                word_count: scene.bounds()[0],
                max_steps,
            };
            ctx.one_shot("query", |rec| {
                rec.dispatch_pass(
                    "query",
                    &self.kernel.pipeline,
                    &[&set],
                    bytemuck::bytes_of(&push),
                    trace_groups(count),
                )?;
                rec.to_host_barrier();
                Ok(())
            })
            .map_err(RenderError::from)?;
            out.extend(answers.read::<QueryAnswer>()?);
        }
        Ok(out)
    }
}

/// Inserts `item` into `list[..n]`, kept in descending order of its key (equal keys keep
/// their arrival order), and counts it: the kernel's insertion sort of a node's children
/// before they are pushed, so that the smallest key is popped first.
fn insert_descending(list: &mut [(f32, u32); 8], n: &mut usize, item: (f32, u32)) {
    let mut i = *n;
    while i > 0 && list[i - 1].0 < item.0 {
        list[i] = list[i - 1];
        i -= 1;
    }
    list[i] = item;
    *n += 1;
}
