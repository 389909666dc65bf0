//! The structure kernels against their CPU twins (lavapipe, validation on): the same hit
//! voxel and t on at least 99.9 % of the rays, every other ray a tie by the rule of
//! docs/COMPARE.md, no disagreement. The grid, brickmap and VDB kernels walk in f32, their
//! twins in f64: a ray through an edge or a corner may step the other way. Revelles' kernel
//! and twin are both f32, step for step; a tie there comes from the GPU's own rounding of
//! the same expressions (division, contraction into fused multiply-adds).
#![cfg(feature = "vulkan")]

use crate::common::gpu as gpu_common;
use esvo::format::raycast::{world_ray, Footprint, Ray};
use esvo::format::{build, BuildOptions};
use esvo::render::structures::{
    BrickmapTracer, GpuBrickmap, GpuGrid, GpuRevelles, GpuVdb, GridTracer, RevellesTracer, VdbTracer,
};
use esvo::render::{GpuRay, GpuScene};
use esvo::structures::compare::{judge, Verdict};
use esvo::structures::grid::DEFAULT_MEMORY_LIMIT;
use esvo::structures::vdb::Vdb;
use esvo::structures::{Brickmap, DenseGrid, Hit, Revelles, Traversal};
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

/// Rays judged so far: all, identical, ties, hits.
#[derive(Default)]
struct Tally {
    total: usize,
    identical: usize,
    ties: usize,
    hits: usize,
}

impl Tally {
    fn add(&mut self, what: &str, ray: &Ray, cpu: &Hit, gpu: &Hit) {
        self.total += 1;
        self.hits += cpu.hit as usize;
        match judge(ray, cpu, gpu) {
            Verdict::Identical => self.identical += 1,
            Verdict::Tie => self.ties += 1,
            Verdict::Differs => panic!("{what}: ray {ray:?}: cpu {cpu:?}, gpu {gpu:?}"),
        }
    }

    fn check(&self, what: &str) {
        eprintln!(
            "{what}: {} rays, {} identical, {} ties, {} hits",
            self.total, self.identical, self.ties, self.hits
        );
        assert!(self.hits > self.total / 10, "{what}: {} hits of {}", self.hits, self.total);
        assert!(
            self.identical as f64 >= 0.999 * self.total as f64,
            "{what}: only {} of {} identical ({} ties)",
            self.identical,
            self.total,
            self.ties
        );
    }
}

/// Scenes of the kernel checks: the default scene at two depths, a sphere, one voxel,
/// a wall, a checkerboard and a tree with far pointers.
const SCENES: [(&str, u32); 7] = [
    ("default", 6),
    ("default", 8),
    ("sphere", 7),
    ("one-voxel", 5),
    ("wall", 6),
    ("checkerboard", 5),
    ("far-pointers", 8),
];

fn gpu_rays(rays: &[Ray]) -> Vec<GpuRay> {
    rays.iter().map(|r| GpuRay::new(r.o, r.d, 0.0, 0.0)).collect()
}

#[test]
fn gpu_brickmap_and_vdb_traces_match_their_cpu_twins() {
    let ctx = gpu_common::context();
    let bricks = BrickmapTracer::new(&ctx).expect("brickmap tracer");
    let trees = VdbTracer::new(&ctx).expect("vdb tracer");
    let mut rng = rand_pcg::Pcg64::seed_from_u64(0xB41C);
    let (mut map_tally, mut vdb_tally) = (Tally::default(), Tally::default());
    for (name, depth) in SCENES {
        let scene = esvo::scene::by_name(name, depth).expect("scene");
        let map = Brickmap::build(scene.as_ref(), scene.cube(), DEFAULT_MEMORY_LIMIT).expect("brickmap");
        let vdb = Vdb::build(scene.as_ref(), scene.cube(), DEFAULT_MEMORY_LIMIT).expect("vdb");
        let rays = rays(scene.as_ref(), &mut rng);
        let g = gpu_rays(&rays);
        let (map_hits, seconds) = bricks
            .trace_timed(&ctx, &GpuBrickmap::upload(&ctx, &map).expect("upload"), &g, 2)
            .expect("trace");
        assert_eq!((map_hits.len(), seconds.len()), (rays.len(), 2));
        let (vdb_hits, _) =
            trees.trace_timed(&ctx, &GpuVdb::upload(&ctx, &vdb).expect("upload"), &g, 1).expect("trace");
        assert_eq!(vdb_hits.len(), rays.len());
        for ((ray, m), v) in rays.iter().zip(&map_hits).zip(&vdb_hits) {
            let what = format!("{name}@{depth}");
            map_tally.add(&format!("brickmap {what}"), ray, &map.cast(ray).expect("cpu cast"), m);
            vdb_tally.add(&format!("vdb {what}"), ray, &vdb.cast(ray).expect("cpu cast"), v);
        }
    }
    gpu_common::assert_clean(&ctx);
    map_tally.check("brickmap");
    vdb_tally.check("vdb");
}

#[test]
fn gpu_revelles_trace_matches_its_cpu_twin_on_the_esvo_words() {
    let ctx = gpu_common::context();
    let tracer = RevellesTracer::new(&ctx).expect("revelles tracer");
    let mut rng = rand_pcg::Pcg64::seed_from_u64(0x2E7E);
    let mut tally = Tally::default();
    let (mut iterations_equal, mut both_hit) = (0usize, 0usize);
    for (name, depth) in SCENES.into_iter().chain([("default", 10)]) {
        let scene = esvo::scene::by_name(name, depth).expect("scene");
        let options = BuildOptions { cube: scene.cube(), source_name: name.into(), ..Default::default() };
        let octree = build(scene.as_ref(), &options).expect("build");
        // The node buffer exactly as the ESVO kernel gets it.
        let uploaded = GpuScene::upload(&ctx, &octree).expect("upload");
        let rays = rays(scene.as_ref(), &mut rng);
        let (gpu, seconds) =
            tracer.trace_timed(&ctx, &GpuRevelles(&uploaded), &gpu_rays(&rays), 2).expect("trace");
        assert_eq!((gpu.len(), seconds.len()), (rays.len(), 2));
        let twin = Revelles(&octree);
        for (ray, g) in rays.iter().zip(&gpu) {
            let c = twin.cast(ray).expect("cpu cast");
            tally.add(&format!("revelles {name}@{depth}"), ray, &c, g);
            if c.hit && g.hit && c.voxel == g.voxel {
                both_hit += 1;
                iterations_equal += (c.iterations == g.iterations) as usize;
            }
        }
    }
    gpu_common::assert_clean(&ctx);
    tally.check("revelles");
    // The same f32 walk: the same steps on (nearly) every ray.
    assert!(iterations_equal as f64 >= 0.999 * both_hit as f64, "{iterations_equal} of {both_hit}");
}

#[test]
fn gpu_revelles_trace_ends_hostile_words_as_misses() {
    let ctx = gpu_common::context();
    let tracer = RevellesTracer::new(&ctx).expect("revelles tracer");
    // A root whose eight children are all non-leaves behind a pointer far past the words,
    // and one whose far pointer points at itself (a cycle the stack depth must end).
    let far_out = 0x7FFF << 17 | 0xFF << 8 | 0xFF;
    let cycle = 1 << 17 | 0x1_0000 | 0xFF << 8 | 0xFF;
    let rays: Vec<GpuRay> = (0..64)
        .map(|k| GpuRay::new([0.5, 1.1 + k as f32 * 0.01, 1.3], [1.0, 0.01, 0.02], 0.0, 0.0))
        .collect();
    for words in [vec![far_out, 0], vec![cycle, 0, 0, 0]] {
        let scene = GpuScene::from_words(&ctx, &words, 0, false).expect("upload");
        let (hits, _) = tracer.trace_timed(&ctx, &GpuRevelles(&scene), &rays, 1).expect("trace");
        assert!(hits.iter().all(|h| !h.hit), "{hits:?}");
    }
    gpu_common::assert_clean(&ctx);
}
