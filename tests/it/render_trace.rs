//! The GPU trace kernel against the CPU reference ray cast (spec §10 tolerances), on every
//! built-in scene (random rays and camera rays with the LOD footprint) and on the §7.6
//! trees. Validation (with synchronization validation) must stay silent.
//!
//! Rules checked:
//! - ≥ 99.9 % of rays have the same discrete outcome (hit/miss, node, child, scale), and
//!   those have |Δt| ≤ 1e-5;
//! - every other ray is a boundary tie: |Δt| ≤ 1e-4, and each side's voxel touches the
//!   CPU hit point within 1e-4 octree units (the ray grazes a voxel edge or face);
//! - iteration counts within ±1 for ≥ 99.9 % of rays.

// GPU tests: the Vulkan renderer is behind the `vulkan` feature.
#![cfg(feature = "vulkan")]

use crate::common::gpu as gpu_common;
use crate::common::render as render_common;

use esvo::format::query::voxel_at;
use esvo::format::raycast::{cast_ray, CastOptions, CastResult, Ray};
use esvo::render::{GpuRay, GpuScene, RayGen, TraceHit, Tracer};
use rand::{Rng, SeedableRng};

const TIE_EPS: f32 = 1e-4;

#[derive(Default, Debug)]
struct Tally {
    rays: usize,
    same: usize,
    ties: usize,
    iter_ok: usize,
    max_dt: f32,
}

/// Does the voxel (node, child) at `level` contain a point within `eps` of `q`?
fn touches(words: &[u32], root: u32, q: [f32; 3], node: u32, child: u32, level: u32, eps: f32) -> bool {
    for dz in [-eps, 0.0, eps] {
        for dy in [-eps, 0.0, eps] {
            for dx in [-eps, 0.0, eps] {
                let p = [q[0] + dx, q[1] + dy, q[2] + dz];
                if let Ok(Some(v)) = voxel_at(words, root, p, level) {
                    if v.node == node && v.child == child {
                        return true;
                    }
                }
            }
        }
    }
    false
}

/// Is `q` within `eps` of empty space (or of the outside)?
fn near_empty(words: &[u32], root: u32, q: [f32; 3], eps: f32) -> bool {
    for dz in [-eps, 0.0, eps] {
        for dy in [-eps, 0.0, eps] {
            for dx in [-eps, 0.0, eps] {
                let p = [q[0] + dx, q[1] + dy, q[2] + dz];
                if !esvo::format::query::occupied(words, root, p).unwrap_or(false) {
                    return true;
                }
            }
        }
    }
    false
}

fn point(r: &Ray, t: f32) -> [f32; 3] {
    std::array::from_fn(|a| r.o[a] + t * r.d[a])
}

fn compare(
    words: &[u32],
    root: u32,
    rays: &[Ray],
    cpu: &[CastResult],
    gpu: &[TraceHit],
    tally: &mut Tally,
    what: &str,
) {
    for ((ray, c), g) in rays.iter().zip(cpu).zip(gpu) {
        tally.rays += 1;
        if c.iterations.abs_diff(g.iterations) <= 1 {
            tally.iter_ok += 1;
        }
        let same =
            c.hit == g.hit() && (!c.hit || (c.node == g.node && c.child == g.child && c.scale == g.scale));
        let dt = (c.t - g.t).abs();
        if same {
            tally.same += 1;
            assert!(dt <= 1e-5, "{what}: same voxel but |dt| = {dt} for {ray:?}: cpu {c:?} gpu {g:?}");
            tally.max_dt = tally.max_dt.max(dt);
            continue;
        }
        // A mismatch must be a tie at a voxel boundary.
        let t_ref = if c.hit { c.t } else { g.t };
        let q = point(ray, t_ref);
        let ok = match (c.hit, g.hit()) {
            (true, true) => {
                dt <= 1e-4
                    && touches(words, root, q, g.node, g.child, 23 - g.scale, TIE_EPS)
                    && touches(words, root, q, c.node, c.child, 23 - c.scale, TIE_EPS)
            }
            // One side grazed a voxel the other passed: the point lies on that voxel's
            // boundary, next to empty space.
            (true, false) => near_empty(words, root, q, TIE_EPS),
            (false, true) => near_empty(words, root, q, TIE_EPS),
            (false, false) => unreachable!(),
        };
        assert!(ok, "{what}: mismatch that is not a boundary tie for {ray:?}:\n cpu {c:?}\n gpu {g:?}");
        tally.ties += 1;
    }
}

fn to_gpu(r: &Ray) -> GpuRay {
    GpuRay::new(r.o, r.d, r.orig_sz, r.dir_sz)
}

/// Rays of the comparison for one octree: random ones around and inside the cube,
/// axis-aligned ones, rays aimed at points inside sampled leaves (any level) and the
/// camera's rays with the pixel footprint (LOD cut-off).
fn test_rays(
    octree: &esvo::format::Octree,
    cam: &esvo::scene::Camera,
    rng: &mut rand_pcg::Pcg64,
) -> Vec<Ray> {
    // Random rays: origins around and inside the cube, any direction and length.
    let mut rays: Vec<Ray> = (0..2500)
        .map(|_| {
            let o: [f32; 3] = std::array::from_fn(|_| rng.gen_range(0.3f32..2.7));
            let d: [f32; 3] = std::array::from_fn(|_| rng.gen_range(-1.0f32..1.0));
            let len = rng.gen_range(1.0f32..3.5) / (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-3);
            Ray::new(o, d.map(|v| v * len))
        })
        .collect();
    // Axis-aligned rays from random origins (exercise the ε fix and exact plane ties).
    for k in 0..300 {
        let o: [f32; 3] = std::array::from_fn(|_| rng.gen_range(0.5f32..2.5));
        let mut d = [0.0f32; 3];
        d[k % 3] = if k % 2 == 0 { 2.0 } else { -2.0 };
        rays.push(Ray::new(o, d));
    }
    // Rays aimed at points inside leaves, from random origins outside the cube.
    let leaves = sample_leaves(octree, 600);
    for &(level, v) in leaves.iter().cycle().take(600) {
        let cell = 1.0 / (1u32 << level) as f32;
        let target: [f32; 3] =
            std::array::from_fn(|a| 1.0 + (v[a] as f32 + rng.gen_range(0.05f32..0.95)) * cell);
        let o: [f32; 3] = std::array::from_fn(|_| {
            if rng.gen::<bool>() {
                rng.gen_range(-0.5f32..0.9)
            } else {
                rng.gen_range(2.1f32..3.5)
            }
        });
        let d: [f32; 3] = std::array::from_fn(|a| (target[a] - o[a]) * 1.7);
        rays.push(Ray::new(o, d));
    }
    // Camera rays of the scene's own camera with the pixel footprint (LOD cut-off).
    let gen = RayGen::new(cam, &octree.cube, 64, 48);
    for j in 0..48 {
        for i in 0..64 {
            let (o, d) = gen.ray(i, j);
            rays.push(Ray { o, d, orig_sz: 0.0, dir_sz: gen.dir_sz });
        }
    }
    rays
}

/// The rays through the GPU trace kernel (the variant the octree needs: `trace.contours`
/// when it has contours) and through the CPU reference cast.
fn trace_and_cast(
    ctx: &esvo::gpu::GpuContext,
    octree: &esvo::format::Octree,
    rays: &[Ray],
) -> (Vec<CastResult>, Vec<TraceHit>) {
    let scene = GpuScene::upload(ctx, octree).expect("upload");
    let tracer = Tracer::new(ctx, &scene).expect("tracer");
    assert_eq!(tracer.contours(), octree.has_contours, "the kernel variant");
    let gpu_rays: Vec<GpuRay> = rays.iter().map(to_gpu).collect();
    let records = tracer.trace(ctx, &scene, &gpu_rays).expect("trace");
    let gpu = records.into_iter().map(TraceHit::from_record).collect();
    let options = CastOptions { contours: octree.has_contours, ..CastOptions::default() };
    let cpu =
        rays.iter().map(|r| cast_ray(&octree.words, octree.root, r, &options).expect("cpu cast")).collect();
    (cpu, gpu)
}

/// Up to `max` leaves of the octree as (level, coordinates), spread over all of them.
fn sample_leaves(octree: &esvo::format::Octree, max: usize) -> Vec<(u32, [u32; 3])> {
    let mut all = Vec::new();
    octree.for_each_leaf(|v| all.push((v.level, esvo::format::morton_decode(v.morton)))).expect("walk");
    let step = all.len().div_ceil(max).max(1);
    all.into_iter().step_by(step).collect()
}

#[test]
fn gpu_trace_matches_the_cpu_reference_on_every_scene() {
    let ctx = gpu_common::context();
    let mut rng = rand_pcg::Pcg64::seed_from_u64(0xE5F0);
    let mut total = Tally::default();
    for entry in esvo::scene::entries() {
        let depth = render_common::test_depth(entry.name);
        let (octree, cam) = render_common::build_scene(entry.name, depth);
        let rays = test_rays(&octree, &cam, &mut rng);
        let (cpu, gpu) = trace_and_cast(&ctx, &octree, &rays);
        let mut tally = Tally::default();
        compare(&octree.words, octree.root, &rays, &cpu, &gpu, &mut tally, entry.name);
        let hits = cpu.iter().filter(|c| c.hit).count();
        eprintln!("{} (depth {depth}): {:?}, {hits} hits", entry.name, tally);
        assert!(hits > 100, "{}: too few hits ({hits}) to mean anything", entry.name);
        assert!(tally.same as f64 >= 0.999 * tally.rays as f64, "{}: {tally:?}", entry.name);
        assert!(tally.iter_ok as f64 >= 0.999 * tally.rays as f64, "{}: {tally:?}", entry.name);
        total.rays += tally.rays;
        total.same += tally.same;
        total.ties += tally.ties;
        total.iter_ok += tally.iter_ok;
        total.max_dt = total.max_dt.max(tally.max_dt);
    }
    eprintln!("all scenes: {total:?}");
    gpu_common::assert_clean(&ctx);
}

/// Contour builds from triangles (`esvo build --contours`): a tilted plane, the sphere
/// and the default scene as meshes, through the `trace.contours` kernel under the same
/// rules as the fixed-depth scenes.
#[test]
fn gpu_trace_matches_the_cpu_reference_on_contour_builds() {
    use esvo::format::{AttributeMode, Cube};
    use esvo::voxelize::{contours::ContourOptions, Mesh, Tri};
    let ctx = gpu_common::context();
    let mut rng = rand_pcg::Pcg64::seed_from_u64(0xC0_7002);
    let plane = {
        let p = |x: f32, z: f32| [x, 0.45 + 0.3 * x - 0.2 * z, z];
        let (a, b, c, d) = (p(-0.2, -0.2), p(1.2, -0.2), p(1.2, 1.2), p(-0.2, 1.2));
        Mesh { tris: vec![Tri::flat([a, d, c]), Tri::flat([a, c, b])], ..Default::default() }
    };
    let unit = Cube { origin: [0.0; 3], size: 1.0 };
    let overview = esvo::scene::Camera::overview(unit);
    let sphere = esvo::scene::by_name("sphere", 7).expect("scene");
    let default = esvo::scene::by_name("default", 7).expect("scene");
    let models: Vec<(&str, Mesh, Cube, esvo::scene::Camera, u32)> = vec![
        ("plane", plane, unit, overview, 8),
        ("sphere", sphere.mesh().expect("mesh"), sphere.cube(), sphere.camera(), 7),
        ("default", default.mesh().expect("mesh"), default.cube(), default.camera(), 7),
    ];
    for (name, mesh, cube, cam, depth) in models {
        let opts = ContourOptions { depth, ..Default::default() };
        let octree = esvo::voxelize::build_contours(
            &mesh,
            std::path::Path::new(name),
            cube,
            &opts,
            AttributeMode::Palette,
            None,
        )
        .expect("contour build");
        assert!(octree.has_contours && octree.stats.contours > 100, "{name}: no contours");
        let rays = test_rays(&octree, &cam, &mut rng);
        let (cpu, gpu) = trace_and_cast(&ctx, &octree, &rays);
        let mut tally = Tally::default();
        compare(&octree.words, octree.root, &rays, &cpu, &gpu, &mut tally, name);
        // Contours must matter on these rays: the cast without them differs.
        let changed = rays
            .iter()
            .zip(&cpu)
            .filter(|(r, c)| {
                let plain = CastOptions { contours: false, ..CastOptions::default() };
                cast_ray(&octree.words, octree.root, r, &plain).expect("cast").t != c.t
            })
            .count();
        let hits = cpu.iter().filter(|c| c.hit).count();
        eprintln!(
            "{name} with contours (depth {depth}): {tally:?}, {hits} hits, {changed} changed by contours"
        );
        assert!(hits > 500 && changed > 300, "{name}: too little exercised ({hits} hits, {changed} changed)");
        assert!(tally.same as f64 >= 0.999 * tally.rays as f64, "{name}: {tally:?}");
        assert!(tally.iter_ok as f64 >= 0.999 * tally.rays as f64, "{name}: {tally:?}");
    }
    gpu_common::assert_clean(&ctx);
}

/// The spec's §7.6 trees (typed as in tests/raycast_vectors.rs) and rays, through the GPU
/// kernel: every discrete field and the iteration count identical to the CPU reference
/// (which tests/raycast_vectors.rs checks against the spec's table), t within 1e-5.
#[test]
fn spec_vectors_through_the_gpu_kernel() {
    let ctx = gpu_common::context();
    let tree = |len: usize, set: &[(usize, u32)]| {
        let mut w = vec![0u32; len];
        for &(i, v) in set {
            w[i] = v;
        }
        w
    };
    let t1 = tree(16, &[(2, 0x0002_8180), (4, 0x0000_0100)]);
    let t1far = tree(80_016, &[(2, 0x0003_8180), (4, 40_000), (80_002, 0x0000_0100)]);
    let t2 = tree(16, &[(2, 0x0000_0100), (3, 0x0000_0401), (6, 0x0201_F000)]);
    let t2b = tree(16, &[(2, 0x0000_0100), (3, 0x0000_0401), (6, 0x17F9_F7C0)]);
    let t3 = tree(16, &[(2, 0x0002_8181), (4, 0x0004_8080), (6, 0x0000_0100), (8, 0x0000_8100)]);
    let p = |v: f32| [v; 3];
    let r = |o: [f32; 3], d: [f32; 3]| Ray::new(o, d);
    // (tree, contours, rays) for the vectors R*, F2, C*, D*, S*.
    let cases: Vec<(&str, &[u32], bool, Vec<Ray>)> = vec![
        (
            "T1",
            &t1,
            true,
            vec![
                r(p(0.5), p(2.0)),
                r(p(2.5), p(-2.0)),
                r([0.5, 1.25, 1.25], [2.0, 0.0, 0.0]),
                r([0.5, 1.25, 1.25], [2.0, -0.0, 0.0]),
                r([0.5, 1.75, 1.25], [2.0, 0.0, 0.0]),
                r([1.25, 1.25, 1.25], [0.5, 0.5, 0.5]),
                r([0.5, 0.5, 2.5], [2.0, 2.0, -2.0]),
            ],
        ),
        ("T1far", &t1far, true, vec![r(p(2.5), p(-2.0)), r(p(0.5), p(2.0))]),
        (
            "T2",
            &t2,
            true,
            vec![
                r([0.5, 1.25, 1.25], [2.0, 0.0, 0.0]),
                r([2.5, 1.25, 1.25], [-2.0, 0.0, 0.0]),
                r([1.25, 0.5, 1.25], [0.0, 2.0, 0.0]),
            ],
        ),
        ("T2 contours off", &t2, false, vec![r([0.5, 1.25, 1.25], [2.0, 0.0, 0.0])]),
        (
            "T2b",
            &t2b,
            true,
            vec![r([0.5, 1.25, 1.25], [2.0, 0.0, 0.0]), r([0.5, 0.5, 1.25], [2.0, 2.0, 0.0])],
        ),
        (
            "T3",
            &t3,
            true,
            vec![
                r(p(0.5), p(2.0)),
                r([1.45, 1.45, 0.5], [0.0, 0.0, 2.0]),
                r([2.5, 1.45, 1.45], [-2.0, 0.0, 0.0]),
                r([0.5, 1.55, 1.55], [2.0, 0.02, 0.02]),
                Ray { o: p(0.5), d: p(2.0), orig_sz: 0.0, dir_sz: 0.6 },
                r([57.0 / 64.0, 75.0 / 64.0, 37.0 / 64.0], [1.9375, 1.125, 2.34375]),
                r([1.109375, 0.75, 0.84375], [1.25, 2.0, 2.15625]),
            ],
        ),
    ];
    let mut checked = 0;
    for (name, words, contours, rays) in cases {
        let scene = GpuScene::from_words(&ctx, words, 2, contours).expect("upload");
        let tracer = Tracer::new(&ctx, &scene).expect("tracer");
        let options = CastOptions { contours, ..CastOptions::default() };
        let gpu = tracer.trace(&ctx, &scene, &rays.iter().map(to_gpu).collect::<Vec<_>>()).expect("trace");
        for (ray, rec) in rays.iter().zip(gpu) {
            let g = TraceHit::from_record(rec);
            let c = cast_ray(words, 2, ray, &options).expect("cpu");
            assert_eq!(g.hit(), c.hit, "{name} {ray:?}: hit");
            assert_eq!(g.iterations, c.iterations, "{name} {ray:?}: iterations (gpu {g:?}, cpu {c:?})");
            assert!((g.t - c.t).abs() <= 1e-5, "{name} {ray:?}: t {} vs {}", g.t, c.t);
            if c.hit {
                assert_eq!((g.node, g.child, g.scale), (c.node, c.child, c.scale), "{name} {ray:?}");
            }
            checked += 1;
        }
    }
    assert_eq!(checked, 22);
    gpu_common::assert_clean(&ctx);
}
