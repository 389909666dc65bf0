//! Contours in the ray cast (spec §6.6) beyond the single-contour vectors C1–C5: trees
//! whose leaves carry random contours (several per parent, so contour ranks > 0 occur),
//! checked against an independent f64 model.
//!
//! **Model.** A leaf with a contour is the part of its cube inside the slab
//! `|n·(p − C)/S − pos| ≤ thick/2` (C the voxel centre, S its edge; n, pos and thick
//! decoded here in f64 from the spec's §6.2 shifts). Along the ray the leaf is the
//! t-interval `[max(cube entry, slab entry), min(cube exit, slab exit)]` within [0,1];
//! the first leaf (in DDA order) whose interval is not empty is the hit, at its start.
//!
//! **Tie rule** (as in `raycast_dda.rs`, extended to slabs): with `tol_t = 1e-5`, a leaf
//! whose interval is longer than tol_t is hit *robustly*; the cast's hit must be a leaf
//! whose interval, widened by tol_t, is non-empty and starts no later than the first
//! robust hit (+ tol_t); a cast miss needs no robust hit. Disagreements that satisfy this
//! are ties, counted and bounded; all others fail.

use crate::common::raycast as raycast_util;

use esvo::format::contour::encode_contour;
use esvo::format::raycast::{cast_ray, voxel_coords, CastOptions, Ray};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use raycast_util::{cell_box, dda_walk, write_tree_with_contours, Grid};
use std::collections::HashMap;

/// The slab of a contour word in voxel units, decoded in f64 by shifting the whole word.
fn slab(w: u32) -> ([f64; 3], f64, f64) {
    let p26 = (2.0f64).powi(-26);
    let n =
        [((w << 14) as i32) as f64 * p26, ((w << 20) as i32) as f64 * p26, ((w << 26) as i32) as f64 * p26];
    let pos = ((w << 7) as i32) as f64 * (2.0f64).powi(-25) * 0.75;
    let thick = w as f64 * 0.75 * (2.0f64).powi(-25);
    (n, pos, thick)
}

/// The t-interval of the segment `o + t·d`, t in [0,1], inside the leaf `cell` of a
/// depth-`depth` grid, cut by the slab of every voxel on its path (levels 1..=depth)
/// that `contour_at(level, coords)` gives a contour; empty when a > b.
fn leaf_interval(
    depth: u32,
    cell: [i64; 3],
    contour_at: &dyn Fn(u32, [u32; 3]) -> Option<u32>,
    o: [f64; 3],
    d: [f64; 3],
) -> (f64, f64) {
    let (lo, hi) = cell_box(1 << depth, cell);
    let (mut a, mut b) = (0.0f64, 1.0f64);
    for k in 0..3 {
        if d[k] == 0.0 {
            if o[k] < lo[k] || o[k] > hi[k] {
                return (1.0, 0.0);
            }
        } else {
            let (ta, tb) = ((lo[k] - o[k]) / d[k], (hi[k] - o[k]) / d[k]);
            a = a.max(ta.min(tb));
            b = b.min(ta.max(tb));
        }
    }
    for level in 1..=depth {
        let coords: [u32; 3] = std::array::from_fn(|k| (cell[k] as u32) >> (depth - level));
        let Some(w) = contour_at(level, coords) else { continue };
        let (n, pos, thick) = slab(w);
        let s = 1.0 / (1u64 << level) as f64;
        let c: [f64; 3] = std::array::from_fn(|k| 1.0 + (coords[k] as f64 + 0.5) * s);
        // n·(p(t) − C)/S = u + t·v
        let u = (0..3).map(|k| n[k] * (o[k] - c[k])).sum::<f64>() / s;
        let v = (0..3).map(|k| n[k] * d[k]).sum::<f64>() / s;
        let (s_lo, s_hi) = (pos - thick / 2.0, pos + thick / 2.0);
        if v == 0.0 {
            if u < s_lo || u > s_hi {
                return (1.0, 0.0);
            }
        } else {
            let (ta, tb) = ((s_lo - u) / v, (s_hi - u) / v);
            a = a.max(ta.min(tb));
            b = b.min(ta.max(tb));
        }
    }
    (a, b)
}

fn random_unit(rng: &mut Pcg64) -> [f64; 3] {
    loop {
        let v: [f64; 3] = std::array::from_fn(|_| rng.gen_range(-1.0..1.0));
        let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        if l > 0.05 && l <= 1.0 {
            return v.map(|x| x / l);
        }
    }
}

#[test]
fn random_leaf_contours_against_an_f64_slab_model() {
    check_against_model(false);
}

#[test]
fn random_ancestor_contours_against_an_f64_slab_model() {
    // Internal voxels carry contours too: their slabs cut every leaf below them (§6.6
    // "t-span shrinking").
    check_against_model(true);
}

fn check_against_model(internal: bool) {
    let (mut rays, mut hits, mut ties, mut contour_hits, mut ranked_hits) = (0usize, 0, 0, 0, 0);
    let mut failures = Vec::new();
    for case in 0..8u64 {
        let depth = 3 + (case % 3) as u32;
        let mut rng = Pcg64::seed_from_u64(1000 + case);
        let n = 1usize << depth;
        let occ: Vec<bool> = (0..n * n * n).map(|_| rng.gen_bool(0.15)).collect();
        let grid = Grid::new(depth, |[x, y, z]| occ[x as usize + n * (y as usize + n * z as usize)]);
        // Contours on 70 % of the leaves (and, with `internal`, on 30 % of the internal
        // voxels, wider so that something is left): a random plane, random width.
        let mut contours: HashMap<(u32, [u32; 3]), u32> = HashMap::new();
        for level in 1..=depth {
            let m = 1u32 << level;
            let (p, widest) = if level == depth { (0.7, 12.0) } else { (0.3 * internal as u32 as f64, 30.0) };
            for z in 0..m {
                for y in 0..m {
                    for x in 0..m {
                        if grid.any(level, [x, y, z]) && rng.gen_bool(p) {
                            let normal = random_unit(&mut rng).map(|v| v as f32);
                            let centre = rng.gen_range(-8.0f32..8.0);
                            let half = rng.gen_range(0.5f32..widest);
                            let w = encode_contour(normal, centre - half, centre + half);
                            contours.insert((level, [x, y, z]), w);
                        }
                    }
                }
            }
        }
        let contour_at = |l: u32, c: [u32; 3]| contours.get(&(l, c)).copied();
        let leaf_contour = |c: [i64; 3]| contour_at(depth, [c[0] as u32, c[1] as u32, c[2] as u32]);
        let words = write_tree_with_contours(depth, &|l, c| grid.any(l, c), case % 2 == 1, &contour_at);
        let options = CastOptions::default();
        for _ in 0..4000 {
            let o: [f32; 3] = std::array::from_fn(|_| rng.gen_range(-0.5f32..3.5));
            let target: [f64; 3] = std::array::from_fn(|_| rng.gen_range(1.0..2.0));
            let dir: [f64; 3] = std::array::from_fn(|k| target[k] - o[k] as f64);
            let len = (dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2]).sqrt();
            let span = o.iter().map(|&v| (v as f64 - 1.5).powi(2)).sum::<f64>().sqrt() + 3f64.sqrt();
            let d32: [f32; 3] = std::array::from_fn(|k| (dir[k] / len * span) as f32);
            let r = cast_ray(&words, 0, &Ray::new(o, d32), &options).expect("cast");
            rays += 1;
            let of: [f64; 3] = o.map(|v| v as f64);
            let df: [f64; 3] = d32.map(|v| v as f64);

            // The model: walk the cells, first leaf with a non-empty interval.
            let tol_t = 1e-5;
            let mut first_robust: Option<([i64; 3], f64)> = None;
            let mut first_any: Option<([i64; 3], f64)> = None;
            dda_walk(&grid, of, df, &mut |c, _, _| {
                if !grid.occupied(c) {
                    return false;
                }
                let (a, b) = leaf_interval(depth, c, &contour_at, of, df);
                if first_any.is_none() && a <= b {
                    first_any = Some((c, a));
                }
                if b - a > tol_t {
                    first_robust = Some((c, a));
                    return true;
                }
                false
            });
            let got = r.hit.then(|| voxel_coords(r.pos, r.scale).map(|v| v as i64));
            if let Some(v) = got {
                hits += 1;
                if leaf_contour(v).is_some() {
                    contour_hits += 1;
                    // Did this hit need a contour rank > 0 (an earlier sibling with one)?
                    let c = (v[0] & 1) | (v[1] & 1) << 1 | (v[2] & 1) << 2;
                    let parent = v.map(|x| x & !1);
                    let earlier = (0..c).any(|s| {
                        let sib =
                            [parent[0] | (s & 1), parent[1] | ((s >> 1) & 1), parent[2] | ((s >> 2) & 1)];
                        grid.occupied(sib) && leaf_contour(sib).is_some()
                    });
                    ranked_hits += earlier as usize;
                }
            }
            let want = first_robust.or(first_any);
            let agree = match (got, want) {
                (Some(v), Some((c, t))) => v == c && (r.t as f64 - t).abs() <= 1e-4,
                (None, None) => true,
                _ => false,
            };
            if agree {
                continue;
            }
            let tie = match got {
                Some(v) if grid.occupied(v) => {
                    let (a, b) = leaf_interval(depth, v, &contour_at, of, df);
                    b - a >= -tol_t && first_robust.is_none_or(|(_, t)| a <= t + tol_t)
                }
                Some(_) => false,
                None => first_robust.is_none(),
            };
            if tie {
                ties += 1;
            } else {
                failures
                    .push(format!("case {case}: o={o:?} d={d32:?}: cast {got:?} t {}, model {want:?}", r.t));
            }
        }
    }
    println!(
        "contour rays {rays} hits {hits} (on a contour {contour_hits}, with contour rank > 0 {ranked_hits}) \
         ties {ties} failures {}",
        failures.len()
    );
    for f in failures.iter().take(10) {
        println!("  {f}");
    }
    assert!(failures.is_empty(), "{} rays disagree with the slab model", failures.len());
    assert!(ties * 100 < rays, "too many ties: {ties} of {rays}");
    assert!(contour_hits > 1000 && ranked_hits > 200, "contours barely exercised");
}

#[test]
fn contours_only_remove_geometry() {
    // With contours, the cast can only hit later (or miss): slabs shrink spans (§6.6).
    let depth = 4;
    let mut rng = Pcg64::seed_from_u64(55);
    let n = 1usize << depth;
    let occ: Vec<bool> = (0..n * n * n).map(|_| rng.gen_bool(0.2)).collect();
    let grid = Grid::new(depth, |[x, y, z]| occ[x as usize + n * (y as usize + n * z as usize)]);
    let mut table = HashMap::new();
    for (i, &occupied) in occ.iter().enumerate() {
        if occupied {
            let normal = random_unit(&mut rng).map(|v| v as f32);
            table.insert(i, encode_contour(normal, -2.0, 2.0));
        }
    }
    let words = write_tree_with_contours(depth, &|l, c| grid.any(l, c), false, &|l, [x, y, z]| {
        (l == depth).then(|| table.get(&(x as usize + n * (y as usize + n * z as usize))).copied()).flatten()
    });
    let on = CastOptions::default();
    let off = CastOptions { contours: false, ..on };
    let mut later = 0;
    for _ in 0..5000 {
        let o: [f32; 3] = std::array::from_fn(|_| rng.gen_range(-0.5f32..3.5));
        let d: [f32; 3] = std::array::from_fn(|k| rng.gen_range(1.0f32..2.0) - o[k]).map(|v| v * 3.0);
        let a = cast_ray(&words, 0, &Ray::new(o, d), &off).expect("cast");
        let b = cast_ray(&words, 0, &Ray::new(o, d), &on).expect("cast");
        assert!(b.t >= a.t, "contours moved a hit earlier: {} < {}", b.t, a.t);
        later += (b.t > a.t) as u32;
    }
    assert!(later > 500, "contours changed only {later} rays");
}
