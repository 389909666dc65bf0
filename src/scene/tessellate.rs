//! Triangle meshes of the built-in shapes, for the paths that need source triangles
//! (contour construction, `esvo build SCENE --contours`).
//!
//! A scene's mesh is a fixed model: it does not change with the build depth (the
//! procedural scenes make their thin features one voxel thick at every depth; the mesh
//! keeps them at the depth it was made for). Coordinates are grid-normalised (`[0,1]³` is
//! the scene's cube) until [`to_world`] maps them. Corners carry the shape's exact
//! normal; each triangle is painted flat with the shape's colour at its centroid, so
//! colour patterns aligned with the tessellation (the plateau's tiles) stay crisp.

use super::shape::{Cuboid, HeightBounds, HeightField, Paint, Pyramid, Sphere, V3};
use crate::format::Cube;
use crate::voxelize::texture::srgb_to_linear;
use crate::voxelize::{Material, Mesh, Tri};
use glam::Vec3;

/// Quads per axis of a height field's grid over the unit square.
pub const HEIGHT_GRID: u32 = 256;
/// Longitude segments of a sphere (latitude rings: half of it).
pub const SPHERE_SEGMENTS: u32 = 128;

fn linear(c: [u8; 4]) -> [f32; 4] {
    [srgb_to_linear(c[0]), srgb_to_linear(c[1]), srgb_to_linear(c[2]), c[3] as f32 / 255.0]
}

fn unit(v: V3) -> [f32; 3] {
    let l = v.length();
    if l > 0.0 {
        (v / l).as_vec3().to_array()
    } else {
        [0.0, 1.0, 0.0]
    }
}

/// Push the triangle `p` with corner normals `n`, painted at its centroid.
fn push(out: &mut Vec<Tri>, p: [V3; 3], n: [[f32; 3]; 3], paint: Paint, material: u8) {
    let pf = p.map(|v| v.as_vec3().to_array());
    if pf[0] == pf[1] || pf[1] == pf[2] || pf[0] == pf[2] {
        return; // a pole of a sphere: no area
    }
    let c = (p[0] + p[1] + p[2]) / 3.0;
    let nc = unit((Vec3::from(n[0]) + Vec3::from(n[1]) + Vec3::from(n[2])).as_dvec3());
    let colour = linear(paint(c, nc));
    out.push(Tri { p: pf, n, uv: [[0.0; 2]; 3], color: [colour; 3], material: material as u32 });
}

/// Push the quad `a b c d` (counter-clockwise seen from outside) as two triangles.
fn quad(out: &mut Vec<Tri>, q: [V3; 4], n: [[f32; 3]; 4], paint: Paint, material: u8) {
    push(out, [q[0], q[1], q[2]], [n[0], n[1], n[2]], paint, material);
    push(out, [q[0], q[2], q[3]], [n[0], n[2], n[3]], paint, material);
}

/// Shapes that can give their surface as triangles.
pub trait Tessellate {
    /// Append the surface's triangles in grid-normalised coordinates.
    fn tessellate(&self, out: &mut Vec<Tri>);
}

impl Tessellate for Sphere {
    fn tessellate(&self, out: &mut Vec<Tri>) {
        let (seg, rings) = (SPHERE_SEGMENTS, SPHERE_SEGMENTS / 2);
        let dir = |i: u32, j: u32| -> V3 {
            let phi = std::f64::consts::TAU * (i % seg) as f64 / seg as f64;
            let theta = std::f64::consts::PI * j as f64 / rings as f64;
            V3::new(theta.sin() * phi.cos(), theta.cos(), theta.sin() * phi.sin())
        };
        let at = |d: V3| -> V3 { self.centre + self.radius * d };
        for j in 0..rings {
            for i in 0..seg {
                let d = [dir(i, j + 1), dir(i, j), dir(i + 1, j), dir(i + 1, j + 1)];
                quad(out, d.map(at), d.map(unit), self.paint, self.material);
            }
        }
    }
}

impl Tessellate for Cuboid {
    fn tessellate(&self, out: &mut Vec<Tri>) {
        box_faces(out, self.lo, self.hi, self.paint, self.material, [true; 6]);
    }
}

/// The faces of the box `[lo, hi]` (−x, +x, −y, +y, −z, +z as `faces` selects), each as
/// two triangles with the face normal.
fn box_faces(out: &mut Vec<Tri>, lo: V3, hi: V3, paint: Paint, material: u8, faces: [bool; 6]) {
    for a in 0..3 {
        let (u, v) = ((a + 1) % 3, (a + 2) % 3);
        for (side, k) in [(0usize, lo[a]), (1, hi[a])] {
            if !faces[2 * a + side] {
                continue;
            }
            let corner = |s: f64, t: f64| {
                let mut p = V3::ZERO;
                p[a] = k;
                p[u] = s;
                p[v] = t;
                p
            };
            let mut n = [0.0f32; 3];
            n[a] = if side == 1 { 1.0 } else { -1.0 };
            let mut q =
                [corner(lo[u], lo[v]), corner(hi[u], lo[v]), corner(hi[u], hi[v]), corner(lo[u], hi[v])];
            if side == 0 {
                q.reverse();
            }
            quad(out, q, [n; 4], paint, material);
        }
    }
}

impl<H: HeightBounds> Tessellate for HeightField<H> {
    fn tessellate(&self, out: &mut Vec<Tri>) {
        let g = HEIGHT_GRID;
        let vertex = |i: u32, k: u32| -> (V3, [f32; 3]) {
            let (x, z) = (i as f64 / g as f64, k as f64 / g as f64);
            let (h, dx, dz) = self.height.eval(x, z);
            (V3::new(x, h, z), unit(V3::new(-dx, 1.0, -dz)))
        };
        for k in 0..g {
            for i in 0..g {
                let c = [vertex(i, k), vertex(i, k + 1), vertex(i + 1, k + 1), vertex(i + 1, k)];
                quad(out, c.map(|v| v.0), c.map(|v| v.1), self.paint, self.material);
            }
        }
    }
}

impl Tessellate for Pyramid {
    fn tessellate(&self, out: &mut Vec<Tri>) {
        // Terrace k (0 = the top) is the box |x − cx|, |z − cz| < (k+1)·w, from the base up
        // to base + h·(steps − k); a box's bottom lies on the ground and is left out.
        let t = &self.terraces;
        for k in 0..t.steps {
            let r = (k + 1) as f64 * t.step_w;
            let top = t.base + t.step_h * (t.steps - k) as f64;
            let lo = V3::new(t.cx - r, t.base, t.cz - r);
            let hi = V3::new(t.cx + r, top, t.cz + r);
            box_faces(out, lo, hi, self.paint, self.material, [true, true, false, true, true, true]);
        }
    }
}

/// Map grid-normalised triangles into the world cube and wrap them as a mesh with one
/// plain white material per material index (the colour is in the vertex colours).
pub fn to_world(tris: Vec<Tri>, cube: Cube) -> Mesh {
    let materials = tris.iter().map(|t| t.material as usize + 1).max().unwrap_or(1);
    let tris = tris
        .into_iter()
        .map(|t| Tri { p: t.p.map(|p| std::array::from_fn(|a| cube.origin[a] + p[a] * cube.size)), ..t })
        .collect();
    Mesh { tris, materials: vec![Material::default(); materials] }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::shape::Shape;

    /// The (unnormalised) geometric normal of a triangle, in f64.
    fn normal(p: &[[f32; 3]; 3]) -> V3 {
        let v = p.map(|q| Vec3::from(q).as_dvec3());
        (v[1] - v[0]).cross(v[2] - v[0])
    }

    fn red(_: V3, _: [f32; 3]) -> [u8; 4] {
        [255, 0, 0, 255]
    }

    #[test]
    fn sphere_mesh_lies_on_the_sphere_and_is_closed() {
        let s = Sphere { centre: V3::splat(0.5), radius: 0.3, paint: red, material: 2 };
        let mut tris = Vec::new();
        s.tessellate(&mut tris);
        assert!(tris.len() > 10_000);
        let mut edges = std::collections::HashMap::new();
        for t in &tris {
            for (k, p) in t.p.iter().enumerate() {
                let r = (0..3).map(|a| (p[a] as f64 - 0.5).powi(2)).sum::<f64>().sqrt();
                assert!((r - 0.3).abs() < 1e-6, "vertex off the sphere: {r}");
                // Corner normals point outwards along the radius.
                let d: f64 = (0..3).map(|a| (p[a] as f64 - 0.5) / r * t.n[k][a] as f64).sum();
                assert!(d > 0.9999);
            }
            for k in 0..3 {
                let (a, b) = (t.p[k].map(f32::to_bits), t.p[(k + 1) % 3].map(f32::to_bits));
                *edges.entry(if a < b { (a, b) } else { (b, a) }).or_insert(0) += 1;
            }
            // The winding faces outwards.
            let n = normal(&t.p);
            let out = n.dot(Vec3::from(t.p[0]).as_dvec3() - 0.5);
            assert!(out > 0.0, "inward triangle");
            assert_eq!(t.material, 2);
        }
        assert!(edges.values().all(|&n| n == 2), "the sphere mesh has open edges");
    }

    #[test]
    fn cuboid_mesh_is_its_six_faces() {
        let c = Cuboid { lo: V3::new(0.1, 0.2, 0.3), hi: V3::new(0.4, 0.6, 0.9), paint: red, material: 1 };
        let mut tris = Vec::new();
        c.tessellate(&mut tris);
        assert_eq!(tris.len(), 12);
        let area: f64 = tris
            .iter()
            .map(|t| {
                let n = normal(&t.p);
                // Geometric normal agrees with the stored one (outward winding).
                assert!(n.dot(Vec3::from(t.n[0]).as_dvec3()) > 0.0);
                0.5 * n.length()
            })
            .sum();
        let want = 2.0 * (0.3 * 0.4 + 0.4 * 0.6 + 0.3 * 0.6);
        assert!((area - want).abs() < 1e-6, "{area} vs {want}");
        // Every vertex is on the box's boundary, where the shape says inside meets outside.
        for t in &tris {
            for p in &t.p {
                let p = Vec3::from(*p).as_dvec3();
                let e = 1e-4;
                let (_, out) = c.classify(p - e, p + e);
                assert!(out);
            }
        }
    }
}
