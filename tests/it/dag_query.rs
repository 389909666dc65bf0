//! `esvo::query` on SVDAG files (through `query::dag::view`, spec §11.5) against brute force
//! over the voxel set (occupancy at every level, box overlap and count, nearest distance)
//! and against the same queries on the octree of the same voxels (nearest, segments, rays
//! and sphere sweeps, which `query_brute` checks against brute force): same answers, same
//! voxels, bit for bit. And `esvo query` answers an SVDAG file as the octree file.

use esvo::dag::{self, DagAttributes};
use esvo::format::{build, AttributeMode, Attributes, BuildOptions, Cube, Octree, VoxelSet};
use esvo::query::{Query, VoxelRef};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use std::collections::HashSet;

use crate::query_brute::DEPTH;

const CUBE: Cube = Cube { origin: [-3.0, 1.0, 2.0], size: 5.0 };

/// A clustered random voxel set, its octree and the query view of its SVDAG.
fn scene(seed: u64) -> (Octree, esvo::format::ValidOctree, Vec<[u32; 3]>) {
    let coords = crate::query_brute::clustered_coords(seed);
    let voxels = VoxelSet::from_coords(DEPTH, coords.iter().copied(), Attributes::default());
    let octree = build(&voxels, &BuildOptions { cube: CUBE, ..Default::default() }).expect("build");
    let d = dag::from_source(&voxels, CUBE, AttributeMode::Compact, None).expect("svdag");
    let view = esvo::query::dag::view(&d).expect("view");
    (octree, view, coords)
}

fn point(rng: &mut Pcg64) -> [f32; 3] {
    std::array::from_fn(|k| CUBE.origin[k] + CUBE.size * rng.gen_range(-0.1f32..1.1))
}

/// A voxel as the two structures can agree on it (the descriptor dwords differ).
fn voxel(v: &VoxelRef) -> (u32, [u32; 3], u32, bool) {
    (v.level, v.coords, v.child, v.leaf)
}

#[test]
fn the_view_holds_the_voxels_and_is_smaller_than_the_tree() {
    let (octree, view, coords) = scene(11);
    let mortons = |o: &Octree| o.leaves().expect("walk").into_iter().map(|l| l.0).collect::<Vec<_>>();
    assert_eq!(mortons(&view), mortons(&octree));
    assert_eq!(view.stats.leaves, coords.len() as u64);
    assert_eq!(view.stats.tree_nodes, octree.stats.nodes);
    assert!(view.stats.nodes < octree.stats.nodes);
    // A highly regular scene: the view stays as small as the DAG.
    let scene = esvo::scene::by_name("checkerboard", 7).expect("scene");
    let d = dag::from_source(scene.as_ref(), scene.cube(), AttributeMode::Palette, None).expect("svdag");
    assert!(matches!(d.attributes, DagAttributes::Palette { .. }));
    let v = esvo::query::dag::view(&d).expect("view");
    assert!(v.stats.nodes < 64, "{} descriptors", v.stats.nodes);
    assert_eq!(v.stats.tree_nodes, dag::stats(&d).expect("stats").tree_per_level.iter().sum::<u64>());
}

#[test]
fn occupancy_and_overlap_are_exact() {
    let (_, view, coords) = scene(1);
    let q = Query::new(&view);
    let levels: Vec<HashSet<[u32; 3]>> =
        (0..=DEPTH).map(|l| coords.iter().map(|c| c.map(|v| v >> (DEPTH - l))).collect()).collect();
    let mut rng = Pcg64::seed_from_u64(2);
    let mut occupied = 0;
    for i in 0..100_000 {
        let p = if i % 2 == 0 {
            let c = coords[rng.gen_range(0..coords.len())];
            let e = CUBE.size / (1u32 << DEPTH) as f32;
            std::array::from_fn(|k| CUBE.origin[k] + (c[k] as f32 + rng.gen::<f32>()) * e)
        } else {
            point(&mut rng)
        };
        let o = CUBE.to_octree(p);
        let level = 1 + i as u32 % DEPTH;
        let want = o.iter().all(|v| (1.0..2.0).contains(v)) && {
            let cell = o.map(|v| ((v - 1.0) * (1u32 << level) as f32) as u32);
            levels[level as usize].contains(&cell)
        };
        assert_eq!(q.occupied(p, Some(level)).expect("query"), want, "{p:?} at level {level}");
        occupied += want as usize;
    }
    assert!(occupied > 40_000, "{occupied}");
    let shift = 23 - DEPTH;
    for i in 0..20_000 {
        let a = point(&mut rng);
        let scale = if i % 10 == 0 { 0.5 } else { 0.05 };
        let b: [f32; 3] = std::array::from_fn(|k| a[k] + CUBE.size * scale * rng.gen::<f32>());
        let g = q.grid_box(a, b).expect("box");
        let want = coords
            .iter()
            .filter(|c| {
                (0..3).all(|k| {
                    let lo = (c[k] as i64) << shift;
                    lo <= g.max[k] && lo + (1 << shift) > g.min[k]
                })
            })
            .count() as u64;
        assert_eq!(q.overlap_count(a, b).expect("count"), want, "box {a:?}..{b:?}");
        assert_eq!(q.overlaps(a, b).expect("any"), want > 0);
    }
}

#[test]
fn nearest_segment_ray_and_sweep_equal_the_octree_queries() {
    let (octree, view, coords) = scene(5);
    let (qo, qd) = (Query::new(&octree), Query::new(&view));
    let mut rng = Pcg64::seed_from_u64(6);
    let leaf = CUBE.size / (1u32 << DEPTH) as f32;
    let (mut near, mut seg, mut sweeps) = (0, 0, 0);
    for _ in 0..20_000 {
        let p = point(&mut rng);
        let radius = leaf * rng.gen_range(0.0f32..8.0);
        let (a, b) = (qo.nearest(p, radius).expect("nearest"), qd.nearest(p, radius).expect("nearest"));
        assert_eq!(
            a.map(|h| (h.distance, voxel(&h.voxel), h.point, h.normal)),
            b.map(|h| (h.distance, voxel(&h.voxel), h.point, h.normal))
        );
        // Brute force: the distance to the closest leaf box, when within the radius.
        let lp = CUBE.to_octree(p).map(|v| (v as f64 - 1.0) * CUBE.size as f64);
        let best = coords
            .iter()
            .map(|c| {
                (0..3)
                    .map(|k| {
                        let lo = c[k] as f64 * leaf as f64;
                        (lo - lp[k]).max(lp[k] - lo - leaf as f64).max(0.0).powi(2)
                    })
                    .sum::<f64>()
                    .sqrt()
            })
            .fold(f64::INFINITY, f64::min);
        match b {
            Some(h) => assert!(
                (h.distance as f64 - best).abs() <= 1e-4 * CUBE.size as f64,
                "{p:?}: {} vs {best}",
                h.distance
            ),
            None => assert!(best >= radius as f64 * (1.0 - 1e-5), "{p:?}: missed {best} within {radius}"),
        }
        near += b.is_some() as usize;

        let (s, e) = (point(&mut rng), point(&mut rng));
        let (a, b) = (qo.segment(s, e).expect("segment"), qd.segment(s, e).expect("segment"));
        assert_eq!(
            a.map(|h| (h.t, h.distance, h.point, voxel(&h.voxel), h.normal)),
            b.map(|h| (h.t, h.distance, h.point, voxel(&h.voxel), h.normal))
        );
        seg += b.is_some() as usize;
        let dir: [f32; 3] = std::array::from_fn(|k| e[k] - s[k]);
        let (a, b) = (qo.ray(s, dir, 3.0).expect("ray"), qd.ray(s, dir, 3.0).expect("ray"));
        assert_eq!(a.map(|h| (h.t, h.point, voxel(&h.voxel))), b.map(|h| (h.t, h.point, voxel(&h.voxel))));

        let r = leaf * rng.gen_range(0.0f32..3.0);
        let (a, b) = (qo.sweep(s, e, r).expect("sweep"), qd.sweep(s, e, r).expect("sweep"));
        assert_eq!(
            a.map(|h| (h.t, h.center, voxel(&h.voxel), h.normal)),
            b.map(|h| (h.t, h.center, voxel(&h.voxel), h.normal))
        );
        sweeps += b.is_some() as usize;
    }
    assert!(near > 2_000 && seg > 2_000 && sweeps > 2_000, "{near} {seg} {sweeps}");
}

#[cfg(feature = "cli")]
#[test]
fn esvo_query_answers_an_svdag_file_as_the_octree_file() {
    let dir = tempfile::tempdir().expect("tmp");
    let (o, d) = (dir.path().join("o.esvo"), dir.path().join("d.esvo"));
    for (kind, path) in [(None, &o), (Some("svdag"), &d)] {
        let mut cmd = crate::common::cli::esvo();
        cmd.args(["build", "sphere", "--depth", "6", "-o"]).arg(path);
        if let Some(k) = kind {
            cmd.args(["--dag", k]);
        }
        assert!(cmd.output().expect("run").status.success());
    }
    let input = dir.path().join("q.jsonl");
    let lines = [
        r#"{"op":"occupied","p":[0.0,0.0,0.0]}"#,
        r#"{"op":"occupied","p":[0.5,0.1,0.2],"level":3}"#,
        r#"{"op":"nearest","p":[2.0,2.0,2.0],"radius":3.0}"#,
        r#"{"op":"segment","a":[-2.0,0.1,0.2],"b":[2.0,0.1,0.2]}"#,
        r#"{"op":"ray","origin":[-2.0,0.3,0.1],"dir":[1.0,0.0,0.0],"max":5.0}"#,
        r#"{"op":"overlap","min":[-0.5,-0.5,-0.5],"max":[0.5,0.5,0.5]}"#,
        r#"{"op":"sweep","a":[-2.0,0.0,0.0],"b":[2.0,0.0,0.0],"radius":0.1}"#,
    ];
    std::fs::write(&input, lines.join("\n")).expect("write");
    let answer = |path: &std::path::Path| {
        let out = crate::common::cli::esvo()
            .arg("query")
            .arg(path)
            .arg("--input")
            .arg(&input)
            .output()
            .expect("run");
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        // The voxels' descriptor dwords differ between the two files.
        let v: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
            .lines()
            .map(|l| {
                let mut v: serde_json::Value = serde_json::from_str(l).expect("json");
                strip_nodes(&mut v);
                v
            })
            .collect();
        v
    };
    let (a, b) = (answer(&o), answer(&d));
    assert_eq!(a.len(), lines.len());
    assert_eq!(a, b);
    assert!(a.iter().any(|v| v.to_string().contains("true")), "{a:?}");
}

#[cfg(feature = "cli")]
fn strip_nodes(v: &mut serde_json::Value) {
    match v {
        serde_json::Value::Object(m) => {
            m.remove("node");
            m.values_mut().for_each(strip_nodes);
        }
        serde_json::Value::Array(a) => a.iter_mut().for_each(strip_nodes),
        _ => {}
    }
}
