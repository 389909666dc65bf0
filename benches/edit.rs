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
//! Usage: `cargo bench --bench edit` (`ESVO_EDIT_ROUNDS`, default 1000, sets the rounds).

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

fn main() {
    let mut c = Criterion::default().configure_from_args();
    overlay(&mut c);
    flush(&mut c);
    c.final_summary();
    rounds_and_uploads();
}
