//! Candidate planes of a voxel's contour and the measures that choose and check one:
//! de-duplicated candidates, a decoded slab's half-spaces, extents over clipped
//! triangles, and the point-to-triangle distance of the refinement test.

use super::*;

#[derive(Clone, Copy, Debug)]
pub(super) struct Cand {
    pub(super) n: DVec3,
    pub(super) weight: f64,
}

/// Add a candidate plane unless a similar one (|cos| ≥ 0.98) exists; a heavier one replaces it.
pub(super) fn add_candidate(cands: &mut Vec<Cand>, n: DVec3, weight: f64) {
    let len = n.length();
    if !(len > 1e-300 && len.is_finite()) {
        return;
    }
    let n = n.map(|x| x / len);
    if !n.is_finite() || n.length() < 0.5 {
        return;
    }
    for c in cands.iter_mut() {
        if n.dot(c.n).abs() >= 0.98 {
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
    let n = Vec3::from(d.normal).as_dvec3();
    let (pos, half) = (d.pos as f64, d.thick as f64 * 0.5);
    [Plane::new(n, pos + half), Plane::new(-n, -(pos - half))].into_iter().flatten()
}

/// Min and max of `n·p` over the points.
pub(super) fn extent(pts: &[DVec3], n: DVec3) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for &p in pts {
        let d = n.dot(p);
        lo = lo.min(d);
        hi = hi.max(d);
    }
    (lo, hi)
}

/// Does some point lie farther than `dev` from every triangle?
pub(super) fn needs_refine(verts: &[DVec3], tris: &[[DVec3; 3]], dev: f64) -> bool {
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
pub(super) fn point_triangle_dist2(p: DVec3, t: &[DVec3; 3]) -> f64 {
    let [a, b, c] = *t;
    let ab = b - a;
    let ac = c - a;
    let n = ab.cross(ac);
    let closest = |q: DVec3| {
        let d = p - q;
        d.dot(d)
    };
    if n.dot(n) <= 1e-30 * ab.dot(ab).max(ac.dot(ac)).max(1e-300) {
        return segment_dist2(p, a, b).min(segment_dist2(p, b, c)).min(segment_dist2(p, c, a));
    }
    let ap = p - a;
    let d1 = ab.dot(ap);
    let d2 = ac.dot(ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return closest(a);
    }
    let bp = p - b;
    let d3 = ab.dot(bp);
    let d4 = ac.dot(bp);
    if d3 >= 0.0 && d4 <= d3 {
        return closest(b);
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return closest(a + ab * v);
    }
    let cp = p - c;
    let d5 = ab.dot(cp);
    let d6 = ac.dot(cp);
    if d6 >= 0.0 && d5 <= d6 {
        return closest(c);
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return closest(a + ac * w);
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return closest(b + (c - b) * w);
    }
    let den = 1.0 / (va + vb + vc);
    let v = vb * den;
    let w = vc * den;
    closest((a + ab * v) + ac * w)
}

pub(super) fn segment_dist2(p: DVec3, a: DVec3, b: DVec3) -> f64 {
    let ab = b - a;
    let l2 = ab.dot(ab);
    let t = if l2 > 0.0 { ((p - a).dot(ab) / l2).clamp(0.0, 1.0) } else { 0.0 };
    let d = p - (a + ab * t);
    d.dot(d)
}

/// Does the segment `pq` touch the closed cube [−½,½]³?
pub(super) fn segment_touches_cube(p: DVec3, q: DVec3) -> bool {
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
pub(super) fn clip_to_cube(t: &[DVec3; 3], out: &mut Vec<DVec3>, a: &mut Vec<DVec3>, b: &mut Vec<DVec3>) {
    if t.iter().all(|p| p.abs().max_element() <= 0.5) {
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
                    let mut x = p + (q - p) * t;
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
