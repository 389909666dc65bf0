//! The earlier SVDAG node layout (section `DAGN`, docs/FORMAT.md §3.5), read and converted
//! to the current one (spec §11.1) so that files written before prefix counts still load.
//!
//! In that layout an interior node is its child mask, the leaf count of the node itself,
//! then one pointer per present child (`2 + n` words); bricks are as now. A ray had to sum
//! the counts of the preceding siblings at every level; the current layout stores those
//! sums (the prefix counts) with the pointers instead.
//!
//! The conversion checks what the old validation checked (every word in exactly one node
//! reachable from the root, pointers to the start of a node one level down, stored counts
//! equal to the children's sum), so a damaged old file is one clean error, never a
//! different DAG; the result then goes through [`super::validate`] like any other.

use super::{interior_words, DagError, BRICK_WORDS, MAX_DEPTH, MIN_DEPTH};

/// Words of an interior node of the old layout before its pointers (mask, leaf count).
pub const HEADER_WORDS: u32 = 2;

/// Word not part of any node yet.
const FREE: u8 = u8::MAX;
/// Word inside a node (not its first word).
const INSIDE: u8 = u8::MAX - 1;

/// A node being converted: its old word, level, the next child rank, and what its
/// children became (new word index and leaf count, by rank).
struct Frame {
    at: u32,
    level: u32,
    next: u32,
    children: [u32; 8],
    leaves: [u64; 8],
}

/// Convert the old-layout `words` with root `root` of a DAG of `depth` levels; returns the
/// new words and root. Children are written before their parents, as the builder does.
pub fn convert(words: &[u32], root: u32, depth: u32) -> Result<(Vec<u32>, u32), DagError> {
    if !(MIN_DEPTH..=MAX_DEPTH).contains(&depth) {
        return Err(DagError::BadDepth { depth, max: MAX_DEPTH });
    }
    if u32::try_from(words.len()).is_err() {
        return Err(DagError::TooManyWords);
    }
    let brick_level = depth - 2;
    let node_err =
        |word: u32, level: u32, problem: String| DagError::Node { word: word as u64, level, problem };
    // Per old word: FREE, INSIDE, or the level of the node starting there.
    let mut mark = vec![FREE; words.len()];
    // Per old node start: its new word index and its leaves (once converted).
    let mut new_at = vec![u32::MAX; words.len()];
    let mut leaves_of = vec![0u64; words.len()];
    let mut out: Vec<u32> = Vec::with_capacity(words.len());

    // Claim the old node at `at` on `level`; returns its length.
    let claim = |mark: &mut Vec<u8>, at: u32, level: u32| -> Result<usize, DagError> {
        let a = at as usize;
        let len = if level == brick_level {
            BRICK_WORDS as usize
        } else {
            let m = *words
                .get(a)
                .ok_or_else(|| node_err(at, level, "node starts past the end of the words".into()))?;
            if m == 0 || m >> 8 != 0 {
                return Err(node_err(
                    at,
                    level,
                    format!("child mask word {m:#x} is empty or has reserved bits"),
                ));
            }
            (HEADER_WORDS + m.count_ones()) as usize
        };
        if a + len > words.len() {
            return Err(node_err(
                at,
                level,
                format!("node of {len} words runs past the end of the {} words", words.len()),
            ));
        }
        if let Some(k) = (a..a + len).find(|&k| mark[k] != FREE) {
            return Err(node_err(at, level, format!("node overlaps another node at word {k}")));
        }
        mark[a] = level as u8;
        mark[a + 1..a + len].fill(INSIDE);
        Ok(len)
    };
    // Convert a brick (copied as it is).
    let brick = |out: &mut Vec<u32>, at: u32| -> Result<(u32, u64), DagError> {
        let (lo, hi) = (words[at as usize], words[at as usize + 1]);
        if lo == 0 && hi == 0 {
            return Err(node_err(at, brick_level, "leaf brick with an empty mask".into()));
        }
        let n = u32::try_from(out.len()).map_err(|_| DagError::TooManyWords)?;
        out.extend_from_slice(&[lo, hi]);
        Ok((n, (lo.count_ones() + hi.count_ones()) as u64))
    };

    if root as usize >= words.len() {
        return Err(DagError::Dag(format!("root word {root} lies past the {} words", words.len())));
    }
    claim(&mut mark, root, 0)?;
    let new_root = if brick_level == 0 {
        brick(&mut out, root)?.0
    } else {
        let frame = |at, level| Frame { at, level, next: 0, children: [0; 8], leaves: [0; 8] };
        let mut stack = vec![frame(root, 0)];
        loop {
            let Some(f) = stack.last_mut() else {
                return Err(DagError::Dag("conversion lost the root".into()));
            };
            let a = f.at as usize;
            let n = (words[a] & 0xFF).count_ones();
            if f.next == n {
                // All children converted: check the stored count, then write the node.
                let sum = f.leaves[..n as usize].iter().fold(0u64, |s, &l| s.saturating_add(l));
                if words[a + 1] as u64 != sum {
                    return Err(node_err(
                        f.at,
                        f.level,
                        format!("stores {} leaves, its children hold {sum}", words[a + 1]),
                    ));
                }
                let at = u32::try_from(out.len()).map_err(|_| DagError::TooManyWords)?;
                let mut node = [0u32; 16];
                node[0] = words[a] & 0xFF;
                let mut before = 0u64;
                for r in 0..n as usize {
                    node[1 + r] = f.children[r];
                    if r > 0 {
                        node[n as usize + r] =
                            u32::try_from(before).map_err(|_| DagError::TooManyLeaves(before))?;
                    }
                    before = before.saturating_add(f.leaves[r]);
                }
                out.extend_from_slice(&node[..interior_words(n) as usize]);
                new_at[a] = at;
                leaves_of[a] = sum;
                stack.pop();
                match stack.last_mut() {
                    Some(p) => {
                        p.children[p.next as usize] = at;
                        p.leaves[p.next as usize] = sum;
                        p.next += 1;
                    }
                    None => break at,
                }
                continue;
            }
            let ptr_word = f.at + HEADER_WORDS + f.next;
            let child = words[ptr_word as usize];
            let child_level = f.level + 1;
            let (level, rank) = (f.level, f.next as usize);
            let done = match mark.get(child as usize).copied() {
                None => {
                    return Err(node_err(
                        ptr_word,
                        level,
                        format!("child pointer {child} lies past the {} words", words.len()),
                    ))
                }
                Some(FREE) => {
                    claim(&mut mark, child, child_level)?;
                    if child_level == brick_level {
                        let (at, l) = brick(&mut out, child)?;
                        new_at[child as usize] = at;
                        leaves_of[child as usize] = l;
                        Some((at, l))
                    } else {
                        if stack.len() > MAX_DEPTH as usize {
                            return Err(node_err(child, child_level, "path deeper than the DAG".into()));
                        }
                        stack.push(frame(child, child_level));
                        None
                    }
                }
                // A node of the right level is converted once its check has ended (nodes
                // still on the stack are ancestors, of smaller levels).
                Some(l) if l as u32 == child_level && new_at[child as usize] != u32::MAX => {
                    Some((new_at[child as usize], leaves_of[child as usize]))
                }
                Some(INSIDE) => {
                    return Err(node_err(
                        ptr_word,
                        level,
                        format!("child pointer {child} leads into the middle of a node"),
                    ))
                }
                Some(l) => {
                    return Err(node_err(
                        ptr_word,
                        level,
                        format!("child pointer {child} leads to a node of level {l}, not {child_level}"),
                    ))
                }
            };
            if let (Some((at, l)), Some(f)) = (done, stack.last_mut()) {
                f.children[rank] = at;
                f.leaves[rank] = l;
                f.next += 1;
            }
        }
    };
    if let Some(k) = mark.iter().position(|&m| m == FREE) {
        return Err(node_err(k as u32, 0, "word belongs to no node reachable from the root".into()));
    }
    Ok((out, new_root))
}

/// The old layout of a valid DAG in the current one (the inverse of [`convert`], for
/// tests: it panics on a malformed DAG).
#[cfg(test)]
pub(crate) fn to_count_layout(words: &[u32], root: u32, depth: u32) -> (Vec<u32>, u32) {
    use std::collections::HashMap;
    fn node(
        w: &[u32],
        at: u32,
        level: u32,
        depth: u32,
        out: &mut Vec<u32>,
        memo: &mut HashMap<u32, (u32, u32)>,
    ) -> (u32, u32) {
        if let Some(&r) = memo.get(&at) {
            return r;
        }
        let r = if level + 2 == depth {
            let a = at as usize;
            out.extend_from_slice(&w[a..a + 2]);
            ((out.len() - 2) as u32, w[a].count_ones() + w[a + 1].count_ones())
        } else {
            let n = (w[at as usize] & 0xFF).count_ones();
            let kids: Vec<(u32, u32)> =
                (0..n).map(|k| node(w, w[(at + 1 + k) as usize], level + 1, depth, out, memo)).collect();
            let count = kids.iter().map(|k| k.1).sum();
            let here = out.len() as u32;
            out.extend([w[at as usize], count]);
            out.extend(kids.iter().map(|k| k.0));
            (here, count)
        };
        memo.insert(at, r);
        r
    }
    let mut out = Vec::new();
    let (root, _) = node(words, root, 0, depth, &mut out, &mut HashMap::new());
    (out, root)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn built_dags_survive_the_round_trip() {
        for (name, depth) in [("sphere", 6), ("default", 6), ("checkerboard", 5), ("one-voxel", 2)] {
            let scene = crate::scene::by_name(name, depth).unwrap();
            let d = crate::dag::from_source(
                scene.as_ref(),
                scene.cube(),
                crate::format::AttributeMode::Compact,
                None,
            )
            .unwrap();
            let (old, old_root) = to_count_layout(&d.words, d.root, d.depth);
            let (words, root) = convert(&old, old_root, d.depth).unwrap();
            // The same DAG, its nodes in another order (the builder writes a node when
            // the next one begins, the conversion in depth-first post-order).
            let back = crate::dag::Svdag { words, root, ..d.clone() };
            assert_eq!(crate::dag::validate(&back), crate::dag::validate(&d), "{name}");
            assert_eq!(crate::dag::expand(&back), crate::dag::expand(&d), "{name}");
            assert_eq!(crate::dag::stats(&back), crate::dag::stats(&d), "{name}");
        }
    }

    #[test]
    fn shared_brick_converts() {
        // Old: brick [1, 0]; root: mask 0b11, count 2, both pointers to the brick.
        let (w, root) = convert(&[1, 0, 0b11, 2, 0, 0], 2, 3).unwrap();
        assert_eq!((w, root), (vec![1, 0, 0b11, 0, 0, 1], 2));
    }

    #[test]
    fn damaged_old_nodes_are_errors() {
        let cases: &[(&[u32], &str)] = &[
            (&[1, 0, 0b11, 3, 0, 0], "word 2 (level 0): stores 3 leaves, its children hold 2"),
            (&[1, 0, 0b11, 2, 0, 9], "word 5 (level 0): child pointer 9 lies past"),
            (&[1, 0, 0b11, 2, 0, 1], "word 5 (level 0): child pointer 1 leads into the middle"),
            (&[1, 0, 0b11, 2, 0, 2], "word 5 (level 0): child pointer 2 leads to a node of level 0"),
            (&[1, 0, 0b1, 1, 0, 7], "word 5 (level 0): word belongs to no node"),
        ];
        for (words, want) in cases {
            let got = convert(words, 2, 3).unwrap_err().to_string();
            assert!(got.contains(want), "{got:?} does not say {want:?}");
        }
    }
}
