//! The builder on adaptive sources (spec §2, §4.5, §6): leaves at any level and contour
//! words on leaves and internal voxels. Trees are read back the way readers do (walk,
//! validate, ray cast) and compared with the source, with their fixed-depth expansion
//! and with the independent word writer of the ray-cast tests.

use crate::common::raycast as raycast_util;

use esvo::format::attrib::{encode_compact, palette_value};
use esvo::format::contour::encode_contour;
use esvo::format::raycast::{cast_ray, CastOptions, Ray};
use esvo::format::{
    build, AttributeMode, Attributes, BuildError, BuildOptions, LeafVoxel, SourceNode, StoredAttr, VoxelSet,
    VoxelSource,
};
use esvo::format::{morton_decode, morton_encode};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use raycast_util::{write_tree_with_contours, Grid};
use std::collections::HashMap;

/// An in-memory adaptive source.
struct Nodes {
    depth: u32,
    nodes: Vec<SourceNode>,
}

impl VoxelSource for Nodes {
    fn depth(&self) -> u32 {
        self.depth
    }
    fn visit(&self, _: &mut dyn FnMut(LeafVoxel) -> Result<(), BuildError>) -> Result<(), BuildError> {
        Err(BuildError::Source("adaptive test source".into()))
    }
    fn visit_nodes(
        &self,
        sink: &mut dyn FnMut(SourceNode) -> Result<(), BuildError>,
    ) -> Result<(), BuildError> {
        self.nodes.iter().try_for_each(|n| sink(*n))
    }
}

fn random_attr(rng: &mut Pcg64) -> Attributes {
    let n: [f32; 3] = std::array::from_fn(|_| rng.gen_range(-1.0f32..1.0));
    let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt().max(1e-3);
    Attributes { rgba: [rng.gen(), rng.gen(), rng.gen(), 255], normal: n.map(|v| v / l), material: rng.gen() }
}

fn random_contour(rng: &mut Pcg64) -> u32 {
    let n: [f32; 3] = std::array::from_fn(|_| rng.gen_range(-1.0f32..1.0));
    let c = rng.gen_range(-8.0f32..8.0);
    let h = rng.gen_range(0.5f32..20.0);
    encode_contour(n, c - h, c + h)
}

/// A random adaptive tree in pre-order: below level 1 a node becomes a leaf with
/// probability `p_leaf` (always at full depth), else it gets a random non-empty set of
/// children. Every internal node is listed (with or without a contour) when `all_internal`,
/// else only those with a contour.
fn random_tree(
    rng: &mut Pcg64,
    depth: u32,
    p_leaf: f64,
    p_contour: f64,
    all_internal: bool,
) -> Vec<SourceNode> {
    fn rec(
        rng: &mut Pcg64,
        out: &mut Vec<SourceNode>,
        depth: u32,
        level: u32,
        code: u64,
        p: (f64, f64, bool),
    ) {
        let contour = rng.gen_bool(p.1).then(|| random_contour(rng));
        if level == depth || (level > 1 && rng.gen_bool(p.0)) {
            out.push(SourceNode { level, code, leaf: Some(random_attr(rng)), contour });
            return;
        }
        if contour.is_some() || p.2 {
            out.push(SourceNode { level, code, leaf: None, contour });
        }
        let mut mask: u8 = rng.gen();
        if mask == 0 {
            mask = 1 << rng.gen_range(0..8);
        }
        for c in 0..8u64 {
            if mask >> c & 1 != 0 {
                rec(rng, out, depth, level + 1, code << 3 | c, p);
            }
        }
    }
    let mut out = Vec::new();
    for c in 0..8u64 {
        if rng.gen_bool(0.7) || c == 7 {
            rec(rng, &mut out, depth, 1, c, (p_leaf, p_contour, all_internal));
        }
    }
    out
}

fn options(attributes: AttributeMode, block_dwords: u32) -> BuildOptions {
    BuildOptions { attributes, block_dwords, ..Default::default() }
}

#[test]
fn adaptive_trees_with_contours_read_back_exactly() {
    let mut checked = (0usize, 0usize, 0usize);
    for case in 0..24u64 {
        let mut rng = Pcg64::seed_from_u64(case);
        let depth = 2 + (case % 6) as u32;
        let nodes = random_tree(&mut rng, depth, 0.3, 0.5, case % 2 == 0);
        let source = Nodes { depth, nodes: nodes.clone() };
        let mode = if case % 3 == 0 { AttributeMode::Compact } else { AttributeMode::Palette };
        // Tiny blocks force many blocks and cross-block far pointers.
        let block = if case % 4 < 2 { 64 } else { 1 << 18 };
        let tree = build(&source, &options(mode, block)).expect("build");
        tree.validate().unwrap_or_else(|e| panic!("case {case}: {e}"));
        let contours = nodes.iter().filter(|n| n.contour.is_some()).count();
        assert_eq!(tree.has_contours, contours > 0);
        assert_eq!(tree.stats.contours, contours as u64);
        assert_eq!(tree.stats.contour_bytes, 4 * contours as u64);
        assert_eq!(tree.stats.leaves, nodes.iter().filter(|n| n.leaf.is_some()).count() as u64);

        // Every voxel of the tree, in pre-order, against the source: same level, code,
        // leaf-ness, contour word and (for leaves) stored attributes.
        let by_key: HashMap<(u32, u64), SourceNode> = nodes.iter().map(|n| ((n.level, n.code), *n)).collect();
        let mut seen = Vec::new();
        tree.for_each_voxel(|v| seen.push(*v)).expect("walk");
        let leaves: Vec<_> = seen.iter().filter(|v| v.leaf).map(|v| (v.level, v.morton)).collect();
        let want: Vec<_> = nodes.iter().filter(|n| n.leaf.is_some()).map(|n| (n.level, n.code)).collect();
        assert_eq!(leaves, want, "case {case}: leaves");
        for v in &seen {
            let src = by_key.get(&(v.level, v.morton));
            let word = tree.contour_word(v.node, v.child).expect("contour lookup");
            assert_eq!(word, src.and_then(|n| n.contour), "case {case}: contour of {:?}", v);
            if v.leaf {
                let a = src.and_then(|n| n.leaf).expect("a leaf of the source");
                let stored = match mode {
                    AttributeMode::Palette => {
                        let (colour, normal) = palette_value(&a);
                        StoredAttr::Palette { colour, normal }
                    }
                    AttributeMode::Compact => StoredAttr::Compact(encode_compact(&a)),
                    AttributeMode::Compact6 => {
                        StoredAttr::Compact6(esvo::format::attrib::encode_compact6(&a))
                    }
                };
                assert_eq!(v.attr, Some(stored), "case {case}: attributes of {v:?}");
                checked.1 += 1;
            } else {
                assert!(src.is_none_or(|n| n.leaf.is_none()), "case {case}: {v:?} should be a leaf");
            }
            checked.2 += word.is_some() as usize;
        }
        checked.0 += 1;
    }
    assert!(checked.1 > 500 && checked.2 > 500, "too little exercised: {checked:?}");
}

#[test]
fn adaptive_leaves_cast_like_their_full_depth_expansion() {
    // A coarse leaf is a solid cube: the ray cast must see exactly what the tree with
    // that cube's full-depth cells sees (same hit or miss, same t).
    let options_cast = CastOptions { contours: false, ..CastOptions::default() };
    let (mut hits, mut coarse_hits) = (0, 0);
    for case in 0..6u64 {
        let mut rng = Pcg64::seed_from_u64(100 + case);
        let depth = 4 + (case % 2) as u32;
        let nodes = random_tree(&mut rng, depth, 0.35, 0.0, false);
        let adaptive =
            build(&Nodes { depth, nodes: nodes.clone() }, &options(AttributeMode::Palette, 1 << 18))
                .expect("build adaptive");
        let mut cells = Vec::new();
        for n in nodes.iter().filter(|n| n.leaf.is_some()) {
            let s = depth - n.level;
            let base = morton_decode(n.code).map(|v| v << s);
            for m in 0..1u64 << (3 * s) {
                let o = morton_decode(m);
                cells.push(LeafVoxel {
                    morton: morton_encode(base[0] + o[0], base[1] + o[1], base[2] + o[2]),
                    attr: Attributes::default(),
                });
            }
        }
        let full = build(&VoxelSet::new(depth, cells), &options(AttributeMode::Palette, 1 << 18))
            .expect("build expansion");
        for _ in 0..3000 {
            let o: [f32; 3] = std::array::from_fn(|_| rng.gen_range(-0.5f32..3.5));
            let d: [f32; 3] = std::array::from_fn(|k| (rng.gen_range(1.0f32..2.0) - o[k]) * 3.0);
            let a = adaptive.cast(&Ray::new(o, d), &options_cast).expect("cast");
            let b = full.cast(&Ray::new(o, d), &options_cast).expect("cast");
            assert_eq!(a.hit, b.hit, "case {case} o {o:?} d {d:?}");
            if a.hit {
                assert!((a.t - b.t).abs() <= 1e-6, "case {case}: t {} vs {}", a.t, b.t);
                hits += 1;
                coarse_hits += (a.scale > b.scale) as usize;
            }
        }
    }
    assert!(hits > 3000 && coarse_hits > 1000, "hits {hits}, on coarse leaves {coarse_hits}");
}

#[test]
fn built_contour_trees_cast_exactly_like_hand_written_ones() {
    // The same occupancy and contours written by the builder and by the independent
    // writer of the ray-cast tests: every cast result is identical.
    let opts = CastOptions::default();
    let mut contour_changed = 0;
    for case in 0..6u64 {
        let mut rng = Pcg64::seed_from_u64(200 + case);
        let depth = 3 + (case % 3) as u32;
        let n = 1usize << depth;
        let occ: Vec<bool> = (0..n * n * n).map(|_| rng.gen_bool(0.2)).collect();
        let grid = Grid::new(depth, |[x, y, z]| occ[x as usize + n * (y as usize + n * z as usize)]);
        let mut contours: HashMap<(u32, [u32; 3]), u32> = HashMap::new();
        let mut nodes = Vec::new();
        // Pre-order over the occupied cells: internal voxels (with a contour on 30 %) and
        // leaves (contour on 70 %).
        fn rec(
            grid: &Grid,
            rng: &mut Pcg64,
            level: u32,
            c: [u32; 3],
            contours: &mut HashMap<(u32, [u32; 3]), u32>,
            nodes: &mut Vec<SourceNode>,
        ) {
            if !grid.any(level, c) {
                return;
            }
            let leaf = level == grid.depth;
            let contour = if level > 0 && rng.gen_bool(if leaf { 0.7 } else { 0.3 }) {
                let w = random_contour(rng);
                contours.insert((level, c), w);
                Some(w)
            } else {
                None
            };
            let code = morton_encode(c[0], c[1], c[2]);
            if leaf {
                nodes.push(SourceNode { level, code, leaf: Some(Attributes::default()), contour });
                return;
            }
            if level > 0 {
                nodes.push(SourceNode { level, code, leaf: None, contour });
            }
            for k in 0..8 {
                let cc = [2 * c[0] + (k & 1), 2 * c[1] + ((k >> 1) & 1), 2 * c[2] + ((k >> 2) & 1)];
                rec(grid, rng, level + 1, cc, contours, nodes);
            }
        }
        rec(&grid, &mut rng, 0, [0; 3], &mut contours, &mut nodes);
        let hand = write_tree_with_contours(depth, &|l, c| grid.any(l, c), false, &|l, c| {
            contours.get(&(l, c)).copied()
        });
        let built = build(&Nodes { depth, nodes }, &options(AttributeMode::Palette, 64)).expect("build");
        built.validate().expect("valid");
        for _ in 0..4000 {
            let o: [f32; 3] = std::array::from_fn(|_| rng.gen_range(-0.5f32..3.5));
            let d: [f32; 3] = std::array::from_fn(|k| (rng.gen_range(1.0f32..2.0) - o[k]) * 3.0);
            let ray = Ray::new(o, d);
            let a = cast_ray(&hand, 0, &ray, &opts).expect("cast hand-written");
            let b = built.cast(&ray, &opts).expect("cast built");
            assert_eq!(
                (a.hit, a.t.to_bits(), a.pos.map(f32::to_bits), a.scale, a.child, a.iterations),
                (b.hit, b.t.to_bits(), b.pos.map(f32::to_bits), b.scale, b.child, b.iterations),
                "case {case} o {o:?} d {d:?}"
            );
            let plain = built.cast(&ray, &CastOptions { contours: false, ..opts }).expect("cast");
            contour_changed += (plain.t != b.t) as usize;
        }
    }
    assert!(contour_changed > 2000, "contours changed only {contour_changed} rays");
}

#[test]
fn malformed_adaptive_sources_are_errors() {
    let leaf = |level, code| SourceNode { level, code, leaf: Some(Attributes::default()), contour: None };
    let internal = |level, code| SourceNode { level, code, leaf: None, contour: Some(0x0200_001F) };
    // (case, nodes, a part of the message it must give)
    let cases: Vec<(&str, Vec<SourceNode>, &str)> = vec![
        ("node inside a leaf", vec![leaf(1, 0), leaf(2, 1)], "inside a leaf"),
        ("internal without leaves", vec![internal(1, 0), leaf(1, 1)], "no descendant leaf"),
        ("internal at full depth", vec![internal(3, 0)], "at level 3 of a depth-3 source (internal)"),
        ("level 0", vec![leaf(0, 0)], "at level 0"),
        ("level beyond depth", vec![leaf(4, 0)], "at level 4"),
        ("code out of range", vec![leaf(1, 8)], "outside a depth-1 grid"),
        ("child before its parent", vec![leaf(2, 0), internal(1, 0)], "not in pre-order"),
        ("unsorted siblings", vec![leaf(2, 3), leaf(2, 1)], "not in strictly increasing Morton order"),
        ("repeated leaf", vec![leaf(2, 3), leaf(2, 3)], "not in strictly increasing Morton order"),
    ];
    for (what, nodes, needle) in cases {
        let r = build(&Nodes { depth: 3, nodes }, &BuildOptions::default());
        let e = r.err().unwrap_or_else(|| panic!("{what}: built"));
        assert!(e.to_string().contains(needle), "{what}: {e}");
    }
}
