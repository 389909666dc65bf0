//! Octrees for the file tests. Until they come from `format::build`, they are hand-made:
//! structurally consistent (aligned blocks, root in block 0, compact base per qword slot)
//! with arbitrary word contents, which is all the file layer looks at.

#![allow(dead_code)]

use esvo::format::{AttributeMode, AttributeStore, BlockRange, CompactAttributes, Cube, Octree, OctreeStats};
use rand::{Rng, SeedableRng};

pub fn sample(mode: AttributeMode, seed: u64) -> Octree {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    let blocks = vec![BlockRange { start: 0, len: 300 }, BlockRange { start: 2048, len: 90 }];
    let words: Vec<u32> = (0..2048 + 90).map(|_| rng.gen()).collect();
    let attributes = match mode {
        AttributeMode::Palette => AttributeStore::Palette,
        AttributeMode::Compact => AttributeStore::Compact({
            let records: Vec<[u8; 5]> = (0..40).map(|_| rng.gen()).collect();
            let base = (0..words.len().div_ceil(2))
                .map(|i| if i % 3 == 0 { rng.gen_range(0..40) } else { u32::MAX })
                .collect();
            CompactAttributes { base, records }
        }),
        AttributeMode::Compact6 => AttributeStore::Compact6({
            let records: Vec<[u8; 6]> = (0..40).map(|_| rng.gen()).collect();
            let base = (0..words.len().div_ceil(2))
                .map(|i| if i % 3 == 0 { rng.gen_range(0..40) } else { u32::MAX })
                .collect();
            CompactAttributes { base, records }
        }),
    };
    Octree {
        words,
        blocks,
        root: 2,
        depth: 5,
        cube: Cube { origin: [-1.5, 0.25, 3.0], size: 2.75 },
        attributes,
        has_contours: false,
        stats: OctreeStats { nodes: 12, leaves: 77, pages: 2, topology_bytes: 1560, ..Default::default() },
        source: "hand-made".into(),
        build_options: r#"{"attributes":"palette"}"#.into(),
    }
}
