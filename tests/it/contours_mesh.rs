//! Contours built from triangles (spec §6.7), seen through the CPU reference ray cast: on
//! a plane and a sphere, hit points lie on the true surface within the stated tolerance,
//! and much closer than the hits of a build without contours at the same depth.
//!
//! **Tolerance.** A contoured leaf above full depth stopped refining because every
//! vertex of its polyhedron (cube ∩ its and its ancestors' slabs) lies within the
//! deviation `√3·2^−L` (L = `--contour-error`, default 15) of the surface; a hit point lies
//! on that polyhedron's boundary, so for a plane it is within the deviation too. A leaf at
//! full depth is always kept; its slab is as thin as the encoding allows around the
//! surface, so there the bound is a small fraction of the voxel: `0.1·2^−N` of the cube
//! (measured: at most 0.05 of a voxel on the plane at depth 10, 0.07 on the sphere at
//! depth 8). The test bound is the larger of the two.

use esvo::format::raycast::{CastOptions, Ray};
use esvo::format::{self, AttributeMode, BuildOptions, Cube, Octree};
use esvo::voxelize::contours::{deviation, ContourOptions};
use esvo::voxelize::{self, Mesh, MeshVoxels, Tri, VoxelizeOptions};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use std::path::Path;

fn contoured(mesh: &Mesh, cube: Cube, depth: u32) -> Octree {
    let opts = ContourOptions { depth, ..Default::default() };
    let o = voxelize::build_contours(mesh, Path::new("test"), cube, &opts, AttributeMode::Palette, None)
        .expect("contour build");
    o.validate().expect("a valid octree");
    assert!(o.has_contours);
    o
}

fn plain(mesh: &Mesh, cube: Cube, depth: u32) -> Octree {
    let source = MeshVoxels::new(mesh, cube, &VoxelizeOptions { depth, ..Default::default() });
    format::build(&source, &BuildOptions { cube, ..Default::default() }).expect("plain build")
}

/// World hit point of a world ray on `o`, or `None` on a miss.
fn hit_point(o: &Octree, origin: [f32; 3], dir: [f32; 3]) -> Option<[f64; 3]> {
    let ray = Ray::new(o.cube.to_octree(origin), o.cube.dir_to_octree(dir));
    let r = o.cast(&ray, &CastOptions { contours: o.has_contours, ..CastOptions::default() }).expect("cast");
    r.hit.then(|| std::array::from_fn(|a| origin[a] as f64 + r.t as f64 * dir[a] as f64))
}

struct Stats {
    n: usize,
    mean: f64,
    max: f64,
}

fn stats(errors: &[f64]) -> Stats {
    let n = errors.len();
    Stats {
        n,
        mean: errors.iter().sum::<f64>() / n.max(1) as f64,
        max: errors.iter().copied().fold(0.0, f64::max),
    }
}

#[test]
fn plane_hits_lie_on_the_plane() {
    // A tilted plane through the unit cube, as two triangles reaching past its edges.
    let n = {
        let v = [0.3f64, 1.0, 0.2];
        let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        v.map(|x| x / l)
    };
    let c = [0.5f64, 0.5, 0.5];
    let on_plane = |x: f64, z: f64| [x, c[1] - (n[0] * (x - c[0]) + n[2] * (z - c[2])) / n[1], z];
    let corner = |x, z| on_plane(x, z).map(|v| v as f32);
    let (a, b, cc, d) = (corner(-0.5, -0.5), corner(1.5, -0.5), corner(1.5, 1.5), corner(-0.5, 1.5));
    let mesh = Mesh { tris: vec![Tri::flat([a, d, cc]), Tri::flat([a, cc, b])], ..Default::default() };
    let cube = Cube { origin: [0.0; 3], size: 1.0 };
    let depth = 10;
    let with = contoured(&mesh, cube, depth);
    let without = plain(&mesh, cube, depth);
    // At the default tolerance a plane's leaves stop at level 9–10 (the thinnest slab the
    // word can encode is ~1/40 of a voxel, which the deviation allows from level 9 on).
    let early = 4 * with.stats.leaves < 3 * without.stats.leaves;
    assert!(
        early,
        "the plane should stop refining early: {} vs {} leaves",
        with.stats.leaves, without.stats.leaves
    );

    let dist = |p: [f64; 3]| ((0..3).map(|k| n[k] * (p[k] - c[k])).sum::<f64>()).abs();
    let mut rng = Pcg64::seed_from_u64(7);
    let (mut ew, mut eo) = (Vec::new(), Vec::new());
    for _ in 0..4000 {
        // From above the plane toward a point of its middle, within 60° of the normal.
        let t = on_plane(rng.gen_range(0.2..0.8), rng.gen_range(0.2..0.8));
        let dir = loop {
            let v: [f64; 3] = std::array::from_fn(|_| rng.gen_range(-1.0..1.0));
            let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            if l > 0.1 && l <= 1.0 && (0..3).map(|k| -v[k] / l * n[k]).sum::<f64>() > 0.5 {
                break v.map(|x| x / l);
            }
        };
        let origin: [f32; 3] = std::array::from_fn(|k| (t[k] - 0.3 * dir[k]) as f32);
        let d: [f32; 3] = dir.map(|x| (x * 0.6) as f32);
        ew.push(dist(hit_point(&with, origin, d).expect("a hit with contours")));
        eo.push(dist(hit_point(&without, origin, d).expect("a hit without contours")));
    }
    let (sw, so) = (stats(&ew), stats(&eo));
    let voxel = 1.0 / (1u64 << depth) as f64;
    let tol = deviation(15.0).max(0.1 * voxel);
    println!(
        "plane, depth {depth}: contours mean {:.2e} max {:.2e} (tolerance {tol:.2e}); without mean {:.2e} max {:.2e}; {} rays",
        sw.mean, sw.max, so.mean, so.max, sw.n
    );
    assert!(sw.max <= tol + 1e-6, "a contour hit is {:.3e} off the plane (tolerance {tol:.3e})", sw.max);
    assert!(so.mean > 10.0 * sw.mean, "contours are not much closer: {:.3e} vs {:.3e}", sw.mean, so.mean);
}

#[test]
fn sphere_hits_lie_on_the_sphere() {
    // The built-in sphere scene as a mesh: radius 0.4 of a [-1,1]³ cube, i.e. 0.8 around
    // the origin, 128 segments (its facets stray at most 0.8·(1 − cos(π/128)) ≈ 2.4e-4
    // from the true sphere, which the bound below includes).
    let scene = esvo::scene::by_name("sphere", 8).expect("scene");
    let mesh = scene.mesh().expect("the sphere scene has a mesh");
    let cube = scene.cube();
    let depth = 8;
    let with = contoured(&mesh, cube, depth);
    let without = plain(&mesh, cube, depth);
    let radius = 0.8f64;
    let dist = |p: [f64; 3]| ((p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() - radius).abs();
    let mut rng = Pcg64::seed_from_u64(8);
    let (mut ew, mut eo) = (Vec::new(), Vec::new());
    for _ in 0..4000 {
        // From outside toward a point near the centre.
        let o: [f64; 3] = loop {
            let v: [f64; 3] = std::array::from_fn(|_| rng.gen_range(-1.0..1.0));
            let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            if l > 0.1 && l <= 1.0 {
                break v.map(|x| x / l * 1.6);
            }
        };
        let target: [f64; 3] = std::array::from_fn(|_| rng.gen_range(-0.3..0.3));
        let origin = o.map(|v| v as f32);
        let d: [f32; 3] = std::array::from_fn(|k| (target[k] - o[k]) as f32);
        ew.push(dist(hit_point(&with, origin, d).expect("a hit with contours")));
        eo.push(dist(hit_point(&without, origin, d).expect("a hit without contours")));
    }
    let (sw, so) = (stats(&ew), stats(&eo));
    let voxel = cube.size as f64 / (1u64 << depth) as f64;
    let tol = (deviation(15.0) * cube.size as f64).max(0.1 * voxel) + 2.4e-4;
    println!(
        "sphere, depth {depth}: contours mean {:.2e} max {:.2e} (tolerance {tol:.2e}, voxel {voxel:.2e}); \
         without mean {:.2e} max {:.2e}; {} rays",
        sw.mean, sw.max, so.mean, so.max, sw.n
    );
    assert!(sw.max <= tol, "a contour hit is {:.3e} off the sphere (tolerance {tol:.3e})", sw.max);
    assert!(so.mean > 5.0 * sw.mean, "contours are not much closer: {:.3e} vs {:.3e}", sw.mean, so.mean);
}
