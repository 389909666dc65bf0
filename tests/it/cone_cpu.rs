//! The cone's view of the octree (`esvo::cone::sample`) against brute force over the voxel
//! set: at every level a voxel exists iff a leaf lies inside it, and its opacity is 1 for
//! a leaf and the fraction of its eight children that exist otherwise. And cone occlusion
//! against what it must be in scenes whose answer is known.

use esvo::cone::{self, Cone, ConeParams, Surface};
use esvo::format::{build, BuildOptions};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use std::collections::HashSet;

#[test]
fn samples_equal_brute_force_over_the_leaves() {
    for (name, depth) in [("default", 6), ("sphere", 6), ("far-pointers", 7), ("checkerboard", 4)] {
        let s = esvo::scene::by_name(name, depth).expect("scene");
        let o = build(s.as_ref(), &BuildOptions { cube: s.cube(), ..Default::default() }).expect("build");
        let mut leaves = HashSet::new();
        s.visit(&mut |v| {
            leaves.insert(esvo::format::morton_decode(v.morton));
            Ok(())
        })
        .expect("visit");
        // Occupied cells per level, from the leaves alone.
        let cells: Vec<HashSet<[u32; 3]>> =
            (0..=depth).map(|l| leaves.iter().map(|v| v.map(|c| c >> (depth - l))).collect()).collect();
        let mut rng = Pcg64::seed_from_u64(17);
        let mut seen = [0usize; 3];
        for i in 0..20_000 {
            let leaf: [u32; 3] = *leaves.iter().nth(i % 97).expect("a leaf");
            let p: [f32; 3] = if i % 2 == 0 {
                std::array::from_fn(|_| rng.gen_range(1.0f32..2.0))
            } else {
                // Near the surface, where partial opacities live.
                std::array::from_fn(|k| {
                    (1.0 + (leaf[k] as f32 + rng.gen_range(-4.0f32..5.0)) / (1u32 << depth) as f32)
                        .clamp(1.0, 1.999_99)
                })
            };
            let level = rng.gen_range(1..=depth + 2);
            let got = cone::sample(&o.words, o.root, p, level).expect("sample");
            let at = |l: u32| -> [u32; 3] { p.map(|v| ((v - 1.0) * (1u32 << l) as f32) as u32) };
            // Brute force: the first level on the path without a cell is empty; a cell at
            // the leaf depth (or reached at `level` with every child) is what it is.
            let mut expect = None;
            for l in 1..=level.min(depth) {
                if !cells[l as usize].contains(&at(l)) {
                    expect = Some((0.0, l));
                    break;
                }
            }
            let expect = expect.unwrap_or_else(|| {
                if level >= depth {
                    (1.0, 0)
                } else {
                    let c = at(level);
                    let n = (0..8u32)
                        .filter(|k| {
                            let ch =
                                [c[0] * 2 + (k & 1), c[1] * 2 + ((k >> 1) & 1), c[2] * 2 + ((k >> 2) & 1)];
                            cells[level as usize + 1].contains(&ch)
                        })
                        .count();
                    // A cell with all eight leaves below... is still an internal voxel unless
                    // the builder made it a leaf; the octree keeps leaves at the leaf depth.
                    (n as f32 / 8.0, 0)
                }
            });
            seen[if expect.0 == 0.0 {
                0
            } else if expect.0 == 1.0 {
                2
            } else {
                1
            }] += 1;
            assert_eq!((got.opacity, got.empty_level), expect, "{name} d{depth}: point {p:?} level {level}");
        }
        assert!(seen.iter().all(|&n| n > 100), "{name}: empty/partial/opaque samples {seen:?}");
    }
}

#[test]
fn occlusion_is_zero_in_the_open_and_full_into_a_wall() {
    let s = esvo::scene::by_name("wall", 6).expect("scene");
    let o = build(s.as_ref(), &BuildOptions { cube: s.cube(), ..Default::default() }).expect("build");
    // Find the wall: a point of it, and an empty point in front of it along some axis.
    let mut leaf = None;
    s.visit(&mut |v| {
        leaf.get_or_insert(esvo::format::morton_decode(v.morton));
        Ok(())
    })
    .expect("visit");
    let leaf = leaf.expect("the wall has leaves");
    let e = 1.0 / 64.0;
    let centre = leaf.map(|c| 1.0 + (c as f32 + 0.5) * e);
    assert!(esvo::format::query::occupied(&o.words, o.root, centre).expect("occupied"));
    let mut checked = 0;
    for axis in 0..3 {
        for sign in [-1.0f32, 1.0] {
            let mut start = centre;
            start[axis] += sign * 3.0 * e;
            if !(1.0..2.0).contains(&start[axis])
                || esvo::format::query::occupied(&o.words, o.root, start).expect("q")
            {
                continue;
            }
            let mut toward = [0.0f32; 3];
            toward[axis] = -sign;
            let mut normal = [0.0f32; 3];
            normal[axis] = sign;
            let mut plane = start;
            plane[axis] -= sign * 1.5 * e;
            let cone = Cone {
                origin: start,
                dir: toward,
                tan: 0.02,
                length: 3.0,
                start_diameter: e,
                plane_point: plane,
                plane_normal: [0.0; 3],
            };
            let occ = cone::occlusion(&o.words, o.root, &cone).expect("cone");
            assert!(occ >= cone::OPAQUE, "axis {axis} sign {sign}: {occ}");
            // Away from the wall within a short length, in open space: nothing.
            let away = Cone { dir: normal, length: e, plane_normal: normal, ..cone };
            let free = cone::occlusion(&o.words, o.root, &away).expect("cone");
            assert!(free < 0.5, "axis {axis} sign {sign}: {free}");
            checked += 1;
        }
    }
    assert!(checked > 0);
    // An AO hemisphere over an empty cube is fully open, a sun cone fully visible.
    let s = esvo::scene::by_name("one-voxel", 4).expect("scene");
    let o = build(s.as_ref(), &BuildOptions { cube: s.cube(), ..Default::default() }).expect("build");
    let surface = Surface {
        origin: [1.1, 1.1, 1.1],
        point: [1.1, 1.09, 1.1],
        normal: [0.0, 1.0, 0.0],
        b1: [0.0, 0.0, -1.0],
        b2: [-1.0, 0.0, 0.0],
        face_normal: [0.0, 1.0, 0.0],
        edge: 1.0 / 16.0,
    };
    let p = ConeParams::default();
    assert_eq!(cone::ambient(&o.words, o.root, &surface, &p, 0.05).expect("ao"), 1.0);
    assert_eq!(cone::sun_visibility(&o.words, o.root, &surface, [0.0, 1.0, 0.0], &p, 3.0).expect("sun"), 1.0);
}
