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
//! Every comparison allows a relative [`SLACK`] so that rounding never turns a touching
//! contact into a gap: without it, a face lying exactly on a grid plane (a box top at
//! y = 0.375 of a 20 m cube, say) could round to "separated" from the cells on both
//! sides and vanish.

use glam::DVec3;

/// Relative tolerance of every separating-axis comparison (many ulps of f64, far below
/// any gap that matters).
pub const SLACK: f64 = 1e-12;

/// Does the triangle `v` overlap the closed axis-aligned cube with centre `c` and
/// half-size `h`?
#[inline]
pub fn tri_box_overlap(v: &[DVec3; 3], c: DVec3, h: f64) -> bool {
    let p = v.map(|q| q - c);
    // Magnitude of the coordinates before centring: the rounding of every product scales with it.
    let mag = max_abs(v) + c.abs().max_element() + h;
    // Box normals: the triangle's bounding box against the box.
    for a in 0..3 {
        let lo = p[0][a].min(p[1][a]).min(p[2][a]);
        let hi = p[0][a].max(p[1][a]).max(p[2][a]);
        let r = h + SLACK * mag;
        if lo > r || hi < -r {
            return false;
        }
    }
    let e = [p[1] - p[0], p[2] - p[1], p[0] - p[2]];
    // Edge × box axis: axis = unit_a × e.
    for ei in &e {
        for a in 0..3 {
            let axis = cross_unit(a, *ei);
            if separates(&p, axis, h, mag) {
                return false;
            }
        }
    }
    // Triangle normal.
    let n = e[0].cross(e[1]);
    let d = n.dot(p[0]);
    let len = l1(n);
    d.abs() <= h * len + SLACK * mag * len
}

#[inline]
fn separates(p: &[DVec3; 3], axis: DVec3, h: f64, mag: f64) -> bool {
    let [d0, d1, d2] = p.map(|q| axis.dot(q));
    let len = l1(axis);
    let r = h * len + SLACK * mag * len;
    d0.min(d1).min(d2) > r || d0.max(d1).max(d2) < -r
}

/// `unit(a) × e` without multiplications by zero.
#[inline]
fn cross_unit(a: usize, e: DVec3) -> DVec3 {
    match a {
        0 => DVec3::new(0.0, -e.z, e.y),
        1 => DVec3::new(e.z, 0.0, -e.x),
        _ => DVec3::new(-e.y, e.x, 0.0),
    }
}

/// |x| + |y| + |z|: the projection radius of a unit box on `axis`, up to its half-size.
#[inline]
fn l1(axis: DVec3) -> f64 {
    axis.abs().element_sum()
}

/// The largest coordinate magnitude of a triangle.
#[inline]
pub(crate) fn max_abs(v: &[DVec3; 3]) -> f64 {
    v[0].abs().max(v[1].abs()).max(v[2].abs()).max_element()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tri(v: [[f64; 3]; 3]) -> [DVec3; 3] {
        v.map(DVec3::from)
    }

    fn overlap(v: [[f64; 3]; 3], c: [f64; 3], h: f64) -> bool {
        tri_box_overlap(&tri(v), DVec3::from(c), h)
    }

    #[test]
    fn touching_counts_and_gaps_do_not() {
        // A triangle in the plane x = 1 touches the unit box [0,1]^3 (centre 0.5).
        let t = [[1.0, 0.2, 0.2], [1.0, 0.8, 0.2], [1.0, 0.2, 0.8]];
        assert!(overlap(t, [0.5; 3], 0.5));
        assert!(overlap(t, [1.5, 0.5, 0.5], 0.5));
        assert!(!overlap(t, [2.5, 0.5, 0.5], 0.5));
        // Tilted triangle passing near but not through a corner.
        let t = [[1.1, 0.0, 0.0], [0.0, 1.1, 0.0], [0.0, 0.0, 1.1]];
        assert!(!overlap(t, [-0.5, -0.5, -0.5], 0.5));
        assert!(overlap(t, [0.5, 0.5, 0.5], 0.5));
        assert!(!overlap(t, [1.5, 1.5, 1.5], 0.5));
        // A point exactly on a corner.
        let p = [[1.0, 1.0, 1.0]; 3];
        assert!(overlap(p, [0.5; 3], 0.5));
        assert!(overlap(p, [1.5; 3], 0.5));
        assert!(!overlap(p, [2.5, 1.5, 1.5], 0.5));
    }

    #[test]
    fn a_face_on_a_grid_plane_touches_both_sides_despite_rounding() {
        // World y = 2.5 in a cube from -5 of size 20 at 256 cells: exactly the grid plane
        // y = 96, with x and z off the dyadic grid, as a mesh loader gives them. Rounding
        // of the products once left it separated from the cells on both sides.
        let s = 256.0 / 20.0;
        let g = |x: f64, z: f64| [(x + 10.0) * s, (2.5f64 + 5.0) * s, (z + 10.0) * s];
        let t = [g(-4.6, 3.8000002), g(-4.6, 5.0), g(-3.3999996, 5.0)];
        let prep = Prepared::new(&tri(t));
        for cy in [95.5, 96.5] {
            let c = [(-4.2 + 10.0) * s, cy, (4.7 + 10.0) * s]
                .map(|v: f64| v.floor() + if v == cy { 0.0 } else { 0.5 });
            let c = [c[0], cy, c[2]];
            assert!(overlap(t, c, 0.5), "cell at y {cy}");
            assert!(
                prep.column_ok(1, DVec3::from(c)) && prep.cell_ok(1, DVec3::from(c)),
                "prepared, cell at y {cy}"
            );
        }
        // A real gap stays a gap.
        assert!(!overlap(t, [(-4.2 + 10.0) * s, 97.5, (4.7 + 10.0) * s], 0.5));
    }
}

/// One triangle prepared for many unit-cell tests: the 13 axes with the triangle's
/// projection interval on each and the box's projection radius, so a test is one dot
/// product and two comparisons per axis. Same rule and axes as [`tri_box_overlap`].
#[derive(Clone, Debug)]
pub struct Prepared {
    /// Axes: 0..3 box normals, 3 the triangle normal, 4.. the 9 edge × box-axis products.
    axes: [DVec3; 13],
    lo: [f64; 13],
    hi: [f64; 13],
    /// The cell's projection radius plus the rounding slack.
    r: [f64; 13],
}

impl Prepared {
    /// For cells of edge 1 (half-size 0.5).
    pub fn new(v: &[DVec3; 3]) -> Self {
        let e = [v[1] - v[0], v[2] - v[1], v[0] - v[2]];
        let mut axes = [DVec3::ZERO; 13];
        axes[0] = DVec3::X;
        axes[1] = DVec3::Y;
        axes[2] = DVec3::Z;
        axes[3] = e[0].cross(e[1]);
        for (i, ei) in e.iter().enumerate() {
            for a in 0..3 {
                axes[4 + 3 * i + a] = cross_unit(a, *ei);
            }
        }
        let mut lo = [0.0; 13];
        let mut hi = [0.0; 13];
        let mut r = [0.0; 13];
        // The slack of `tri_box_overlap` for the cells near the triangle (their centres lie
        // within about the triangle's coordinates).
        let mag = 2.0 * max_abs(v) + 1.5;
        for k in 0..13 {
            let ax = axes[k];
            let d = v.map(|q| ax.dot(q));
            lo[k] = d[0].min(d[1]).min(d[2]);
            hi[k] = d[0].max(d[1]).max(d[2]);
            let len = l1(ax);
            r[k] = 0.5 * len + SLACK * mag * len;
        }
        Self { axes, lo, hi, r }
    }

    #[inline]
    fn axis_ok(&self, k: usize, c: DVec3) -> bool {
        let p = self.axes[k].dot(c);
        self.lo[k] - p <= self.r[k] && p - self.hi[k] <= self.r[k]
    }

    /// Is any cell of the column along axis `w` through cell centre `c` (the `w`
    /// coordinate of `c` ignored) possibly overlapped? Tests the axes that do not depend
    /// on `w`: the two other box normals and the three edge × `w` products.
    #[inline]
    pub fn column_ok(&self, w: usize, c: DVec3) -> bool {
        let mut c = c;
        c[w] = 0.0;
        (0..3).filter(|&a| a != w).all(|a| self.axis_ok(a, c))
            && (0..3).all(|i| self.axis_ok(4 + 3 * i + w, c))
    }

    /// The closed unit cell with centre `c`: the remaining axes (a column must have
    /// passed [`Prepared::column_ok`] for the same `w`).
    #[inline]
    pub fn cell_ok(&self, w: usize, c: DVec3) -> bool {
        self.axis_ok(w, c)
            && self.axis_ok(3, c)
            && (0..3).all(|i| (0..3).filter(|&a| a != w).all(|a| self.axis_ok(4 + 3 * i + a, c)))
    }
}
