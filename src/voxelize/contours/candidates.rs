//! Candidate planes of a voxel's contour and the measures that choose and check one:
//! de-duplicated candidates, a decoded slab's half-spaces, extents over clipped
//! triangles, and the point-to-triangle distance of the refinement test.

use super::*;

#[derive(Clone, Copy, Debug)]
pub(super) struct Cand {
    pub(super) n: [f64; 3],
    pub(super) weight: f64,
}

/// Add a candidate plane unless a similar one (|cos| ≥ 0.98) exists; a heavier one replaces it.
pub(super) fn add_candidate(cands: &mut Vec<Cand>, n: [f64; 3], weight: f64) {
    let len = norm(n);
    if !(len > 1e-300 && len.is_finite()) {
        return;
    }
    let n = n.map(|x| x / len);
    if n.iter().any(|x| !x.is_finite()) || norm(n) < 0.5 {
        return;
    }
    for c in cands.iter_mut() {
        if dot(n, c.n).abs() >= 0.98 {
            if weight > c.weight {
                *c = Cand { n, weight };
            }
            return;
        }
    }
    cands.push(Cand { n, weight });
}

/// The two half-spaces of a contour's decoded slab `|n·x − pos| ≤ thick/2`.
pub(super) fn slab_planes(w: u32) -> impl Iterator<Item = Plane> {
    let d = decode_contour(w);
    let n = d.normal.map(f64::from);
    let (pos, half) = (d.pos as f64, d.thick as f64 * 0.5);
    [Plane::new(n, pos + half), Plane::new(n.map(|x| -x), -(pos - half))].into_iter().flatten()
}

/// Min and max of `n·p` over the points.
pub(super) fn extent(pts: &[[f64; 3]], n: [f64; 3]) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for &p in pts {
        let d = dot(n, p);
        lo = lo.min(d);
        hi = hi.max(d);
    }
    (lo, hi)
}

pub(super) fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

/// Does some point lie farther than `dev` from every triangle?
pub(super) fn needs_refine(verts: &[[f64; 3]], tris: &[[[f64; 3]; 3]], dev: f64) -> bool {
    let dev2 = dev * dev;
    verts.iter().any(|&p| {
        !tris.iter().any(|t| {
            // Cheap rejection: the point is farther than dev from the triangle's box.
            for a in 0..3 {
                let lo = t[0][a].min(t[1][a]).min(t[2][a]);
                let hi = t[0][a].max(t[1][a]).max(t[2][a]);
                if p[a] < lo - dev || p[a] > hi + dev {
                    return false;
                }
            }
            point_triangle_dist2(p, t) <= dev2
        })
    })
}

/// Squared distance from `p` to the closed triangle `t` (Ericson, closest point on a
/// triangle); a degenerate triangle falls back to its edges.
pub(super) fn point_triangle_dist2(p: [f64; 3], t: &[[f64; 3]; 3]) -> f64 {
    let [a, b, c] = *t;
    let ab = sub(b, a);
    let ac = sub(c, a);
    let n = cross(ab, ac);
    let closest = |q: [f64; 3]| {
        let d = sub(p, q);
        dot(d, d)
    };
    if dot(n, n) <= 1e-30 * dot(ab, ab).max(dot(ac, ac)).max(1e-300) {
        return segment_dist2(p, a, b).min(segment_dist2(p, b, c)).min(segment_dist2(p, c, a));
    }
    let ap = sub(p, a);
    let d1 = dot(ab, ap);
    let d2 = dot(ac, ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return closest(a);
    }
    let bp = sub(p, b);
    let d3 = dot(ab, bp);
    let d4 = dot(ac, bp);
    if d3 >= 0.0 && d4 <= d3 {
        return closest(b);
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return closest(add_scaled(a, ab, v));
    }
    let cp = sub(p, c);
    let d5 = dot(ab, cp);
    let d6 = dot(ac, cp);
    if d6 >= 0.0 && d5 <= d6 {
        return closest(c);
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return closest(add_scaled(a, ac, w));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return closest(add_scaled(b, sub(c, b), w));
    }
    let den = 1.0 / (va + vb + vc);
    let v = vb * den;
    let w = vc * den;
    closest(add_scaled(add_scaled(a, ab, v), ac, w))
}

pub(super) fn segment_dist2(p: [f64; 3], a: [f64; 3], b: [f64; 3]) -> f64 {
    let ab = sub(b, a);
    let l2 = dot(ab, ab);
    let t = if l2 > 0.0 { (dot(sub(p, a), ab) / l2).clamp(0.0, 1.0) } else { 0.0 };
    let d = sub(p, add_scaled(a, ab, t));
    dot(d, d)
}

pub(super) fn add_scaled(a: [f64; 3], d: [f64; 3], t: f64) -> [f64; 3] {
    [a[0] + d[0] * t, a[1] + d[1] * t, a[2] + d[2] * t]
}

/// Does the segment `pq` touch the closed cube [−½,½]³?
pub(super) fn segment_touches_cube(p: [f64; 3], q: [f64; 3]) -> bool {
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for a in 0..3 {
        let d = q[a] - p[a];
        if d == 0.0 {
            if p[a] < -0.5 || p[a] > 0.5 {
                return false;
            }
        } else {
            let (mut ta, mut tb) = ((-0.5 - p[a]) / d, (0.5 - p[a]) / d);
            if ta > tb {
                std::mem::swap(&mut ta, &mut tb);
            }
            t0 = t0.max(ta);
            t1 = t1.min(tb);
            if t0 > t1 {
                return false;
            }
        }
    }
    true
}

/// Append the corners of triangle `t` clipped to the closed cube [−½,½]³ (Sutherland–Hodgman,
/// points on the boundary kept) to `out`.
pub(super) fn clip_to_cube(
    t: &[[f64; 3]; 3],
    out: &mut Vec<[f64; 3]>,
    a: &mut Vec<[f64; 3]>,
    b: &mut Vec<[f64; 3]>,
) {
    if t.iter().all(|p| p.iter().all(|c| c.abs() <= 0.5)) {
        out.extend_from_slice(t);
        return;
    }
    a.clear();
    a.extend_from_slice(t);
    for axis in 0..3 {
        for sign in [-1.0f64, 1.0] {
            // Keep sign·x_axis ≤ ½.
            if a.iter().all(|p| sign * p[axis] <= 0.5) {
                continue;
            }
            b.clear();
            let len = a.len();
            for i in 0..len {
                let p = a[i];
                let q = a[(i + 1) % len];
                let dp = sign * p[axis] - 0.5;
                let dq = sign * q[axis] - 0.5;
                if dp <= 0.0 {
                    b.push(p);
                }
                if (dp < 0.0 && dq > 0.0) || (dp > 0.0 && dq < 0.0) {
                    let t = dp / (dp - dq);
                    let mut x = add_scaled(p, sub(q, p), t);
                    x[axis] = sign * 0.5;
                    b.push(x);
                }
            }
            std::mem::swap(a, b);
            if a.is_empty() {
                return;
            }
        }
    }
    out.extend_from_slice(a);
}
