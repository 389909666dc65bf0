//! The ESVO-DAG (spec §11.5): the ESVO layout with identical subtrees shared. Lossless
//! against its source octree (voxels, stored attributes, contours, CPU ray casts), checked
//! by the DAG-aware validation, a normal octree file, and traced by the unchanged ESVO
//! kernel exactly as the CPU cast traces it.

use esvo::dag::esvo::share_subtrees;
use esvo::format::raycast::{cast_ray, CastOptions, Ray};
use esvo::format::{self, AttributeMode, Attributes, BuildOptions, LeafVoxel, Octree, VoxelSet};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};

fn attr(i: u64, palette: u64) -> Attributes {
    // A small palette, so that equal subtrees with equal attributes occur.
    let i = i % palette.max(1);
    let b = |s: u32| (i.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> s) as u8;
    let n = [b(8) as f32 - 127.5, b(16) as f32 - 127.5, b(24) as f32 - 127.5];
    Attributes { rgba: [b(0), b(32), b(40), 255], normal: n, material: b(56) }
}

fn rays(n: usize, seed: u64) -> Vec<Ray> {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let o: [f32; 3] = std::array::from_fn(|_| rng.gen_range(0.3f32..2.7));
            let d: [f32; 3] = std::array::from_fn(|_| rng.gen_range(-1.0f32..1.0));
            let len = rng.gen_range(1.0f32..3.5) / (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-3);
            Ray::new(o, d.map(|v| v * len))
        })
        .collect()
}

/// The ESVO-DAG of `o` validates, has the same leaves with the same stored attributes,
/// the same voxels with their contour words, and casts every ray to the same hit with
/// the same attributes; it stores at most as many descriptors.
fn check_lossless(o: &Octree) -> Octree {
    let d = share_subtrees(o).unwrap();
    let summary = d.validate().unwrap();
    assert_eq!(summary.nodes, d.stats.nodes);
    assert_eq!(d.stats.tree_nodes, o.stats.nodes);
    assert!(d.stats.nodes <= o.stats.nodes);
    assert_eq!(d.leaves().unwrap(), o.leaves().unwrap());
    let contours = |t: &Octree| {
        let mut v = Vec::new();
        t.for_each_voxel(|x| v.push((x.level, x.morton, x.leaf, t.contour_word(x.node, x.child).unwrap())))
            .unwrap();
        v
    };
    assert_eq!(contours(&d), contours(o));
    let options = CastOptions { contours: o.has_contours, ..CastOptions::default() };
    for r in rays(400, o.stats.nodes) {
        let a = cast_ray(&o.words, o.root, &r, &options).unwrap();
        let b = cast_ray(&d.words, d.root, &r, &options).unwrap();
        assert_eq!(
            (a.hit, a.t, a.scale, a.child, a.iterations),
            (b.hit, b.t, b.scale, b.child, b.iterations)
        );
        if a.hit {
            assert_eq!(o.stored_attr(a.node, a.child).unwrap(), d.stored_attr(b.node, b.child).unwrap());
        }
    }
    d
}

fn build(set: &VoxelSet, mode: AttributeMode) -> Octree {
    format::build(set, &BuildOptions { attributes: mode, ..Default::default() }).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 40, ..ProptestConfig::default() })]

    #[test]
    fn random_sets_are_lossless(
        depth in 1u32..=6, seed in any::<u64>(), density in 1u32..=6, palette in 1u64..=4, compact in any::<bool>()
    ) {
        let n = 1u64 << (3 * depth);
        let codes = (0..n).filter(|&m| {
            let h = (m ^ seed).wrapping_mul(0x2545_F491_4F6C_DD1D) >> 58;
            (h as u32) < density * density || (m >> 3) % 5 == seed % 5
        });
        let set = VoxelSet::new(depth, codes.map(|m| LeafVoxel { morton: m, attr: attr(m, palette) }).collect());
        prop_assume!(!set.is_empty());
        let mode = if compact { AttributeMode::Compact } else { AttributeMode::Palette };
        check_lossless(&build(&set, mode));
    }
}

#[test]
fn scenes_are_lossless_and_smaller() {
    for (name, depth) in [("default", 7), ("checkerboard", 6), ("far-pointers", 7), ("sphere", 6)] {
        let scene = esvo::scene::by_name(name, depth).unwrap();
        for mode in [AttributeMode::Palette, AttributeMode::Compact] {
            let o = format::build(scene.as_ref(), &BuildOptions { attributes: mode, ..Default::default() })
                .unwrap();
            let d = check_lossless(&o);
            eprintln!("{name} {depth} {mode:?}: {} of {} nodes", d.stats.nodes, o.stats.nodes);
            if name == "checkerboard" {
                // One pattern repeated: a handful of groups per level.
                assert!(d.stats.nodes * 20 < o.stats.nodes, "{} of {}", d.stats.nodes, o.stats.nodes);
            }
        }
    }
}

#[test]
fn small_blocks_and_far_pointers() {
    // Many blocks in the source (cross-block far pointers) and a source that is itself
    // an ESVO-DAG.
    let scene = esvo::scene::by_name("default", 7).unwrap();
    let o = format::build(scene.as_ref(), &BuildOptions { block_dwords: 64, ..Default::default() }).unwrap();
    assert!(o.blocks.len() > 10);
    let d = check_lossless(&o);
    let again = share_subtrees(&d).unwrap();
    assert_eq!(again.stats.nodes, d.stats.nodes);
    assert_eq!(again.stats.tree_nodes, o.stats.nodes);
}

#[test]
fn contours_are_shared_with_their_subtrees() {
    use esvo::voxelize::{contours::ContourOptions, Mesh, Tri};
    // A tilted plane and the sphere: contours everywhere.
    let plane = {
        let p = |x: f32, z: f32| [x, 0.45 + 0.3 * x - 0.2 * z, z];
        let (a, b, c, d) = (p(-0.2, -0.2), p(1.2, -0.2), p(1.2, 1.2), p(-0.2, 1.2));
        Mesh { tris: vec![Tri::flat([a, d, c]), Tri::flat([a, c, b])], ..Default::default() }
    };
    let unit = format::Cube { origin: [0.0; 3], size: 1.0 };
    let opts = ContourOptions { depth: 7, ..Default::default() };
    let o = esvo::voxelize::build_contours(
        &plane,
        std::path::Path::new("plane"),
        unit,
        &opts,
        AttributeMode::Palette,
        None,
    )
    .unwrap();
    assert!(o.has_contours && o.stats.contours > 0);
    check_lossless(&o);
}

#[test]
fn file_round_trip_keeps_the_dag_and_strict_mode_refuses_it() {
    let scene = esvo::scene::by_name("checkerboard", 6).unwrap();
    let o = format::build(scene.as_ref(), &BuildOptions::default()).unwrap();
    let d = share_subtrees(&o).unwrap();
    let bytes = format::file::to_bytes(&d).unwrap();
    let back = format::file::read_from_bytes(&bytes).unwrap();
    assert_eq!(back, d);
    back.validate().unwrap();
    // Without the ESVO-DAG mark the shared groups break the tree rules.
    let mut strict = d.clone();
    strict.stats.tree_nodes = 0;
    assert!(matches!(strict.validate(), Err(format::ValidateError::Overlap(_))));
}

#[test]
fn bunny_is_lossless() {
    let Some(path) = crate::common::voxelize::asset("bunny.obj") else { return };
    let esvo::voxelize::Input::Mesh(mesh) = esvo::voxelize::load(&path).unwrap() else {
        panic!("bunny.obj is a mesh")
    };
    let cube = esvo::voxelize::mesh_cube(&mesh, &path).unwrap();
    let opts = esvo::voxelize::VoxelizeOptions { depth: 8, ..Default::default() };
    let source = esvo::voxelize::MeshVoxels::new(&mesh, cube, &opts);
    let o = format::build(&source, &BuildOptions::default()).unwrap();
    let d = check_lossless(&o);
    assert!(o.stats.leaves > 1000);
    eprintln!("bunny 8: {} of {} nodes", d.stats.nodes, o.stats.nodes);
}

/// The unchanged ESVO kernel traces the ESVO-DAG as the CPU cast does.
#[cfg(feature = "vulkan")]
#[test]
fn gpu_trace_of_the_dag_equals_the_cpu_cast() {
    use esvo::render::{GpuRay, GpuScene, TraceHit, Tracer};
    let ctx = crate::common::gpu::context();
    for (name, depth) in [("default", 8), ("checkerboard", 6), ("far-pointers", 7)] {
        let scene = esvo::scene::by_name(name, depth).unwrap();
        let o = format::build(scene.as_ref(), &BuildOptions::default()).unwrap();
        let d = share_subtrees(&o).unwrap();
        let rays = rays(3000, 7);
        let gpu_scene = GpuScene::upload(&ctx, &d).expect("upload");
        let tracer = Tracer::new(&ctx, &gpu_scene).expect("tracer");
        let gpu_rays: Vec<GpuRay> = rays.iter().map(|r| GpuRay::new(r.o, r.d, r.orig_sz, r.dir_sz)).collect();
        let gpu: Vec<TraceHit> = tracer
            .trace(&ctx, &gpu_scene, &gpu_rays)
            .expect("trace")
            .into_iter()
            .map(TraceHit::from_record)
            .collect();
        let mut same = 0;
        let mut hits = 0;
        for (r, g) in rays.iter().zip(&gpu) {
            let c = cast_ray(&d.words, d.root, r, &CastOptions::default()).unwrap();
            hits += c.hit as usize;
            if c.hit == g.hit() && (!c.hit || (c.node == g.node && c.child == g.child && c.scale == g.scale))
            {
                assert!((c.t - g.t).abs() <= 1e-5, "{name}: {c:?} vs {g:?}");
                same += 1;
            }
        }
        eprintln!("{name} {depth}: {same} of {} rays agree, {hits} hits", rays.len());
        assert!(hits > 100, "{name}: {hits} hits");
        assert!(same as f64 >= 0.999 * rays.len() as f64, "{name}: {same} of {}", rays.len());
    }
    crate::common::gpu::assert_clean(&ctx);
}

#[test]
fn esvo_build_dag_esvo_writes_an_octree_file() {
    let dir = tempfile::tempdir().unwrap();
    let (plain, shared) = (dir.path().join("o.esvo"), dir.path().join("d.esvo"));
    let run = |args: &[&std::ffi::OsStr]| {
        let out = crate::common::cli::esvo().args(args).output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        out
    };
    run(&[
        "build".as_ref(),
        "default".as_ref(),
        "--depth".as_ref(),
        "7".as_ref(),
        "-o".as_ref(),
        plain.as_ref(),
    ]);
    let out = run(&[
        "build".as_ref(),
        "default".as_ref(),
        "--depth".as_ref(),
        "7".as_ref(),
        "--dag".as_ref(),
        "esvo".as_ref(),
        "-o".as_ref(),
        shared.as_ref(),
    ]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("shared identical subtrees"));
    let o = format::file::load(&plain).unwrap();
    let d = format::file::load(&shared).unwrap();
    assert_eq!(d.stats.tree_nodes, o.stats.nodes);
    assert!(d.stats.nodes < o.stats.nodes);
    assert_eq!(d.leaves().unwrap(), o.leaves().unwrap());
    let info = run(&["info".as_ref(), "--json".as_ref(), shared.as_ref()]);
    let v: serde_json::Value = serde_json::from_slice(&info.stdout).unwrap();
    assert_eq!(v["kind"], "octree");
    assert_eq!(v["valid"], true);
    assert_eq!(v["nodes"].as_u64(), Some(d.stats.nodes));
    assert_eq!(v["nodes_before_sharing"].as_u64(), Some(o.stats.nodes));
    let text = run(&["info".as_ref(), shared.as_ref()]);
    assert!(String::from_utf8_lossy(&text.stdout).contains("before sharing subtrees"));
    run(&["validate".as_ref(), shared.as_ref()]);
}
