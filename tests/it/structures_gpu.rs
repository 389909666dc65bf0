//! The structure kernels against their CPU twins (lavapipe, validation on): the same hit
//! voxel and t on at least 99.9 % of the rays, every other ray a tie by the rule of
//! docs/COMPARE.md (the kernels walk in f32, the twins in f64: a ray through an edge or a
//! corner may step the other way), no disagreement.
#![cfg(feature = "vulkan")]

use crate::common::gpu as gpu_common;
use esvo::format::raycast::{world_ray, Footprint, Ray};
use esvo::render::structures::{GpuGrid, GridTracer};
use esvo::render::GpuRay;
use esvo::structures::compare::{judge, Verdict};
use esvo::structures::grid::DEFAULT_MEMORY_LIMIT;
use esvo::structures::{DenseGrid, Traversal};
use rand::{Rng, SeedableRng};

/// Camera rays and random rays (around and inside the cube, some axis-aligned).
fn rays(scene: &dyn esvo::scene::Scene, rng: &mut rand_pcg::Pcg64) -> Vec<Ray> {
    let cube = scene.cube();
    let gen = esvo::scene::RayGen::new(&scene.camera(), &cube, 64, 48);
    let mut rays: Vec<Ray> = (0..48 * 64)
        .map(|k| {
            let (o, d) = gen.ray(k % 64, k / 64);
            Ray::new(o, d)
        })
        .collect();
    for _ in 0..3000 {
        let inside = rng.gen_bool(0.3);
        let o: [f32; 3] = std::array::from_fn(|a| {
            let u = if inside { rng.gen_range(0.0..1.0) } else { rng.gen_range(-1.0..2.0) };
            cube.origin[a] + u * cube.size
        });
        let target: [f32; 3] = std::array::from_fn(|a| cube.origin[a] + rng.gen_range(0.0..1.0) * cube.size);
        let mut d: [f32; 3] = std::array::from_fn(|a| target[a] - o[a]);
        if rng.gen_bool(0.2) {
            let keep = rng.gen_range(0..3);
            for (a, da) in d.iter_mut().enumerate() {
                if a != keep {
                    *da = 0.0;
                }
            }
            if d[keep] == 0.0 {
                d[keep] = 1.0;
            }
        }
        rays.push(world_ray(&cube, o, d, Footprint::default()).expect("ray").ray);
    }
    rays
}

#[test]
fn gpu_grid_trace_matches_the_cpu_twin() {
    let ctx = gpu_common::context();
    let tracer = GridTracer::new(&ctx).expect("grid tracer");
    let mut rng = rand_pcg::Pcg64::seed_from_u64(0x6A1D);
    let (mut total, mut identical, mut hits) = (0usize, 0usize, 0usize);
    for (name, depth) in
        [("default", 6), ("default", 8), ("sphere", 7), ("one-voxel", 5), ("wall", 6), ("checkerboard", 5)]
    {
        let scene = esvo::scene::by_name(name, depth).expect("scene");
        let grid = DenseGrid::build(scene.as_ref(), scene.cube(), DEFAULT_MEMORY_LIMIT).expect("grid");
        let gpu_grid = GpuGrid::upload(&ctx, &grid).expect("upload");
        let rays = rays(scene.as_ref(), &mut rng);
        let gpu_rays: Vec<GpuRay> = rays.iter().map(|r| GpuRay::new(r.o, r.d, 0.0, 0.0)).collect();
        let (gpu, seconds) = tracer.trace_timed(&ctx, &gpu_grid, &gpu_rays, 2).expect("trace");
        assert_eq!(gpu.len(), rays.len());
        assert_eq!(seconds.len(), 2);
        for (ray, g) in rays.iter().zip(&gpu) {
            let c = grid.cast(ray).expect("cpu cast");
            total += 1;
            hits += c.hit as usize;
            match judge(ray, &c, g) {
                Verdict::Identical => identical += 1,
                Verdict::Tie => {}
                Verdict::Differs => panic!("{name}@{depth}: ray {ray:?}: cpu {c:?}, gpu {g:?}"),
            }
            if c.hit && g.hit && c.voxel == g.voxel {
                assert!(g.iterations.abs_diff(c.iterations) <= 2, "{name}@{depth}: {c:?} vs {g:?}");
            }
        }
    }
    gpu_common::assert_clean(&ctx);
    assert!(hits > total / 10, "{hits} hits of {total}");
    assert!(identical as f64 >= 0.999 * total as f64, "only {identical} of {total} identical");
}

#[test]
fn gpu_grid_trace_hits_the_entry_cell_and_skips_empty_slots() {
    let ctx = gpu_common::context();
    let tracer = GridTracer::new(&ctx).expect("grid tracer");
    let scene = esvo::scene::by_name("full-cube", 4).expect("scene");
    let grid = DenseGrid::build(scene.as_ref(), scene.cube(), DEFAULT_MEMORY_LIMIT).expect("grid");
    let gpu_grid = GpuGrid::upload(&ctx, &grid).expect("upload");
    let ray = GpuRay::new([0.5, 1.5, 1.5], [1.0, 0.0, 0.0], 0.0, 0.0);
    let (hits, _) = tracer.trace_timed(&ctx, &gpu_grid, &[ray, GpuRay::EMPTY], 1).expect("trace");
    assert!(hits[0].hit && hits[0].voxel == [0, 8, 8], "{:?}", hits[0]);
    assert!(!hits[1].hit, "an empty slot misses");
    gpu_common::assert_clean(&ctx);
}
