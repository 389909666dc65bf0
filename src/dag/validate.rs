//! Proof that an [`Svdag`] is well formed (spec §11.4): what every reader of a DAG it did
//! not build must run before following a pointer.
//!
//! One walk from the root, depth first, each node checked once: a mark per word records
//! the level of the node that starts there (or that the word belongs to a node), so a node
//! shared by many parents is checked once, a pointer into the middle of a node or to a
//! node of another level is an error, and so is a pointer that goes "up" (its target is
//! marked with a smaller level). Levels strictly increase along every path, so the walk
//! ends after at most one visit per word; the iteration count is capped all the same.

use super::{
    interior_words, prefix_word, DagError, Svdag, BRICK_WORDS, INTERIOR_HEADER_WORDS, MAX_DEPTH, MIN_DEPTH,
};
use serde::Serialize;

/// What a valid DAG holds.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct DagSummary {
    /// Levels below the root.
    pub depth: u32,
    /// Words of the node array.
    pub words: u64,
    /// Leaf voxels.
    pub leaf_count: u64,
    /// Unique nodes per level `0..=depth − 2` (the last entry counts the bricks).
    pub nodes_per_level: Vec<u64>,
}

impl DagSummary {
    /// Unique nodes of all levels.
    pub fn nodes(&self) -> u64 {
        self.nodes_per_level.iter().sum()
    }
}

/// Word not part of any node yet.
const FREE: u8 = u8::MAX;
/// Word inside a node (not its first word).
const INSIDE: u8 = u8::MAX - 1;
/// First word of a node whose check has begun but not ended (its subtree is on the stack).
const OPEN: u8 = u8::MAX - 2;

/// Check every rule of spec §11.4 and return the counts. The first problem found is
/// returned, naming the word index where it applies.
pub fn validate(d: &Svdag) -> Result<DagSummary, DagError> {
    match d.attributes.len() {
        None => return Err(DagError::Dag("the colour and normal arrays differ in length".into())),
        Some(n) if n != d.leaf_count => {
            return Err(DagError::Dag(format!("{n} attribute entries for {} leaf voxels", d.leaf_count)))
        }
        Some(_) => {}
    }
    validate_nodes(&d.words, d.root, d.depth, d.leaf_count)
}

/// The rules of [`validate`] that concern the nodes alone (for a [`super::build::Geometry`]
/// whose attributes went elsewhere).
pub fn validate_nodes(words: &[u32], root: u32, depth: u32, leaf_count: u64) -> Result<DagSummary, DagError> {
    struct Nodes<'a> {
        words: &'a [u32],
        root: u32,
        depth: u32,
        leaf_count: u64,
    }
    let d = Nodes { words, root, depth, leaf_count };
    if !(MIN_DEPTH..=MAX_DEPTH).contains(&d.depth) {
        return Err(DagError::BadDepth { depth: d.depth, max: MAX_DEPTH });
    }
    if u32::try_from(d.words.len()).is_err() {
        return Err(DagError::TooManyWords);
    }
    if d.leaf_count > u32::MAX as u64 {
        return Err(DagError::TooManyLeaves(d.leaf_count));
    }
    let brick_level = d.depth - 2;
    let words = &d.words;
    // Per word: FREE, INSIDE, OPEN, or the level of the checked node starting there.
    let mut mark = vec![FREE; words.len()];
    let mut summary = DagSummary {
        depth: d.depth,
        words: words.len() as u64,
        leaf_count: d.leaf_count,
        nodes_per_level: vec![0; brick_level as usize + 1],
    };
    let node_err =
        |word: u32, level: u32, problem: String| DagError::Node { word: word as u64, level, problem };

    // Claim the words of a node at `level` starting at `at`; check its own words.
    let mut claim = |mark: &mut Vec<u8>, at: u32, level: u32| -> Result<usize, DagError> {
        let a = at as usize;
        let len = if level == brick_level {
            BRICK_WORDS as usize
        } else {
            let m = *words.get(a).ok_or_else(|| {
                node_err(at, level, format!("node starts past the end of the {} words", words.len()))
            })?;
            if m == 0 {
                return Err(node_err(at, level, "interior node with an empty child mask".into()));
            }
            if m >> 8 != 0 {
                return Err(node_err(at, level, format!("child mask word {m:#x} has reserved bits set")));
            }
            interior_words(m.count_ones()) as usize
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
        if level == brick_level && words[a] == 0 && words[a + 1] == 0 {
            return Err(node_err(at, level, "leaf brick with an empty mask".into()));
        }
        mark[a] = OPEN;
        mark[a + 1..a + len].fill(INSIDE);
        summary.nodes_per_level[level as usize] += 1;
        Ok(len)
    };

    // A stack frame: the node, its level, the next child rank to look at, the leaf sum.
    struct Frame {
        at: u32,
        level: u32,
        next: u32,
        sum: u64,
    }
    // Leaves below a checked node: along its last children, the prefix count of each
    // (the leaves before the last child) down to the brick's popcount (at most `depth`
    // steps; every word read belongs to a checked node).
    let leaves_of_checked = |mut at: u32, mut level: u32| -> u64 {
        let mut sum = 0u64;
        while level < brick_level {
            let n = (words[at as usize] & 0xFF).count_ones();
            if n > 1 {
                sum += words[prefix_word(at, n, n - 1) as usize] as u64;
            }
            at = words[(at + INTERIOR_HEADER_WORDS + n - 1) as usize];
            level += 1;
        }
        let a = at as usize;
        sum + (words[a] as u64 | (words[a + 1] as u64) << 32).count_ones() as u64
    };

    let root_leaves;
    if d.root as usize >= words.len() {
        return Err(DagError::Dag(format!("root word {} lies past the {} words", d.root, words.len())));
    }
    claim(&mut mark, d.root, 0)?;
    if brick_level == 0 {
        mark[d.root as usize] = 0;
        root_leaves = leaves_of_checked(d.root, 0);
    } else {
        let mut stack = vec![Frame { at: d.root, level: 0, next: 0, sum: 0 }];
        // Each word is claimed at most once and every step claims or finishes one node or
        // follows one pointer; the cap only guards against a mistake in that argument.
        let mut budget = 4 * words.len() as u64 + 16;
        root_leaves = loop {
            budget = budget.checked_sub(1).ok_or_else(|| DagError::Dag("validation did not end".into()))?;
            let Some(f) = stack.last_mut() else {
                return Err(DagError::Dag("validation lost the root".into()));
            };
            let a = f.at as usize;
            let children = (words[a] & 0xFF).count_ones();
            if f.next == children {
                // All children checked (each prefix count was checked before its child).
                mark[a] = f.level as u8;
                let sum = f.sum;
                stack.pop();
                match stack.last_mut() {
                    Some(parent) => parent.sum = parent.sum.saturating_add(sum),
                    None => break sum,
                }
                continue;
            }
            if f.next > 0 {
                // The prefix count of this child: the leaves of the children before it.
                let at = prefix_word(f.at, children, f.next);
                let stored = words[at as usize] as u64;
                if stored != f.sum {
                    return Err(node_err(
                        at,
                        f.level,
                        format!(
                            "prefix count {stored} of child rank {}, its preceding children hold {}",
                            f.next, f.sum
                        ),
                    ));
                }
            }
            let ptr_word = f.at + INTERIOR_HEADER_WORDS + f.next;
            let child = words[ptr_word as usize];
            let child_level = f.level + 1;
            f.next += 1;
            let c = child as usize;
            match mark.get(c).copied() {
                None => {
                    return Err(node_err(
                        ptr_word,
                        f.level,
                        format!("child pointer {child} lies past the {} words", words.len()),
                    ))
                }
                Some(FREE) => {
                    claim(&mut mark, child, child_level)?;
                    if child_level == brick_level {
                        mark[c] = child_level as u8;
                        let n = leaves_of_checked(child, child_level);
                        if let Some(f) = stack.last_mut() {
                            f.sum = f.sum.saturating_add(n);
                        }
                    } else {
                        if stack.len() > MAX_DEPTH as usize {
                            return Err(node_err(child, child_level, "path deeper than the DAG".into()));
                        }
                        stack.push(Frame { at: child, level: child_level, next: 0, sum: 0 });
                    }
                }
                Some(l) if l as u32 == child_level => {
                    let n = leaves_of_checked(child, child_level);
                    f.sum = f.sum.saturating_add(n);
                }
                Some(OPEN) => {
                    return Err(node_err(
                        ptr_word,
                        f.level,
                        format!("child pointer {child} leads to an ancestor"),
                    ))
                }
                Some(INSIDE) => {
                    return Err(node_err(
                        ptr_word,
                        f.level,
                        format!("child pointer {child} leads into the middle of a node"),
                    ))
                }
                Some(l) => {
                    return Err(node_err(
                        ptr_word,
                        f.level,
                        format!("child pointer {child} leads to a node of level {l}, not {child_level}"),
                    ))
                }
            }
        };
    }
    if root_leaves != d.leaf_count {
        return Err(DagError::Dag(format!(
            "the root holds {root_leaves} leaves, the DAG says {}",
            d.leaf_count
        )));
    }
    if let Some(k) = mark.iter().position(|&m| m == FREE) {
        return Err(DagError::Node {
            word: k as u64,
            level: 0,
            problem: "word belongs to no node reachable from the root".into(),
        });
    }
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dag::DagAttributes;
    use crate::format::Cube;

    fn dag(words: Vec<u32>, root: u32, depth: u32, leaves: u64) -> Svdag {
        Svdag {
            words,
            root,
            depth,
            leaf_count: leaves,
            cube: Cube::default(),
            attributes: DagAttributes::Compact { records: vec![[0; 5]; leaves as usize] },
        }
    }

    #[test]
    fn shared_brick_is_valid() {
        let s = validate(&dag(vec![1, 0, 0b11, 0, 0, 1], 2, 3, 2)).unwrap();
        assert_eq!(s.nodes_per_level, vec![1, 1]);
    }

    #[test]
    fn each_problem_names_its_word() {
        let cases: Vec<(Svdag, &str)> = vec![
            (
                dag(vec![1, 0, 0b11, 0, 0, 3], 2, 3, 2),
                "word 5 (level 0): prefix count 3 of child rank 1, its preceding children hold 1",
            ),
            (dag(vec![1, 0, 0b11, 0, 9, 1], 2, 3, 2), "word 4 (level 0): child pointer 9 lies past"),
            (
                dag(vec![1, 0, 0b11, 0, 1, 1], 2, 3, 2),
                "word 4 (level 0): child pointer 1 leads into the middle",
            ),
            (
                dag(vec![1, 0, 0b11, 0, 2, 1], 2, 3, 2),
                "word 4 (level 0): child pointer 2 leads to an ancestor",
            ),
            (dag(vec![1, 0, 0x103, 0, 0, 1], 2, 3, 2), "word 2 (level 0): child mask word 0x103"),
            (dag(vec![0, 0, 0b11, 0, 0, 0], 2, 3, 0), "word 0 (level 1): leaf brick with an empty mask"),
            (dag(vec![1, 0, 0b1, 0, 7], 2, 3, 1), "word 4 (level 0): word belongs to no node"),
            (dag(vec![1, 0, 0b11, 0, 0, 1], 2, 3, 3), "the root holds 2 leaves, the DAG says 3"),
        ];
        for (d, want) in cases {
            let got = validate(&d).unwrap_err().to_string();
            assert!(got.starts_with(want) || got.contains(want), "{got:?} does not say {want:?}");
        }
    }

    #[test]
    fn wrong_prefix_count_deeper_down_is_found() {
        // Depth 4: root -> one level-1 node with two bricks (1 and 2 leaves).
        let words = vec![1, 0, 3, 0, 0b11, 0, 2, 1, 0b1, 4];
        assert_eq!(validate(&dag(words.clone(), 8, 4, 3)).unwrap().nodes_per_level, vec![1, 1, 2]);
        let mut bad = words;
        bad[7] = 2;
        let got = validate(&dag(bad, 8, 4, 3)).unwrap_err().to_string();
        assert!(got.contains("word 7 (level 1): prefix count 2"), "{got}");
    }
}
