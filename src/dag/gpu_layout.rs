//! The packed GPU layout of an SVDAG (spec §11.6): the file's words with every child
//! pointer of an interior node replaced by `child << 8 | child_mask`, where `child_mask` is
//! the child's 2³ mask (an interior child's mask word, a brick child's mask of non-empty
//! level-`D-1` voxels). Node positions and sizes are the file's, so roots, prefix counts
//! and bricks are unchanged; a kernel gets each child's mask with its pointer. Derived at
//! upload from a validated DAG; the file format does not change.

use super::{Svdag, BRICK_WORDS, INTERIOR_HEADER_WORDS};

/// Word indices the packed pointers hold (24 bits): DAGs of more words keep the pointer
/// layout.
pub const MAX_PACKED_WORDS: usize = 1 << 24;

/// The 2³ mask of a brick's level-`D-1` voxels: bit `c` set when byte `c` of the 64-bit
/// mask `lo | hi << 32` is non-zero (the GLSL `dag_brick_children`).
pub fn brick_children(lo: u32, hi: u32) -> u32 {
    let mask = lo as u64 | (hi as u64) << 32;
    (0..8).filter(|c| (mask >> (8 * c)) & 0xFF != 0).fold(0, |m, c| m | 1 << c)
}

/// The packed words of a validated DAG ([`super::validate`]), or `None` when it has more
/// than [`MAX_PACKED_WORDS`] words or (not for a valid DAG) a word it needs lies outside.
/// Each interior node is packed once however many parents it has.
pub fn packed_words(d: &Svdag) -> Option<Vec<u32>> {
    if d.words.len() > MAX_PACKED_WORDS {
        return None;
    }
    let w = &d.words;
    let mut out = w.clone();
    let brick_level = d.depth.checked_sub(2)?;
    let mut seen = vec![false; w.len()];
    // (node word, level); interior nodes only.
    let mut stack: Vec<(u32, u32)> = Vec::new();
    if brick_level > 0 {
        stack.push((d.root, 0));
    }
    // A valid DAG visits each word once; the cap only bounds a malformed one.
    let mut steps = 0usize;
    while let Some((node, level)) = stack.pop() {
        steps += 1;
        if steps > w.len() + 1 {
            return None;
        }
        let n = node as usize;
        if *seen.get(n)? {
            continue;
        }
        seen[n] = true;
        let mask = w.get(n)? & 0xFF;
        for rank in 0..mask.count_ones() as usize {
            let slot = n + INTERIOR_HEADER_WORDS as usize + rank;
            let child = *w.get(slot)?;
            let c = child as usize;
            let child_mask = if level + 1 == brick_level {
                let _ = w.get(c + BRICK_WORDS as usize - 1)?;
                brick_children(w[c], w[c + 1])
            } else {
                stack.push((child, level + 1));
                w.get(c)? & 0xFF
            };
            out[slot] = child << 8 | child_mask;
        }
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::format::{AttributeMode, Attributes, Cube, VoxelSet};

    fn dag_of(depth: u32, coords: &[[u32; 3]]) -> Svdag {
        let set = VoxelSet::from_coords(depth, coords.iter().copied(), Attributes::default());
        crate::dag::from_source(&set, Cube::default(), AttributeMode::Palette, None).expect("build")
    }

    #[test]
    fn brick_children_marks_the_non_empty_bytes() {
        assert_eq!(brick_children(0, 0), 0);
        assert_eq!(brick_children(0x0000_0100, 0), 0b10);
        assert_eq!(brick_children(0x8000_0001, 0x0001_0000), 0b0100_1001);
        assert_eq!(brick_children(u32::MAX, u32::MAX), 0xFF);
    }

    #[test]
    fn pointers_carry_the_child_masks() {
        for depth in 2..7 {
            let n = 1u32 << depth;
            let coords: Vec<[u32; 3]> = (0..300u32)
                .map(|i| [(i * 7) % n, (i * 13 + i / 5) % n, (i * i) % n])
                .chain((0..n).map(|i| [i, i, 0]))
                .collect();
            let dag = dag_of(depth, &coords);
            crate::dag::validate(&dag).expect("valid");
            let packed = packed_words(&dag).expect("packs");
            assert_eq!(packed.len(), dag.words.len());
            // Walk the file's layout and check each pointer slot, and that nothing else moved.
            let mut pointer_slots = 0;
            let mut changed = vec![false; dag.words.len()];
            let mut stack = if depth > 2 { vec![(dag.root, 0u32)] } else { vec![] };
            while let Some((node, level)) = stack.pop() {
                let mask = dag.words[node as usize] & 0xFF;
                for rank in 0..mask.count_ones() {
                    let slot = (node + 1 + rank) as usize;
                    let child = dag.words[slot];
                    let expect = if level + 1 == depth - 2 {
                        brick_children(dag.words[child as usize], dag.words[child as usize + 1])
                    } else {
                        stack.push((child, level + 1));
                        dag.words[child as usize] & 0xFF
                    };
                    assert_ne!(expect, 0, "depth {depth}: empty child");
                    assert_eq!(packed[slot], child << 8 | expect, "depth {depth}: slot {slot}");
                    if !changed[slot] {
                        pointer_slots += 1;
                    }
                    changed[slot] = true;
                }
            }
            for (i, (&a, &b)) in packed.iter().zip(&dag.words).enumerate() {
                assert!(changed[i] || a == b, "depth {depth}: word {i} is not a pointer but changed");
            }
            assert_eq!(pointer_slots > 0, depth > 2, "depth {depth}");
        }
    }

    #[test]
    fn too_many_words_keep_the_pointer_layout() {
        let mut dag = dag_of(4, &[[0, 0, 0], [3, 2, 1]]);
        assert!(packed_words(&dag).is_some());
        dag.words.resize(MAX_PACKED_WORDS + 1, 0);
        assert!(packed_words(&dag).is_none());
    }
}
