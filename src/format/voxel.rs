//! Voxel sources: what the builder consumes.

use super::BuildError;

/// Attributes of one voxel as a source delivers them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Attributes {
    /// Colour: RGB in sRGB encoding, alpha linear, 0..=255.
    pub rgba: [u8; 4],
    /// Surface normal; unit length, or zero when unknown.
    pub normal: [f32; 3],
    /// Material index.
    pub material: u8,
}

impl Default for Attributes {
    fn default() -> Self {
        Self { rgba: [255, 255, 255, 255], normal: [0.0, 0.0, 0.0], material: 0 }
    }
}

/// One occupied voxel at the source's depth.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LeafVoxel {
    /// Morton code of the integer coordinate (x bit 0, y bit 1, z bit 2 per level), so
    /// that the three bits of a level are the ESVO child index `c = x | y<<1 | z<<2`.
    pub morton: u64,
    /// Colour, normal and material.
    pub attr: Attributes,
}

/// Interleave three coordinates of up to 21 bits into a Morton code (x lowest).
pub fn morton_encode(x: u32, y: u32, z: u32) -> u64 {
    fn spread(v: u32) -> u64 {
        let mut v = v as u64 & 0x1F_FFFF;
        v = (v | v << 32) & 0x1F00000000FFFF;
        v = (v | v << 16) & 0x1F0000FF0000FF;
        v = (v | v << 8) & 0x100F00F00F00F00F;
        v = (v | v << 4) & 0x10C30C30C30C30C3;
        v = (v | v << 2) & 0x1249249249249249;
        v
    }
    spread(x) | spread(y) << 1 | spread(z) << 2
}

/// Inverse of [`morton_encode`].
pub fn morton_decode(m: u64) -> [u32; 3] {
    fn compact(mut v: u64) -> u32 {
        v &= 0x1249249249249249;
        v = (v | v >> 2) & 0x10C30C30C30C30C3;
        v = (v | v >> 4) & 0x100F00F00F00F00F;
        v = (v | v >> 8) & 0x1F0000FF0000FF;
        v = (v | v >> 16) & 0x1F00000000FFFF;
        v = (v | v >> 32) & 0x1F_FFFF;
        v as u32
    }
    [compact(m), compact(m >> 1), compact(m >> 2)]
}

/// One node of an adaptive voxel source: a leaf at any level, or an internal node that
/// carries a contour (spec §6).
///
/// A source yields nodes in depth-first pre-order, children in ascending child index,
/// i.e. sorted by `(code << 3·(depth − level), level)`, each at most once. Leaves may sit
/// at any level `1..=depth`; nothing may lie inside a leaf. An internal node needs at
/// least one descendant leaf and appears only to give its contour: internal nodes
/// without one are implied by their descendants and may be left out.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SourceNode {
    /// Levels below the root, `1..=depth` (the root carries no contour: contours are
    /// stored with the parent).
    pub level: u32,
    /// Morton code of the node at its level (`3·level` bits).
    pub code: u64,
    /// The attributes of a leaf; `None` for an internal node, whose stored value the
    /// builder filters from its children.
    pub leaf: Option<Attributes>,
    /// The node's contour word (§6.1), or `None`.
    pub contour: Option<u32>,
}

impl SourceNode {
    /// A leaf at the source's full depth, without contour.
    pub fn from_leaf(depth: u32, v: LeafVoxel) -> Self {
        Self { level: depth, code: v.morton, leaf: Some(v.attr), contour: None }
    }
}

/// Anything that yields occupied voxels at a fixed depth.
pub trait VoxelSource {
    /// Levels below the root; voxels have integer coordinates in `0..2^depth`.
    fn depth(&self) -> u32;
    /// Visit every occupied voxel exactly once, in strictly increasing Morton order.
    /// The builder checks the order and fails with [`BuildError::Unsorted`] otherwise.
    fn visit(&self, sink: &mut dyn FnMut(LeafVoxel) -> Result<(), BuildError>) -> Result<(), BuildError>;
    /// Visit the source as adaptive nodes ([`SourceNode`], pre-order); what the builder
    /// reads. By default every voxel of [`VoxelSource::visit`] is a leaf at full depth.
    /// Sources with leaves above full depth or with contours override this; their
    /// [`VoxelSource::visit`] has no fixed-depth view to give and may return an error.
    fn visit_nodes(
        &self,
        sink: &mut dyn FnMut(SourceNode) -> Result<(), BuildError>,
    ) -> Result<(), BuildError> {
        let depth = self.depth();
        self.visit(&mut |v| sink(SourceNode::from_leaf(depth, v)))
    }
}

/// A voxel set held in memory; sorts and de-duplicates (last write wins) on creation.
#[derive(Clone, Debug, Default)]
pub struct VoxelSet {
    depth: u32,
    voxels: Vec<LeafVoxel>,
}

impl VoxelSet {
    /// A set of `voxels` in a depth-`depth` grid, sorted by Morton code; of equal codes the last wins.
    pub fn new(depth: u32, mut voxels: Vec<LeafVoxel>) -> Self {
        voxels.sort_by_key(|v| v.morton);
        // Keep the last of equal codes: reverse, dedup keeps the first, reverse back.
        voxels.reverse();
        voxels.dedup_by_key(|v| v.morton);
        voxels.reverse();
        Self { depth, voxels }
    }

    /// Voxels from integer coordinates, all with the same attributes.
    pub fn from_coords(depth: u32, coords: impl IntoIterator<Item = [u32; 3]>, attr: Attributes) -> Self {
        let voxels =
            coords.into_iter().map(|[x, y, z]| LeafVoxel { morton: morton_encode(x, y, z), attr }).collect();
        Self::new(depth, voxels)
    }

    /// The voxels in Morton order.
    pub fn voxels(&self) -> &[LeafVoxel] {
        &self.voxels
    }

    /// The voxels in Morton order, taken out of the set (no copy).
    pub fn into_voxels(self) -> Vec<LeafVoxel> {
        self.voxels
    }

    /// Number of voxels.
    pub fn len(&self) -> usize {
        self.voxels.len()
    }

    /// Whether the set has no voxels.
    pub fn is_empty(&self) -> bool {
        self.voxels.is_empty()
    }
}

impl VoxelSource for VoxelSet {
    fn depth(&self) -> u32 {
        self.depth
    }

    fn visit(&self, sink: &mut dyn FnMut(LeafVoxel) -> Result<(), BuildError>) -> Result<(), BuildError> {
        self.voxels.iter().try_for_each(|v| sink(*v))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn morton_round_trip_and_child_order() {
        for &(x, y, z) in &[(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1), (0x1F_FFFF, 5, 0x12345), (7, 3, 1)] {
            assert_eq!(morton_decode(morton_encode(x, y, z)), [x, y, z]);
        }
        // The low three bits are the ESVO child index c = x | y<<1 | z<<2.
        assert_eq!(morton_encode(1, 0, 0), 1);
        assert_eq!(morton_encode(0, 1, 0), 2);
        assert_eq!(morton_encode(0, 0, 1), 4);
        assert_eq!(morton_encode(2, 0, 0), 8);
    }

    #[test]
    fn voxel_set_sorts_and_dedups() {
        let a = Attributes::default();
        let b = Attributes { material: 7, ..a };
        let set = VoxelSet::new(
            2,
            vec![
                LeafVoxel { morton: 5, attr: a },
                LeafVoxel { morton: 1, attr: a },
                LeafVoxel { morton: 5, attr: b },
            ],
        );
        assert_eq!(set.voxels().iter().map(|v| v.morton).collect::<Vec<_>>(), vec![1, 5]);
        assert_eq!(set.voxels()[1].attr.material, 7);
    }
}
