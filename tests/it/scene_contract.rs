//! Built-in scenes: the `VoxelSource` contract, exact counts, and the shapes they promise.

use esvo::format::{morton_decode, morton_encode, LeafVoxel, VoxelSource};
use esvo::scene::{self, scenes, DefaultScene, SceneError};
use std::collections::HashSet;

fn collect(src: &dyn VoxelSource) -> Vec<LeafVoxel> {
    let mut out = Vec::new();
    src.visit(&mut |v| {
        out.push(v);
        Ok(())
    })
    .expect("scene visit");
    out
}

/// Strictly increasing Morton codes inside the grid, unit or zero normals, opaque colour.
fn check_contract(name: &str, depth: u32, voxels: &[LeafVoxel]) {
    let limit = 1u64 << (3 * depth);
    for w in voxels.windows(2) {
        assert!(w[0].morton < w[1].morton, "{name}@{depth}: {:#x} then {:#x}", w[0].morton, w[1].morton);
    }
    for v in voxels {
        assert!(v.morton < limit, "{name}@{depth}: code {:#x} outside the grid", v.morton);
        let n = v.attr.normal;
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        assert!((len - 1.0).abs() < 1e-4, "{name}@{depth}: normal {n:?} is not unit");
        assert_eq!(v.attr.rgba[3], 255);
    }
}

#[test]
fn every_scene_keeps_the_contract_at_several_depths() {
    for e in scene::entries() {
        for depth in [1, 2, 3, 5, 6, 7] {
            if depth > e.max_depth {
                continue;
            }
            let s = scene::by_name(e.name, depth).expect("scene");
            assert_eq!(s.depth(), depth);
            assert_eq!(s.name(), e.name);
            let c = s.cube();
            assert!(c.size > 0.0 && c.size.is_finite());
            let v = collect(s.as_ref());
            assert!(!v.is_empty(), "{}@{depth} is empty", e.name);
            check_contract(e.name, depth, &v);
        }
    }
}

#[test]
fn registry_rejects_unknown_names_and_bad_depths() {
    let err = scene::by_name("no-such-scene", 4).err().expect("error");
    assert!(matches!(err, SceneError::Unknown { .. }));
    let msg = err.to_string();
    for n in scene::names() {
        assert!(msg.contains(n), "message {msg:?} lacks {n}");
    }
    assert!(matches!(scene::by_name("sphere", 0), Err(SceneError::BadDepth { depth: 0, .. })));
    assert!(matches!(scene::by_name("default", 99), Err(SceneError::BadDepth { depth: 99, .. })));
    assert!(matches!(scene::by_name("full-cube", 9), Err(SceneError::BadDepth { .. })));
    assert!(scene::names().contains(&"default"));
}

#[test]
fn exact_counts_of_the_dense_test_scenes() {
    for depth in 1..=5u32 {
        let n = 1u64 << depth;
        let full = collect(&scenes::full_cube(depth));
        assert_eq!(full.len() as u64, n * n * n);
        let cb = collect(&scenes::checkerboard(depth));
        assert_eq!(cb.len() as u64, n * n * n / 2);
        for v in &cb {
            let [x, y, z] = morton_decode(v.morton);
            assert_eq!((x + y + z) % 2, 0);
        }
        let one = collect(&scenes::OneVoxel::new(depth));
        let h = (n / 2) as u32;
        assert_eq!(one.iter().map(|v| v.morton).collect::<Vec<_>>(), vec![morton_encode(h, h, h)]);
    }
}

#[test]
fn wall_is_exactly_one_voxel_thick() {
    for depth in [1, 2, 4, 6, 9] {
        let v = collect(&scenes::wall(depth));
        let (a, b) = scenes::wall_span(depth);
        assert_eq!(v.len() as u64, (b - a) as u64 * (b - a) as u64, "depth {depth}");
        let k = (1u32 << depth) / 2;
        for vox in &v {
            let [x, y, z] = morton_decode(vox.morton);
            assert_eq!(x, k, "depth {depth}: voxel off the wall plane");
            assert!((a..b).contains(&y) && (a..b).contains(&z));
            assert_eq!(vox.attr.normal[0].abs(), 1.0, "wall normal is ±x");
        }
    }
}

#[test]
fn sphere_is_a_thin_closed_shell() {
    let depth = 6;
    let v = collect(&scenes::sphere(depth));
    let n = (1u32 << depth) as f64;
    let set: HashSet<u64> = v.iter().map(|v| v.morton).collect();
    for vox in &v {
        let p = morton_decode(vox.morton).map(|c| (c as f64 + 0.5) / n);
        let d = ((p[0] - 0.5).powi(2) + (p[1] - 0.5).powi(2) + (p[2] - 0.5).powi(2)).sqrt();
        // The surface passes through the voxel: its centre is within a half-diagonal.
        assert!((d - 0.4).abs() <= 0.5 * 3f64.sqrt() / n + 1e-12, "voxel at distance {d}");
        let [x, y, z] = morton_decode(vox.morton);
        let out = [(x as f64 + 0.5) / n - 0.5, (y as f64 + 0.5) / n - 0.5, (z as f64 + 0.5) / n - 0.5];
        let dot = out[0] * vox.attr.normal[0] as f64
            + out[1] * vox.attr.normal[1] as f64
            + out[2] * vox.attr.normal[2] as f64;
        assert!(dot > 0.0, "normal points inwards");
    }
    // Closed: walking from the centre along +x meets the shell.
    let c = (n / 2.0) as u32;
    assert!((c..1 << depth).any(|x| set.contains(&morton_encode(x, c, c))));
    // Thin: between the sphere's area in voxels and √3 times it (a shell one voxel thick
    // along the normal's dominant axis).
    let area = 4.0 * std::f64::consts::PI * (0.4 * n).powi(2);
    let count = v.len() as f64;
    assert!(count > area && count < area * 3f64.sqrt(), "{count} voxels for an area of {area}");
}

#[test]
fn far_pointer_scene_has_a_dense_block_and_a_distant_cluster() {
    let depth = 7;
    let v = collect(&scenes::far_pointers(depth));
    let e = scenes::far_block_edge(depth) as usize;
    assert_eq!(v.len(), e * e * e + 8);
    let last = morton_decode(v.last().expect("voxels").morton);
    assert_eq!(last, [127, 127, 127]);
}

/// Flat, curved and thin parts of the default scene, checked on the voxels.
#[test]
fn default_scene_has_flat_curved_and_thin_parts() {
    let depth = 7;
    let s = DefaultScene::new(depth);
    let v = collect(&s);
    check_contract("default", depth, &v);
    let set: HashSet<[u32; 3]> = v.iter().map(|v| morton_decode(v.morton)).collect();
    let n = 1u32 << depth;

    // Flat: an 8×8 patch of the plateau is one layer at plateau_y.
    let py = s.plateau_y();
    for x in 60..68 {
        for z in 2..10 {
            assert!(set.contains(&[x, py, z]), "plateau hole at {x},{z}");
            assert!(
                !set.contains(&[x, py + 1, z]) && !set.contains(&[x, py - 1, z]),
                "plateau thick at {x},{z} (py {py})"
            );
        }
    }
    let flat_up = v.iter().filter(|v| v.attr.normal == [0.0, 1.0, 0.0]).count();
    assert!(flat_up > (n * n / 4) as usize, "too few flat voxels: {flat_up}");

    // Curved: many distinct normal directions that are neither axis-aligned nor +y.
    let curved: HashSet<[i32; 3]> = v
        .iter()
        .map(|v| v.attr.normal)
        .filter(|n| n.iter().filter(|c| c.abs() > 0.2).count() >= 2)
        .map(|n| n.map(|c| (c * 8.0).round() as i32))
        .collect();
    assert!(curved.len() > 50, "only {} curved normal directions", curved.len());

    // Thin: the wall is one voxel thick in x over its whole extent, and so are the poles.
    let t = s.thin_features();
    let wall: Vec<&[u32; 3]> =
        set.iter().filter(|p| p[0] == t.wall_x && p[1] > py + 2 && p[1] < py + 10).collect();
    assert!(wall.len() > 100, "wall has {} voxels", wall.len());
    for p in &wall {
        if p[2] > 20 && p[2] < 45 {
            assert!(
                !set.contains(&[p[0] + 1, p[1], p[2]]) && !set.contains(&[p[0] - 1, p[1], p[2]]),
                "wall thick at {p:?}"
            );
        }
    }
    for &(px, pz) in &t.poles {
        let y = py + 3;
        assert!(set.contains(&[px, y, pz]), "pole ({px},{pz}) missing");
        for (dx, dz) in [(1i32, 0i32), (-1, 0), (0, 1), (0, -1)] {
            let q = [(px as i32 + dx) as u32, y, (pz as i32 + dz) as u32];
            assert!(!set.contains(&q), "pole ({px},{pz}) is thicker than one voxel");
        }
    }
    // Large empty space: the top quarter of the grid is almost empty.
    let high = set.iter().filter(|p| p[1] >= 3 * n / 4).count();
    assert!(high < 20, "{high} voxels in the sky");
    // Colour variation.
    let colours: HashSet<[u8; 4]> = v.iter().map(|v| v.attr.rgba).collect();
    assert!(colours.len() > 20, "only {} colours", colours.len());
}

#[test]
fn default_scene_is_the_same_on_one_and_many_threads() {
    // depth >= 6 takes the parallel path; compare it with the sequential descent.
    let s = DefaultScene::new(6);
    let par = collect(&s);
    let mut seq = Vec::new();
    s.visit_with_threads(1, &mut |v| {
        seq.push(v);
        Ok(())
    })
    .expect("visit");
    assert_eq!(par.len(), seq.len());
    assert!(par.iter().zip(&seq).all(|(a, b)| a == b));
}

#[test]
fn default_camera_looks_at_the_scene() {
    let s = scene::by_name("default", 5).expect("scene");
    let cam = s.camera();
    let c = s.cube();
    for a in 0..3 {
        assert!(cam.target[a] > c.origin[a] && cam.target[a] < c.origin[a] + c.size);
    }
    assert!(cam.fov_deg > 10.0 && cam.fov_deg < 120.0);
    assert!(cam.to_spec().starts_with("eye="));
}

#[test]
fn far_pointer_scene_really_needs_far_pointers() {
    use esvo::format::{build, BuildOptions};
    for depth in [7, 8, 10] {
        let s = scene::by_name("far-pointers", depth).expect("scene");
        // One block, so every far pointer comes from the 15-bit near reach (spec §3.3).
        let opts = BuildOptions {
            cube: s.cube(),
            block_dwords: esvo::format::builder::MAX_BLOCK_DWORDS,
            ..Default::default()
        };
        let o = build(s.as_ref(), &opts).expect("build");
        assert_eq!(o.blocks.len(), 1, "depth {depth}");
        assert!(o.stats.far_pointers > 0, "depth {depth}: no far pointers");
        o.validate().expect("valid");
    }
}
