//! Editing against a dense grid: random edits (mixed operations and brushes, overlapping,
//! on brick and block boundaries and across the cube's faces) go to the overlay and to a
//! dense reference grid rasterised independently from the brush rules of
//! `docs/EDITING.md`; octree ∘ overlay, then the flushed octree, must match it voxel for
//! voxel and attribute for attribute.

use esvo::edit::{base_attributes, memory_bytes, stored_of, Edit, EditError, EditedOctree, Op, Shape, Stamp};
use esvo::format::{
    build, morton_decode, morton_encode, AttributeMode, Attributes, BuildError, BuildOptions, Cube,
    SourceNode, StoredAttr, ValidOctree, VoxelSource,
};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use std::sync::Arc;

/// A dense voxel grid of attributes.
struct Dense {
    depth: u32,
    n: i64,
    cells: Vec<Option<Attributes>>,
}

impl Dense {
    fn idx(&self, v: [i64; 3]) -> Option<usize> {
        v.iter().all(|c| (0..self.n).contains(c)).then(|| ((v[2] * self.n + v[1]) * self.n + v[0]) as usize)
    }
}

/// A source with leaves at any level (some above full depth), in pre-order.
struct Nodes(u32, Vec<SourceNode>);

impl VoxelSource for Nodes {
    fn depth(&self) -> u32 {
        self.0
    }
    fn visit(
        &self,
        _: &mut dyn FnMut(esvo::format::LeafVoxel) -> Result<(), BuildError>,
    ) -> Result<(), BuildError> {
        Err(BuildError::Source("adaptive only".into()))
    }
    fn visit_nodes(
        &self,
        sink: &mut dyn FnMut(SourceNode) -> Result<(), BuildError>,
    ) -> Result<(), BuildError> {
        self.1.iter().try_for_each(|n| sink(*n))
    }
}

fn attr(rng: &mut impl Rng) -> Attributes {
    let n = [rng.gen_range(-1.0f32..1.0), rng.gen_range(-1.0f32..1.0), rng.gen_range(0.1f32..1.0)];
    Attributes { rgba: [rng.gen(), rng.gen(), rng.gen(), 255], normal: n, material: rng.gen() }
}

/// A base octree: a shell, random voxels and a few leaves above full depth (one larger
/// than a brick), with many small blocks (far pointers across blocks).
fn base(depth: u32, mode: AttributeMode, seed: u64) -> ValidOctree {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    let n = 1u32 << depth;
    // Coarse leaves: one at level depth-4 (16³ at full depth: larger than a brick), two at
    // depth-2 (4³); the other voxels avoid them.
    let top = (1u32 << (depth - 2)) - 1;
    let coarse = [
        ((depth - 4).max(1), 0u64),
        (depth - 2, morton_encode(top, 1, top - 1)),
        (depth - 2, morton_encode(1, top, top)),
    ];
    let inside_coarse = |m: u64| coarse.iter().any(|&(l, c)| m >> (3 * (depth - l)) == c);
    let mut nodes = Vec::new();
    for &(level, code) in &coarse {
        nodes.push(SourceNode { level, code, leaf: Some(attr(&mut rng)), contour: None });
    }
    let c = n as f32 / 2.0;
    for z in 0..n {
        for y in 0..n {
            for x in 0..n {
                let d = ((x as f32 + 0.5 - c).powi(2)
                    + (y as f32 + 0.5 - c).powi(2)
                    + (z as f32 + 0.5 - c).powi(2))
                .sqrt();
                let m = morton_encode(x, y, z);
                if ((d - c * 0.7).abs() < 1.0 || rng.gen_bool(0.02)) && !inside_coarse(m) {
                    nodes.push(SourceNode {
                        level: depth,
                        code: m,
                        leaf: Some(attr(&mut rng)),
                        contour: None,
                    });
                }
            }
        }
    }
    nodes.sort_by_key(|s| (s.code << (3 * (depth - s.level)), s.level));
    let options = BuildOptions {
        attributes: mode,
        cube: Cube { origin: [-2.0, 1.0, 3.0], size: 8.0 },
        source_name: "edit-test".into(),
        block_dwords: 64,
    };
    let tree = build(&Nodes(depth, nodes), &options).unwrap();
    assert!(depth < 6 || tree.blocks.len() > 1, "the test wants several blocks");
    tree.into_valid().unwrap()
}

/// The octree's leaves into a dense grid, decoded so that they re-encode exactly.
fn dense_of(tree: &ValidOctree) -> Dense {
    let n = 1i64 << tree.depth;
    let mut d = Dense { depth: tree.depth, n, cells: vec![None; (n * n * n) as usize] };
    tree.for_each_leaf(|v| {
        let a = v.attr.map(|a| base_attributes(&a)).unwrap_or_default();
        let s = 3 * (tree.depth - v.level);
        for i in 0..1u64 << s {
            let c = morton_decode(v.morton << s | i).map(|c| c as i64);
            let k = d.idx(c).unwrap();
            assert!(d.cells[k].is_none(), "voxel {c:?} twice");
            d.cells[k] = Some(a);
        }
    })
    .unwrap();
    d
}

/// The reference rasteriser: every voxel whose centre is inside the shape (brute force
/// over the bounding box), clipped voxels counted.
fn reference_apply(d: &mut Dense, cube: &Cube, e: &Edit) -> (u64, u64) {
    let scale = d.n as f64 / cube.size as f64;
    let q =
        |p: [f32; 3]| -> [f64; 3] { std::array::from_fn(|a| (p[a] as f64 - cube.origin[a] as f64) * scale) };
    let mut covered: Vec<([i64; 3], [f32; 3], Option<Attributes>)> = Vec::new();
    match &e.shape {
        Shape::Voxel(p) => covered.push((q(*p).map(|c| c.floor() as i64), e.attr.normal, None)),
        Shape::Sphere { center, radius } => {
            let c = q(*center);
            let r = *radius as f64 * scale;
            let lo = c.map(|v| (v - r - 2.0).floor() as i64);
            let hi = c.map(|v| (v + r + 2.0).ceil() as i64);
            for z in lo[2]..=hi[2] {
                for y in lo[1]..=hi[1] {
                    for x in lo[0]..=hi[0] {
                        let dv = [x as f64 + 0.5 - c[0], y as f64 + 0.5 - c[1], z as f64 + 0.5 - c[2]];
                        if dv[0] * dv[0] + dv[1] * dv[1] + dv[2] * dv[2] <= r * r {
                            let l = (dv[0] * dv[0] + dv[1] * dv[1] + dv[2] * dv[2]).sqrt();
                            let nrm = if l > 0.0 { dv.map(|v| (v / l) as f32) } else { [0.0, 0.0, 1.0] };
                            covered.push(([x, y, z], nrm, None));
                        }
                    }
                }
            }
        }
        Shape::Box { min, max } => {
            let (a, b) = (q(*min), q(*max));
            let centre: [f64; 3] = std::array::from_fn(|k| (a[k] + b[k]) * 0.5);
            let half: [f64; 3] = std::array::from_fn(|k| ((b[k] - a[k]) * 0.5).max(1e-9));
            let lo = a.map(|v| v.floor() as i64 - 1);
            let hi = b.map(|v| v.ceil() as i64 + 1);
            for z in lo[2]..=hi[2] {
                for y in lo[1]..=hi[1] {
                    for x in lo[0]..=hi[0] {
                        let p = [x as f64 + 0.5, y as f64 + 0.5, z as f64 + 0.5];
                        if (0..3).all(|k| a[k] <= p[k] && p[k] <= b[k]) {
                            let rel: [f64; 3] = std::array::from_fn(|k| (p[k] - centre[k]) / half[k]);
                            let axis = (0..3).max_by(|&i, &j| rel[i].abs().total_cmp(&rel[j].abs())).unwrap();
                            let mut nrm = [0.0; 3];
                            nrm[axis] = if rel[axis] < 0.0 { -1.0 } else { 1.0 };
                            covered.push(([x, y, z], nrm, None));
                        }
                    }
                }
            }
        }
        Shape::Stamp { stamp, at } => {
            let o = q(*at).map(|c| c.floor() as i64);
            for (s, a) in stamp.voxels() {
                covered.push((
                    [o[0] + s[0] as i64, o[1] + s[1] as i64, o[2] + s[2] as i64],
                    a.normal,
                    Some(*a),
                ));
            }
        }
    }
    let (mut inside, mut clipped) = (0, 0);
    for (v, nrm, sa) in covered {
        let Some(k) = d.idx(v) else {
            clipped += 1;
            continue;
        };
        inside += 1;
        d.cells[k] = match e.op {
            Op::Union => Some(sa.unwrap_or(Attributes { normal: nrm, ..e.attr })),
            Op::Subtract => None,
            Op::Paint => d.cells[k].map(|b| Attributes { rgba: sa.map_or(e.attr.rgba, |a| a.rgba), ..b }),
        };
    }
    (inside, clipped)
}

/// A random edit in world units near brick/block boundaries and the cube's faces.
fn random_edit(rng: &mut impl Rng, cube: &Cube, n: i64, stamp: &Arc<Stamp>) -> Edit {
    let vs = cube.size / n as f32;
    // Positions snap to multiples of 8 voxels (brick boundaries) or to the faces half the time.
    let coord = |rng: &mut dyn rand::RngCore, a: usize| -> f32 {
        let v = match rng.gen_range(0..4) {
            0 => (rng.gen_range(0..=n / 8) * 8) as f32 + rng.gen_range(-1.0..1.0),
            1 => [0.0, n as f32][rng.gen_range(0..2)] + rng.gen_range(-3.0..3.0),
            _ => rng.gen_range(-2.0..n as f32 + 2.0),
        };
        cube.origin[a] + v * vs
    };
    let p: [f32; 3] = std::array::from_fn(|a| coord(rng, a));
    let shape = match rng.gen_range(0..10) {
        0..=3 => Shape::Sphere { center: p, radius: rng.gen_range(0.0..5.0) * vs },
        4..=6 => {
            let ext: [f32; 3] = std::array::from_fn(|_| rng.gen_range(0.0..6.0) * vs);
            Shape::Box { min: p, max: std::array::from_fn(|a| p[a] + ext[a]) }
        }
        7..=8 => Shape::Voxel(p),
        _ => Shape::Stamp { stamp: stamp.clone(), at: p },
    };
    let a = attr(rng);
    match rng.gen_range(0..3) {
        0 => Edit::fill(shape, a),
        1 => Edit::carve(shape),
        _ => Edit::paint(shape, a.rgba),
    }
}

fn small_stamp(rng: &mut impl Rng) -> Arc<Stamp> {
    let mut v = Vec::new();
    for z in 0..3u32 {
        for y in 0..4u32 {
            for x in 0..5u32 {
                if rng.gen_bool(0.6) {
                    v.push(([x, y, z], attr(rng)));
                }
            }
        }
    }
    Arc::new(Stamp::new(v).unwrap())
}

/// Mismatches of octree ∘ overlay against the reference: attributes exactly, or (after
/// a flush, when the octree's values come from the stored ones) as the octree would store them.
fn overlay_mismatches(ed: &EditedOctree, d: &Dense, stored: bool) -> usize {
    let mode = ed.base().attributes.mode();
    let q = |a: Option<Attributes>| -> Option<StoredAttr> { a.as_ref().map(|a| stored_of(mode, a)) };
    let mut bad = 0;
    for z in 0..d.n {
        for y in 0..d.n {
            for x in 0..d.n {
                let got = ed.voxel([x as u32, y as u32, z as u32]).unwrap();
                let want = d.cells[d.idx([x, y, z]).unwrap()];
                if if stored { q(got) != q(want) } else { got != want } {
                    bad += 1;
                }
            }
        }
    }
    bad
}

/// A built octree's leaves as stored (dense).
fn stored_dense(tree: &ValidOctree) -> Vec<Option<StoredAttr>> {
    let n = 1i64 << tree.depth;
    let mut cells = vec![None; (n * n * n) as usize];
    tree.for_each_leaf(|v| {
        let s = 3 * (tree.depth - v.level);
        for i in 0..1u64 << s {
            let c = morton_decode(v.morton << s | i).map(|c| c as i64);
            cells[((c[2] * n + c[1]) * n + c[0]) as usize] = Some(v.attr.expect("leaf attributes"));
        }
    })
    .unwrap();
    cells
}

/// Mismatches of a built octree's leaves (as stored) against the reference (quantised).
fn octree_mismatches(tree: &ValidOctree, d: &Dense) -> usize {
    let mode = tree.attributes.mode();
    let got = stored_dense(tree);
    got.iter().zip(&d.cells).filter(|(g, e)| **g != e.as_ref().map(|a| stored_of(mode, a))).count()
}

/// Rounds of `per_round` random edits in batches, with a flush after each round; every
/// stage compared with the dense grid. Returns the number of edits applied.
fn differential(mode: AttributeMode, seed: u64, rounds: usize, per_round: usize) -> usize {
    differential_with(Flush::Full, 6, mode, seed, rounds, per_round)
}

/// How a round's edits are merged.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Flush {
    /// The whole octree rebuilt.
    Full,
    /// Only the subtrees around edited bricks, into free space; the octree is repacked
    /// at the end.
    Incremental,
}

/// The counts an incremental flush keeps are those validation finds.
fn assert_counts(tree: &ValidOctree) {
    let s = tree.summary();
    assert_eq!(
        (tree.stats.nodes, tree.stats.leaves, tree.stats.far_pointers, tree.stats.blocks),
        (s.nodes, s.leaves, s.far_pointers, tree.blocks.len() as u64),
        "stats after a flush"
    );
}

/// Every voxel (internal ones with their LOD values too) as stored.
fn all_voxels(tree: &ValidOctree) -> Vec<(u32, u64, bool, Option<StoredAttr>)> {
    let mut v = Vec::new();
    tree.for_each_voxel(|r| v.push((r.level, r.morton, r.leaf, r.attr))).unwrap();
    v
}

/// A fresh build of the octree's leaves with the test's options.
fn fresh_build(tree: &ValidOctree) -> ValidOctree {
    let mut nodes = Vec::new();
    tree.for_each_leaf(|v| {
        let a = v.attr.map(|a| base_attributes(&a)).unwrap_or_default();
        nodes.push(SourceNode { level: v.level, code: v.morton, leaf: Some(a), contour: None });
    })
    .unwrap();
    let options = BuildOptions {
        attributes: tree.attributes.mode(),
        cube: tree.cube,
        source_name: "edit-test".into(),
        block_dwords: 64,
    };
    build(&Nodes(tree.depth, nodes), &options).unwrap().into_valid().unwrap()
}

fn differential_with(
    how: Flush,
    depth: u32,
    mode: AttributeMode,
    seed: u64,
    rounds: usize,
    per_round: usize,
) -> usize {
    let tree = base(depth, mode, seed);
    let cube = tree.cube;
    let mut dense = dense_of(&tree);
    assert_eq!(octree_mismatches(&tree, &dense), 0, "the exact decoding re-encodes the base");
    let mut ed = EditedOctree::new(tree).unwrap();
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed ^ 0x5eed);
    let stamp = small_stamp(&mut rng);
    let mut edits = 0;
    let (mut clipped_total, mut covered_total) = (0, 0);
    let (mut units, mut fallbacks) = (0u64, 0u64);
    for round in 0..rounds {
        let mut left = per_round;
        while left > 0 {
            let batch: Vec<Edit> = (0..left.min(rng.gen_range(1..64)))
                .map(|_| random_edit(&mut rng, &cube, dense.n, &stamp))
                .collect();
            left -= batch.len();
            let mut expect = (0, 0);
            for e in &batch {
                let (i, c) = reference_apply(&mut dense, &cube, e);
                expect.0 += i;
                expect.1 += c;
            }
            let r = ed.apply(&batch).unwrap();
            assert_eq!((r.voxels, r.clipped), expect, "covered and clipped voxels of a batch");
            covered_total += r.voxels;
            clipped_total += r.clipped;
            edits += batch.len();
        }
        assert_eq!(overlay_mismatches(&ed, &dense, round > 0), 0, "overlay, round {round}");
        match how {
            Flush::Full => {
                ed.flush().unwrap();
            }
            Flush::Incremental => {
                // The same edits flushed fully give the same stored values, LOD included.
                let mut full = ed.clone();
                full.flush().unwrap();
                let r = ed.flush_incremental().unwrap();
                assert_counts(ed.base());
                assert!(r.units > 0 || r.full, "{r:?}");
                assert_eq!(all_voxels(ed.base()), all_voxels(full.base()), "LOD values, round {round}");
                units += r.units;
                fallbacks += r.full as u64;
            }
        }
        assert!(ed.overlay().is_empty());
        assert_eq!(octree_mismatches(ed.base(), &dense), 0, "flushed octree, round {round}");
        assert_eq!(overlay_mismatches(&ed, &dense, true), 0, "queries after the flush, round {round}");
        // The flushed octree also survives the file round trip.
        let bytes = esvo::format::file::to_bytes(ed.base()).unwrap();
        let back = esvo::format::file::load_from_bytes(&bytes).unwrap();
        assert_eq!(octree_mismatches(&back, &dense), 0);
    }
    assert!(clipped_total > 0 && covered_total > 0, "edits crossed the cube's faces");
    if how == Flush::Incremental {
        assert!(units > fallbacks, "{units} units, {fallbacks} full rebuilds");
        let fresh = fresh_build(ed.base());
        let before = memory_bytes(ed.base());
        let r = ed.repack().unwrap();
        assert_counts(ed.base());
        assert_eq!(octree_mismatches(ed.base(), &dense), 0, "repacked octree");
        assert_eq!(all_voxels(ed.base()), all_voxels(&fresh), "repack is a fresh build");
        assert_eq!((r.bytes_before, r.bytes_after), (before, memory_bytes(ed.base())));
        let ratio = r.bytes_after as f64 / memory_bytes(&fresh) as f64;
        eprintln!(
            "depth {depth} {mode:?}: {units} units in {rounds} rounds; {before} bytes before repack, {} after, fresh build {} ({ratio:.3}x)",
            r.bytes_after,
            memory_bytes(&fresh)
        );
        assert!(ratio <= 1.1, "repack within 1.1x of a fresh build: {ratio}");
    }
    assert_eq!(dense.depth, ed.base().depth);
    edits
}

#[test]
fn random_edits_match_a_dense_grid_palette() {
    assert_eq!(differential(AttributeMode::Palette, 1, 10, 10_000), 100_000);
}

#[test]
fn random_edits_match_a_dense_grid_compact() {
    assert_eq!(differential(AttributeMode::Compact, 2, 4, 2500), 10_000);
}

#[test]
fn incremental_flushes_match_a_dense_grid_palette() {
    assert_eq!(differential_with(Flush::Incremental, 7, AttributeMode::Palette, 11, 10, 10_000), 100_000);
}

#[test]
fn incremental_flushes_match_a_dense_grid_compact() {
    assert_eq!(differential_with(Flush::Incremental, 7, AttributeMode::Compact, 12, 20, 100), 2000);
}

#[test]
fn incremental_flushes_at_depth_6_with_small_rounds() {
    assert_eq!(differential_with(Flush::Incremental, 6, AttributeMode::Palette, 13, 30, 20), 600);
}

#[test]
fn bad_brushes_are_refused_and_change_nothing() {
    let tree = base(6, AttributeMode::Palette, 3);
    let before = dense_of(&tree);
    let mut ed = EditedOctree::new(tree).unwrap();
    let ok = Edit::fill(Shape::Sphere { center: [2.0, 5.0, 7.0], radius: 1.0 }, Attributes::default());
    let bad = [
        (Shape::Sphere { center: [0.0; 3], radius: f32::NAN }, "not a finite number"),
        (Shape::Sphere { center: [0.0; 3], radius: -1.0 }, "negative"),
        (Shape::Sphere { center: [f32::INFINITY, 0.0, 0.0], radius: 1.0 }, "not a finite number"),
        (Shape::Box { min: [1.0; 3], max: [0.0, 2.0, 2.0] }, "axis x"),
        (Shape::Voxel([0.0, f32::NEG_INFINITY, 0.0]), "not a finite number"),
        (Shape::Sphere { center: [0.0; 3], radius: 1e9 }, "too large"),
    ];
    for (shape, needle) in bad {
        let e = ed.apply(&[ok.clone(), Edit::carve(shape)]).unwrap_err();
        assert!(e.to_string().contains(needle), "{e}");
        assert!(ed.overlay().is_empty(), "a refused batch applies nothing");
    }
    // Entirely outside: clipped, counted, nothing changes.
    let far = Edit::fill(Shape::Sphere { center: [100.0, 0.0, 0.0], radius: 0.5 }, Attributes::default());
    let r = ed.apply(&[far]).unwrap();
    assert_eq!(r.voxels, 0);
    assert!(r.clipped > 0);
    assert_eq!(overlay_mismatches(&ed, &before, false), 0);
    // Carving everything is refused at the flush (an ESVO file cannot be empty).
    ed.apply(&[Edit::carve(Shape::Box { min: [-100.0; 3], max: [100.0; 3] })]).unwrap();
    assert!(matches!(ed.flush(), Err(EditError::Empty)));
    assert_eq!(octree_mismatches(ed.base(), &before), 0, "the base is unchanged");
}

#[test]
fn single_voxel_api_and_world_queries() {
    let tree = base(6, AttributeMode::Palette, 4);
    let mut dense = dense_of(&tree);
    let cube = tree.cube;
    let mut ed = EditedOctree::new(tree).unwrap();
    let a = Attributes { rgba: [10, 20, 30, 255], normal: [0.0, 1.0, 0.0], material: 0 };
    let o = ed.overlay_mut();
    o.set_voxel([63, 0, 8], a).unwrap();
    o.clear_voxel([0, 0, 0]).unwrap();
    o.paint_voxel([1, 1, 1], [1, 2, 3, 4]).unwrap();
    assert!(o.set_voxel([64, 0, 0], a).is_err());
    let k = |d: &Dense, v: [i64; 3]| d.idx(v).unwrap();
    let (i0, i1, i2) = (k(&dense, [63, 0, 8]), k(&dense, [0, 0, 0]), k(&dense, [1, 1, 1]));
    dense.cells[i0] = Some(a);
    dense.cells[i1] = None;
    dense.cells[i2] = dense.cells[i2].map(|b| Attributes { rgba: [1, 2, 3, 4], ..b });
    assert_eq!(overlay_mismatches(&ed, &dense, false), 0);
    let vs = cube.size / 64.0;
    let world = |v: [f32; 3]| std::array::from_fn(|i| cube.origin[i] + (v[i] + 0.5) * vs);
    assert!(ed.occupied_world(world([63.0, 0.0, 8.0])).unwrap());
    assert!(!ed.occupied_world(world([0.0, 0.0, 0.0])).unwrap());
    assert!(!ed.occupied_world([1e6, 0.0, 0.0]).unwrap());
    assert!(ed.voxel_world([f32::NAN, 0.0, 0.0]).is_err());
    ed.flush().unwrap();
    assert_eq!(octree_mismatches(ed.base(), &dense), 0);
}

#[test]
fn overlay_cast_matches_the_flushed_octree() {
    let tree = base(6, AttributeMode::Palette, 5);
    let cube = tree.cube;
    let mut ed = EditedOctree::new(tree).unwrap();
    let mut rng = rand_pcg::Pcg64::seed_from_u64(55);
    let stamp = small_stamp(&mut rng);
    let edits: Vec<Edit> = (0..400).map(|_| random_edit(&mut rng, &cube, 64, &stamp)).collect();
    ed.apply(&edits).unwrap();
    let centre: [f32; 3] = std::array::from_fn(|a| cube.origin[a] + cube.size * 0.5);
    let rays: Vec<([f32; 3], [f32; 3])> = (0..3000)
        .map(|_| {
            let o: [f32; 3] = std::array::from_fn(|a| centre[a] + rng.gen_range(-1.5f32..1.5) * cube.size);
            let target: [f32; 3] =
                std::array::from_fn(|a| cube.origin[a] + rng.gen_range(0.0f32..1.0) * cube.size);
            (o, std::array::from_fn(|a| target[a] - o[a]))
        })
        .collect();
    let before: Vec<_> = rays.iter().map(|&(o, d)| ed.cast_world(o, d).unwrap()).collect();
    ed.flush().unwrap();
    let vs = cube.size as f64 / 64.0;
    let (mut hits, mut disagree) = (0, 0);
    for (&(o, d), b) in rays.iter().zip(&before) {
        let esvo = ed.base().cast_world(o, d, Default::default()).unwrap();
        let after = ed.cast_world(o, d).unwrap();
        assert_eq!(
            after.map(|h| h.voxel),
            b.map(|h| h.voxel),
            "the overlay cast is the same before and after the flush"
        );
        match b {
            Some(h) if esvo.hit => {
                hits += 1;
                if (h.t - esvo.t as f64).abs() > 1e-3 * vs {
                    disagree += 1;
                }
            }
            None if !esvo.hit => {}
            _ => disagree += 1,
        }
    }
    assert!(hits > 500, "{hits} hits");
    // Rays that graze an edge or corner may be decided differently by the two casts.
    assert!(disagree * 500 <= rays.len(), "{disagree} of {} rays disagree", rays.len());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// Short random edit lists at depth 4 (one brick spans half the cube): overlay and
    /// flush agree with the dense grid.
    #[test]
    fn short_edit_lists_match(seed in any::<u64>(), count in 1usize..40, compact in any::<bool>()) {
        let mode = if compact { AttributeMode::Compact } else { AttributeMode::Palette };
        let tree = base(4, mode, seed);
        let cube = tree.cube;
        let mut dense = dense_of(&tree);
        let mut ed = EditedOctree::new(tree).unwrap();
        let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
        let stamp = small_stamp(&mut rng);
        let edits: Vec<Edit> = (0..count).map(|_| random_edit(&mut rng, &cube, dense.n, &stamp)).collect();
        for e in &edits {
            reference_apply(&mut dense, &cube, e);
        }
        ed.apply(&edits).unwrap();
        prop_assert_eq!(overlay_mismatches(&ed, &dense, false), 0);
        match ed.flush() {
            Ok(_) => prop_assert_eq!(octree_mismatches(ed.base(), &dense), 0),
            Err(EditError::Empty) => prop_assert!(dense.cells.iter().all(|c| c.is_none())),
            Err(e) => prop_assert!(false, "flush failed: {}", e),
        }
    }
}

/// Incremental flushes leave free space between blocks; a dword hidden there (or a compact
/// base entry of a free slot) is refused by validation.
#[test]
fn free_space_is_zero_and_validated() {
    for mode in [AttributeMode::Palette, AttributeMode::Compact] {
        let tree = base(7, mode, 21);
        let cube = tree.cube;
        let mut ed = EditedOctree::new(tree).unwrap();
        let mut rng = rand_pcg::Pcg64::seed_from_u64(22);
        let stamp = small_stamp(&mut rng);
        let mut free = 0;
        for _ in 0..20 {
            let edits: Vec<Edit> = (0..5).map(|_| random_edit(&mut rng, &cube, 128, &stamp)).collect();
            ed.apply(&edits).unwrap();
            free = ed.flush_incremental().unwrap().free_dwords;
            if free > 0 {
                break;
            }
        }
        assert!(free > 0, "the flushes freed a block");
        let t = ed.base();
        let gap = t.blocks.windows(2).find(|w| w[1].start > w[0].start + w[0].len).expect("a gap");
        let at = (gap[0].start + gap[0].len) as usize;
        let mut bad = (**t).clone();
        bad.words[at] = 7;
        assert!(matches!(bad.validate(), Err(esvo::format::ValidateError::FreeSpace(d)) if d as usize == at));
        if t.attributes.compact().is_some() {
            let mut bad = (**t).clone();
            let slot = gap[1].start as usize / 2 - 1;
            bad.attributes.compact_mut().unwrap().base[slot] = 0;
            assert!(matches!(bad.validate(), Err(esvo::format::ValidateError::FreeSpace(_))));
        }
    }
}
