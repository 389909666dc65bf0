//! The voxeliser against an independent brute-force reference: every voxel of the grid
//! against every triangle, decided by an exact separating-axis test in integer
//! arithmetic on coordinates snapped to 1/16 voxel, written independently of the
//! library's f64 test (generic axes, the box's 8 corners projected).

use esvo::format::{morton_decode, Cube, VoxelSource};
use esvo::voxelize::{Mesh, MeshVoxels, Tri, VoxelizeOptions};
use rand::{Rng, SeedableRng};
use std::collections::BTreeSet;

const S: i64 = 16; // sub-voxel units per voxel

type IV = [i64; 3];

fn cross(a: IV, b: IV) -> IV {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
fn dot(a: IV, b: IV) -> i128 {
    (0..3).map(|i| a[i] as i128 * b[i] as i128).sum()
}
fn sub(a: IV, b: IV) -> IV {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// Closed box `[lo, lo + S]^3` against the triangle `t` (integer sub-voxel units).
fn reference_overlap(t: &[IV; 3], lo: IV) -> bool {
    let corners: Vec<IV> = (0..8)
        .map(|c| [lo[0] + (c & 1) * S, lo[1] + ((c >> 1) & 1) * S, lo[2] + ((c >> 2) & 1) * S])
        .collect();
    let edges = [sub(t[1], t[0]), sub(t[2], t[1]), sub(t[0], t[2])];
    let units = [[1, 0, 0], [0, 1, 0], [0, 0, 1]];
    let mut axes: Vec<IV> = units.to_vec();
    axes.push(cross(edges[0], edges[1]));
    for e in edges {
        for u in units {
            axes.push(cross(e, u));
        }
    }
    for ax in axes {
        let tp: Vec<i128> = t.iter().map(|&v| dot(ax, v)).collect();
        let bp: Vec<i128> = corners.iter().map(|&v| dot(ax, v)).collect();
        let (tmin, tmax) = (*tp.iter().min().unwrap(), *tp.iter().max().unwrap());
        let (bmin, bmax) = (*bp.iter().min().unwrap(), *bp.iter().max().unwrap());
        if tmax < bmin || bmax < tmin {
            return false; // strict: touching intervals do not separate (closed boxes)
        }
    }
    true
}

fn brute_force(tris: &[[IV; 3]], depth: u32) -> BTreeSet<[u32; 3]> {
    let n = 1i64 << depth;
    let mut out = BTreeSet::new();
    for x in 0..n {
        for y in 0..n {
            for z in 0..n {
                if tris.iter().any(|t| reference_overlap(t, [x * S, y * S, z * S])) {
                    out.insert([x as u32, y as u32, z as u32]);
                }
            }
        }
    }
    out
}

fn voxelize(tris: &[[IV; 3]], depth: u32, chunk_log2: u32, threads: usize) -> BTreeSet<[u32; 3]> {
    voxelize_with(tris, depth, chunk_log2, threads, false)
}

/// `structure_first`: the first visit takes the occupancy-only path (bitmap, no sort).
fn voxelize_with(
    tris: &[[IV; 3]],
    depth: u32,
    chunk_log2: u32,
    threads: usize,
    structure_first: bool,
) -> BTreeSet<[u32; 3]> {
    let mesh = Mesh {
        tris: tris.iter().map(|t| Tri::flat(t.map(|v| v.map(|c| c as f32 / S as f32)))).collect(),
        materials: vec![Default::default()],
    };
    // One world unit per voxel: grid coordinates equal world coordinates exactly.
    let cube = Cube { origin: [0.0; 3], size: (1u32 << depth) as f32 };
    let opts = VoxelizeOptions { depth, chunk_log2, threads, structure_first, ..Default::default() };
    let src = MeshVoxels::new(&mesh, cube, &opts);
    let mut out = BTreeSet::new();
    let mut prev = None;
    src.visit(&mut |v| {
        assert!(prev.is_none_or(|p| v.morton > p), "not strictly increasing");
        prev = Some(v.morton);
        out.insert(morton_decode(v.morton));
        Ok(())
    })
    .unwrap();
    out
}

fn check(tris: &[[IV; 3]], depth: u32) {
    let expected = brute_force(tris, depth);
    for (chunk_log2, threads, structure_first) in
        [(depth, 1, false), (1, 2, false), (2, 1, true), (depth, 2, true)]
    {
        let got = voxelize_with(tris, depth, chunk_log2, threads, structure_first);
        assert_eq!(
            got.symmetric_difference(&expected).take(10).collect::<Vec<_>>(),
            Vec::<&[u32; 3]>::new(),
            "depth {depth} chunk_log2 {chunk_log2}: {} voxels expected, {} got for {tris:?}",
            expected.len(),
            got.len()
        );
    }
}

fn v(x: f64, y: f64, z: f64) -> IV {
    [(x * S as f64) as i64, (y * S as f64) as i64, (z * S as f64) as i64]
}

#[test]
fn triangle_on_a_voxel_face_occupies_both_sides() {
    // Plane x = 2 (a voxel face): both the voxels with x = 1 and x = 2 are occupied.
    let t = [v(2.0, 0.5, 0.5), v(2.0, 3.25, 0.5), v(2.0, 0.5, 3.0)];
    let got = voxelize(&[t], 3, 3, 1);
    assert!(got.contains(&[1, 1, 1]) && got.contains(&[2, 1, 1]));
    assert!(got.iter().all(|c| c[0] == 1 || c[0] == 2));
    for d in 2..=4 {
        check(&[t], d);
    }
}

#[test]
fn axis_aligned_edges_and_corners() {
    let tris = [
        // On the plane y = 1, edges on voxel edges.
        [v(1.0, 1.0, 1.0), v(3.0, 1.0, 1.0), v(1.0, 1.0, 3.0)],
        // Edge along a voxel edge line x = 2, z = 2.
        [v(2.0, 0.5, 2.0), v(2.0, 3.5, 2.0), v(3.5, 2.0, 3.5)],
        // Vertex exactly on a voxel corner, tilted.
        [v(2.0, 2.0, 2.0), v(3.5, 2.25, 2.5), v(2.5, 3.75, 3.0)],
    ];
    for d in 2..=4 {
        check(&tris, d);
    }
}

#[test]
fn degenerate_triangles_are_segments_and_points() {
    let tris = [
        [v(0.5, 0.5, 0.5), v(3.5, 2.5, 1.5), v(2.0, 1.5, 1.0)], // collinear: a segment
        [v(1.0, 2.0, 3.0); 3],                                  // a point on a corner
        [v(0.25, 3.0, 0.25), v(0.25, 3.0, 0.25), v(3.75, 3.0, 3.75)], // repeated vertex
    ];
    for d in 2..=4 {
        check(&tris, d);
    }
}

#[test]
fn random_tilted_and_huge_triangles() {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
    for depth in [2u32, 3, 4, 5] {
        let n = (1i64 << depth) * S;
        let tris: Vec<[IV; 3]> = (0..12)
            .map(|i| {
                // Mix of small, large and full-grid triangles; some snapped to whole voxels.
                let span = if i % 3 == 0 { n } else { n / 4 + 1 };
                let base: IV = std::array::from_fn(|_| rng.gen_range(0..=n - span));
                std::array::from_fn(|_| {
                    std::array::from_fn(|a| {
                        let c = base[a] + rng.gen_range(0..=span);
                        if i % 4 == 1 {
                            c / S * S
                        } else {
                            c
                        }
                    })
                })
            })
            .collect();
        check(&tris, depth);
    }
}
