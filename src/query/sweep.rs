//! Sphere sweeps: the first time a moving sphere touches a leaf cube. The distance from
//! the path to a cube is convex along the path and its square is piecewise quadratic
//! (the pieces change where the centre crosses a face plane), so the first contact is the
//! first root of a quadratic on one piece. A cube's contact time bounds its leaves'.

use super::walk::{self, Children, Node, STACK};
use super::VoxelRef;
use crate::format::raycast::RaycastError;
use glam::DVec3;

pub struct Found {
    pub t: f64,
    pub voxel: VoxelRef,
    pub normal: [f32; 3],
}

/// The smallest t in [0, 1] at which the sphere of radius `r` centred at `c + t·d` meets
/// the closed cube `[lo, hi]`, if any.
pub fn first_contact(c: DVec3, d: DVec3, lo: DVec3, hi: DVec3, r: f64) -> Option<f64> {
    let r2 = r * r;
    // Breakpoints: where the centre crosses a face plane, inside (0, 1).
    let mut ts = [0.0f64; 8];
    let mut n = 1;
    for k in 0..3 {
        if d[k] != 0.0 {
            for plane in [lo[k], hi[k]] {
                let t = (plane - c[k]) / d[k];
                if t > 0.0 && t < 1.0 {
                    ts[n] = t;
                    n += 1;
                }
            }
        }
    }
    ts[n] = 1.0;
    n += 1;
    ts[1..n].sort_unstable_by(f64::total_cmp);
    for w in ts[..n].windows(2) {
        let (t0, t1) = (w[0], w[1]);
        let tm = 0.5 * (t0 + t1);
        // f(t) = A t² + B t + C: squared distance on this piece, minus r².
        let (mut a, mut b, mut cc) = (0.0, 0.0, -r2);
        for k in 0..3 {
            let x = c[k] + tm * d[k];
            let m = if x < lo[k] {
                lo[k] - c[k]
            } else if x > hi[k] {
                hi[k] - c[k]
            } else {
                continue;
            };
            // (c + t d - plane)² = d² t² - 2 m d t + m², with m = plane - c.
            a += d[k] * d[k];
            b -= 2.0 * m * d[k];
            cc += m * m;
        }
        let f0 = (a * t0 + b) * t0 + cc;
        if f0 <= 0.0 {
            return Some(t0);
        }
        // No active axis (a = 0, and then b = 0): the distance is constant on the piece.
        let disc = b * b - 4.0 * a * cc;
        if a == 0.0 || disc < 0.0 {
            continue;
        }
        // The smaller root, in the form without cancellation. f(t0) > 0 and f convex: a
        // crossing on this piece is that root (q = 0 only for a double root at 0).
        let q = -0.5 * (b + disc.sqrt().copysign(b));
        let root = if q == 0.0 { 0.0 } else { (q / a).min(cc / q) };
        // The slack keeps a tangent contact at a breakpoint that rounding moved across it.
        if root >= t0 - 1e-12 && root <= t1 + 1e-12 {
            return Some(root.clamp(t0, t1));
        }
    }
    None
}

/// First contact of the sphere of local radius `r` moving from `a` to `b` (local units).
pub fn sweep(
    words: &[u32],
    root: u32,
    a: [f32; 3],
    b: [f32; 3],
    r: f32,
) -> Result<Option<Found>, RaycastError> {
    let c = DVec3::from(a.map(f64::from));
    let d = DVec3::from(b.map(f64::from)) - c;
    let r = r as f64;
    let inv = d.recip();
    // A hair wider than r, so that rounding cannot reject a tangent contact.
    let grown = r * (1.0 + 1e-9) + 1e-12;
    let contact = |level: u32, coords: [u32; 3]| {
        let (lo, hi) = walk::cell_bounds(level, coords);
        let (lo, hi) = (DVec3::from(lo.map(f64::from)), DVec3::from(hi.map(f64::from)));
        // The cube grown by r contains the rounded cube: a path that misses it (slab
        // test) cannot touch, and most children are rejected here, cheaply.
        let (mut t0, mut t1) = (0.0f64, 1.0f64);
        for k in 0..3 {
            if d[k] == 0.0 {
                if c[k] < lo[k] - grown || c[k] > hi[k] + grown {
                    return None;
                }
                continue;
            }
            let (u, v) = ((lo[k] - grown - c[k]) * inv[k], (hi[k] + grown - c[k]) * inv[k]);
            t0 = t0.max(u.min(v));
            t1 = t1.min(u.max(v));
        }
        if t0 > t1 {
            return None;
        }
        first_contact(c, d, lo, hi, r)
    };
    let Some(t_root) = contact(0, [0; 3]) else {
        return Ok(None);
    };
    let mut best_t = f64::INFINITY;
    let mut best: Option<VoxelRef> = None;
    let mut stack = [Node::default(); STACK];
    stack[0] = Node { key: t_root, ..walk::root(root) };
    let mut len = 1;
    while len > 0 {
        len -= 1;
        let node = stack[len];
        if node.key >= best_t {
            continue;
        }
        let ch = Children::read(words, &node)?;
        let level = node.level + 1;
        let mut order = [(0f64, 0u32); 8];
        let mut n = 0;
        let mut valid = ch.valid;
        while valid != 0 {
            let ci = valid.trailing_zeros();
            valid &= valid - 1;
            let coords = walk::child_coords(node.coords, ci);
            let Some(t) = contact(level, coords) else { continue };
            if t >= best_t {
                continue;
            }
            if ch.is_leaf(ci) {
                best_t = t;
                best = Some(VoxelRef { level, coords, node: node.desc, child: ci, leaf: true });
                continue;
            }
            // Latest first, so that the earliest is popped first.
            let mut i = n;
            while i > 0 && order[i - 1].0 < t {
                order[i] = order[i - 1];
                i -= 1;
            }
            order[i] = (t, ci);
            n += 1;
        }
        for &(t, ci) in &order[..n] {
            if t < best_t {
                stack[len] =
                    Node { desc: ch.desc(ci), level, coords: walk::child_coords(node.coords, ci), key: t };
                len += 1;
            }
        }
    }
    Ok(best.map(|voxel| finish(c, d, best_t, voxel)))
}

/// The hit at `t` on the path `c + t·d` (local units) with the leaf `voxel`: its normal
/// from the voxel's closest point towards the centre (`-d` with the centre inside).
pub fn finish(c: DVec3, d: DVec3, t: f64, voxel: VoxelRef) -> Found {
    let (lo, hi) = walk::cell_bounds(voxel.level, voxel.coords);
    let (lo, hi) = (DVec3::from(lo.map(f64::from)), DVec3::from(hi.map(f64::from)));
    let centre = c + t * d;
    let mut n = centre - centre.clamp(lo, hi);
    let mut len = n.length();
    if len == 0.0 {
        n = -d;
        len = n.length();
    }
    let normal = if len > 0.0 { (n / len).as_vec3().to_array() } else { [0.0; 3] };
    Found { t, voxel, normal }
}
