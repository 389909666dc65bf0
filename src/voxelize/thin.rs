//! Triangles thinner than a leaf: their smallest height (twice the area over the longest
//! edge) is below the leaf's side, so a build at that depth cannot resolve their shape
//! (a thin strip or a sliver becomes a line of voxels, and two faces of a thin wall fall
//! into one voxel). Reported by `esvo build` so that a user sees what a depth loses.

use super::mesh::Mesh;
use glam::Vec3;

/// How many triangles are thinner than a leaf, and where.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ThinReport {
    /// Triangles whose smallest height is below the leaf side.
    pub count: usize,
    /// Bounding box of those triangles, `None` when there are none.
    pub bounds: Option<([f32; 3], [f32; 3])>,
    /// The first few of their indices in the mesh.
    pub first: Vec<usize>,
}

/// Indices kept in [`ThinReport::first`].
const FIRST: usize = 5;

/// The smallest height of a triangle: 2·area / longest edge (0 for a degenerate one).
pub fn min_height(p: &[[f32; 3]; 3]) -> f64 {
    let v = p.map(|q| Vec3::from(q).as_dvec3());
    let (e1, e2) = (v[1] - v[0], v[2] - v[0]);
    let longest = e1.length().max(e2.length()).max((v[2] - v[1]).length());
    if longest > 0.0 {
        e1.cross(e2).length() / longest
    } else {
        0.0
    }
}

/// The triangles of `mesh` thinner than `leaf` (a leaf's side in world units).
pub fn thin_triangles(mesh: &Mesh, leaf: f64) -> ThinReport {
    let mut r = ThinReport::default();
    for (i, t) in mesh.tris.iter().enumerate() {
        if min_height(&t.p) >= leaf {
            continue;
        }
        r.count += 1;
        if r.first.len() < FIRST {
            r.first.push(i);
        }
        let (mut lo, mut hi) = r.bounds.unwrap_or(([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]));
        for p in &t.p {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        r.bounds = Some((lo, hi));
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::voxelize::Tri;

    #[test]
    fn slivers_are_found() {
        let fat = Tri::flat([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]);
        let sliver = Tri::flat([[0.0, 0.0, 5.0], [1.0, 0.0, 5.0], [0.5, 0.01, 5.0]]);
        assert!((min_height(&fat.p) - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-6);
        assert!((min_height(&sliver.p) - 0.01).abs() < 1e-6);
        let mesh = Mesh { tris: vec![fat, sliver, fat], materials: vec![Default::default()] };
        let r = thin_triangles(&mesh, 0.1);
        assert_eq!(r.count, 1);
        assert_eq!(r.first, vec![1]);
        assert_eq!(r.bounds, Some(([0.0, 0.0, 5.0], [1.0, 0.01, 5.0])));
        assert_eq!(thin_triangles(&mesh, 1.0).count, 3);
        assert_eq!(thin_triangles(&mesh, 0.001).count, 0);
    }
}
