//! The SVDAG (spec §11): lossless against the input and the ESVO build of the same input,
//! the file sections round-trip, and hostile words or files never panic or hang.

use esvo::dag::{self, file as dagfile, DagAttributes, DagError, Svdag};
use esvo::format::{self, AttributeMode, Attributes, BuildOptions, Cube, LeafVoxel, StoredAttr, VoxelSet};
use proptest::prelude::*;

fn attr(i: u64) -> Attributes {
    let b = |s: u32| (i.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> s) as u8;
    let n = [b(8) as f32 - 127.5, b(16) as f32 - 127.5, b(24) as f32 - 127.5];
    Attributes { rgba: [b(0), b(32), b(40), b(48)], normal: n, material: b(56) }
}

fn voxel_set(depth: u32, codes: impl IntoIterator<Item = u64>) -> VoxelSet {
    VoxelSet::new(depth, codes.into_iter().map(|m| LeafVoxel { morton: m, attr: attr(m) }).collect())
}

/// The raw stored attributes of leaf `i` of a DAG, as the ESVO walk reports them.
fn stored(d: &Svdag, i: usize) -> StoredAttr {
    match &d.attributes {
        DagAttributes::Palette { color, normal } => {
            StoredAttr::Palette { colour: color[i], normal: normal[i] }
        }
        DagAttributes::Compact { records } => StoredAttr::Compact(records[i]),
    }
}

/// The DAG of `src` expands to exactly the voxels of `src` and to exactly the leaves (codes
/// and stored attribute words) of the ESVO build of `src`; the counts agree with it too.
fn check_lossless(src: &dyn format::VoxelSource, mode: AttributeMode) -> Svdag {
    let d = dag::from_source(src, Cube::default(), mode, None).unwrap();
    dag::validate(&d).unwrap();
    let expanded = dag::expand(&d).unwrap();
    let mut input = Vec::new();
    src.visit(&mut |v| {
        input.push(v);
        Ok(())
    })
    .unwrap();
    assert_eq!(expanded.len(), input.len());
    for (e, v) in expanded.iter().zip(&input) {
        assert_eq!(e.morton, v.morton);
        let want = match mode {
            AttributeMode::Palette => {
                let (c, n) = format::attrib::palette_value(&v.attr);
                format::attrib::palette_attributes(c, n)
            }
            AttributeMode::Compact | AttributeMode::Compact6 => {
                format::attrib::decode_compact(format::attrib::encode_compact(&v.attr))
            }
        };
        assert_eq!(e.attr, want);
    }
    let octree = format::build(src, &BuildOptions { attributes: mode, ..Default::default() }).unwrap();
    let leaves = octree.into_valid().unwrap().leaves().unwrap();
    assert_eq!(leaves.len(), expanded.len());
    for (i, ((m, a), e)) in leaves.iter().zip(&expanded).enumerate() {
        assert_eq!(*m, e.morton, "leaf {i}");
        assert_eq!(*a, Some(stored(&d, i)), "leaf {i}");
    }
    let s = dag::stats(&d).unwrap();
    let tree: u64 = s.tree_per_level.iter().sum();
    let esvo = format::build(src, &BuildOptions { attributes: mode, ..Default::default() }).unwrap();
    assert_eq!(tree, esvo.stats.nodes, "tree nodes before merging = ESVO descriptors");
    assert_eq!(s.esvo_descriptor_bytes, 8 * esvo.stats.nodes);
    d
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn random_sets_are_lossless(depth in 2u32..=6, seed in any::<u64>(), density in 1u32..=6, compact in any::<bool>()) {
        let n = 1u64 << (3 * depth);
        // Clustered sets (so that subtrees repeat) and sparse ones.
        let codes = (0..n).filter(|&m| {
            let h = (m ^ seed).wrapping_mul(0x2545_F491_4F6C_DD1D) >> 58;
            (h as u32) < density * density || (m >> 3) % 5 == seed % 5
        });
        let set = voxel_set(depth, codes);
        prop_assume!(!set.is_empty());
        let mode = if compact { AttributeMode::Compact } else { AttributeMode::Palette };
        check_lossless(&set, mode);
    }

    /// Random words never panic or hang the validator (nor expand, which validates).
    #[test]
    fn hostile_words_never_panic(
        words in proptest::collection::vec(any::<u32>(), 0..64),
        small in proptest::collection::vec(0u32..24, 0..64),
        root in 0u32..70, depth in 0u32..26, leaves in 0u64..40, mix in any::<u64>()
    ) {
        // Mix random words with small ones, which look like masks, counts and pointers.
        let words: Vec<u32> = words.iter().zip(small.iter().chain(std::iter::repeat(&0)))
            .enumerate()
            .map(|(i, (&w, &s))| if mix >> (i % 64) & 1 == 0 { s } else { w })
            .collect();
        let d = Svdag {
            words, root, depth, leaf_count: leaves, cube: Cube::default(),
            attributes: DagAttributes::Compact { records: vec![[0; 5]; leaves as usize] },
        };
        if dag::validate(&d).is_ok() {
            // What validates expands to exactly its leaf count and validates again from bytes.
            prop_assert_eq!(dag::expand(&d).unwrap().len() as u64, leaves);
            let bytes = dagfile::to_bytes(&d, "").unwrap();
            prop_assert_eq!(dagfile::load_from_bytes(&bytes).unwrap().dag, d);
        } else {
            prop_assert!(dag::expand(&d).is_err());
            prop_assert!(dag::stats(&d).is_err());
        }
    }
}

#[test]
fn scenes_are_lossless() {
    for (name, depth) in
        [("default", 7), ("sphere", 7), ("wall", 6), ("far-pointers", 7), ("checkerboard", 4)]
    {
        let scene = esvo::scene::by_name(name, depth).unwrap();
        for mode in [AttributeMode::Palette, AttributeMode::Compact] {
            check_lossless(scene.as_ref(), mode);
        }
    }
}

#[test]
fn bunny_is_lossless() {
    // The OBJ: the GPU-free core reads it without the `voxelize` feature.
    let Some(path) = crate::common::voxelize::asset("bunny.obj") else { return };
    let esvo::voxelize::Input::Mesh(mesh) = esvo::voxelize::load(&path).unwrap() else {
        panic!("bunny.obj is a mesh")
    };
    let cube = esvo::voxelize::mesh_cube(&mesh, &path).unwrap();
    let opts = esvo::voxelize::VoxelizeOptions { depth: 7, ..Default::default() };
    let source = esvo::voxelize::MeshVoxels::new(&mesh, cube, &opts);
    let d = check_lossless(&source, AttributeMode::Palette);
    assert!(d.leaf_count > 1000, "{} leaves", d.leaf_count);
}

#[test]
fn sharing_compresses_a_regular_scene() {
    // The checkerboard is one brick repeated: one node per level.
    let scene = esvo::scene::by_name("checkerboard", 6).unwrap();
    let d = dag::from_source(scene.as_ref(), scene.cube(), AttributeMode::Palette, None).unwrap();
    let s = dag::validate(&d).unwrap();
    assert_eq!(s.nodes_per_level, vec![1; 5]);
    assert_eq!(d.leaf_count, 8u64.pow(6) / 2);
    assert_eq!(d.cube, scene.cube());
}

fn palette_dag() -> Svdag {
    let scene = esvo::scene::by_name("sphere", 6).unwrap();
    dag::from_source(scene.as_ref(), scene.cube(), AttributeMode::Palette, None).unwrap()
}

#[test]
fn file_round_trip_and_kind() {
    let dir = tempfile::tempdir().unwrap();
    for mode in [AttributeMode::Palette, AttributeMode::Compact] {
        let scene = esvo::scene::by_name("default", 6).unwrap();
        let d = dag::from_source(scene.as_ref(), scene.cube(), mode, None).unwrap();
        let path = dir.path().join("d.esvo");
        dagfile::write_with_source(&d, "default", &path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(bytes, dagfile::to_bytes(&d, "default").unwrap());
        assert!(dagfile::is_svdag(&path) && dagfile::is_svdag_bytes(&bytes));
        let f = dagfile::load_file(&path).unwrap();
        assert_eq!((f.dag, f.source.as_str()), (d, "default"));
        // The octree reader recognises the file and says what it is.
        let e = format::file::read_from_bytes(&bytes).unwrap_err();
        assert!(matches!(e.kind, format::file::FileErrorKind::IsSvdag), "{e}");
    }
    // An octree file is not an SVDAG file, and the DAG reader says so.
    let octree =
        format::build(esvo::scene::by_name("sphere", 4).unwrap().as_ref(), &BuildOptions::default()).unwrap();
    let bytes = format::file::to_bytes(&octree).unwrap();
    assert!(!dagfile::is_svdag_bytes(&bytes));
    let e = dagfile::load_from_bytes(&bytes).unwrap_err();
    assert!(matches!(e.kind, format::file::FileErrorKind::NotSvdag), "{e}");
}

/// Put `words` in place of the node section of a DAG file and fix every checksum, so
/// that only the validation can object.
fn with_words(bytes: &[u8], words: &[u32]) -> Vec<u8> {
    let mut b = bytes.to_vec();
    let le32 = |b: &[u8], at: usize| u32::from_le_bytes(b[at..at + 4].try_into().unwrap());
    let count = le32(&b, 16) as usize;
    for e in 0..count {
        let at = 64 + 32 * e;
        if &b[at..at + 4] == b"DAGP" {
            let off = u64::from_le_bytes(b[at + 8..at + 16].try_into().unwrap()) as usize;
            for (i, w) in words.iter().enumerate() {
                b[off + 4 * i..off + 4 * i + 4].copy_from_slice(&w.to_le_bytes());
            }
            let len = 4 * words.len();
            let crc = crc32fast::hash(&b[off..off + len]);
            b[at + 24..at + 28].copy_from_slice(&crc.to_le_bytes());
        }
    }
    let tcrc = crc32fast::hash(&b[64..64 + 32 * count]);
    b[56..60].copy_from_slice(&tcrc.to_le_bytes());
    let hcrc = crc32fast::hash(&b[..60]);
    b[60..64].copy_from_slice(&hcrc.to_le_bytes());
    b
}

#[test]
fn corrupt_nodes_are_one_clean_error() {
    let d = palette_dag();
    let bytes = dagfile::to_bytes(&d, "sphere").unwrap();
    assert!(dagfile::load_from_bytes(&with_words(&bytes, &d.words)).is_ok());
    let root = d.root as usize;
    let mut cases: Vec<(Vec<u32>, String)> = Vec::new();
    // A child pointer out of range, to the root (a cycle), prefix leaf counts that
    // disagree (at the root and deeper down).
    let first_ptr = root + dag::INTERIOR_HEADER_WORDS as usize;
    let mut w = d.words.clone();
    w[first_ptr] = d.words.len() as u32 + 7;
    cases.push((w, format!("word {first_ptr} (level 0): child pointer")));
    let mut w = d.words.clone();
    w[first_ptr] = d.root;
    cases.push((w, format!("word {first_ptr} (level 0): child pointer {} leads to an ancestor", d.root)));
    let children = d.words[root].count_ones();
    assert!(children > 1, "the sphere's root has several children");
    let last_prefix = dag::prefix_word(d.root, children, children - 1) as usize;
    let mut w = d.words.clone();
    w[last_prefix] += 1;
    cases.push((w, format!("word {last_prefix} (level 0): prefix count")));
    // A level-1 node with a prefix count: one less there.
    let (child, n) = (0..children as usize)
        .map(|k| d.words[first_ptr + k])
        .map(|c| (c, d.words[c as usize].count_ones()))
        .find(|&(_, n)| n > 1)
        .expect("a level-1 node with several children");
    let deeper = dag::prefix_word(child, n, 1) as usize;
    let mut w = d.words.clone();
    w[deeper] -= 1;
    cases.push((w, format!("word {deeper} (level 1): prefix count")));
    let mut w = d.words.clone();
    w[root] |= 0x100;
    cases.push((w, format!("word {root} (level 0): child mask word")));
    for (words, want) in cases {
        let e = dagfile::load_from_bytes(&with_words(&bytes, &words)).unwrap_err();
        let msg = e.to_string();
        assert!(matches!(e.kind, format::file::FileErrorKind::Dag(_)), "{msg}");
        assert!(msg.contains(&want), "{msg:?} does not say {want:?}");
        assert_eq!(msg.lines().count(), 1);
    }
}

#[test]
fn flipped_bytes_never_panic() {
    let d = palette_dag();
    let bytes = dagfile::to_bytes(&d, "sphere").unwrap();
    let mut state = 0x1234_5678_9abc_def0u64;
    for _ in 0..400 {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        let at = (state >> 33) as usize % bytes.len();
        let mut b = bytes.clone();
        b[at] ^= 1 << (state >> 29 & 7);
        // Any flipped bit is caught: a checksum, the framing or the validation.
        assert!(dagfile::load_from_bytes(&b).is_err(), "flip at byte {at} went unnoticed");
        let _ = dagfile::is_svdag_bytes(&b);
    }
    for cut in [0, 10, 64, 100, bytes.len() / 2, bytes.len() - 1] {
        assert!(dagfile::load_from_bytes(&bytes[..cut]).is_err());
    }
}

#[test]
fn builder_errors_are_typed() {
    let e = dag::from_source(&voxel_set(1, [0]), Cube::default(), AttributeMode::Palette, None);
    assert!(matches!(e, Err(DagError::BadDepth { depth: 1, .. })));
    let e = dag::from_source(&voxel_set(22, [0]), Cube::default(), AttributeMode::Palette, None);
    assert!(matches!(e, Err(DagError::BadDepth { depth: 22, .. })));
    let e = dag::from_source(&voxel_set(3, [1 << 9]), Cube::default(), AttributeMode::Palette, None);
    assert_eq!(e, Err(DagError::OutOfRange(1 << 9, 3)));
}

#[test]
fn out_of_core_build_writes_the_same_file() {
    let dir = tempfile::tempdir().unwrap();
    for mode in [AttributeMode::Palette, AttributeMode::Compact] {
        let scene = esvo::scene::by_name("default", 7).unwrap();
        let d = dag::from_source(scene.as_ref(), scene.cube(), mode, None).unwrap();
        let path = dir.path().join("streamed.esvo");
        let s = dagfile::build_to_file(scene.as_ref(), scene.cube(), mode, "default", &path, None).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), dagfile::to_bytes(&d, "default").unwrap());
        assert_eq!(s, dag::stats(&d).unwrap());
    }
    // A failing build leaves nothing behind (the temporary files are unnamed).
    let e = dagfile::build_to_file(
        &voxel_set(1, [0]),
        Cube::default(),
        AttributeMode::Palette,
        "",
        &dir.path().join("x.esvo"),
        None,
    );
    assert!(matches!(e, Err(dagfile::BuildFileError::Build(DagError::BadDepth { .. }))));
    let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(left, vec![std::ffi::OsString::from("streamed.esvo")]);
}
