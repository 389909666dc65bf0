//! Pass 2 of the builder (layout): sibling groups placed into the node areas of blocks
//! with the page padding rule, far slots reserved by the layout rule, blocks partitioned
//! by the block partition rule (see the module comment of [`super`]).

use super::source::*;
use super::*;

/// Where a group's parent descriptor lives, so that its pointer can be patched.
#[derive(Clone, Copy)]
pub(super) struct ParentRef {
    pub(super) block: u32,
    /// Block-relative dword of the descriptor.
    pub(super) n: u32,
    /// Block-relative dword of its reserved far slot.
    pub(super) slot: Option<u32>,
}

/// A sibling group waiting to be placed: members `first..first + num` of `level`.
#[derive(Clone, Copy)]
pub(super) struct Item {
    pub(super) level: u32,
    pub(super) first: u32,
    pub(super) num: u32,
    pub(super) parent: Option<ParentRef>,
    /// Part of a subtree already accounted for in the block budget: no decisions.
    pub(super) whole: bool,
}

/// The node area of one block, before assembly.
#[derive(Default)]
pub(super) struct Area {
    /// Absolute dword where the block starts in the output.
    pub(super) start: u32,
    pub(super) node: Vec<u32>,
    /// One bit per qword slot: a descriptor starts there.
    pub(super) is_desc: Vec<u64>,
    /// Palette value dwords (2 per valid child of every descriptor).
    pub(super) values: u64,
    /// Contour words (one per contourMask bit of every descriptor).
    pub(super) contours: u64,
}

impl Area {
    pub(super) fn mark(&mut self, q: u32) {
        let (w, b) = (q as usize / 64, q % 64);
        if self.is_desc.len() <= w {
            self.is_desc.resize(w + 1, 0);
        }
        self.is_desc[w] |= 1 << b;
    }
    pub(super) fn is_desc(&self, q: u32) -> bool {
        self.is_desc.get(q as usize / 64).is_some_and(|w| (w >> (q % 64)) & 1 != 0)
    }
}

pub(super) struct Layout {
    pub(super) depth: u32,
    pub(super) areas: Vec<Area>,
    /// Output length in dwords.
    pub(super) total: u64,
    /// Absolute descriptor index of every node, per level.
    pub(super) pos: Vec<Vec<u32>>,
    pub(super) stats: OctreeStats,
    pub(super) palette: bool,
    pub(super) contours: bool,
}

pub(super) struct Writer<'a> {
    pub(super) topo: &'a Topology,
    pub(super) budget: u32,
    pub(super) palette: bool,
    pub(super) areas: Vec<Area>,
    pub(super) cur: Area,
    /// Next free dword of the current block's node area.
    pub(super) o: u32,
    /// Output length so far (all finished blocks).
    pub(super) total: u64,
    pub(super) pos: Vec<Vec<u32>>,
    pub(super) stats: OctreeStats,
}

/// Soft size estimate of a subtree with `desc` internal descendants (dwords).
pub(super) fn soft_estimate(desc: u32) -> u64 {
    2 * desc as u64 + desc as u64 / 16 + 2
}

/// Strict upper bound of the node area a subtree with `desc` internal descendants can
/// take in one block (see the module comment).
pub(super) fn strict_bound(desc: u32) -> u64 {
    10 * desc as u64
}

pub(super) fn limit(what: &str) -> BuildError {
    BuildError::Limit(format!("{what} exceeds the 32-bit dword range"))
}

impl Writer<'_> {
    pub(super) fn cur_block(&self) -> u32 {
        self.areas.len() as u32
    }

    /// Place one sibling group; appends the child groups of its members, in member
    /// order, with whether each stays in this block.
    pub(super) fn place(&mut self, it: Item, out: &mut Vec<(Item, bool)>) -> Result<(), BuildError> {
        let topo = self.topo;
        let lvl = &topo.levels[it.level as usize];
        let num = it.num as usize;
        let first = it.first as usize;

        // Decide which members keep their subtree here, and which need a far slot
        // (members whose children are all leaves need neither).
        let mut stays = [true; 8];
        let mut reserve = [false; 8];
        {
            let mut used = self.o as u64 + 2 * num as u64 + 2;
            let mut prefix = 0u64;
            for k in 0..num {
                if lvl.non_leaf[first + k] == 0 {
                    continue;
                }
                let desc = lvl.desc[first + k];
                let soft = soft_estimate(desc);
                stays[k] = it.whole || used + soft <= self.budget as u64;
                if stays[k] {
                    used += soft;
                    reserve[k] = 66 + prefix > 0xFFFE;
                    prefix += strict_bound(desc);
                } else {
                    reserve[k] = true;
                }
            }
        }
        let k_res = reserve[..num].iter().filter(|&&r| r).count() as u32;
        let n_dwords = 2 * it.num + 2 * k_res;
        let (start, next) = place_group(self.o, n_dwords, NODE_ALIGN);
        let header = start & !(PAGE_DWORDS - 1);
        let skipped = start - self.o - if header >= self.o { NODE_ALIGN } else { 0 };
        self.stats.padding_dwords += skipped as u64;
        self.o = next;
        if self.cur.node.len() < next as usize {
            self.cur.node.resize(next as usize, 0);
        }
        if let Some(pr) = it.parent {
            self.patch_parent(pr, start)?;
        }

        let mut slot = start + 2 * it.num;
        for k in 0..num {
            let j = first + k;
            let (valid, non_leaf, contour) = (lvl.valid[j], lvl.non_leaf[j], lvl.contour[j]);
            let pos = start + 2 * k as u32;
            self.cur.node[pos as usize] = encode_x(0, valid, non_leaf);
            // y holds the contourMask now; assembly adds the contour pointer.
            self.cur.node[pos as usize + 1] = contour as u32;
            self.cur.mark(pos / 2);
            self.cur.values += 2 * valid.count_ones() as u64;
            self.cur.contours += contour.count_ones() as u64;
            let abs = self.cur.start as u64 + pos as u64;
            self.pos[it.level as usize][j] = u32::try_from(abs).map_err(|_| limit("the octree"))?;
            self.stats.nodes += 1;
            if non_leaf != 0 {
                let my_slot = reserve[k].then(|| {
                    slot += 2;
                    slot - 2
                });
                let child = Item {
                    level: it.level + 1,
                    first: lvl.first[j],
                    num: non_leaf.count_ones(),
                    parent: Some(ParentRef { block: self.cur_block(), n: pos, slot: my_slot }),
                    whole: stays[k],
                };
                out.push((child, stays[k]));
            }
        }
        Ok(())
    }

    pub(super) fn patch_parent(&mut self, pr: ParentRef, start: u32) -> Result<(), BuildError> {
        if pr.block == self.cur_block() {
            let dist = start as i64 - pr.n as i64;
            match pointer_kind(dist) {
                PointerKind::Near(q) => {
                    self.cur.node[pr.n as usize] |= q << 17;
                    if pr.slot.is_some() {
                        self.stats.far_slots_unused += 1;
                    }
                }
                PointerKind::Far => {
                    let f = pr.slot.ok_or_else(|| {
                        BuildError::Limit(format!(
                            "internal: near pointer of {dist} dwords without a far slot"
                        ))
                    })?;
                    self.cur.node[f as usize] = (dist / 2) as u32;
                    self.cur.node[pr.n as usize] |= ((f - pr.n) | 1) << 16;
                    self.stats.far_pointers += 1;
                }
            }
        } else {
            // Always far across blocks, so that blocks stay relocatable. The value is
            // relative to the referencing descriptor (§3.3 rule 4).
            let f = pr.slot.ok_or_else(|| {
                BuildError::Limit("internal: cross-block pointer without a far slot".into())
            })?;
            let parent = &mut self.areas[pr.block as usize];
            let n_abs = parent.start as i64 + pr.n as i64;
            let target = self.cur.start as i64 + start as i64;
            let qwords = (target - n_abs) / 2;
            let far = i32::try_from(qwords)
                .map_err(|_| BuildError::Limit(format!("far pointer of {qwords} qwords exceeds 32 bits")))?;
            parent.node[f as usize] = far as u32;
            parent.node[pr.n as usize] |= ((f - pr.n) | 1) << 16;
            self.stats.far_pointers += 1;
        }
        Ok(())
    }

    /// Close the current block's node area and work out the block's length.
    pub(super) fn finish_block(&mut self) -> Result<(), BuildError> {
        let bio = round_up(self.o, NODE_ALIGN);
        let mut area = std::mem::take(&mut self.cur);
        area.node.resize(bio as usize, 0);
        write_page_headers(&mut area.node, bio);
        self.stats.pages += bio.div_ceil(PAGE_DWORDS) as u64;
        self.stats.topology_bytes += 4 * bio as u64;
        let attr = if self.palette { round_up_u64(bio as u64 / 2 + area.values, 2) } else { 0 };
        self.stats.attribute_bytes += 4 * attr;
        self.stats.contours += area.contours;
        self.stats.contour_bytes += 4 * area.contours;
        let len = bio as u64 + ATTACH_DATA_OFS as u64 + round_up_u64(area.contours, 2) + attr;
        self.total = area.start as u64 + len;
        self.areas.push(area);
        let next = round_up_u64(self.total, PAGE_DWORDS as u64);
        self.cur.start = u32::try_from(next).map_err(|_| limit("the octree"))?;
        self.o = 0;
        Ok(())
    }
}

pub(super) fn round_up_u64(v: u64, a: u64) -> u64 {
    v.div_ceil(a) * a
}

pub(super) fn layout(topo: Topology, budget: u32, palette: bool) -> Result<Layout, BuildError> {
    let pos = topo.levels.iter().map(|l| vec![0u32; l.valid.len()]).collect();
    let contours = topo.contours > 0;
    let mut w = Writer {
        topo: &topo,
        budget,
        palette,
        areas: Vec::new(),
        cur: Area::default(),
        o: 0,
        total: 0,
        pos,
        stats: OctreeStats { leaves: topo.leaves, ..Default::default() },
    };
    let root = Item { level: 0, first: 0, num: 1, parent: None, whole: false };
    let mut queue: VecDeque<Item> = VecDeque::from([root]);
    let mut stack: Vec<Item> = Vec::new();
    let mut children: Vec<(Item, bool)> = Vec::with_capacity(8);
    while let Some(item) = queue.pop_front() {
        stack.push(item);
        loop {
            while let Some(it) = stack.pop() {
                children.clear();
                w.place(it, &mut children)?;
                for &(child, stays) in children.iter().rev() {
                    if stays {
                        stack.push(child);
                    } else {
                        queue.push_back(child);
                    }
                }
            }
            // Pending groups join this block while they fit.
            match queue.front() {
                Some(f) if w.o as u64 + 2 * f.num as u64 + 2 <= w.budget as u64 => {
                    stack.extend(queue.pop_front());
                }
                _ => break,
            }
        }
        w.finish_block()?;
    }
    w.stats.blocks = w.areas.len() as u64;
    Ok(Layout {
        depth: topo.depth,
        areas: w.areas,
        total: w.total,
        pos: w.pos,
        stats: w.stats,
        palette,
        contours,
    })
}
