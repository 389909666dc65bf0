//! Round trip voxels → octree → walk, for both attribute modes, several depths, far
//! pointers, page padding and tiny blocks; every tree must pass `validate()`.

use esvo::format::attrib::{encode_compact, palette_value};
use esvo::format::builder::MIN_BLOCK_DWORDS;
use esvo::format::{
    build, morton_encode, AttributeMode, Attributes, BuildError, BuildOptions, LeafVoxel, Octree, StoredAttr,
    VoxelSet, VoxelSource,
};
use proptest::prelude::*;
use std::collections::BTreeMap;

fn attr_of(seed: u64) -> Attributes {
    let h = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    let b = h.to_le_bytes();
    let n = [(b[4] as f32 - 127.5), (b[5] as f32 - 127.5), (b[6] as f32 - 127.5)];
    Attributes { rgba: [b[0], b[1], b[2], b[3]], normal: n, material: b[7] }
}

fn expected(mode: AttributeMode, a: &Attributes) -> StoredAttr {
    match mode {
        AttributeMode::Palette => {
            let (colour, normal) = palette_value(a);
            StoredAttr::Palette { colour, normal }
        }
        AttributeMode::Compact => StoredAttr::Compact(encode_compact(a)),
        AttributeMode::Compact6 => StoredAttr::Compact6(esvo::format::attrib::encode_compact6(a)),
    }
}

fn options(mode: AttributeMode, block_dwords: Option<u32>) -> BuildOptions {
    let mut o = BuildOptions { attributes: mode, ..Default::default() };
    if let Some(b) = block_dwords {
        o.block_dwords = b;
    }
    o
}

/// Build, validate, walk, and compare with the input set.
fn round_trip(set: &VoxelSet, mode: AttributeMode, block_dwords: Option<u32>) -> Octree {
    let tree = build(set, &options(mode, block_dwords)).expect("build");
    tree.validate().expect("validate");
    let leaves = tree.leaves().expect("walk");
    assert_eq!(leaves.len(), set.len());
    for ((m, attr), v) in leaves.iter().zip(set.voxels()) {
        assert_eq!(*m, v.morton);
        assert_eq!(*attr, Some(expected(mode, &v.attr)), "morton {m:#x}");
    }
    // Every leaf is at the source depth.
    tree.for_each_leaf(|v| assert_eq!(v.level, set.depth())).unwrap();
    assert_eq!(tree.stats.leaves, set.len() as u64);
    let mut internal = 0u64;
    tree.for_each_voxel(|v| internal += !v.leaf as u64).unwrap();
    assert_eq!(tree.stats.nodes, internal + 1);
    assert_eq!(tree.stats.blocks, tree.blocks.len() as u64);
    assert!(!tree.has_contours);
    assert_eq!(tree.attributes.mode(), mode);
    tree
}

fn set_from(depth: u32, codes: impl IntoIterator<Item = u64>) -> VoxelSet {
    VoxelSet::new(depth, codes.into_iter().map(|m| LeafVoxel { morton: m, attr: attr_of(m) }).collect())
}

/// Dense cubes of side `side` at the given corners: far pointers once clusters are big.
fn clusters(depth: u32, side: u32, corners: &[[u32; 3]]) -> VoxelSet {
    let mut codes = Vec::new();
    for c in corners {
        for z in 0..side {
            for y in 0..side {
                for x in 0..side {
                    codes.push(morton_encode(c[0] + x, c[1] + y, c[2] + z));
                }
            }
        }
    }
    set_from(depth, codes)
}

#[test]
fn single_voxel_every_depth() {
    for depth in 1..=21 {
        let max = (1u32 << depth) - 1;
        for coord in [[0, 0, 0], [max, max, max], [max / 3, max, 0]] {
            let set = set_from(depth, [morton_encode(coord[0], coord[1], coord[2])]);
            for mode in [AttributeMode::Palette, AttributeMode::Compact] {
                let t = round_trip(&set, mode, None);
                assert_eq!(t.stats.nodes, depth as u64);
                assert_eq!(t.root, 2);
            }
        }
    }
}

#[test]
fn depth_one_full() {
    let set = set_from(1, 0..8);
    let t = round_trip(&set, AttributeMode::Palette, None);
    assert_eq!(t.words[2], 0xFF00, "root: 8 leaves, no pointer");
    assert_eq!(t.stats.nodes, 1);
}

#[test]
fn far_pointers_in_one_block() {
    // Two dense 64³ cubes in root children 0 and 7: the first subtree (~37 K descriptors,
    // ~75 K dwords) is larger than the 15-bit reach of root child 7's pointer.
    let set = clusters(8, 64, &[[0, 0, 0], [128, 128, 128]]);
    let t = round_trip(&set, AttributeMode::Palette, Some(1 << 20));
    assert_eq!(t.blocks.len(), 1);
    assert!(t.stats.far_pointers > 0, "{:?}", t.stats);
    assert!(t.stats.padding_dwords > 0);
    assert!(t.stats.pages > 1);
}

#[test]
fn far_pointers_across_blocks_both_modes() {
    let set = clusters(7, 12, &[[0, 0, 0], [100, 10, 50], [20, 110, 100]]);
    for mode in [AttributeMode::Palette, AttributeMode::Compact] {
        for block in [MIN_BLOCK_DWORDS, 500, 1000] {
            let t = round_trip(&set, mode, Some(block));
            assert!(t.blocks.len() > 1, "block {block}: {} blocks", t.blocks.len());
            assert!(t.stats.far_pointers > 0);
            assert!(t.blocks.iter().all(|b| b.start % 2048 == 0));
        }
    }
}

/// Blocks hold only relative pointers: moving the whole buffer by a multiple of 8 KiB
/// keeps every pointer and lookup valid.
#[test]
fn blocks_relocate() {
    let set = clusters(7, 10, &[[0, 0, 0], [90, 30, 60], [10, 100, 110]]);
    for mode in [AttributeMode::Palette, AttributeMode::Compact, AttributeMode::Compact6] {
        let t = round_trip(&set, mode, Some(MIN_BLOCK_DWORDS));
        assert!(t.blocks.len() > 3);
        let shift = 3 * 2048u32;
        let mut moved = t.clone();
        moved.words = vec![0u32; shift as usize];
        moved.words.extend_from_slice(&t.words);
        moved.root += shift;
        for b in &mut moved.blocks {
            b.start += shift;
        }
        if let Some(c) = moved.attributes.compact_mut() {
            let mut base = vec![u32::MAX; shift as usize / 2];
            base.extend_from_slice(&c.base);
            c.base = base;
        }
        if let Some(c) = moved.attributes.compact6_mut() {
            let mut base = vec![u32::MAX; shift as usize / 2];
            base.extend_from_slice(&c.base);
            c.base = base;
        }
        moved.validate().expect("moved tree validates");
        assert_eq!(moved.leaves().unwrap(), t.leaves().unwrap());
        // Decoded attributes agree with the codecs.
        let (m, a) = t.leaves().unwrap()[0];
        let v = set.voxels().iter().find(|v| v.morton == m).unwrap();
        let d = a.unwrap().decode();
        match mode {
            AttributeMode::Palette => assert_eq!(d.rgba, v.attr.rgba),
            AttributeMode::Compact | AttributeMode::Compact6 => assert_eq!(d.material, v.attr.material),
        }
    }
}

/// The contour reader path on the hand-made tree T2 of spec §7.6: root at dword 2 with
/// one leaf child 0 carrying the contour word at dword 6 (contourPtr 4, mask {0}).
#[test]
fn contour_reader_path() {
    let set = set_from(1, [0]);
    let mut t = build(&set, &BuildOptions::default()).unwrap();
    assert_eq!(t.contour_word(t.root, 0).unwrap(), None);
    assert_eq!(t.words[t.root as usize], 0x0000_0100);
    t.words[t.root as usize + 1] = 0x0000_0401;
    t.words[t.root as usize + 4] = 0x0201_F000;
    assert_eq!(t.contour_word(t.root, 0).unwrap(), Some(0x0201_F000));
    assert_eq!(t.contour_word(t.root, 1).unwrap(), None);
    let d = esvo::format::contour::decode_contour(0x0201_F000);
    assert_eq!(d.normal, [31.0, 0.0, 0.0]);
}

#[test]
fn lod_filter_by_hand() {
    // Depth 2: two leaves in root child 0 (children 0 and 1 of it), one in root child 7.
    let red = Attributes { rgba: [255, 0, 0, 255], normal: [1.0, 0.0, 0.0], material: 1 };
    let blue = Attributes { rgba: [0, 0, 255, 255], normal: [0.0, 1.0, 0.0], material: 2 };
    let set = VoxelSet::new(
        2,
        vec![
            LeafVoxel { morton: 0, attr: red },
            LeafVoxel { morton: 1, attr: blue },
            LeafVoxel { morton: 63, attr: blue },
        ],
    );
    let t = round_trip(&set, AttributeMode::Palette, None);
    // Root child 0 = mean of red and blue in linear light: (0.5, 0, 0.5) → sRGB 188.
    let Some(StoredAttr::Palette { colour, normal }) = t.stored_attr(t.root, 0).unwrap() else { panic!() };
    assert_eq!(colour.to_le_bytes(), [188, 0, 188, 255]);
    let n = esvo::format::attrib::decode_raw_normal_unit(normal);
    let s = std::f32::consts::FRAC_1_SQRT_2;
    assert!((n[0] - s).abs() < 1e-3 && (n[1] - s).abs() < 1e-3 && n[2].abs() < 1e-3, "{n:?}");
    // Root child 7 has a single leaf: its value is that leaf's.
    let Some(StoredAttr::Palette { colour, .. }) = t.stored_attr(t.root, 7).unwrap() else { panic!() };
    assert_eq!(colour.to_le_bytes(), [0, 0, 255, 255]);
    // Compact mode: material of the tie (1 vs 2) is the first child's.
    let t = round_trip(&set, AttributeMode::Compact, None);
    let Some(StoredAttr::Compact(r)) = t.stored_attr(t.root, 0).unwrap() else { panic!() };
    assert_eq!(r[4], 1);
}

#[test]
fn unsorted_and_bad_sources() {
    struct Raw(u32, Vec<u64>);
    impl VoxelSource for Raw {
        fn depth(&self) -> u32 {
            self.0
        }
        fn visit(&self, sink: &mut dyn FnMut(LeafVoxel) -> Result<(), BuildError>) -> Result<(), BuildError> {
            self.1.iter().try_for_each(|&m| sink(LeafVoxel { morton: m, attr: Attributes::default() }))
        }
    }
    let o = BuildOptions::default();
    assert!(matches!(build(&Raw(3, vec![5, 3]), &o), Err(BuildError::Unsorted(3, 5))));
    assert!(matches!(build(&Raw(3, vec![5, 5]), &o), Err(BuildError::Unsorted(5, 5))));
    assert!(matches!(build(&Raw(3, vec![]), &o), Err(BuildError::Empty)));
    assert!(matches!(build(&Raw(2, vec![64]), &o), Err(BuildError::OutOfRange(64, 2))));
    assert!(matches!(build(&Raw(0, vec![0]), &o), Err(BuildError::BadDepth(0))));
    assert!(matches!(build(&Raw(22, vec![0]), &o), Err(BuildError::BadDepth(22))));
    // A source that changes between the two passes is caught.
    struct Fickle(std::cell::Cell<u32>);
    impl VoxelSource for Fickle {
        fn depth(&self) -> u32 {
            4
        }
        fn visit(&self, sink: &mut dyn FnMut(LeafVoxel) -> Result<(), BuildError>) -> Result<(), BuildError> {
            let pass = self.0.get();
            self.0.set(pass + 1);
            let codes: &[u64] = if pass == 0 { &[1, 9, 100] } else { &[1, 10, 100] };
            codes.iter().try_for_each(|&m| sink(LeafVoxel { morton: m, attr: Attributes::default() }))
        }
    }
    assert!(matches!(build(&Fickle(Default::default()), &o), Err(BuildError::Source(_))));
    let tiny = BuildOptions { block_dwords: 1, ..Default::default() };
    assert!(matches!(build(&Raw(3, vec![0]), &tiny), Err(BuildError::Limit(_))));
}

#[test]
fn validate_catches_corruption() {
    let set = clusters(5, 6, &[[0, 0, 0], [20, 20, 20]]);
    let t = build(&set, &BuildOptions::default()).unwrap();
    t.validate().unwrap();
    let root = t.root as usize;
    let mut bad = t.clone();
    bad.words[root] &= !0xFF00; // valid mask 0
    assert!(bad.validate().is_err());
    let mut bad = t.clone();
    bad.words[root + 1] = 1; // y without contours
    assert!(bad.validate().is_err());
    let mut bad = t.clone();
    bad.words[0] += 2; // page header
    assert!(bad.validate().is_err());
    let mut bad = t.clone();
    let last = t.blocks[0].start as usize + t.words[0] as usize - 1;
    bad.words[last] ^= 1; // a stray bit at the end of the node area
    assert!(bad.validate().is_err());

    // Far pointers across blocks: bend one by a qword and the tree no longer validates.
    let t = build(&set, &BuildOptions { block_dwords: MIN_BLOCK_DWORDS, ..Default::default() }).unwrap();
    t.validate().unwrap();
    let mut bent = 0;
    t.for_each_voxel(|v| {
        let x = t.words[v.node as usize];
        if x & 0x1_0000 != 0 && bent == 0 {
            bent = v.node + 2 * (x >> 17);
        }
    })
    .unwrap();
    assert!(bent > 0, "no far pointer found");
    for delta in [1u32, u32::MAX, 1 << 30] {
        let mut bad = t.clone();
        bad.words[bent as usize] = bad.words[bent as usize].wrapping_add(delta);
        assert!(bad.validate().is_err(), "delta {delta}");
    }
}

fn sparse_codes(depth: u32) -> impl Strategy<Value = Vec<u64>> {
    let max = 1u64 << (3 * depth);
    prop::collection::vec(0..max, 1..400)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn random_sparse_sets(depth in 1u32..=12, seed in any::<u64>(), compact in any::<bool>(), tiny in any::<bool>()) {
        let max = 1u64 << (3 * depth);
        let mut rng = seed | 1;
        let count = 1 + (seed % 300) as usize;
        let codes: Vec<u64> = (0..count).map(|_| {
            rng ^= rng << 13; rng ^= rng >> 7; rng ^= rng << 17;
            rng % max
        }).collect();
        let set = set_from(depth, codes);
        let mode = if compact { AttributeMode::Compact } else { AttributeMode::Palette };
        round_trip(&set, mode, tiny.then_some(MIN_BLOCK_DWORDS));
    }

    #[test]
    fn random_sets_deep(codes in sparse_codes(16), compact in any::<bool>()) {
        let set = set_from(16, codes);
        let mode = if compact { AttributeMode::Compact } else { AttributeMode::Palette };
        round_trip(&set, mode, None);
        round_trip(&set, mode, Some(MIN_BLOCK_DWORDS));
    }

    #[test]
    fn random_clusters(depth in 6u32..=9, side in 4u32..14, n in 1usize..4, seed in any::<u64>(), tiny in 0u8..3) {
        let max = (1u32 << depth) - side;
        let corners: Vec<[u32; 3]> = (0..n).map(|i| {
            let h = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15).rotate_left(i as u32 * 21);
            [(h as u32) % max, ((h >> 21) as u32) % max, ((h >> 42) as u32) % max]
        }).collect();
        let set = clusters(depth, side, &corners);
        let block = [None, Some(MIN_BLOCK_DWORDS), Some(3000)][tiny as usize];
        let t = round_trip(&set, AttributeMode::Palette, block);
        // Same set with a map: no voxel lost or invented.
        let map: BTreeMap<u64, ()> = set.voxels().iter().map(|v| (v.morton, ())).collect();
        prop_assert_eq!(map.len() as u64, t.stats.leaves);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    /// Readers never panic on corrupted words: they return errors.
    #[test]
    fn corrupted_words_do_not_panic(seed in any::<u64>(), hits in prop::collection::vec((any::<u32>(), any::<u32>()), 1..6), compact in any::<bool>()) {
        let set = set_from(5, (0..200u64).map(|i| i.wrapping_mul(seed | 1) % (1 << 15)));
        let mode = if compact { AttributeMode::Compact } else { AttributeMode::Palette };
        let mut t = build(&set, &options(mode, Some(MIN_BLOCK_DWORDS))).unwrap();
        for (at, value) in hits {
            let len = t.words.len() as u32;
            let i = (at % len) as usize;
            // Mostly small perturbations, sometimes arbitrary words.
            t.words[i] = if value & 1 == 0 { t.words[i] ^ (1 << (value >> 27)) } else { value };
        }
        let _ = t.validate();
        let _ = t.leaves();
    }
}
