//! A small, independent SVDAG encoder for the tests: hash-consing a voxel set into the
//! layout of `esvo::dag` (interior nodes with prefix leaf counts, 4³ leaf bricks),
//! post-order, so that the trace
//! tests do not depend on the library's builder.

#![allow(dead_code)]

use std::collections::HashMap;

use esvo::dag::{DagAttributes, Svdag};
use esvo::format::attrib::{encode_compact, palette_value};
use esvo::format::{AttributeMode, BuildError, Cube, LeafVoxel, VoxelSource};

struct Encoder {
    depth: u32,
    words: Vec<u32>,
    interned: HashMap<(u32, Vec<u32>), u32>,
}

impl Encoder {
    fn intern(&mut self, level: u32, node: Vec<u32>) -> u32 {
        if let Some(&i) = self.interned.get(&(level, node.clone())) {
            return i;
        }
        let i = self.words.len() as u32;
        self.words.extend_from_slice(&node);
        self.interned.insert((level, node), i);
        i
    }

    /// The node of the voxels in `v` (all inside one node on `level`): its word index.
    fn node(&mut self, v: &[LeafVoxel], level: u32) -> u32 {
        let d = self.depth;
        if level == d - 2 {
            let mask = v.iter().fold(0u64, |m, x| m | 1 << (x.morton & 63));
            return self.intern(level, vec![mask as u32, (mask >> 32) as u32]);
        }
        let shift = 3 * (d - level - 1);
        let mut mask = 0u32;
        let mut ptrs = Vec::new();
        // Prefix leaf counts of the children after the first: the voxels before them.
        let mut prefixes = Vec::new();
        let mut start = 0;
        while start < v.len() {
            let c = (v[start].morton >> shift) & 7;
            let end = start + v[start..].iter().take_while(|x| (x.morton >> shift) & 7 == c).count();
            mask |= 1 << c;
            if start > 0 {
                prefixes.push(start as u32);
            }
            ptrs.push(self.node(&v[start..end], level + 1));
            start = end;
        }
        let mut node = vec![mask];
        node.extend(ptrs);
        node.extend(prefixes);
        self.intern(level, node)
    }
}

/// The voxels of a fixed-depth source, in Morton order.
pub fn voxels(source: &dyn VoxelSource) -> Vec<LeafVoxel> {
    let mut out = Vec::new();
    source
        .visit(&mut |v| {
            out.push(v);
            Ok::<(), BuildError>(())
        })
        .expect("visit");
    out
}

/// The SVDAG of `voxels` (strictly increasing Morton codes, `depth >= 2`).
pub fn encode(voxels: &[LeafVoxel], depth: u32, cube: Cube, mode: AttributeMode) -> Svdag {
    assert!(depth >= 2);
    assert!(voxels.windows(2).all(|w| w[0].morton < w[1].morton), "sorted voxels");
    let mut e = Encoder { depth, words: Vec::new(), interned: HashMap::new() };
    let root = e.node(voxels, 0);
    let attributes = match mode {
        AttributeMode::Palette => {
            let (color, normal) = voxels.iter().map(|v| palette_value(&v.attr)).unzip();
            DagAttributes::Palette { color, normal }
        }
        AttributeMode::Compact | AttributeMode::Compact6 => {
            DagAttributes::Compact { records: voxels.iter().map(|v| encode_compact(&v.attr)).collect() }
        }
    };
    Svdag { words: e.words, root, depth, leaf_count: voxels.len() as u64, cube, attributes }
}

/// The SVDAG of a fixed-depth source.
pub fn encode_source(source: &dyn VoxelSource, cube: Cube, mode: AttributeMode) -> Svdag {
    encode(&voxels(source), source.depth(), cube, mode)
}
