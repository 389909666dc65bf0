//! The SVDAG ray cast (`esvo::dag::trace`) against the ESVO reference cast on the same
//! voxels (contours off): every ray gives the bit-identical t, position, scale, child,
//! iteration and step counts, and the leaf index names the hit voxel and its attributes.
//! Then the GPU kernel (`dag_trace.comp`) against the CPU twin in both GPU layouts (spec
//! §11.6: pointers, and child masks packed into the pointers), the two layouts against each
//! other, and hostile words on both.
//! DAGs come from the independent test encoder (tests/common/dag.rs).

use crate::common::dag as dag_common;
use crate::common::render as render_common;

use esvo::dag::trace::{cast_dag, DagCastResult};
use esvo::dag::{DagAttributes, Svdag};
use esvo::format::raycast::{cast_ray, voxel_coords, CastOptions, CastResult, Ray};
use esvo::format::{
    build, morton_encode, AttributeMode, Attributes, BuildOptions, Cube, LeafVoxel, Octree, StoredAttr,
    VoxelSet,
};
use rand::{Rng, SeedableRng};

const PLAIN: CastOptions = CastOptions {
    contours: false,
    push_optimisation: true,
    max_iterations: esvo::constants::MAX_RAYCAST_ITERATIONS,
};

/// Random rays around and through the cube, axis-aligned rays, rays aimed at voxels and
/// rays with a footprint (LOD cut-off at every level).
pub fn test_rays(voxels: &[LeafVoxel], depth: u32, rng: &mut rand_pcg::Pcg64, n: usize) -> Vec<Ray> {
    let mut rays: Vec<Ray> = (0..n)
        .map(|_| {
            let o: [f32; 3] = std::array::from_fn(|_| rng.gen_range(0.3f32..2.7));
            let d: [f32; 3] = std::array::from_fn(|_| rng.gen_range(-1.0f32..1.0));
            let len = rng.gen_range(1.0f32..3.5) / (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-3);
            Ray::new(o, d.map(|v| v * len))
        })
        .collect();
    for k in 0..n / 8 {
        let o: [f32; 3] = std::array::from_fn(|_| rng.gen_range(0.5f32..2.5));
        let mut d = [0.0f32; 3];
        d[k % 3] = if k % 2 == 0 { 2.0 } else { -2.0 };
        rays.push(Ray::new(o, d));
    }
    if !voxels.is_empty() {
        let cell = 1.0 / (1u32 << depth) as f32;
        for k in 0..n / 2 {
            let v = esvo::format::morton_decode(voxels[rng.gen_range(0..voxels.len())].morton);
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
            // Every fourth with a footprint from a pixel to several leaves wide.
            let dir_sz = if k % 4 == 0 { cell * rng.gen_range(0.05f32..4.0) } else { 0.0 };
            rays.push(Ray { o, d, orig_sz: 0.0, dir_sz });
        }
    }
    rays
}

/// A random voxel set: blobs of repeated patterns (so that subtrees are shared) plus noise.
fn random_set(depth: u32, rng: &mut rand_pcg::Pcg64) -> VoxelSet {
    let n = 1u32 << depth;
    let mut coords = Vec::new();
    let pattern: Vec<[u32; 3]> =
        (0..rng.gen_range(1..20)).map(|_| std::array::from_fn(|_| rng.gen_range(0..4u32.min(n)))).collect();
    for _ in 0..rng.gen_range(1..12) {
        let at: [u32; 3] = std::array::from_fn(|_| rng.gen_range(0..n) & !3);
        for p in &pattern {
            coords.push(std::array::from_fn(|a| (at[a] + p[a]).min(n - 1)));
        }
    }
    for _ in 0..rng.gen_range(0..200) {
        coords.push(std::array::from_fn(|_| rng.gen_range(0..n)));
    }
    let voxels = coords
        .into_iter()
        .map(|[x, y, z]| LeafVoxel {
            morton: morton_encode(x, y, z),
            attr: Attributes {
                rgba: [rng.gen(), rng.gen(), rng.gen(), 255],
                normal: [rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0), 0.5],
                material: rng.gen(),
            },
        })
        .collect();
    VoxelSet::new(depth, voxels)
}

fn esvo_of(source: &dyn esvo::format::VoxelSource, cube: Cube) -> Octree {
    let octree = build(source, &BuildOptions { cube, ..Default::default() }).expect("ESVO build");
    assert!(!octree.has_contours);
    octree
}

/// Asserts the DAG cast equals the ESVO cast on every ray and that each hit's leaf index
/// names the hit voxel (its first leaf above the leaves) with the ESVO voxel's attributes.
/// Returns (hits, LOD hits).
fn check_against_esvo(
    dag: &Svdag,
    octree: &Octree,
    voxels: &[LeafVoxel],
    rays: &[Ray],
    what: &str,
) -> (usize, usize) {
    let (mut hits, mut lod) = (0, 0);
    for ray in rays {
        let e: CastResult = cast_ray(&octree.words, octree.root, ray, &PLAIN).expect("ESVO cast");
        let d: DagCastResult = dag.cast(ray, &PLAIN).expect("DAG cast");
        let same = e.hit == d.hit
            && e.t.to_bits() == d.t.to_bits()
            && e.pos.map(f32::to_bits) == d.pos.map(f32::to_bits)
            && e.scale == d.scale
            && e.iterations == d.iterations
            && e.counters == d.counters
            && (!e.hit || e.child == d.child);
        assert!(same, "{what}: {ray:?}\n esvo {e:?}\n dag  {d:?}");
        if !d.hit {
            continue;
        }
        hits += 1;
        let level = 23 - d.scale;
        let code = {
            let [x, y, z] = voxel_coords(d.pos, d.scale);
            morton_encode(x, y, z)
        };
        let leaf = voxels
            .get(d.leaf as usize)
            .unwrap_or_else(|| panic!("{what}: leaf {} of {}", d.leaf, voxels.len()));
        let shift = 3 * (dag.depth - level);
        assert_eq!(leaf.morton >> shift, code, "{what}: leaf {} is not below the hit voxel", d.leaf);
        if level < dag.depth {
            lod += 1;
            // The first leaf below the voxel: the one before it lies outside.
            if d.leaf > 0 {
                assert_ne!(voxels[d.leaf as usize - 1].morton >> shift, code, "{what}: not the first leaf");
            }
            continue;
        }
        let stored = octree.stored_attr(e.node, e.child).expect("ESVO attributes").expect("a leaf value");
        let ours = match &dag.attributes {
            DagAttributes::Palette { color, normal } => {
                StoredAttr::Palette { colour: color[d.leaf as usize], normal: normal[d.leaf as usize] }
            }
            DagAttributes::Compact { records } => StoredAttr::Compact(records[d.leaf as usize]),
        };
        assert_eq!(ours, stored, "{what}: attributes of leaf {}", d.leaf);
    }
    (hits, lod)
}

#[test]
fn dag_cast_equals_the_esvo_cast_on_random_sets() {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(0xDA6_0001);
    let (mut hits, mut lod, mut rays_total) = (0, 0, 0);
    for round in 0..40 {
        let depth = 2 + round % 7;
        let set = random_set(depth, &mut rng);
        let mode = if round % 3 == 2 { AttributeMode::Compact } else { AttributeMode::Palette };
        let cube = Cube { origin: [0.0; 3], size: 1.0 };
        let dag = dag_common::encode(set.voxels(), depth, cube, mode);
        let octree =
            build(&set, &BuildOptions { cube, attributes: mode, ..Default::default() }).expect("build");
        let rays = test_rays(set.voxels(), depth, &mut rng, 400);
        rays_total += rays.len();
        let (h, l) =
            check_against_esvo(&dag, &octree, set.voxels(), &rays, &format!("set {round} depth {depth}"));
        hits += h;
        lod += l;
    }
    eprintln!("{rays_total} rays, {hits} hits, {lod} above the leaves");
    assert!(hits > 3000 && lod > 200, "too little exercised: {hits} hits, {lod} LOD hits");
}

#[test]
fn dag_cast_equals_the_esvo_cast_on_the_built_in_scenes() {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(0xDA6_0002);
    for entry in esvo::scene::entries() {
        let depth = render_common::test_depth(entry.name).max(2);
        let scene = esvo::scene::by_name(entry.name, depth).expect("scene");
        let voxels = dag_common::voxels(scene.as_ref());
        let dag = dag_common::encode(&voxels, depth, scene.cube(), AttributeMode::Palette);
        let octree = esvo_of(scene.as_ref(), scene.cube());
        let mut rays = test_rays(&voxels, depth, &mut rng, 1500);
        let gen = esvo::scene::RayGen::new(&scene.camera(), &octree.cube, 48, 32);
        for j in 0..32 {
            for i in 0..48 {
                let (o, d) = gen.ray(i, j);
                rays.push(Ray { o, d, orig_sz: 0.0, dir_sz: gen.dir_sz });
            }
        }
        let (hits, lod) = check_against_esvo(&dag, &octree, &voxels, &rays, entry.name);
        eprintln!(
            "{} (depth {depth}): {} words vs {} ESVO, {hits} hits, {lod} LOD",
            entry.name,
            dag.words.len(),
            octree.words.len()
        );
        assert!(hits > 100, "{}: too few hits ({hits})", entry.name);
    }
}

/// Random words, and valid structure with pointers bent out of range: the cast returns a
/// result or a typed error, never panics, and stays inside the iteration cap.
#[test]
fn hostile_words_end_in_a_result_or_an_error() {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(0xDA6_0003);
    let set = random_set(6, &mut rng);
    let good = dag_common::encode(set.voxels(), 6, Cube::default(), AttributeMode::Palette);
    let rays = test_rays(set.voxels(), 6, &mut rng, 200);
    let (mut errors, mut results) = (0, 0);
    for round in 0..60 {
        let mut words = good.words.clone();
        match round % 3 {
            0 => words.iter_mut().for_each(|w| *w = rng.gen()),
            1 => {
                for _ in 0..4 {
                    let i = rng.gen_range(0..words.len());
                    words[i] = rng.gen_range(0..words.len() as u32 * 2);
                }
            }
            _ => words.truncate(rng.gen_range(1..words.len())),
        }
        let root = if round % 5 == 0 { rng.gen_range(0..words.len() as u32 + 3) } else { good.root };
        for ray in &rays {
            match cast_dag(&words, root, 6, ray, &PLAIN) {
                Ok(r) => {
                    assert!(r.iterations <= PLAIN.max_iterations + 1);
                    results += 1;
                }
                Err(_) => errors += 1,
            }
        }
    }
    assert!(errors > 100 && results > 100, "{errors} errors, {results} results");
    assert!(cast_dag(&good.words, good.root, 1, &rays[0], &PLAIN).is_err(), "depth 1 is refused");
    assert!(cast_dag(&good.words, good.root, 24, &rays[0], &PLAIN).is_err(), "depth 24 is refused");
}

/// The `dag_trace` kernel against the CPU twin (lavapipe, validation on).
#[cfg(feature = "vulkan")]
mod gpu {
    use super::*;
    use crate::common::gpu as gpu_common;
    use esvo::dag::gpu_layout::packed_words;
    use esvo::format::query::occupied;
    use esvo::render::{DagLayout, DagTracer, GpuRay, GpuScene, TraceHit};

    fn to_gpu(r: &Ray) -> GpuRay {
        GpuRay::new(r.o, r.d, r.orig_sz, r.dir_sz)
    }

    /// Is `q` within `eps` of empty space in the octree of the same voxels?
    fn near_empty(octree: &Octree, q: [f32; 3], eps: f32) -> bool {
        (0..27).any(|k| {
            let off = [(k % 3) as f32 - 1.0, ((k / 3) % 3) as f32 - 1.0, (k / 9) as f32 - 1.0];
            let p: [f32; 3] = std::array::from_fn(|a| q[a] + off[a] * eps);
            !occupied(&octree.words, octree.root, p).unwrap_or(false)
        })
    }

    #[derive(Default, Debug)]
    struct Tally {
        rays: usize,
        same: usize,
        ties: usize,
        iter_ok: usize,
        hits: usize,
    }

    /// GPU records against the CPU twin: the same (hit, leaf, child, scale) with |Δt| ≤ 1e-5,
    /// or a boundary tie (|Δt| ≤ 1e-4 between two hits, or a graze next to empty space).
    fn compare(dag: &Svdag, octree: &Octree, rays: &[Ray], gpu: &[TraceHit], tally: &mut Tally, what: &str) {
        for (ray, g) in rays.iter().zip(gpu) {
            let c = dag.cast(ray, &PLAIN).expect("CPU twin");
            tally.rays += 1;
            tally.hits += usize::from(c.hit);
            if c.iterations.abs_diff(g.iterations) <= 1 {
                tally.iter_ok += 1;
            }
            let same = c.hit == g.hit()
                && (!c.hit || (c.leaf == g.node && c.child == g.child && c.scale == g.scale));
            let dt = (c.t - g.t).abs();
            if same {
                assert!(dt <= 1e-5, "{what}: same voxel, |dt| = {dt} for {ray:?}: cpu {c:?} gpu {g:?}");
                tally.same += 1;
                continue;
            }
            let t = if c.hit { c.t } else { g.t };
            let q: [f32; 3] = std::array::from_fn(|a| ray.o[a] + t * ray.d[a]);
            let tie = match (c.hit, g.hit()) {
                (true, true) => dt <= 1e-4,
                _ => near_empty(octree, q, 1e-4),
            };
            assert!(tie, "{what}: mismatch that is not a boundary tie for {ray:?}:\n cpu {c:?}\n gpu {g:?}");
            tally.ties += 1;
        }
    }

    /// Random sets of depths 2..=`2 + depths - 1` and the built-in scenes with random and
    /// camera rays.
    fn gpu_cases(
        rng: &mut rand_pcg::Pcg64,
        sets: u32,
        depths: u32,
    ) -> Vec<(String, Svdag, Octree, Vec<Ray>)> {
        let mut cases: Vec<(String, Svdag, Octree, Vec<Ray>)> = Vec::new();
        for round in 0..sets {
            let depth = 2 + round % depths;
            let set = random_set(depth, rng);
            let dag = dag_common::encode(set.voxels(), depth, Cube::default(), AttributeMode::Palette);
            let octree = esvo_of(&set, Cube::default());
            let rays = test_rays(set.voxels(), depth, rng, 600);
            cases.push((format!("random set {round} (depth {depth})"), dag, octree, rays));
        }
        for entry in esvo::scene::entries() {
            let depth = render_common::test_depth(entry.name).max(2);
            let scene = esvo::scene::by_name(entry.name, depth).expect("scene");
            let voxels = dag_common::voxels(scene.as_ref());
            let dag = dag_common::encode(&voxels, depth, scene.cube(), AttributeMode::Palette);
            let octree = esvo_of(scene.as_ref(), scene.cube());
            let mut rays = test_rays(&voxels, depth, rng, 1500);
            let gen = esvo::scene::RayGen::new(&scene.camera(), &octree.cube, 64, 48);
            for j in 0..48 {
                for i in 0..64 {
                    let (o, d) = gen.ray(i, j);
                    rays.push(Ray { o, d, orig_sz: 0.0, dir_sz: gen.dir_sz });
                }
            }
            cases.push((entry.name.to_string(), dag, octree, rays));
        }
        cases
    }

    /// Both layouts against the CPU twin; `upload_dag` picks the packed one for these.
    #[test]
    fn gpu_dag_trace_matches_the_cpu_twin() {
        let ctx = gpu_common::context();
        let tracer = DagTracer::new(&ctx).expect("dag tracer");
        let mut rng = rand_pcg::Pcg64::seed_from_u64(0xDA6_0004);
        let mut total = Tally::default();
        let cases = gpu_cases(&mut rng, 8, 6);
        for (what, dag, octree, rays) in &cases {
            for layout in [DagLayout::Packed, DagLayout::Pointers] {
                let scene = if layout == DagLayout::Packed {
                    GpuScene::upload_dag(&ctx, dag).expect("upload")
                } else {
                    GpuScene::upload_dag_as(&ctx, dag, layout).expect("upload")
                };
                assert_eq!(scene.dag_layout(), Some(layout), "{what}");
                let records =
                    tracer.trace(&ctx, &scene, &rays.iter().map(to_gpu).collect::<Vec<_>>()).expect("trace");
                let gpu: Vec<TraceHit> = records.into_iter().map(TraceHit::from_record).collect();
                let mut tally = Tally::default();
                let what = format!("{what} ({layout:?})");
                compare(dag, octree, rays, &gpu, &mut tally, &what);
                eprintln!("{what}: {tally:?}");
                assert!(tally.same as f64 >= 0.999 * tally.rays as f64, "{what}: {tally:?}");
                assert!(tally.iter_ok as f64 >= 0.999 * tally.rays as f64, "{what}: {tally:?}");
                total.rays += tally.rays;
                total.same += tally.same;
                total.ties += tally.ties;
                total.iter_ok += tally.iter_ok;
                total.hits += tally.hits;
            }
        }
        eprintln!("all: {total:?}");
        assert!(total.hits > 20_000, "too few hits: {total:?}");
        gpu_common::assert_clean(&ctx);
    }

    /// The packed kernel's records equal the pointer kernel's, all four words, on every ray
    /// (the same float steps; only where the masks come from differs).
    #[test]
    fn gpu_packed_layout_hits_equal_the_pointer_layout() {
        let ctx = gpu_common::context();
        let tracer = DagTracer::new(&ctx).expect("dag tracer");
        let mut rng = rand_pcg::Pcg64::seed_from_u64(0xDA6_0006);
        let (mut rays_total, mut hits, mut lod) = (0usize, 0usize, 0usize);
        for (what, dag, _, rays) in &gpu_cases(&mut rng, 24, 8) {
            let gpu_rays: Vec<GpuRay> = rays.iter().map(to_gpu).collect();
            let packed = GpuScene::upload_dag_as(&ctx, dag, DagLayout::Packed).expect("upload");
            let pointers = GpuScene::upload_dag_as(&ctx, dag, DagLayout::Pointers).expect("upload");
            let a = tracer.trace(&ctx, &packed, &gpu_rays).expect("packed trace");
            let b = tracer.trace(&ctx, &pointers, &gpu_rays).expect("pointer trace");
            assert_eq!(a.len(), rays.len());
            for (k, (ra, rb)) in a.iter().zip(&b).enumerate() {
                assert_eq!(ra, rb, "{what}: ray {k} {:?}", rays[k]);
                let h = TraceHit::from_record(*ra);
                hits += usize::from(h.hit());
                lod += usize::from(h.hit() && h.scale != 23 - dag.depth);
            }
            rays_total += rays.len();
        }
        eprintln!("{rays_total} rays, {hits} hits, {lod} above the leaves");
        assert!(
            rays_total > 40_000 && hits > 15_000 && lod > 500,
            "{rays_total} rays, {hits} hits, {lod} LOD"
        );
        gpu_common::assert_clean(&ctx);
    }

    /// The packed kernel on hostile words (random words, packed pointers bent anywhere,
    /// truncated arrays, bad roots), uploaded unchecked: every dispatch finishes, no
    /// validation message, the iteration cap holds, a faulted ray is a miss, and the
    /// unbent packed words still trace as the pointer words do.
    #[test]
    fn gpu_packed_dag_trace_survives_hostile_words() {
        let ctx = gpu_common::context();
        let tracer = DagTracer::new(&ctx).expect("dag tracer");
        let mut rng = rand_pcg::Pcg64::seed_from_u64(0xDA6_0007);
        let set = random_set(6, &mut rng);
        let good = dag_common::encode(set.voxels(), 6, Cube::default(), AttributeMode::Palette);
        let packed = packed_words(&good).expect("packs");
        let rays = test_rays(set.voxels(), 6, &mut rng, 300);
        let gpu_rays: Vec<GpuRay> = rays.iter().map(to_gpu).collect();
        let unbent =
            GpuScene::dag_from_words_as(&ctx, &packed, good.root, 6, DagLayout::Packed).expect("upload");
        let reference = GpuScene::dag_from_words(&ctx, &good.words, good.root, 6).expect("upload");
        assert_eq!(
            tracer.trace(&ctx, &unbent, &gpu_rays).expect("trace"),
            tracer.trace(&ctx, &reference, &gpu_rays).expect("trace"),
            "unbent packed words"
        );
        let (mut faults, mut total) = (0usize, 0usize);
        let len = packed.len() as u32;
        for round in 0..30 {
            let mut words = packed.clone();
            match round % 5 {
                0 => words.iter_mut().for_each(|w| *w = rng.gen()),
                1 => {
                    // Packed pointers past the end, with any mask.
                    for _ in 0..6 {
                        let i = rng.gen_range(0..words.len());
                        words[i] = rng.gen_range(len..1 << 24) << 8 | rng.gen_range(0..256u32);
                    }
                }
                2 => words.truncate(rng.gen_range(1..words.len())),
                3 => {
                    // Packed pointers to any word (cycles, wrong node kinds) with any mask.
                    for _ in 0..8 {
                        let i = rng.gen_range(0..words.len());
                        words[i] = rng.gen_range(0..len) << 8 | rng.gen_range(0..256u32);
                    }
                }
                _ => {
                    // Right pointers, wrong masks: the masks claim children that are not there.
                    for w in words.iter_mut().filter(|w| **w > 0xFF) {
                        *w |= rng.gen_range(0..256u32);
                    }
                }
            }
            let root =
                if round % 6 == 5 { words.len() as u32 + 7 } else { good.root.min(words.len() as u32 - 1) };
            let scene =
                GpuScene::dag_from_words_as(&ctx, &words, root, 6, DagLayout::Packed).expect("upload");
            let records = tracer.trace(&ctx, &scene, &gpu_rays).expect("hostile trace finishes");
            for r in records {
                let g = TraceHit::from_record(r);
                assert!(g.iterations <= esvo::constants::MAX_RAYCAST_ITERATIONS + 1, "round {round}: {g:?}");
                let fault = g.scale == 24;
                assert!(!fault || !g.hit(), "a faulted ray is a miss");
                faults += usize::from(fault);
                total += 1;
            }
        }
        eprintln!("{total} hostile rays, {faults} faulted");
        assert!(faults > 500, "the hostile words must fault ({faults})");
        assert!(
            GpuScene::dag_from_words_as(&ctx, &vec![0; (1 << 24) + 1], 0, 6, DagLayout::Packed).is_err(),
            "packed words beyond 24-bit indices are refused"
        );
        gpu_common::assert_clean(&ctx);
    }

    /// Random words, pointers bent out of range, truncated arrays and bad roots, uploaded
    /// without validation: every dispatch finishes (no hang), no validation message, the
    /// iteration cap holds, and the rays the CPU twin rejects are faulted misses on the GPU.
    #[test]
    fn gpu_dag_trace_survives_hostile_words() {
        let ctx = gpu_common::context();
        let tracer = DagTracer::new(&ctx).expect("dag tracer");
        let mut rng = rand_pcg::Pcg64::seed_from_u64(0xDA6_0005);
        let set = random_set(6, &mut rng);
        let good = dag_common::encode(set.voxels(), 6, Cube::default(), AttributeMode::Palette);
        let rays = test_rays(set.voxels(), 6, &mut rng, 300);
        let gpu_rays: Vec<GpuRay> = rays.iter().map(to_gpu).collect();
        let (mut faults, mut agree, mut total) = (0usize, 0usize, 0usize);
        for round in 0..24 {
            let mut words = good.words.clone();
            match round % 4 {
                0 => words.iter_mut().for_each(|w| *w = rng.gen()),
                1 => {
                    for _ in 0..6 {
                        let i = rng.gen_range(0..words.len());
                        words[i] = rng.gen_range(words.len() as u32..u32::MAX);
                    }
                }
                2 => words.truncate(rng.gen_range(1..words.len())),
                _ => {
                    // Pointers to any word (cycles, wrong node kinds).
                    for _ in 0..8 {
                        let i = rng.gen_range(0..words.len());
                        words[i] = rng.gen_range(0..words.len() as u32);
                    }
                }
            }
            let root =
                if round % 6 == 5 { words.len() as u32 + 7 } else { good.root.min(words.len() as u32 - 1) };
            let scene = GpuScene::dag_from_words(&ctx, &words, root, 6).expect("upload");
            let records = tracer.trace(&ctx, &scene, &gpu_rays).expect("hostile trace finishes");
            for (ray, r) in rays.iter().zip(records) {
                let g = TraceHit::from_record(r);
                assert!(g.iterations <= esvo::constants::MAX_RAYCAST_ITERATIONS + 1, "round {round}: {g:?}");
                let fault = g.scale == 24;
                assert!(!fault || !g.hit(), "a faulted ray is a miss");
                faults += usize::from(fault);
                let cpu_err = cast_dag(&words, root, 6, ray, &PLAIN).is_err();
                agree += usize::from(cpu_err == fault);
                total += 1;
            }
        }
        eprintln!("{total} hostile rays, {faults} faulted, {agree} agree with the CPU twin");
        assert!(faults > 500, "the hostile words must fault ({faults})");
        assert!(agree as f64 >= 0.99 * total as f64, "{agree} of {total} agree with the CPU twin");
        gpu_common::assert_clean(&ctx);
    }
}
