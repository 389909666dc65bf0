//! The query batch kernel (`glsl/query.comp`) against its CPU twin, record for record, and
//! its decoded answers against the CPU queries, on lavapipe with validation on; its caps
//! and hostile words.

#![cfg(feature = "vulkan")]

use crate::common::gpu as gpu_common;
use crate::common::render as render_common;

use esvo::abi::query::{
    QueryAnswer, QueryItem, QUERY_CAPPED, QUERY_FAULT, QUERY_NEAREST, QUERY_OCCUPIED, QUERY_OVERLAP,
    QUERY_SEGMENT, QUERY_SWEEP,
};
use esvo::query::gpu::{self, GpuQueries};
use esvo::query::ops::{answer, Answer, Op};
use esvo::query::{Query, QueryError};
use esvo::render::GpuScene;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

#[test]
fn the_kernel_matches_its_cpu_twin() {
    let ctx = gpu_common::context();
    let kernel = GpuQueries::new(&ctx).expect("kernel");
    for (name, depth) in [("default", 7), ("far-pointers", 7)] {
        let (octree, _) = render_common::build_scene(name, depth);
        let scene = GpuScene::upload(&ctx, &octree).expect("upload");
        let mut rng = Pcg64::seed_from_u64(11);
        // Raw records in octree space: points around [1, 2)^3 at every level, and
        // segments of every length between such points.
        let octree_point =
            |rng: &mut Pcg64| -> [f32; 3] { std::array::from_fn(|_| rng.gen_range(0.9f32..2.1)) };
        let items: Vec<QueryItem> = (0..20_000)
            .map(|i| {
                let a = octree_point(&mut rng);
                if i % 2 == 0 {
                    QueryItem { a, op: QUERY_OCCUPIED, b: [0.0; 3], level: rng.gen_range(1..=23) }
                } else {
                    let e = octree_point(&mut rng);
                    QueryItem { a, op: QUERY_SEGMENT, b: std::array::from_fn(|k| e[k] - a[k]), level: 0 }
                }
            })
            .collect();
        let got = kernel.run(&ctx, &scene, &items).expect("batch");
        assert_eq!(got.len(), items.len());
        let mut positive = 0;
        for (i, (item, g)) in items.iter().zip(&got).enumerate() {
            let want = gpu::cpu_answer(&octree.words, octree.root, item);
            assert_eq!(*g, want, "{name} query {i}: {item:?}");
            positive +=
                usize::from(g.a[0] == 1 || (item.op == QUERY_SEGMENT && f32::from_bits(g.a[0]) <= 1.0));
        }
        assert!(positive > 2_000, "{name}: only {positive} positive answers");

        // World-space ops through the batch decode to the CPU queries' answers.
        let q = Query::new(&octree);
        let c = octree.cube;
        let world = |rng: &mut Pcg64| -> [f32; 3] {
            std::array::from_fn(|k| c.origin[k] + c.size * rng.gen_range(-0.1f32..1.1))
        };
        let ops: Vec<Op> = (0..6_000)
            .map(|i| match i % 3 {
                0 => Op::Occupied { p: world(&mut rng), level: (i % 2 == 0).then_some(4) },
                1 => Op::Segment { a: world(&mut rng), b: world(&mut rng) },
                _ => Op::Ray { origin: world(&mut rng), dir: world(&mut rng), max: c.size * 0.7 },
            })
            .collect();
        let items: Vec<QueryItem> =
            ops.iter().map(|op| gpu::item(&q, op).expect("valid").expect("on the GPU")).collect();
        let got = kernel.run(&ctx, &scene, &items).expect("batch");
        for ((op, item), rec) in ops.iter().zip(&items).zip(&got) {
            assert_eq!(
                gpu::decode(&q, op, item, rec).expect("decode"),
                answer(&q, op).expect("cpu"),
                "{name}: {op:?}"
            );
        }
    }
    gpu_common::assert_clean(&ctx);
}

/// Records equal, but for the nearest distance (the kernel's `sqrt`): within `ULPS` ulp.
/// Returns the distance's ulp difference.
fn same_record(item: &QueryItem, got: &QueryAnswer, want: &QueryAnswer) -> Option<u64> {
    if item.op != QUERY_NEAREST {
        return (got == want).then_some(0);
    }
    let ulps = (i64::from(got.b[1]) - i64::from(want.b[1])).unsigned_abs();
    let mut g = *got;
    g.b[1] = want.b[1];
    (g == *want && ulps <= ULPS).then_some(ulps)
}

/// Distance tolerance of the GPU nearest, in ulp of the f32 distance: the Vulkan precision
/// of `sqrt` (inherited from `1 / inversesqrt`) is a few ulp; lavapipe's is exact.
const ULPS: u64 = 4;

/// The three trees of the overlap and nearest twins: the default scene, the far-pointer
/// scene and a clustered random voxel set (the scenes of `query_brute`).
fn twin_trees() -> Vec<(&'static str, esvo::format::Octree)> {
    use esvo::format::{build, Attributes, BuildOptions, Cube, VoxelSet};
    let coords = crate::query_brute::clustered_coords(5);
    let voxels =
        VoxelSet::from_coords(crate::query_brute::DEPTH, coords.iter().copied(), Attributes::default());
    let cube = Cube { origin: [-3.0, 1.0, 2.0], size: 5.0 };
    let random = build(&voxels, &BuildOptions { cube, ..Default::default() }).expect("build");
    vec![
        ("default", render_common::build_scene("default", 7).0),
        ("far-pointers", render_common::build_scene("far-pointers", 7).0),
        ("random", random),
    ]
}

#[test]
fn overlap_and_nearest_match_the_cpu() {
    let ctx = gpu_common::context();
    let kernel = GpuQueries::new(&ctx).expect("kernel");
    for (name, octree) in twin_trees() {
        let scene = GpuScene::upload(&ctx, &octree).expect("upload");
        let q = Query::new(&octree);
        let c = octree.cube;
        let mut rng = Pcg64::seed_from_u64(23);
        let world = |rng: &mut Pcg64| -> [f32; 3] {
            std::array::from_fn(|k| c.origin[k] + c.size * rng.gen_range(-0.1f32..1.1))
        };
        // 12 000 boxes (mostly small, some large; any or count) and 12 000 nearest points
        // (radii from a fraction of a voxel to a third of the cube).
        let mut ops = Vec::new();
        for i in 0..12_000 {
            let a = world(&mut rng);
            let scale = if i % 10 == 0 { 0.4 } else { 0.04 };
            let b: [f32; 3] = std::array::from_fn(|k| a[k] + c.size * scale * rng.gen::<f32>());
            ops.push(Op::Overlap { min: a, max: b, count: (i % 3 != 0).then_some(i % 2 == 0) });
            let radius = c.size * [0.003, 0.02, 0.1, 0.33][i % 4] * rng.gen::<f32>();
            ops.push(Op::Nearest { p: world(&mut rng), radius });
        }
        let items: Vec<QueryItem> =
            ops.iter().map(|op| gpu::item(&q, op).expect("valid").expect("on the GPU")).collect();
        let got = kernel.run(&ctx, &scene, &items).expect("batch");
        assert_eq!(got.len(), items.len());
        let (mut worst, mut hits, mut counted) = (0u64, [0usize; 2], 0u64);
        for ((op, item), rec) in ops.iter().zip(&items).zip(&got) {
            let want = gpu::cpu_answer(&octree.words, octree.root, item);
            let ulps = same_record(item, rec, &want)
                .unwrap_or_else(|| panic!("{name}: {op:?}: gpu {rec:?}, twin {want:?}"));
            worst = worst.max(ulps);
            let (g, w) = (gpu::decode(&q, op, item, rec).expect("decode"), answer(&q, op).expect("cpu"));
            match (g, w) {
                (Answer::Nearest(Some(g)), Answer::Nearest(Some(w))) => {
                    assert_eq!((g.voxel, g.point, g.normal), (w.voxel, w.point, w.normal), "{name}: {op:?}");
                    let tol = w.distance.abs() * ULPS as f32 * f32::EPSILON;
                    assert!((g.distance - w.distance).abs() <= tol, "{name}: {op:?}: {g:?} vs {w:?}");
                    hits[1] += 1;
                }
                (g, w) => {
                    assert_eq!(g, w, "{name}: {op:?}");
                    if let Answer::Overlap { any, count } = g {
                        hits[0] += usize::from(any);
                        counted += count.unwrap_or(0);
                    }
                }
            }
        }
        eprintln!(
            "{name}: {} boxes hit ({counted} leaves counted), {} nearest found, distance within {worst} ulp",
            hits[0], hits[1]
        );
        assert!(
            hits[0] > 200 && hits[1] > 500 && counted > 5_000,
            "{name}: too few positive answers {hits:?} {counted}"
        );
    }
    gpu_common::assert_clean(&ctx);
}

#[test]
fn a_search_over_its_cap_says_so() {
    let ctx = gpu_common::context();
    let kernel = GpuQueries::new(&ctx).expect("kernel");
    let (octree, _) = render_common::build_scene("default", 7);
    let scene = GpuScene::upload(&ctx, &octree).expect("upload");
    let q = Query::new(&octree);
    let c = octree.cube;
    let far: [f32; 3] = std::array::from_fn(|k| c.origin[k] + c.size);
    let centre: [f32; 3] = std::array::from_fn(|k| c.origin[k] + 0.5 * c.size);
    let ops = [
        Op::Overlap { min: c.origin, max: far, count: Some(true) },
        Op::Overlap { min: c.origin, max: far, count: Some(false) },
        Op::Nearest { p: centre, radius: c.size },
        Op::Nearest { p: [c.origin[0] - c.size; 3], radius: 4.0 * c.size },
        Op::Sweep { a: c.origin, b: far, radius: 0.3 * c.size },
    ];
    let items: Vec<QueryItem> =
        ops.iter().map(|op| gpu::item(&q, op).expect("valid").expect("gpu")).collect();
    let mut capped = 0;
    for cap in [1, 3, 20, 1 << 20] {
        let got = kernel.run_capped(&ctx, &scene, &items, cap).expect("batch");
        for (i, ((op, item), rec)) in ops.iter().zip(&items).zip(&got).enumerate() {
            let want = gpu::cpu_answer_capped(&octree.words, octree.root, item, cap);
            assert!(same_record(item, rec, &want).is_some(), "cap {cap}: {op:?}: {rec:?} vs {want:?}");
            match gpu::decode(&q, op, item, rec) {
                Err(QueryError::Capped(n)) => {
                    assert!(n == cap && cap < 1 << 20, "cap {cap}: {op:?}: {n}");
                    capped += 1;
                }
                // A count of every leaf cannot finish in 3 reads; the default cap suffices.
                Ok(a) => assert!(cap == 1 << 20 || i != 0 || cap > 3, "cap {cap}: {op:?} answered {a:?}"),
                Err(e) => panic!("cap {cap}: {op:?}: {e}"),
            }
        }
    }
    assert!(capped >= 3, "{capped} capped answers");
    // The whole-cube count over a cap of 3 reads is capped, not a partial count.
    let got = kernel.run_capped(&ctx, &scene, &items[..1], 3).expect("batch");
    assert_eq!(got[0].b[3], QUERY_CAPPED);
    gpu_common::assert_clean(&ctx);
}

#[test]
fn hostile_words_give_faults_never_wild_reads() {
    let ctx = gpu_common::context();
    let kernel = GpuQueries::new(&ctx).expect("kernel");
    let mut rng = Pcg64::seed_from_u64(99);
    let (mut faults, mut total) = (0, 0);
    for round in 0..12 {
        // Random words (pointers anywhere, far bits, deep chains), or a real tree with
        // some words bent.
        let (octree, _) = render_common::build_scene("default", 5);
        let mut words: Vec<u32> = if round % 2 == 0 {
            (0..rng.gen_range(2..600)).map(|_| rng.gen()).collect()
        } else {
            octree.words.clone()
        };
        let len = words.len();
        for _ in 0..(len / 16).max(1) {
            words[rng.gen_range(0..len)] = rng.gen();
        }
        let root = if round % 2 == 0 { rng.gen_range(0..len as u32) } else { octree.root };
        let scene = GpuScene::from_words(&ctx, &words, root, false).expect("upload");
        let items: Vec<QueryItem> = (0..2_000)
            .map(|i| {
                if i % 2 == 0 {
                    let lo: [i32; 3] = std::array::from_fn(|_| rng.gen_range(-1..1 << 23));
                    let hi: [i32; 3] =
                        std::array::from_fn(|k| (lo[k] + rng.gen_range(0..1 << 22)).min(1 << 23));
                    let bits = |v: [i32; 3]| v.map(|x| f32::from_bits(x as u32));
                    QueryItem { a: bits(lo), op: QUERY_OVERLAP, b: bits(hi), level: (i % 4 == 0).into() }
                } else if i % 4 == 1 {
                    let a = std::array::from_fn(|_| rng.gen_range(-0.2f32..1.2));
                    let r = if i % 50 == 1 { f32::NAN } else { rng.gen_range(0.0f32..0.5) };
                    QueryItem { a, op: QUERY_NEAREST, b: [r, 0.0, 0.0], level: 0 }
                } else {
                    // Sweeps, with NaN, infinite, negative and out-of-range radii and ends.
                    let a = std::array::from_fn(|_| rng.gen_range(-0.2f32..1.2));
                    let mut b: [f32; 3] = std::array::from_fn(|_| rng.gen_range(-0.2f32..1.2));
                    let r = match i % 40 {
                        3 => f32::NAN,
                        7 => f32::INFINITY,
                        11 => -0.25,
                        15 => 100.0,
                        _ => rng.gen_range(0.0f32..0.3),
                    };
                    if i % 40 == 19 {
                        b[1] = f32::NEG_INFINITY;
                    }
                    QueryItem { a, op: QUERY_SWEEP, b, level: r.to_bits() }
                }
            })
            .collect();
        let got = kernel.run(&ctx, &scene, &items).expect("hostile batch finishes");
        for (item, rec) in items.iter().zip(&got) {
            let want = gpu::cpu_answer(&words, root, item);
            assert!(same_record(item, rec, &want).is_some(), "round {round}: {item:?}: {rec:?} vs {want:?}");
            faults += usize::from(rec.b[3] == QUERY_FAULT);
            total += 1;
        }
    }
    eprintln!("{total} hostile queries, {faults} faulted");
    assert!(faults > 1_000, "the hostile words must fault ({faults} of {total})");
    gpu_common::assert_clean(&ctx);
}

/// Radius tolerance of the kernel's f32 sweep against the f64 CPU sweep, local units (the
/// cube's edge is 1): 2^-10. The kernel finds where the f32 squared distance minus r²
/// reaches 0; its terms are squared offsets of at most ~2 (paths within [-0.1, 1.1]^3),
/// rounded at 2^-24 relative over a few operations, so that sum is off by at most ~2^-20,
/// and the distance it stands for by at most sqrt(2^-20) = 2^-10 where the contact grazes
/// (a double root; a transversal contact is off by ~2^-20 / r). So the kernel's answer is
/// the first contact of some sphere of radius within r ± 2^-10: no later than the CPU's
/// with r - 2^-10 and no earlier than the CPU's with r + 2^-10.
const SWEEP_TOL: f32 = 1.0 / 1024.0;

#[test]
fn sweeps_match_the_twin_and_the_cpu() {
    let ctx = gpu_common::context();
    let kernel = GpuQueries::new(&ctx).expect("kernel");
    let trees = twin_trees();
    for (name, octree) in trees.iter().filter(|(n, _)| *n != "far-pointers") {
        let scene = GpuScene::upload(&ctx, octree).expect("upload");
        let q = Query::new(octree);
        let c = octree.cube;
        let mut rng = Pcg64::seed_from_u64(31);
        let world = |rng: &mut Pcg64| -> [f32; 3] {
            std::array::from_fn(|k| c.origin[k] + c.size * rng.gen_range(-0.1f32..1.1))
        };
        // 12 000 sweeps: paths across the cube or short hops, radii from 0 to a tenth of it.
        let ops: Vec<Op> = (0..12_000)
            .map(|i| {
                let a = world(&mut rng);
                let b = if i % 3 == 0 {
                    std::array::from_fn(|k| a[k] + c.size * rng.gen_range(-0.05f32..0.05))
                } else {
                    world(&mut rng)
                };
                let radius = c.size * [0.0, 0.003, 0.02, 0.1][i % 4] * rng.gen::<f32>();
                Op::Sweep { a, b, radius }
            })
            .collect();
        let items: Vec<QueryItem> =
            ops.iter().map(|op| gpu::item(&q, op).expect("valid").expect("on the GPU")).collect();
        let got = kernel.run(&ctx, &scene, &items).expect("batch");
        assert_eq!(got.len(), items.len());
        let (mut hits, mut same, mut differ, mut one_sided, mut worst) = (0, 0, 0, 0, 0f64);
        let cpu_t = |op: &Op, grow: f32| -> Option<f32> {
            let Op::Sweep { a, b, radius } = *op else { unreachable!() };
            let radius = (radius + grow * c.size).max(0.0);
            match answer(&q, &Op::Sweep { a, b, radius }).expect("cpu") {
                Answer::Sweep(h) => h.map(|h| h.t),
                _ => unreachable!(),
            }
        };
        for ((op, item), rec) in ops.iter().zip(&items).zip(&got) {
            let want = gpu::cpu_answer(&octree.words, octree.root, item);
            assert_eq!(*rec, want, "{name}: {op:?}: kernel vs twin");
            let Answer::Sweep(g) = gpu::decode(&q, op, item, rec).expect("decode") else {
                panic!("not a sweep")
            };
            let Answer::Sweep(w) = answer(&q, op).expect("cpu") else { panic!("not a sweep") };
            let len = (0..3).map(|k| f64::from(item.b[k] - item.a[k]).powi(2)).sum::<f64>().sqrt();
            match (g, w) {
                (Some(g), Some(w)) => {
                    hits += 1;
                    worst = worst.max((f64::from(g.t) - f64::from(w.t)).abs() * len);
                    if g.voxel == w.voxel {
                        same += 1;
                    } else {
                        differ += 1;
                    }
                }
                (None, None) => {}
                _ => one_sided += 1,
            }
            // The sandwich: contacts with radius r + tol and r - tol bracket the kernel's.
            let (early, late) = (cpu_t(op, SWEEP_TOL), cpu_t(op, -SWEEP_TOL));
            match g {
                Some(g) => {
                    let early = early.unwrap_or_else(|| panic!("{name}: {op:?}: no contact at r + tol"));
                    assert!(early <= g.t + 1e-6, "{name}: {op:?}: {} before r + tol's {early}", g.t);
                    if let Some(late) = late {
                        assert!(g.t <= late + 1e-6, "{name}: {op:?}: {} after r - tol's {late}", g.t);
                    }
                }
                None => assert!(late.is_none(), "{name}: {op:?}: a miss, but r - tol hits at {late:?}"),
            }
        }
        eprintln!(
            "{name}: {} sweeps, {hits} hit on both ({same} same voxel, {differ} another voxel), \
             {one_sided} hit on one side only; largest gap of both hits' contacts {worst:e} local units",
            ops.len()
        );
        assert!(hits > 3_000, "{name}: only {hits} hits");
    }
    gpu_common::assert_clean(&ctx);
}
