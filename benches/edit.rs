//! Editing benchmarks (docs/EDITING.md):
//!
//! - `overlay/*`: edit throughput into an empty overlay at depth 10, voxels per second, for
//!   a 1-voxel brush and spheres of radius 8 and 64 voxels (union);
//! - `flush/*`: one flush of a ~1000-voxel edit (a sphere of radius 6.2 voxels, 968
//!   voxels) into the `sphere` scene at depths 7 and 9: the flush rebuilds the whole tree,
//!   so its time follows the tree's size, not the edit's;
//! - after the timings, printed (not timed): the memory of an octree after rounds of edit
//!   and flush against a fresh build of the same voxels, and the bytes of changed bricks
//!   per edit (what a renderer that mirrors the overlay would upload).
//!
//! - then incremental flushes (`edit::flush_incremental`): the same kind of edit against
//!   the full flush at several depths, and memory after many incremental rounds against a
//!   fresh build, before and after `edit::repack`.
//!
//! Usage: `cargo bench --bench edit` (`ESVO_EDIT_ROUNDS`, default 1000, sets the rounds;
//! `ESVO_EDIT_ONLY_INCREMENTAL=1` runs only the incremental part, `ESVO_EDIT_DEPTHS` and
//! `ESVO_EDIT_INC_ROUNDS` size it).

use criterion::{Criterion, Throughput};
use esvo::edit::{Edit, EditedOctree, Overlay, Shape, BRICK_VOXELS};
use esvo::format::{build, Attributes, BuildOptions, Cube, LeafVoxel, ValidOctree, VoxelSet};
use rand::{Rng, SeedableRng};
use std::hint::black_box;

fn scene(depth: u32) -> ValidOctree {
    let s = esvo::scene::by_name("sphere", depth).expect("scene");
    let options = BuildOptions { cube: s.cube(), source_name: "sphere".into(), ..BuildOptions::default() };
    build(s.as_ref(), &options).expect("build").into_valid().expect("valid")
}

fn sphere_voxels(r: f32) -> Edit {
    // Depth 10 in a cube of size 1024: one world unit per voxel.
    Edit::fill(Shape::Sphere { center: [512.0; 3], radius: r }, Attributes::default())
}

fn overlay(c: &mut Criterion) {
    let cube = Cube { origin: [0.0; 3], size: 1024.0 };
    let mut g = c.benchmark_group("overlay");
    for (name, edit) in [
        ("voxel", Edit::fill(Shape::Voxel([512.5; 3]), Attributes::default())),
        ("sphere_r8", sphere_voxels(8.0)),
        ("sphere_r64", sphere_voxels(64.0)),
    ] {
        let mut o = Overlay::new(10, cube).expect("overlay");
        let n = o.apply(std::slice::from_ref(&edit)).expect("edit").voxels;
        g.throughput(Throughput::Elements(n));
        g.bench_function(name, |b| {
            b.iter(|| {
                let mut o = Overlay::new(10, cube).expect("overlay");
                black_box(o.apply(std::slice::from_ref(&edit)).expect("edit"))
            })
        });
    }
    g.finish();
}

fn flush(c: &mut Criterion) {
    let mut g = c.benchmark_group("flush");
    g.sample_size(10);
    for depth in [7, 9] {
        let tree = scene(depth);
        let cube = tree.cube;
        let vs = cube.size / (1u32 << depth) as f32;
        let centre: [f32; 3] = std::array::from_fn(|a| cube.origin[a] + cube.size * 0.5);
        let edit = Edit::fill(Shape::Sphere { center: centre, radius: 6.2 * vs }, Attributes::default());
        let mut ed = EditedOctree::new(tree).expect("editor");
        let n = ed.apply(std::slice::from_ref(&edit)).expect("edit").voxels;
        eprintln!("flush/depth{depth}: {n} edited voxels, {} leaves", ed.base().summary().leaves);
        g.throughput(Throughput::Elements(n));
        g.bench_function(format!("depth{depth}"), |b| {
            b.iter(|| black_box(esvo::edit::flush(ed.base(), ed.overlay()).expect("flush")))
        });
    }
    g.finish();
}

/// Bytes an octree holds: words plus compact arrays.
fn octree_bytes(t: &esvo::format::Octree) -> usize {
    let compact = t.attributes.compact().map_or(0, |c| c.base.len() * 4 + c.records.len() * 5);
    t.words.len() * 4 + t.blocks.len() * 8 + compact
}

fn rounds_and_uploads() {
    let rounds: usize = std::env::var("ESVO_EDIT_ROUNDS").ok().and_then(|v| v.parse().ok()).unwrap_or(1000);
    let depth = 7;
    let tree = scene(depth);
    let cube = tree.cube;
    let vs = cube.size / (1u32 << depth) as f32;
    let mut ed = EditedOctree::new(tree).expect("editor");
    let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
    let (mut changed_bricks, mut edits) = (0usize, 0usize);
    let t = std::time::Instant::now();
    for _ in 0..rounds {
        let p: [f32; 3] = std::array::from_fn(|a| cube.origin[a] + rng.gen_range(0.2..0.8) * cube.size);
        let r = rng.gen_range(0.5..4.0) * vs;
        let e = if rng.gen_bool(0.5) {
            Edit::carve(Shape::Sphere { center: p, radius: r })
        } else {
            Edit::fill(Shape::Sphere { center: p, radius: r }, Attributes::default())
        };
        ed.apply(&[e]).expect("edit");
        changed_bricks += ed.overlay_mut().take_changed().len();
        edits += 1;
        ed.flush().expect("flush");
    }
    let secs = t.elapsed().as_secs_f64();
    let edited = ed.base();
    // The same voxels from a plain list, built with default options.
    let voxels = edited
        .leaves()
        .expect("leaves")
        .into_iter()
        .map(|(morton, a)| LeafVoxel {
            morton,
            attr: a.map(|a| esvo::edit::base_attributes(&a)).unwrap_or_default(),
        })
        .collect();
    let options = BuildOptions { cube, ..BuildOptions::default() };
    let fresh = build(&VoxelSet::new(depth, voxels), &options).expect("fresh build");
    let (a, b) = (octree_bytes(edited), octree_bytes(&fresh));
    // A brick as a renderer mirrors it: three 512-bit masks and one 4-byte colour a voxel.
    let brick_bytes = 3 * 64 + BRICK_VOXELS * 4;
    println!(
        "rounds: {rounds} edit+flush rounds at depth {depth} in {secs:.2} s ({:.2} ms a round); \
         octree {a} bytes after them, fresh build of the same voxels {b} bytes: {:.3}x",
        secs * 1e3 / rounds as f64,
        a as f64 / b as f64
    );
    println!(
        "uploads: {:.2} changed bricks per edit = {:.0} bytes per edit ({brick_bytes} bytes a brick)",
        changed_bricks as f64 / edits as f64,
        changed_bricks as f64 / edits as f64 * brick_bytes as f64
    );
}

/// Median, minimum and maximum of `reps` timings of `f`, in milliseconds.
fn timed(reps: usize, mut f: impl FnMut()) -> (f64, f64, f64) {
    let mut t: Vec<f64> = (0..reps)
        .map(|_| {
            let s = std::time::Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    (t[t.len() / 2], t[0], t[t.len() - 1])
}

/// Incremental against full flush of the same ~1000-voxel edit (a sphere of radius 6.2
/// voxels off the centre, on the shell), repeated, at the depths of `ESVO_EDIT_DEPTHS`
/// (default 7,9,11); printed as medians with their spread and the ratio.
fn flush_incremental_vs_full() {
    let depths: Vec<u32> = std::env::var("ESVO_EDIT_DEPTHS")
        .unwrap_or_else(|_| "7,9,11".into())
        .split(',')
        .filter_map(|d| d.trim().parse().ok())
        .collect();
    for depth in depths {
        let tree = scene(depth);
        let cube = tree.cube;
        let vs = cube.size / (1u32 << depth) as f32;
        // A point of the sphere scene's shell: the edit changes voxels that exist.
        let leaf = tree.leaves().expect("leaves")[tree.summary().leaves as usize / 3].0;
        let v = esvo::format::morton_decode(leaf);
        let centre: [f32; 3] = std::array::from_fn(|a| cube.origin[a] + (v[a] as f32 + 0.5) * vs);
        let edit = Edit::fill(Shape::Sphere { center: centre, radius: 6.2 * vs }, Attributes::default());
        let mut ed = EditedOctree::new(tree).expect("editor");
        let n = ed.apply(std::slice::from_ref(&edit)).expect("edit").voxels;
        let leaves = ed.base().summary().leaves;
        let reps_full = if depth >= 11 { 3 } else { 5 };
        let inc = timed(9, || {
            black_box(esvo::edit::flush_incremental(ed.base(), ed.overlay()).expect("incremental"));
        });
        let full = timed(reps_full, || {
            black_box(esvo::edit::flush(ed.base(), ed.overlay()).expect("flush"));
        });
        let (_, r) = esvo::edit::flush_incremental(ed.base(), ed.overlay()).expect("incremental");
        let per_k = |ms: f64| ms * 1000.0 / n as f64;
        println!(
            "flush depth {depth} ({leaves} leaves, {n} edited voxels, {} units): incremental {:.2} ms \
             [{:.2}, {:.2}] = {:.2} ms per 1000 voxels; full {:.1} ms [{:.1}, {:.1}] = {:.1} ms per 1000 \
             voxels; full / incremental {:.1}x",
            r.units,
            inc.0,
            inc.1,
            inc.2,
            per_k(inc.0),
            full.0,
            full.1,
            full.2,
            per_k(full.0),
            full.0 / inc.0
        );
    }
}

/// `ESVO_EDIT_INC_ROUNDS` (default 10⁴) rounds of one random sphere edit and an
/// incremental flush at depth 7; memory against a fresh build before and after a repack.
fn incremental_rounds_and_repack() {
    let rounds: usize =
        std::env::var("ESVO_EDIT_INC_ROUNDS").ok().and_then(|v| v.parse().ok()).unwrap_or(10_000);
    let depth = 7;
    let tree = scene(depth);
    let cube = tree.cube;
    let vs = cube.size / (1u32 << depth) as f32;
    let mut ed = EditedOctree::new(tree).expect("editor");
    let mut rng = rand_pcg::Pcg64::seed_from_u64(8);
    let (mut units, mut full) = (0u64, 0u64);
    let t = std::time::Instant::now();
    for _ in 0..rounds {
        let p: [f32; 3] = std::array::from_fn(|a| cube.origin[a] + rng.gen_range(0.2..0.8) * cube.size);
        let r = rng.gen_range(0.5..4.0) * vs;
        let e = if rng.gen_bool(0.5) {
            Edit::carve(Shape::Sphere { center: p, radius: r })
        } else {
            Edit::fill(Shape::Sphere { center: p, radius: r }, Attributes::default())
        };
        ed.apply(&[e]).expect("edit");
        let rep = ed.flush_incremental().expect("flush");
        units += rep.units;
        full += rep.full as u64;
    }
    let secs = t.elapsed().as_secs_f64();
    let voxels = ed
        .base()
        .leaves()
        .expect("leaves")
        .into_iter()
        .map(|(morton, a)| LeafVoxel {
            morton,
            attr: a.map(|a| esvo::edit::base_attributes(&a)).unwrap_or_default(),
        })
        .collect();
    let options = BuildOptions { cube, ..BuildOptions::default() };
    let fresh = build(&VoxelSet::new(depth, voxels), &options).expect("fresh build");
    let fresh_bytes = esvo::edit::memory_bytes(&fresh);
    let blocks = ed.base().blocks.len();
    let rep = ed.repack().expect("repack");
    println!(
        "incremental rounds: {rounds} edit+flush rounds at depth {depth} in {secs:.2} s ({:.2} ms a round; \
         {units} units, {full} full rebuilds); before repack {} bytes in {blocks} blocks = {:.3}x a fresh \
         build ({fresh_bytes} bytes), after repack {} bytes = {:.3}x",
        secs * 1e3 / rounds as f64,
        rep.bytes_before,
        rep.bytes_before as f64 / fresh_bytes as f64,
        rep.bytes_after,
        rep.bytes_after as f64 / fresh_bytes as f64
    );
}

fn main() {
    let mut c = Criterion::default().configure_from_args();
    if std::env::var_os("ESVO_EDIT_ONLY_INCREMENTAL").is_none() {
        overlay(&mut c);
        flush(&mut c);
        c.final_summary();
        rounds_and_uploads();
    }
    flush_incremental_vs_full();
    incremental_rounds_and_repack();
}
