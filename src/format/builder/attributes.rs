//! Pass 4 of the builder (attributes): the second pass over the source writes each
//! node's children's values and contour words where the layout put them.

use super::assembly::*;
use super::source::*;
use super::*;

/// What the builder keeps per voxel while folding, and how it is written.
pub(super) trait Record: Copy + Default {
    fn from_source(a: &Attributes) -> Self;
    /// The LOD value of an internal voxel from its children's stored values.
    fn filter(children: &[Self]) -> Self;
    /// Write the values of the children of the descriptor at dword `n`.
    fn write(children: &[Self], tree: &mut Octree, n: u32) -> Result<(), BuildError>;
}

#[derive(Clone, Copy, Default)]
pub(super) struct PaletteRec {
    pub(super) colour: u32,
    pub(super) normal: u32,
}

impl Record for PaletteRec {
    fn from_source(a: &Attributes) -> Self {
        let (colour, normal) = palette_value(a);
        Self { colour, normal }
    }
    fn filter(children: &[Self]) -> Self {
        let mut vals = [(0u32, 0u32); 8];
        for (v, c) in vals.iter_mut().zip(children) {
            *v = (c.colour, c.normal);
        }
        let (colour, normal) = filter_palette(&vals[..children.len()]);
        Self { colour, normal }
    }
    fn write(children: &[Self], tree: &mut Octree, n: u32) -> Result<(), BuildError> {
        // The same chain as the GPU fetch (§4.6): page header → BlockInfo → PaletteNode.
        let ch = chain(&tree.words, n, ATTACH_SLOT_ATTRIB)
            .map_err(|e| BuildError::Limit(format!("internal: {e}")))?;
        let pn = tree.words[(ch.data + ch.q) as usize];
        let v = (ch.data + (pn >> 8)) as usize;
        for (k, c) in children.iter().enumerate() {
            tree.words[v + 2 * k] = c.colour;
            tree.words[v + 2 * k + 1] = c.normal;
        }
        Ok(())
    }
}

#[derive(Clone, Copy, Default)]
pub(super) struct CompactRec([u8; 5]);

impl Record for CompactRec {
    fn from_source(a: &Attributes) -> Self {
        Self(encode_compact(a))
    }
    fn filter(children: &[Self]) -> Self {
        let mut recs = [[0u8; 5]; 8];
        for (r, c) in recs.iter_mut().zip(children) {
            *r = c.0;
        }
        Self(filter_compact(&recs[..children.len()]))
    }
    fn write(children: &[Self], tree: &mut Octree, n: u32) -> Result<(), BuildError> {
        let ca = tree
            .attributes
            .compact_mut()
            .ok_or_else(|| BuildError::Limit("internal: no compact arrays".into()))?;
        let b = ca.base[n as usize / 2] as usize;
        for (k, c) in children.iter().enumerate() {
            ca.records[b + k] = c.0;
        }
        Ok(())
    }
}

#[derive(Clone, Copy, Default)]
pub(super) struct Compact6Rec([u8; 6]);

impl Record for Compact6Rec {
    fn from_source(a: &Attributes) -> Self {
        Self(crate::format::attrib::encode_compact6(a))
    }
    fn filter(children: &[Self]) -> Self {
        let mut recs = [[0u8; 6]; 8];
        for (r, c) in recs.iter_mut().zip(children) {
            *r = c.0;
        }
        Self(crate::format::attrib::filter_compact6(&recs[..children.len()]))
    }
    fn write(children: &[Self], tree: &mut Octree, n: u32) -> Result<(), BuildError> {
        let ca = tree
            .attributes
            .compact6_mut()
            .ok_or_else(|| BuildError::Limit("internal: no compact6 arrays".into()))?;
        let b = ca.base[n as usize / 2] as usize;
        for (k, c) in children.iter().enumerate() {
            ca.records[b + k] = c.0;
        }
        Ok(())
    }
}

pub(super) fn changed() -> BuildError {
    BuildError::Source("the voxel source yielded different voxels on the second pass".into())
}

pub(super) struct AttrFold<'a, R> {
    pub(super) b: &'a mut Building,
    pub(super) next: Vec<u32>,
    pub(super) _rec: std::marker::PhantomData<R>,
}

impl<R: Record> Fold for AttrFold<'_, R> {
    type Rec = R;
    fn close(&mut self, p: usize, o: &Open<R>) -> Result<(R, u32), BuildError> {
        let index = self.next[p];
        self.next[p] += 1;
        let n = *self.b.pos[p].get(index as usize).ok_or_else(changed)?;
        let words = &mut self.b.tree.words;
        let (x, y) = (words[n as usize], words[n as usize + 1]);
        if (x >> 8) as u8 != o.valid || x as u8 != o.non_leaf || y as u8 != o.contour_mask {
            return Err(changed());
        }
        // The contour words of the children, where the descriptor's y points (§2.3).
        let c0 = n as usize + (y >> DESC_CONTOUR_PTR_SHIFT) as usize;
        let cw = o.contour_words();
        words[c0..c0 + cw.len()].copy_from_slice(cw);
        let children = &o.recs[..o.count as usize];
        R::write(children, &mut self.b.tree, n)?;
        Ok((R::filter(children), index))
    }
}

pub(super) fn fill_attributes<R: Record>(
    source: &dyn VoxelSource,
    b: &mut Building,
) -> Result<(), BuildError> {
    let depth = b.tree.depth;
    let d = depth as usize;
    let fold: AttrFold<R> = AttrFold { b, next: vec![0; d], _rec: std::marker::PhantomData };
    let mut folder = Folder::new(fold, d);
    let counts = stream(source, depth, &mut |n| {
        let rec = n.leaf.as_ref().map(R::from_source).unwrap_or_default();
        folder.node(n, rec)
    })?;
    folder.finish()?;
    let fold = folder.fold;
    if counts.leaves != fold.b.tree.stats.leaves
        || counts.contours != fold.b.tree.stats.contours
        || fold.next.iter().zip(&fold.b.pos).any(|(&n, p)| n as usize != p.len())
    {
        return Err(changed());
    }
    Ok(())
}
