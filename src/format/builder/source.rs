//! Pass 1 of the builder (topology) and the bottom-up fold it shares with pass 4: the
//! source's nodes streamed with the order and range checks, one open node per level.

use super::*;

/// Internal nodes of one level, in Morton order (struct of arrays to avoid padding).
#[derive(Default)]
pub(super) struct Level {
    pub(super) valid: Vec<u8>,
    pub(super) non_leaf: Vec<u8>,
    /// Children with a contour word (the descriptor's contourMask).
    pub(super) contour: Vec<u8>,
    /// Index of the first internal child in the level below (0 when there is none).
    pub(super) first: Vec<u32>,
    /// Number of internal descendants (saturating).
    pub(super) desc: Vec<u32>,
}

pub(super) struct Topology {
    pub(super) depth: u32,
    /// Levels 0 (root) ..= depth − 1.
    pub(super) levels: Vec<Level>,
    pub(super) leaves: u64,
    pub(super) contours: u64,
}

/// No internal child yet.
pub(super) const NO_FIRST: u32 = u32::MAX;

/// The bottom-up fold shared by both passes: one open node per level.
#[derive(Clone, Copy)]
pub(super) struct Open<R> {
    pub(super) code: u64,
    pub(super) valid: u8,
    pub(super) non_leaf: u8,
    pub(super) contour_mask: u8,
    pub(super) count: u8,
    /// Opened by an internal [`SourceNode`] before any child arrived.
    pub(super) header: bool,
    /// The node's own contour (from its header), passed to its parent on closing.
    pub(super) own_contour: Option<u32>,
    pub(super) first: u32,
    pub(super) desc: u32,
    pub(super) recs: [R; 8],
    /// Contour words of the children with one, in child order.
    pub(super) contours: [u32; 8],
}

impl<R: Copy + Default> Open<R> {
    pub(super) fn empty() -> Self {
        Self {
            code: 0,
            valid: 0,
            non_leaf: 0,
            contour_mask: 0,
            count: 0,
            header: false,
            own_contour: None,
            first: NO_FIRST,
            desc: 0,
            recs: [R::default(); 8],
            contours: [0; 8],
        }
    }
    pub(super) fn is_open(&self) -> bool {
        self.count > 0 || self.header
    }
    /// The contour words of the children, in child order.
    pub(super) fn contour_words(&self) -> &[u32] {
        &self.contours[..self.contour_mask.count_ones() as usize]
    }
}

/// One child as the fold adds it to its parent.
#[derive(Clone, Copy)]
pub(super) struct Child<R> {
    /// Level of the child and its Morton code at that level.
    pub(super) level: usize,
    pub(super) code: u64,
    pub(super) rec: R,
    /// Internal descendants of the child, itself included (0 for a leaf).
    pub(super) desc: u32,
    /// Index of an internal child within its level.
    pub(super) index: u32,
    pub(super) internal: bool,
    pub(super) contour: Option<u32>,
}

/// What happens when a node closes, per pass.
pub(super) trait Fold {
    type Rec: Copy + Default;
    /// Node at level `p` closes; returns the record it passes to its parent and its
    /// index within its level.
    fn close(&mut self, p: usize, o: &Open<Self::Rec>) -> Result<(Self::Rec, u32), BuildError>;
}

pub(super) struct Folder<F: Fold> {
    pub(super) fold: F,
    pub(super) open: Vec<Open<F::Rec>>,
}

impl<F: Fold> Folder<F> {
    pub(super) fn new(fold: F, depth: usize) -> Self {
        Self { fold, open: vec![Open::empty(); depth] }
    }

    /// Feed one source node: close the open nodes of earlier subtrees at its level and
    /// below, then open it (internal) or add it to its parent (leaf).
    pub(super) fn node(&mut self, n: &SourceNode, rec: F::Rec) -> Result<(), BuildError> {
        let level = n.level as usize;
        self.close_from(level)?;
        match n.leaf {
            Some(_) => self.push_child(Child {
                level,
                code: n.code,
                rec,
                desc: 0,
                index: 0,
                internal: false,
                contour: n.contour,
            }),
            None => {
                // Internal: its children arrive next and find it open at its level.
                let o = &mut self.open[level];
                o.code = n.code;
                o.header = true;
                o.own_contour = n.contour;
                Ok(())
            }
        }
    }

    /// Add a child to its parent at `level − 1`, closing the previous parent when the
    /// code changes.
    pub(super) fn push_child(&mut self, ch: Child<F::Rec>) -> Result<(), BuildError> {
        let p = ch.level - 1;
        let pcode = ch.code >> 3;
        if self.open[p].is_open() && self.open[p].code != pcode {
            self.close(p)?;
        }
        let o = &mut self.open[p];
        o.code = pcode;
        let bit = 1u8 << (ch.code & 7);
        if o.valid & bit != 0 {
            return Err(BuildError::Source(format!(
                "voxel {:#x} at level {} is given twice (a node lies inside a leaf)",
                ch.code, ch.level
            )));
        }
        o.valid |= bit;
        if ch.internal {
            o.non_leaf |= bit;
            if o.first == NO_FIRST {
                o.first = ch.index;
            }
        }
        if let Some(w) = ch.contour {
            o.contours[o.contour_mask.count_ones() as usize] = w;
            o.contour_mask |= bit;
        }
        o.recs[o.count as usize] = ch.rec;
        o.count += 1;
        o.desc = o.desc.saturating_add(ch.desc);
        Ok(())
    }

    pub(super) fn close(&mut self, p: usize) -> Result<(), BuildError> {
        let o = std::mem::replace(&mut self.open[p], Open::empty());
        if o.count == 0 {
            return Err(BuildError::Source(format!(
                "internal node {:#x} at level {p} has no descendant leaf",
                o.code
            )));
        }
        let (rec, index) = self.fold.close(p, &o)?;
        if p > 0 {
            self.push_child(Child {
                level: p,
                code: o.code,
                rec,
                desc: o.desc.saturating_add(1),
                index,
                internal: true,
                contour: o.own_contour,
            })?;
        }
        Ok(())
    }

    /// Close the open nodes at levels `from` and deeper, deepest first.
    pub(super) fn close_from(&mut self, from: usize) -> Result<(), BuildError> {
        for p in (from..self.open.len()).rev() {
            if self.open[p].is_open() {
                self.close(p)?;
            }
        }
        Ok(())
    }

    /// Close every open node, deepest first.
    pub(super) fn finish(&mut self) -> Result<(), BuildError> {
        self.close_from(0)
    }
}

/// Counts of a source pass.
#[derive(Clone, Copy, Default, PartialEq)]
pub(super) struct Streamed {
    pub(super) leaves: u64,
    pub(super) contours: u64,
}

/// Streams the source's nodes with the order and range checks of both passes. Nodes are
/// ordered by `(code << 3·(depth − level), level)`; an internal node at full depth is
/// rejected.
pub(super) fn stream(
    source: &dyn VoxelSource,
    depth: u32,
    f: &mut dyn FnMut(&SourceNode) -> Result<(), BuildError>,
) -> Result<Streamed, BuildError> {
    let mut prev: Option<(u64, u32)> = None;
    let mut counts = Streamed::default();
    source.visit_nodes(&mut |n: SourceNode| {
        if n.level == 0 || n.level > depth || (n.leaf.is_none() && n.level == depth) {
            return Err(BuildError::Source(format!(
                "node {:#x} at level {} of a depth-{depth} source ({})",
                n.code,
                n.level,
                if n.leaf.is_some() { "leaf" } else { "internal" }
            )));
        }
        if n.code >> (3 * n.level) != 0 {
            return Err(BuildError::OutOfRange(n.code, n.level));
        }
        let key = (n.code << (3 * (depth - n.level)), n.level);
        if let Some(p) = prev {
            if key <= p {
                if key.1 == p.1 {
                    return Err(BuildError::Unsorted(
                        key.0 >> (3 * (depth - n.level)),
                        p.0 >> (3 * (depth - p.1)),
                    ));
                }
                return Err(BuildError::Source(format!(
                    "node {:#x} at level {} comes after node {:#x} at level {}: not in pre-order",
                    n.code,
                    n.level,
                    p.0 >> (3 * (depth - p.1)),
                    p.1
                )));
            }
        }
        prev = Some(key);
        if n.leaf.is_some() {
            counts.leaves += 1;
        }
        if n.contour.is_some() {
            counts.contours += 1;
        }
        f(&n)
    })?;
    Ok(counts)
}

pub(super) struct TopoFold {
    pub(super) levels: Vec<Level>,
}

impl Fold for TopoFold {
    type Rec = ();
    fn close(&mut self, p: usize, o: &Open<()>) -> Result<((), u32), BuildError> {
        let lvl = &mut self.levels[p];
        let index = u32::try_from(lvl.valid.len())
            .map_err(|_| BuildError::Limit(format!("more than 2^32 nodes at level {p}")))?;
        lvl.valid.push(o.valid);
        lvl.non_leaf.push(o.non_leaf);
        lvl.contour.push(o.contour_mask);
        lvl.first.push(if o.first == NO_FIRST { 0 } else { o.first });
        lvl.desc.push(o.desc);
        Ok(((), index))
    }
}

pub(super) fn gather_topology(source: &dyn VoxelSource, depth: u32) -> Result<Topology, BuildError> {
    let d = depth as usize;
    let mut folder = Folder::new(TopoFold { levels: (0..d).map(|_| Level::default()).collect() }, d);
    let counts = stream(source, depth, &mut |n| folder.node(n, ()))?;
    if counts.leaves == 0 {
        return Err(BuildError::Empty);
    }
    folder.finish()?;
    Ok(Topology { depth, levels: folder.fold.levels, leaves: counts.leaves, contours: counts.contours })
}
