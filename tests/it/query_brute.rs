//! `esvo::query` against brute force over the voxel set the tree was built from: random
//! points (occupancy at every level, nearest voxel), boxes (any and count), segments and
//! sphere sweeps. Occupancy and overlap must be exact; distances and contact times agree
//! within float tolerance (a segment that only grazes a voxel may go either way).

use esvo::format::{build, Attributes, BuildOptions, Cube, Octree, VoxelSet};
use esvo::query::{Query, QueryError, TopLevels};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use std::collections::HashSet;

/// Levels of the random scenes (shared with `dag_query`).
pub(crate) const DEPTH: u32 = 6;
const CUBE: Cube = Cube { origin: [-3.0, 1.0, 2.0], size: 5.0 };

/// A clustered random voxel set at `DEPTH`: blobs plus scattered voxels (also the
/// scenes of `dag_query`).
pub(crate) fn clustered_coords(seed: u64) -> Vec<[u32; 3]> {
    let mut rng = Pcg64::seed_from_u64(seed);
    let n = 1u32 << DEPTH;
    let mut set = HashSet::new();
    for _ in 0..6 {
        let c: [i32; 3] = std::array::from_fn(|_| rng.gen_range(8..n as i32 - 8));
        let r = rng.gen_range(2..7);
        for x in -r..=r {
            for y in -r..=r {
                for z in -r..=r {
                    if x * x + y * y + z * z <= r * r && rng.gen_bool(0.7) {
                        set.insert([(c[0] + x) as u32, (c[1] + y) as u32, (c[2] + z) as u32]);
                    }
                }
            }
        }
    }
    for _ in 0..300 {
        set.insert(std::array::from_fn(|_| rng.gen_range(0..n)));
    }
    set.into_iter().collect()
}

/// A clustered random voxel set and its tree.
fn scene(seed: u64) -> (Octree, Vec<[u32; 3]>) {
    let coords = clustered_coords(seed);
    let voxels = VoxelSet::from_coords(DEPTH, coords.iter().copied(), Attributes::default());
    let octree = build(&voxels, &BuildOptions { cube: CUBE, ..Default::default() }).expect("build");
    (octree, coords)
}

/// A world point around the cube (a margin outside it included).
fn point(rng: &mut Pcg64) -> [f32; 3] {
    std::array::from_fn(|k| CUBE.origin[k] + CUBE.size * rng.gen_range(-0.1f32..1.1))
}

/// Local cube of a leaf (`[0, 1)` is the octree), in f64.
fn leaf_box(c: [u32; 3]) -> ([f64; 3], [f64; 3]) {
    let e = 1.0 / (1u32 << DEPTH) as f64;
    (c.map(|v| v as f64 * e), c.map(|v| (v + 1) as f64 * e))
}

fn local(q: &Query, p: [f32; 3]) -> [f64; 3] {
    q.local(p).map(f64::from)
}

fn box_distance(p: [f64; 3], lo: [f64; 3], hi: [f64; 3]) -> f64 {
    (0..3).map(|k| (lo[k] - p[k]).max(p[k] - hi[k]).max(0.0).powi(2)).sum::<f64>().sqrt()
}

#[test]
fn occupancy_at_every_level_is_exact() {
    let (octree, coords) = scene(1);
    let q = Query::new(&octree);
    // Top-level tables above, at and below the leaves' level answer as the full descent.
    let tops: Vec<TopLevels> =
        [1, 2, 4, DEPTH, DEPTH + 2].map(|l| TopLevels::new(&q, l).expect("table")).into();
    let tabled: Vec<Query> = tops.iter().map(|t| q.with_top(t).expect("same tree")).collect();
    let mut batch_points = Vec::new();
    // The occupied cells of every level, from the leaves up.
    let levels: Vec<HashSet<[u32; 3]>> =
        (0..=DEPTH).map(|l| coords.iter().map(|c| c.map(|v| v >> (DEPTH - l))).collect()).collect();
    let mut rng = Pcg64::seed_from_u64(2);
    let mut occupied = 0;
    for i in 0..100_000 {
        // Half of the points inside leaves, half anywhere.
        let p = if i % 2 == 0 {
            let c = coords[rng.gen_range(0..coords.len())];
            let e = CUBE.size / (1u32 << DEPTH) as f32;
            std::array::from_fn(|k| CUBE.origin[k] + (c[k] as f32 + rng.gen::<f32>()) * e)
        } else {
            point(&mut rng)
        };
        let o = CUBE.to_octree(p);
        let inside = o.iter().all(|v| (1.0..2.0).contains(v));
        let cell = |l: u32| o.map(|v| (v.to_bits() - 0x3F80_0000) >> (23 - l));
        for level in [None, Some(1), Some(3), Some(DEPTH), Some(DEPTH + 2)] {
            let l = level.unwrap_or(DEPTH).min(DEPTH);
            let want = inside && levels[l as usize].contains(&cell(l));
            let got = q.occupancy(p, level).expect("query");
            assert_eq!(got.is_some(), want, "point {p:?} level {level:?}");
            for t in &tabled {
                let top = t.top().map(|t| t.level());
                assert_eq!(
                    t.occupancy(p, level).expect("query"),
                    got,
                    "point {p:?} level {level:?} top {top:?}"
                );
            }
            if let Some(v) = got {
                assert_eq!(v.coords, cell(v.level), "point {p:?}: the voxel contains it");
                occupied += 1;
            }
        }
    }
    assert!(occupied > 100_000, "only {occupied} occupied answers: the test says little");
    // Batches, with and without a table, answer point for point as single queries.
    let mut rng = Pcg64::seed_from_u64(3);
    for i in 0..20_000 {
        let p = if i % 2 == 0 {
            let c = coords[rng.gen_range(0..coords.len())];
            let e = CUBE.size / (1u32 << DEPTH) as f32;
            std::array::from_fn(|k| CUBE.origin[k] + (c[k] as f32 + rng.gen::<f32>()) * e)
        } else {
            point(&mut rng)
        };
        batch_points.push(p);
    }
    let mut out = Vec::new();
    for t in std::iter::once(&q).chain(&tabled) {
        for level in [None, Some(2), Some(DEPTH - 1)] {
            t.occupancy_batch(&batch_points, level, &mut out).expect("batch");
            for (p, got) in batch_points.iter().zip(&out) {
                assert_eq!(
                    *got,
                    q.occupancy(*p, level).expect("single"),
                    "batch point {p:?} level {level:?}"
                );
            }
        }
    }
    let (other, _) = scene(2);
    assert!(matches!(Query::new(&other).with_top(&tops[0]), Err(QueryError::BadInput(_))));
    assert!(matches!(TopLevels::new(&q, 0), Err(QueryError::BadInput(_))));
    assert!(matches!(TopLevels::new(&q, 9), Err(QueryError::BadInput(_))));
    for bad in [[f32::NAN, 0.0, 0.0], [0.0, f32::INFINITY, 0.0]] {
        assert!(matches!(q.occupancy(bad, None), Err(QueryError::BadInput(_))));
    }
    assert!(matches!(q.occupancy([0.0; 3], Some(0)), Err(QueryError::BadInput(_))));
    assert!(matches!(q.occupancy([0.0; 3], Some(24)), Err(QueryError::BadInput(_))));
}

#[test]
fn box_overlap_and_count_are_exact() {
    let (octree, coords) = scene(3);
    let q = Query::new(&octree);
    let mut rng = Pcg64::seed_from_u64(4);
    let shift = 23 - DEPTH;
    let (mut hits, mut total) = (0, 0u64);
    for i in 0..100_000 {
        let a = point(&mut rng);
        // Mostly small boxes (a few leaves), some large ones.
        let scale = if i % 10 == 0 { 0.5 } else { 0.05 };
        let e: [f32; 3] = std::array::from_fn(|_| CUBE.size * scale * rng.gen::<f32>());
        let b: [f32; 3] = std::array::from_fn(|k| a[k] + e[k]);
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
        assert_eq!(q.overlaps(a, b).expect("any"), want > 0, "box {a:?}..{b:?}");
        hits += usize::from(want > 0);
        total += want;
    }
    assert!(hits > 5_000 && total > 50_000, "{hits} boxes hit, {total} voxels counted");
    // The whole cube holds every voxel; an inverted box is an error.
    let far: [f32; 3] = std::array::from_fn(|k| CUBE.origin[k] + CUBE.size * 2.0);
    assert_eq!(q.overlap_count([-100.0; 3], far).expect("count"), coords.len() as u64);
    assert!(matches!(q.overlaps([1.0; 3], [0.0; 3]), Err(QueryError::BadInput(_))));
}

#[test]
fn nearest_voxel_matches_brute_force() {
    let (octree, coords) = scene(5);
    let q = Query::new(&octree);
    let tops: Vec<TopLevels> = [2, 4, DEPTH].map(|l| TopLevels::new(&q, l).expect("table")).into();
    let tabled: Vec<Query> = tops.iter().map(|t| q.with_top(t).expect("same tree")).collect();
    let set: HashSet<[u32; 3]> = coords.iter().copied().collect();
    let mut rng = Pcg64::seed_from_u64(6);
    let leaf = CUBE.size / (1u32 << DEPTH) as f32;
    let tol = 1e-5 * CUBE.size as f64;
    let mut found = 0;
    // The queries of radius 20 leaves again, as batches on every table (and none).
    let mut wide = Vec::new();
    for i in 0..100_000 {
        let p = point(&mut rng);
        let radius = leaf * if i % 4 == 0 { 20.0 } else { 4.0 * rng.gen::<f32>() };
        let answer = q.nearest(p, radius).expect("nearest");
        if i % 4 == 0 {
            wide.push((p, answer));
        }
        for t in &tabled {
            assert_eq!(
                t.nearest(p, radius).expect("nearest"),
                answer,
                "{p:?} r {radius}: the table changed it"
            );
        }
        let lp = local(&q, p);
        let want = coords
            .iter()
            .map(|&c| {
                let (lo, hi) = leaf_box(c);
                box_distance(lp, lo, hi) * CUBE.size as f64
            })
            .fold(f64::INFINITY, f64::min);
        match answer {
            Some(n) => {
                found += 1;
                assert!(
                    (n.distance as f64 - want).abs() <= tol,
                    "{p:?} r {radius}: {} vs {want}",
                    n.distance
                );
                assert!(set.contains(&n.voxel.coords) && n.voxel.level == DEPTH, "{p:?}: not a leaf");
                let (lo, hi) = leaf_box(n.voxel.coords);
                let own = box_distance(lp, lo, hi) * CUBE.size as f64;
                assert!((own - want).abs() <= tol, "{p:?}: the voxel is {own} away, not {want}");
                let len = n.normal.iter().map(|v| v * v).sum::<f32>().sqrt();
                assert!((len - 1.0).abs() < 1e-4, "{p:?}: normal {:?}", n.normal);
                // The normal points from the closest point towards the query point.
                if n.distance > 0.0 {
                    let dot: f32 = (0..3).map(|k| (p[k] - n.point[k]) * n.normal[k]).sum();
                    assert!((dot - n.distance).abs() <= 1e-3 * leaf, "{p:?}: normal off");
                }
            }
            None => assert!(want > radius as f64 - tol, "{p:?} r {radius}: missed a voxel {want} away"),
        }
    }
    assert!(found > 25_000, "only {found} queries found a voxel");
    let points: Vec<[f32; 3]> = wide.iter().map(|w| w.0).collect();
    let mut out = Vec::new();
    for t in std::iter::once(&q).chain(&tabled) {
        t.nearest_batch(&points, leaf * 20.0, &mut out).expect("batch");
        for ((p, want), got) in wide.iter().zip(&out) {
            assert_eq!(got, want, "{p:?}: the batch changed it");
        }
    }
    assert!(matches!(q.nearest([0.0; 3], -1.0), Err(QueryError::BadInput(_))));
    assert!(matches!(q.nearest([0.0; 3], f32::NAN), Err(QueryError::BadInput(_))));
}

/// Entry and exit t of the segment `a + t·d` through a box (slab test, f64).
fn slab(a: [f64; 3], d: [f64; 3], lo: [f64; 3], hi: [f64; 3]) -> (f64, f64) {
    let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
    for k in 0..3 {
        if d[k] == 0.0 {
            if a[k] < lo[k] || a[k] >= hi[k] {
                return (1.0, 0.0);
            }
            continue;
        }
        let (u, v) = ((lo[k] - a[k]) / d[k], (hi[k] - a[k]) / d[k]);
        t0 = t0.max(u.min(v));
        t1 = t1.min(u.max(v));
    }
    (t0, t1)
}

#[test]
fn segments_match_brute_force() {
    let (octree, coords) = scene(7);
    let q = Query::new(&octree);
    let set: HashSet<[u32; 3]> = coords.iter().copied().collect();
    let mut rng = Pcg64::seed_from_u64(8);
    let (mut hits, mut grazing) = (0, 0);
    let n = 100_000;
    for _ in 0..n {
        let (a, b) = (point(&mut rng), point(&mut rng));
        let (la, lb) = (local(&q, a), local(&q, b));
        let d: [f64; 3] = std::array::from_fn(|k| lb[k] - la[k]);
        let dlen = d.iter().map(|v| v * v).sum::<f64>().sqrt();
        // The brute-force first hit, and how deep the segment goes into that voxel.
        let mut want: Option<(f64, f64)> = None;
        for &c in &coords {
            let (lo, hi) = leaf_box(c);
            let (t0, t1) = slab(la, d, lo, hi);
            let (t0c, t1c) = (t0.max(0.0), t1.min(1.0));
            if t0c <= t1c && want.is_none_or(|(t, _)| t0c < t) {
                want = Some((t0c, (t1c - t0c) * dlen));
            }
        }
        let got = q.segment(a, b).expect("segment");
        match (got, want) {
            (Some(h), Some((t, _))) if (h.t as f64 - t).abs() * dlen.min(1.0) <= 1e-5 => {
                hits += 1;
                assert!(set.contains(&h.voxel.coords), "{a:?}->{b:?}: not a leaf");
                let len = (0..3).map(|k| (b[k] - a[k]).powi(2)).sum::<f32>().sqrt();
                assert!((h.distance - h.t * len).abs() <= 1e-4 * len.max(1.0));
            }
            // A segment that only grazes a voxel (shorter inside it than float noise).
            (None, Some((_, depth))) if depth < 1e-5 => grazing += 1,
            (Some(h), _) => {
                let (lo, hi) = leaf_box(h.voxel.coords);
                let (t0, t1) = slab(la, d, lo, hi);
                assert!(
                    set.contains(&h.voxel.coords) && (t1.min(1.0) - t0.max(0.0)) * dlen < 1e-5,
                    "{a:?}->{b:?}: hit at t {} (voxel {:?}) but brute force says {want:?}",
                    h.t,
                    h.voxel.coords
                );
                grazing += 1;
            }
            (None, None) => {}
            (None, Some(w)) => panic!("{a:?}->{b:?}: missed the voxel at {w:?}"),
        }
    }
    assert!(hits > 10_000, "only {hits} segments hit");
    assert!(grazing <= n / 1000, "{grazing} grazing disagreements");
    // A ray with a maximum distance is the segment up to it.
    let (o, dir) = ([CUBE.origin[0] - 1.0, 3.5, 4.5], [1.0, 0.0, 0.0]);
    let full = q.ray(o, dir, 100.0).expect("ray");
    if let Some(h) = full {
        assert!(q.ray(o, dir, h.distance * 0.99).expect("ray").is_none());
        let again = q.ray(o, dir, h.distance * 1.01).expect("ray").expect("hit");
        assert_eq!(again.voxel, h.voxel);
        assert_eq!(h.normal, Some([-1.0, 0.0, 0.0]));
    }
    assert!(matches!(q.ray(o, [0.0; 3], 1.0), Err(QueryError::BadInput(_))));
    assert!(matches!(q.ray(o, dir, f32::INFINITY), Err(QueryError::BadInput(_))));
}

/// First contact by bisection on the convex distance along the path (independent of the
/// piecewise-quadratic solution of the library).
fn contact(a: [f64; 3], d: [f64; 3], r: f64, lo: [f64; 3], hi: [f64; 3]) -> Option<f64> {
    let f = |t: f64| box_distance(std::array::from_fn(|k| a[k] + t * d[k]), lo, hi) - r;
    if f(0.0) <= 0.0 {
        return Some(0.0);
    }
    // Minimum of a convex function by golden-section search.
    let (mut x0, mut x1) = (0.0f64, 1.0f64);
    for _ in 0..80 {
        let (m0, m1) = (x0 + (x1 - x0) * 0.382, x0 + (x1 - x0) * 0.618);
        if f(m0) <= f(m1) {
            x1 = m1;
        } else {
            x0 = m0;
        }
    }
    let tm = 0.5 * (x0 + x1);
    if f(tm) > 0.0 {
        return None;
    }
    let (mut lo_t, mut hi_t) = (0.0, tm);
    for _ in 0..80 {
        let m = 0.5 * (lo_t + hi_t);
        if f(m) > 0.0 {
            lo_t = m;
        } else {
            hi_t = m;
        }
    }
    Some(hi_t)
}

#[test]
fn sphere_sweeps_match_brute_force() {
    let (octree, coords) = scene(9);
    let q = Query::new(&octree);
    let mut rng = Pcg64::seed_from_u64(10);
    let leaf = 1.0 / (1u32 << DEPTH) as f64;
    let mut hits = 0;
    let e = CUBE.size / (1u32 << DEPTH) as f32;
    for i in 0..100_000 {
        // Paths across the cube, and short moves (most of them: the brute force over long
        // paths is slow) a few leaves long.
        let a = point(&mut rng);
        let b = if i % 32 == 0 { point(&mut rng) } else { a.map(|v| v + e * rng.gen_range(-4.0f32..4.0)) };
        let radius = e * rng.gen_range(0.0f32..3.0);
        let (la, lb) = (local(&q, a), local(&q, b));
        let d: [f64; 3] = std::array::from_fn(|k| lb[k] - la[k]);
        let r = radius as f64 / CUBE.size as f64;
        let want = coords
            .iter()
            .filter(|&&c| {
                // Only voxels near the path's bounding box can be touched.
                let (lo, hi) = leaf_box(c);
                (0..3).all(|k| lo[k] <= la[k].max(lb[k]) + r && hi[k] >= la[k].min(lb[k]) - r)
            })
            .filter_map(|&c| {
                let (lo, hi) = leaf_box(c);
                contact(la, d, r, lo, hi)
            })
            .fold(None, |m: Option<f64>, t| Some(m.map_or(t, |m| m.min(t))));
        let got = q.sweep(a, b, radius).expect("sweep");
        let dlen = d.iter().map(|v| v * v).sum::<f64>().sqrt().max(leaf);
        match (got, want) {
            (Some(h), Some(t)) => {
                hits += 1;
                assert!((h.t as f64 - t).abs() * dlen <= 1e-5, "{a:?}->{b:?} r {radius}: t {} vs {t}", h.t);
                // The centre at contact is `radius` from the voxel it names.
                let c: [f64; 3] = std::array::from_fn(|k| la[k] + h.t as f64 * d[k]);
                let (lo, hi) = leaf_box(h.voxel.coords);
                let dist = box_distance(c, lo, hi);
                assert!(dist <= r + 1e-5, "{a:?}->{b:?}: the named voxel is {dist} away, radius {r}");
            }
            (None, None) => {}
            (got, want) => panic!("{a:?}->{b:?} r {radius}: {got:?} vs {want:?}"),
        }
    }
    assert!(hits > 1_000, "only {hits} sweeps touched");
    assert!(matches!(q.sweep([0.0; 3], [1.0; 3], -0.5), Err(QueryError::BadInput(_))));
}
