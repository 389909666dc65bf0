//! The ESVO cast against an independent brute-force walk: an Amanatides–Woo DDA over a
//! dense occupancy grid of the same voxel set, in f64 (`raycast_util::dda_walk`).
//!
//! **Tie rule.** The cast works in f32 with the ε-fixed direction of spec §7.2 S1, so a
//! ray that passes through an edge or corner of the grid, or runs in a grid plane, may
//! legitimately hit a neighbour of the DDA's voxel. With `tol = max(1e-5 · edge, 2e-6)`
//! (the floor is about 16 ulps of a coordinate in [1,2), the resolution of the f32 cast),
//! let `B+` / `B-` be a cell box grown / shrunk by tol, and `T-` the first t at which the
//! segment enters the `B-` of an occupied cell (the first *robust* hit). A disagreement
//! is a **tie** when
//! - the cast hit an occupied voxel V whose `B+` the segment enters no later than `T-`
//!   (V is touched, within tol, no later than anything hit robustly), or
//! - the cast missed and no occupied cell is hit robustly (`T-` does not exist).
//!
//! Every other disagreement fails the test, ties must stay under 0.5 % of the rays, and
//! agreeing hits must agree in t (within the f32 error of the entry plane's t).

use crate::common::raycast as raycast_util;

use esvo::format::raycast::{cast_ray, voxel_coords, CastOptions, Ray};
use esvo::format::{Attributes, BuildOptions, VoxelSet};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use raycast_util::{cell_box, dda, dda_walk, segment_box, write_tree, Grid};

#[derive(Default, Debug)]
struct Stats {
    rays: usize,
    hits: usize,
    ties: usize,
    mismatches: Vec<String>,
}

fn unit(v: [f64; 3]) -> [f64; 3] {
    let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    [v[0] / l, v[1] / l, v[2] / l]
}

/// A random octree-space ray: origins inside and outside the cube, any direction, some
/// with ±0 components or axis-aligned; usually long enough to cross the whole cube in
/// t in [0,1], sometimes shorter (the cast clamps t to [0,1]).
/// With `aim`, every ray is aimed at a random point of that box instead.
fn random_ray(rng: &mut Pcg64, aim: Option<([f64; 3], [f64; 3])>) -> ([f32; 3], [f32; 3]) {
    let inside = rng.gen_bool(0.4);
    let o: [f32; 3] = if inside {
        std::array::from_fn(|_| rng.gen_range(1.0f32..2.0))
    } else {
        std::array::from_fn(|_| rng.gen_range(-0.5f32..3.5))
    };
    let mut dir = if aim.is_some() || (!inside && rng.gen_bool(0.6)) {
        // Aim at a point of the cube (or of `aim`) so that outside rays hit often.
        let (lo, hi) = aim.unwrap_or(([1.0; 3], [2.0; 3]));
        let target: [f64; 3] = std::array::from_fn(|a| rng.gen_range(lo[a]..hi[a]));
        unit(std::array::from_fn(|a| target[a] - o[a] as f64))
    } else {
        loop {
            let v: [f64; 3] = std::array::from_fn(|_| rng.gen_range(-1.0..1.0));
            let l2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
            if l2 > 1e-4 && l2 <= 1.0 {
                break unit(v);
            }
        }
    };
    // Zero one or two components (with a random sign of zero) on a quarter of the rays.
    if rng.gen_bool(0.25) {
        let keep = rng.gen_range(0..3);
        let zero_both = rng.gen_bool(0.4);
        for (a, da) in dir.iter_mut().enumerate() {
            if a != keep && (zero_both || a == (keep + 1) % 3) {
                *da = if rng.gen_bool(0.5) { 0.0 } else { -0.0 };
            }
        }
        if dir[keep] == 0.0 {
            dir[keep] = 1.0;
        }
        let signs: [f64; 3] = std::array::from_fn(|a| dir[a].signum());
        let u = unit(dir);
        dir = std::array::from_fn(|a| if dir[a] == 0.0 { 0.0f64.copysign(signs[a]) } else { u[a] });
    }
    let dist = o.iter().map(|&v| (v as f64 - 1.5).powi(2)).sum::<f64>().sqrt();
    let mut len = dist + 3f64.sqrt();
    if rng.gen_bool(0.1) {
        len *= rng.gen_range(0.05..1.0);
    }
    let d: [f32; 3] = std::array::from_fn(|a| (dir[a] * len) as f32);
    (o, d)
}

fn grown(lo: [f64; 3], hi: [f64; 3], by: f64) -> ([f64; 3], [f64; 3]) {
    (std::array::from_fn(|a| lo[a] - by), std::array::from_fn(|a| hi[a] + by))
}

/// Where the ESVO words of a case come from.
#[derive(Clone, Copy)]
enum Tree {
    /// The tests' own writer (`raycast_util::write_tree`); true: far pointers everywhere.
    Writer(bool),
    /// The crate's builder (`esvo::format::build`) with this block size in dwords.
    Builder(u32),
}

/// The grid's voxels through the crate's builder.
fn build_octree(grid: &Grid, block_dwords: u32) -> esvo::format::Octree {
    let n = grid.n;
    let mut coords = Vec::new();
    for z in 0..n {
        for y in 0..n {
            for x in 0..n {
                if grid.occupied([x as i64, y as i64, z as i64]) {
                    coords.push([x, y, z]);
                }
            }
        }
    }
    let set = VoxelSet::from_coords(grid.depth, coords, Attributes::default());
    let options = BuildOptions { block_dwords, ..BuildOptions::default() };
    esvo::format::build(&set, &options).expect("build")
}

struct Case<'a> {
    name: String,
    grid: &'a Grid,
    tree: Tree,
    rays: usize,
    seed: u64,
    aim: Option<([f64; 3], [f64; 3])>,
    /// Move the origin onto a grid plane on every axis where the direction is ±0: the
    /// ray then runs inside that plane, the hardest case for the ε fix.
    snap: bool,
}

fn check_case(case: &Case, stats: &mut Stats) {
    let Case { ref name, grid, tree, rays, seed, aim, snap } = *case;
    let (words, root) = match tree {
        Tree::Writer(force_far) => (write_tree(grid.depth, &|l, c| grid.any(l, c), force_far), 0),
        Tree::Builder(block_dwords) => {
            let built = build_octree(grid, block_dwords);
            (built.words, built.root)
        }
    };
    let n = grid.n;
    let edge = 1.0 / n as f64;
    let tol = (1e-5 * edge).max(2e-6);
    let leaf_scale = 23 - grid.depth;
    let options = CastOptions { contours: false, ..CastOptions::default() };
    let mut rng = Pcg64::seed_from_u64(seed);
    for _ in 0..rays {
        let (mut o32, d32) = random_ray(&mut rng, aim);
        if snap {
            for a in 0..3 {
                if d32[a] == 0.0 {
                    o32[a] = 1.0 + (rng.gen_range(0..=n) as f32) / n as f32;
                }
            }
        }
        let r = cast_ray(&words, root, &Ray::new(o32, d32), &options).expect("well-formed tree");
        let o: [f64; 3] = std::array::from_fn(|a| o32[a] as f64);
        let d: [f64; 3] = std::array::from_fn(|a| d32[a] as f64);
        let want = dda(grid, o, d);
        stats.rays += 1;
        let got = r.hit.then(|| {
            assert_eq!(r.scale, leaf_scale, "{name}: hit above the leaves without LOD: {r:?}");
            let v = voxel_coords(r.pos, r.scale);
            [v[0] as i64, v[1] as i64, v[2] as i64]
        });
        if let Some(v) = got {
            assert!(grid.occupied(v), "{name}: hit an empty voxel {v:?}, ray o={o32:?} d={d32:?}");
            stats.hits += 1;
        }
        if got == want.map(|h| h.cell) {
            if let Some(h) = want {
                // t of the entry plane in f32: cancellation in pos·coef - o·coef costs about
                // ulp(2)/|d_axis|.
                let bound = match h.axis {
                    Some(k) => 1e-6 / d[k].abs() + 1e-7,
                    None => 1e-7,
                };
                assert!(
                    (r.t as f64 - h.t).abs() <= bound,
                    "{name}: t {} vs DDA {} (bound {bound:e}), o={o32:?} d={d32:?}",
                    r.t,
                    h.t
                );
            }
            continue;
        }
        // Disagreement: apply the tie rule.
        let first_robust = dda_walk(grid, o, d, &mut |c, _, _| {
            if !grid.occupied(c) {
                return false;
            }
            let (lo, hi) = cell_box(n, c);
            let (lo, hi) = grown(lo, hi, -tol);
            segment_box(o, d, lo, hi, 0.0, 1.0).is_some()
        })
        .map(|h| {
            let (lo, hi) = cell_box(n, h.cell);
            let (lo, hi) = grown(lo, hi, -tol);
            segment_box(o, d, lo, hi, 0.0, 1.0).unwrap_or(f64::INFINITY)
        });
        let tie = match got {
            Some(v) => {
                let (lo, hi) = cell_box(n, v);
                let (lo, hi) = grown(lo, hi, tol);
                match segment_box(o, d, lo, hi, 0.0, 1.0) {
                    Some(t_touch) => first_robust.is_none_or(|t_robust| t_touch <= t_robust + 1e-12),
                    None => false,
                }
            }
            None => first_robust.is_none(),
        };
        if tie {
            stats.ties += 1;
        } else {
            stats.mismatches.push(format!(
                "{name}: o={o32:?} d={d32:?}: ESVO {:?} (t {}), DDA {:?}",
                got,
                r.t,
                want.map(|h| (h.cell, h.t))
            ));
        }
    }
}

fn report(stats: &Stats) {
    println!(
        "rays {} hits {} ties {} ({:.3} %) mismatches {}",
        stats.rays,
        stats.hits,
        stats.ties,
        100.0 * stats.ties as f64 / stats.rays as f64,
        stats.mismatches.len()
    );
    for m in stats.mismatches.iter().take(10) {
        println!("  {m}");
    }
    assert!(stats.mismatches.is_empty(), "{} rays disagree beyond a tie", stats.mismatches.len());
    assert!(stats.ties * 200 < stats.rays, "too many ties: {} of {}", stats.ties, stats.rays);
    // The comparison means something only if many rays hit.
    assert!(stats.hits * 4 > stats.rays, "only {} of {} rays hit", stats.hits, stats.rays);
}

#[test]
fn random_voxel_sets_depth_3_to_7() {
    let mut stats = Stats::default();
    let mut rng = Pcg64::seed_from_u64(0xE5F0_0001);
    for case in 0..20u64 {
        let depth = 3 + (case % 5) as u32;
        let density = [0.002, 0.02, 0.1, 0.3][(case / 5) as usize % 4];
        let seed: u64 = rng.gen();
        let mut cell_rng = Pcg64::seed_from_u64(seed);
        let n = 1usize << depth;
        let occupancy: Vec<bool> = (0..n * n * n).map(|_| cell_rng.gen_bool(density)).collect();
        let grid = Grid::new(depth, |[x, y, z]| occupancy[x as usize + n * (y as usize + n * z as usize)]);
        if grid.count() == 0 {
            continue;
        }
        let rays = 8000;
        let name = format!("random d{depth} p{density} #{case}");
        check_case(
            &Case {
                name,
                grid: &grid,
                tree: match case % 3 {
                    0 => Tree::Writer(true),
                    1 => Tree::Builder(64),
                    _ => Tree::Builder(esvo::format::builder::DEFAULT_BLOCK_DWORDS),
                },
                rays,
                seed: seed ^ 1,
                aim: None,
                snap: false,
            },
            &mut stats,
        );
    }
    report(&stats);
}

#[test]
fn structured_voxel_sets() {
    let mut stats = Stats::default();
    for depth in [4u32, 6, 7] {
        let n = (1u32 << depth) as f64;
        // A sphere shell about one voxel thick.
        let shell = Grid::new(depth, |c| {
            let r = c.iter().map(|&v| ((v as f64 + 0.5) / n - 0.5).powi(2)).sum::<f64>().sqrt();
            (r - 0.35).abs() < 0.6 / n
        });
        let name = format!("shell d{depth}");
        check_case(
            &Case {
                name,
                grid: &shell,
                tree: Tree::Builder(4096),
                rays: 8000,
                seed: 100 + depth as u64,
                aim: None,
                snap: false,
            },
            &mut stats,
        );
        // A floor slab plus a column: large empty regions next to solid ones.
        let floor = Grid::new(depth, |[x, y, z]| {
            let m = 1u32 << depth;
            y < m / 4 || (x > m / 3 && x < m / 2 && z > m / 3 && z < m / 2)
        });
        let name = format!("floor d{depth}");
        check_case(
            &Case {
                name,
                grid: &floor,
                tree: Tree::Writer(depth == 6),
                rays: 8000,
                seed: 200 + depth as u64,
                aim: None,
                snap: false,
            },
            &mut stats,
        );
        // A single voxel, rays aimed at it and its neighbours: hits and near misses.
        let cell = [1u32, (1 << depth) - 2, 1];
        let single = Grid::new(depth, |c| c == cell);
        let (lo, hi) = cell_box(single.n, [cell[0] as i64 - 1, cell[1] as i64 - 1, cell[2] as i64 - 1]);
        let aim = Some((lo, std::array::from_fn(|a| hi[a] + 2.0 / n)));
        let mut lone = Stats::default();
        let name = format!("single d{depth}");
        check_case(
            &Case {
                name,
                grid: &single,
                tree: Tree::Builder(64),
                rays: 1000,
                seed: 300 + depth as u64,
                aim,
                snap: false,
            },
            &mut lone,
        );
        println!("single d{depth}: rays {} hits {} ties {}", lone.rays, lone.hits, lone.ties);
        assert!(lone.mismatches.is_empty(), "{:?}", lone.mismatches);
        assert!(lone.ties * 200 < lone.rays && lone.hits * 20 > lone.rays);
    }
    report(&stats);
}

#[test]
fn tree_writer_matches_the_grid() {
    // Sanity check of the test's own tree writer: a ray cast straight down every column
    // of a depth-3 grid from above hits the topmost occupied cell of that column.
    let depth = 3;
    let grid = Grid::new(depth, |[x, y, z]| (x * 7 + y * 3 + z * 5) % 4 == 0);
    let words = write_tree(depth, &|l, c| grid.any(l, c), true);
    for x in 0..8u32 {
        for z in 0..8u32 {
            let o = [1.0 + (x as f32 + 0.5) / 8.0, 2.5, 1.0 + (z as f32 + 0.5) / 8.0];
            let r =
                cast_ray(&words, 0, &Ray::new(o, [0.0, -2.0, 0.0]), &CastOptions::default()).expect("cast");
            let top = (0..8u32).rev().find(|&y| grid.occupied([x as i64, y as i64, z as i64]));
            match top {
                Some(y) => {
                    assert!(r.hit);
                    assert_eq!(voxel_coords(r.pos, r.scale), [x, y, z]);
                }
                None => assert!(!r.hit),
            }
        }
    }
}

#[test]
fn rays_inside_grid_planes() {
    // Axis-aligned and ±0 rays that run exactly in a grid plane: the DDA and the ε-fixed
    // cast may pick either side, so ties are expected here (no 0.5 % bound); anything
    // that is not a tie still fails.
    let depth = 5;
    let mut cell_rng = Pcg64::seed_from_u64(77);
    let n = 1usize << depth;
    let occupancy: Vec<bool> = (0..n * n * n).map(|_| cell_rng.gen_bool(0.05)).collect();
    let grid = Grid::new(depth, |[x, y, z]| occupancy[x as usize + n * (y as usize + n * z as usize)]);
    let mut stats = Stats::default();
    let name = "grid planes".to_string();
    check_case(
        &Case { name, grid: &grid, tree: Tree::Writer(false), rays: 8000, seed: 78, aim: None, snap: true },
        &mut stats,
    );
    println!("grid planes: rays {} hits {} ties {}", stats.rays, stats.hits, stats.ties);
    for m in stats.mismatches.iter().take(10) {
        println!("  {m}");
    }
    assert!(stats.mismatches.is_empty(), "{} rays disagree beyond a tie", stats.mismatches.len());
    assert!(stats.ties > 0, "the snapped rays should produce some ties");
}

/// The built-in scenes at small depth, as dense grids.
fn scene_grid(name: &str, depth: u32) -> Grid {
    let scene = esvo::scene::by_name(name, depth).expect("built-in scene");
    let n = 1usize << depth;
    let mut occ = vec![false; n * n * n];
    scene
        .visit(&mut |v| {
            let [x, y, z] = esvo::format::morton_decode(v.morton);
            occ[x as usize + n * (y as usize + n * z as usize)] = true;
            Ok(())
        })
        .expect("scene voxels");
    Grid::new(depth, |[x, y, z]| occ[x as usize + n * (y as usize + n * z as usize)])
}

#[test]
fn builtin_scenes_small_depth() {
    let mut stats = Stats::default();
    // Each scene through the builder (default blocks, or tiny 64-dword blocks that force
    // many blocks and far pointers) and through the tests' own writer.
    const DEFAULT: u32 = esvo::format::builder::DEFAULT_BLOCK_DWORDS;
    for (name, depth, tree) in [
        ("default", 6, Tree::Builder(DEFAULT)),
        ("default", 7, Tree::Builder(64)),
        ("default", 7, Tree::Writer(false)),
        ("sphere", 7, Tree::Builder(DEFAULT)),
        ("wall", 6, Tree::Builder(64)),
        ("checkerboard", 4, Tree::Builder(DEFAULT)),
        ("full-cube", 3, Tree::Builder(64)),
        ("one-voxel", 5, Tree::Builder(DEFAULT)),
        ("far-pointers", 7, Tree::Builder(DEFAULT)),
        ("far-pointers", 7, Tree::Writer(true)),
    ] {
        let grid = scene_grid(name, depth);
        assert!(grid.count() > 0, "{name} is empty");
        let mut case_stats = Stats::default();
        let case = Case {
            name: format!("{name} d{depth}"),
            grid: &grid,
            tree,
            rays: 5000,
            seed: depth as u64 * 31 + name.len() as u64,
            aim: None,
            snap: false,
        };
        check_case(&case, &mut case_stats);
        println!(
            "{name} d{depth}: rays {} hits {} ties {}",
            case_stats.rays, case_stats.hits, case_stats.ties
        );
        stats.rays += case_stats.rays;
        stats.hits += case_stats.hits;
        stats.ties += case_stats.ties;
        stats.mismatches.extend(case_stats.mismatches);
    }
    report(&stats);
}

#[test]
fn result_does_not_depend_on_the_layout() {
    // The same voxel set laid out three ways (the builder with default and with tiny
    // blocks, and the tests' writer with far pointers everywhere): everything but the
    // node index must be bit-identical, since the cast sees the same masks in the same
    // order.
    let grid = scene_grid("default", 7);
    let a = build_octree(&grid, esvo::format::builder::DEFAULT_BLOCK_DWORDS);
    let b = build_octree(&grid, 64);
    let c = write_tree(grid.depth, &|l, cc| grid.any(l, cc), true);
    assert!(b.blocks.len() > 1, "tiny blocks should give several blocks");
    let options = CastOptions::default();
    let mut rng = Pcg64::seed_from_u64(4242);
    for _ in 0..5000 {
        let (o, d) = random_ray(&mut rng, None);
        let ray = Ray::new(o, d);
        let ra = cast_ray(&a.words, a.root, &ray, &options).expect("cast");
        let rb = cast_ray(&b.words, b.root, &ray, &options).expect("cast");
        let rc = cast_ray(&c, 0, &ray, &options).expect("cast");
        for r in [rb, rc] {
            assert_eq!(ra.t.to_bits(), r.t.to_bits());
            assert_eq!(ra.pos.map(f32::to_bits), r.pos.map(f32::to_bits));
            assert_eq!(
                (ra.hit, ra.child, ra.scale, ra.iterations, ra.counters),
                (r.hit, r.child, r.scale, r.iterations, r.counters)
            );
        }
    }
}
