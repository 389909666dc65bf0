//! Exact-as-f64 triangle/box overlap by the separating axis theorem (Akenine-Möller).
//!
//! The box is **closed**: a triangle that only touches a face, an edge or a corner of the
//! box overlaps it. The 13 candidate axes are the 3 box normals, the triangle normal and
//! the 9 cross products of the triangle edges with the box axes. For a degenerate
//! triangle (a segment or a point) some of these axes are zero; a zero axis never
//! separates (both projections are the single value 0), and the remaining axes are
//! exactly the separating axes of a segment (box normals and edge × box axes) or of a
//! point (box normals), so the same test is exact for degenerate input too.
//!
//! All arithmetic is in f64 on coordinates relative to the box centre. It is exact
//! whenever the products involved are representable (e.g. coordinates on a dyadic grid
//! of modest range, as in the tests); otherwise it is correct to within f64 rounding.

/// Does the triangle `v` overlap the closed axis-aligned cube with centre `c` and
/// half-size `h`?
#[inline]
pub fn tri_box_overlap(v: &[[f64; 3]; 3], c: [f64; 3], h: f64) -> bool {
    let p: [[f64; 3]; 3] = std::array::from_fn(|i| std::array::from_fn(|a| v[i][a] - c[a]));
    // Box normals: the triangle's bounding box against the box.
    for a in 0..3 {
        let lo = p[0][a].min(p[1][a]).min(p[2][a]);
        let hi = p[0][a].max(p[1][a]).max(p[2][a]);
        if lo > h || hi < -h {
            return false;
        }
    }
    let e = [sub(p[1], p[0]), sub(p[2], p[1]), sub(p[0], p[2])];
    // Edge × box axis: axis = unit_a × e.
    for ei in &e {
        for a in 0..3 {
            let axis = cross_unit(a, *ei);
            if separates(&p, axis, h) {
                return false;
            }
        }
    }
    // Triangle normal.
    let n = cross(e[0], e[1]);
    let d = dot(n, p[0]);
    let r = h * (n[0].abs() + n[1].abs() + n[2].abs());
    d.abs() <= r
}

#[inline]
fn separates(p: &[[f64; 3]; 3], axis: [f64; 3], h: f64) -> bool {
    let d0 = dot(axis, p[0]);
    let d1 = dot(axis, p[1]);
    let d2 = dot(axis, p[2]);
    let r = h * (axis[0].abs() + axis[1].abs() + axis[2].abs());
    d0.min(d1).min(d2) > r || d0.max(d1).max(d2) < -r
}

/// `unit(a) × e` without multiplications by zero.
#[inline]
fn cross_unit(a: usize, e: [f64; 3]) -> [f64; 3] {
    match a {
        0 => [0.0, -e[2], e[1]],
        1 => [e[2], 0.0, -e[0]],
        _ => [-e[1], e[0], 0.0],
    }
}

#[inline]
pub(crate) fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

#[inline]
pub(crate) fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

#[inline]
pub(crate) fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn touching_counts_and_gaps_do_not() {
        // A triangle in the plane x = 1 touches the unit box [0,1]^3 (centre 0.5).
        let t = [[1.0, 0.2, 0.2], [1.0, 0.8, 0.2], [1.0, 0.2, 0.8]];
        assert!(tri_box_overlap(&t, [0.5; 3], 0.5));
        assert!(tri_box_overlap(&t, [1.5, 0.5, 0.5], 0.5));
        assert!(!tri_box_overlap(&t, [2.5, 0.5, 0.5], 0.5));
        // Tilted triangle passing near but not through a corner.
        let t = [[1.1, 0.0, 0.0], [0.0, 1.1, 0.0], [0.0, 0.0, 1.1]];
        assert!(!tri_box_overlap(&t, [-0.5, -0.5, -0.5], 0.5));
        assert!(tri_box_overlap(&t, [0.5, 0.5, 0.5], 0.5));
        assert!(!tri_box_overlap(&t, [1.5, 1.5, 1.5], 0.5));
        // A point exactly on a corner.
        let p = [[1.0, 1.0, 1.0]; 3];
        assert!(tri_box_overlap(&p, [0.5; 3], 0.5));
        assert!(tri_box_overlap(&p, [1.5; 3], 0.5));
        assert!(!tri_box_overlap(&p, [2.5, 1.5, 1.5], 0.5));
    }
}
