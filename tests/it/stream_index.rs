//! The block index, the block reader and the CPU paged cast (src/stream).

use esvo::constants::PAGE_DWORDS;
use esvo::format::raycast::{cast_ray, CastOptions, Ray};
use esvo::format::{build, BuildOptions, Octree, ValidOctree};
use esvo::stream::index::{block_of, ENTRY_BYTES, NO_PARENT};
use esvo::stream::pages::block_pages;
use esvo::stream::{cast_paged, write_indexed, BlockFile, BlockIndex, PageMap, StreamError};

/// The default scene at `depth` with small blocks, so that it has many.
pub fn multi_block(depth: u32) -> ValidOctree {
    let scene = esvo::scene::by_name("default", depth).expect("scene");
    let options = BuildOptions {
        cube: scene.cube(),
        source_name: "default".into(),
        block_dwords: 1024,
        ..Default::default()
    };
    build(scene.as_ref(), &options).expect("build").into_valid().expect("valid")
}

/// Deterministic rays from outside the cube through random points inside it.
pub fn rays(n: usize, seed: u64) -> Vec<Ray> {
    let mut s = seed;
    let mut next = move || {
        s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((s >> 40) as f32) / (1u64 << 24) as f32
    };
    (0..n)
        .map(|_| {
            let o = [next() * 3.0 - 0.0, next() * 3.0 - 0.0, 2.2 + next()];
            let p = [1.0 + next(), 1.0 + next(), 1.0 + next()];
            // t = 1 reaches past the far side of the cube.
            let d = std::array::from_fn(|a| (p[a] - o[a]) * 2.0);
            Ray::new(o, d)
        })
        .collect()
}

/// A pool holding the blocks `resident` (in reverse order of id, to exercise the
/// translation), and its page map.
pub fn pool(octree: &Octree, resident: &[u32]) -> (Vec<u32>, PageMap) {
    let pages: u32 = resident.iter().map(|&b| block_pages(&octree.blocks[b as usize])).sum();
    let mut map = PageMap::new(&octree.blocks, octree.words.len() as u64, pages);
    let mut words = vec![0u32; (pages * PAGE_DWORDS) as usize];
    let mut at = 0u32;
    for &b in resident.iter().rev() {
        let r = octree.blocks[b as usize];
        let src = &octree.words[r.start as usize..(r.start + r.len) as usize];
        words[(at * PAGE_DWORDS) as usize..][..src.len()].copy_from_slice(src);
        map.map(&r, at);
        at += block_pages(&r);
    }
    (words, map)
}

#[test]
fn index_describes_every_block() {
    let tree = multi_block(8);
    assert!(tree.blocks.len() >= 16, "{} blocks", tree.blocks.len());
    let index = BlockIndex::build(&tree).unwrap();
    assert_eq!(index.entries.len(), tree.blocks.len());
    assert_eq!((index.entries[0].level, index.entries[0].parent), (0, NO_PARENT));
    for (i, e) in index.entries.iter().enumerate().skip(1) {
        let p = &index.entries[e.parent as usize];
        assert!(p.level < e.level, "block {i}");
        assert_eq!(e.offset, 4 * tree.blocks[i].start as u64);
    }
    let bytes = index.encode();
    assert_eq!(bytes.len(), ENTRY_BYTES * tree.blocks.len());
    let blks = 4 * tree.words.len() as u64;
    assert_eq!(BlockIndex::decode(&bytes, &tree.blocks, blks, tree.depth).unwrap(), index);
    assert_eq!(block_of(&tree.blocks, tree.root), Some(0));
}

#[test]
fn hostile_index_is_refused() {
    let tree = multi_block(7);
    let index = BlockIndex::build(&tree).unwrap();
    let good = index.encode();
    let blks = 4 * tree.words.len() as u64;
    let field = |e: usize, at: usize| e * ENTRY_BYTES + at;
    let mut cases: Vec<(&str, Vec<u8>)> = Vec::new();
    let mut put = |name: &'static str, at: usize, v: &[u8]| {
        let mut b = good.clone();
        b[at..at + v.len()].copy_from_slice(v);
        cases.push((name, b));
    };
    put("offset", field(1, 0), &(u64::MAX - 3).to_le_bytes());
    put("length", field(1, 8), &u32::MAX.to_le_bytes());
    put("level", field(1, 16), &99u32.to_le_bytes());
    put("parent self", field(1, 20), &1u32.to_le_bytes());
    put("parent out", field(2, 20), &u32::MAX.to_le_bytes());
    put("root level", field(0, 16), &1u32.to_le_bytes());
    put("cycle", field(1, 16), &0u32.to_le_bytes());
    for (name, bytes) in &cases {
        let e = BlockIndex::decode(bytes, &tree.blocks, blks, tree.depth);
        assert!(matches!(e, Err(StreamError::Index(_))), "{name}: {e:?}");
    }
    assert!(BlockIndex::decode(&good[..good.len() - 1], &tree.blocks, blks, tree.depth).is_err());
    let short = 4 * (tree.blocks.last().unwrap().start as u64 + tree.blocks.last().unwrap().len as u64) - 4;
    assert!(BlockIndex::decode(&good, &tree.blocks, short, tree.depth).is_err());
}

#[test]
fn reader_reads_single_blocks_and_checks_them() {
    let tree = multi_block(7);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.esvo");
    write_indexed(&tree, &path).unwrap();
    // Other readers skip the optional section.
    let back = esvo::format::file::load(&path).unwrap();
    assert_eq!(back.words, tree.words);
    let file = BlockFile::open(&path).unwrap();
    assert_eq!(file.info().blocks, tree.blocks);
    for (i, b) in tree.blocks.iter().enumerate() {
        let words = file.read_block(i as u32).unwrap();
        assert_eq!(words[..], tree.words[b.start as usize..(b.start + b.len) as usize]);
    }
    assert!(file.read_block(tree.blocks.len() as u32).is_err());

    // A flipped byte in block 1 (after opening): its checksum fails, the others still read.
    let (_, layout) = esvo::format::file::read_with_layout(&path).unwrap();
    let blks = layout.sections.iter().find(|s| &s.tag == b"BLKS").unwrap().offset as usize;
    let mut bytes = std::fs::read(&path).unwrap();
    bytes[blks + 4 * tree.blocks[1].start as usize + 20] ^= 0x40;
    std::fs::write(&path, &bytes).unwrap();
    let err = file.read_block(1).unwrap_err();
    assert!(matches!(err, StreamError::Block { block: 1, .. }), "{err}");
    assert!(err.to_string().contains("checksum"), "{err}");
    assert!(file.read_block(0).is_ok());
    // Truncated at run time: the last block cannot be read, the first still can.
    let last = tree.blocks.len() as u32 - 1;
    let cut = blks + 4 * tree.blocks[last as usize].start as usize + 8;
    std::fs::OpenOptions::new().write(true).open(&path).unwrap().set_len(cut as u64).unwrap();
    let err = file.read_block(last).unwrap_err();
    assert!(err.to_string().contains("read failed"), "{err}");
    assert!(file.read_block(0).is_ok());

    // A file without the index names the fix.
    let plain = dir.path().join("plain.esvo");
    esvo::format::file::write(&tree, &plain).unwrap();
    let err = BlockFile::open(&plain).err().unwrap();
    assert!(err.to_string().contains("stream-index"), "{err}");
}

#[test]
fn fully_resident_paged_cast_equals_the_reference() {
    let tree = multi_block(8);
    let all: Vec<u32> = (0..tree.blocks.len() as u32).collect();
    let (words, map) = pool(&tree, &all);
    let mem = map.memory(&words);
    let options = CastOptions { contours: tree.has_contours, ..Default::default() };
    let mut hits = 0;
    for ray in rays(4000, 7) {
        let want = cast_ray(&tree.words, tree.root, &ray, &options).unwrap();
        let got = cast_paged(&mem, tree.root, &ray, &options).unwrap();
        assert_eq!(got.absent, None);
        let mut cast = got.cast;
        if cast.hit {
            cast.node = mem.virtual_of(cast.node).unwrap();
            hits += 1;
        } else {
            cast.node = want.node;
        }
        assert_eq!(cast.t.to_bits(), want.t.to_bits());
        assert_eq!(cast, want, "{ray:?}");
    }
    assert!(hits > 1000, "{hits} hits");
}

#[test]
fn partly_resident_cast_stops_at_absent_blocks() {
    let tree = multi_block(8);
    let index = BlockIndex::build(&tree).unwrap();
    // Block 0 and every block whose parent chain has even ids only.
    let resident: Vec<u32> = (0..tree.blocks.len() as u32)
        .filter(|&b| {
            let mut c = b;
            while c != 0 {
                if c % 3 == 1 {
                    return false;
                }
                c = index.entries[c as usize].parent;
            }
            true
        })
        .collect();
    assert!(resident.len() < tree.blocks.len());
    let (words, map) = pool(&tree, &resident);
    let mem = map.memory(&words);
    let options = CastOptions { contours: tree.has_contours, ..Default::default() };
    let (mut stopped, mut same) = (0, 0);
    for ray in rays(4000, 11) {
        let want = cast_ray(&tree.words, tree.root, &ray, &options).unwrap();
        let got = cast_paged(&mem, tree.root, &ray, &options).unwrap();
        match got.absent {
            Some(b) => {
                stopped += 1;
                assert!(!resident.contains(&b), "block {b} is resident");
                // The ray stopped in a resident block at the deepest resident voxel, an
                // internal one, no later than the full cast's hit.
                assert!(mem.virtual_of(got.cast.node).is_some());
                assert!(got.cast.hit && got.cast.scale > 23 - tree.depth);
                assert!(got.cast.t <= want.t);
            }
            None => {
                same += 1;
                let mut cast = got.cast;
                if cast.hit {
                    cast.node = mem.virtual_of(cast.node).unwrap();
                } else {
                    cast.node = want.node;
                }
                assert_eq!(cast, want);
            }
        }
    }
    assert!(stopped > 50 && same > 50, "{stopped} stopped, {same} unchanged");
}

#[test]
fn residency_pins_the_root_and_evicts_the_least_recently_used() {
    use esvo::stream::{Residency, StreamInfo};
    let tree = multi_block(8);
    let index = BlockIndex::build(&tree).unwrap();
    let info = StreamInfo {
        depth: tree.depth,
        cube: tree.cube,
        root: tree.root,
        word_count: tree.words.len() as u64,
        has_contours: tree.has_contours,
        source: tree.source.clone(),
        blocks: tree.blocks.clone(),
        index: index.clone(),
        attributes: esvo::format::AttributeMode::Palette,
        records: None,
    };
    let page = PAGE_DWORDS as u64 * 4;
    let root_pages = block_pages(&tree.blocks[0]) as u64;
    let err = Residency::new(&info, (root_pages - 1) * page).unwrap_err();
    assert!(matches!(err, StreamError::Budget(_)), "{err}");
    // Room for the root and the two largest other blocks.
    let mut sizes: Vec<u64> = (1..tree.blocks.len()).map(|b| block_pages(&tree.blocks[b]) as u64).collect();
    sizes.sort_unstable();
    let pool = root_pages + sizes[sizes.len() - 1] + sizes[sizes.len() - 2];
    let mut r = Residency::new(&info, pool * page).unwrap();
    assert!(r.place(0, 0).is_some());
    r.map(0, &info);
    // Priority: nearer the root first, then more rays.
    let n = tree.blocks.len() as u32;
    let reqs: Vec<(u32, u32)> = (1..n).map(|b| (b, b % 5)).collect();
    let order = r.schedule(&reqs);
    assert_eq!(order.len(), n as usize - 1);
    for w in order.windows(2) {
        let (a, b) = (&index.entries[w[0] as usize], &index.entries[w[1] as usize]);
        assert!(a.level < b.level || (a.level == b.level && w[0] % 5 >= w[1] % 5), "{w:?}");
    }
    // Scheduled blocks are in flight: not handed out twice.
    assert!(r.schedule(&reqs).is_empty());
    // Fill the pool frame after frame; the root stays, old blocks go first.
    let mut frame = 1;
    let mut placed = vec![0u32];
    for &b in order.iter().take(12) {
        frame += 2;
        if let Some((_, gone)) = r.place(b, frame) {
            assert!(!gone.contains(&0), "the root is pinned");
            placed.retain(|p| !gone.contains(p));
            for g in &gone {
                assert!(!r.is_resident(*g));
            }
            placed.push(b);
            r.sync_table(&info);
            r.map(b, &info);
        }
        assert!(r.is_resident(0));
    }
    r.sync_table(&info);
    assert_eq!(r.resident(), placed.len());
    // A block used by the previous frame is pinned.
    let last = *placed.last().unwrap();
    let page_of = |b: u32| r.map.table[(tree.blocks[b as usize].start / PAGE_DWORDS) as usize];
    let used_page = page_of(last);
    r.touch_pages([used_page], frame + 1);
    let other = order[12..].iter().copied().find(|&b| !r.is_resident(b)).unwrap();
    if let Some((_, gone)) = r.place(other, frame + 2) {
        assert!(!gone.contains(&last));
    }
}
