//! The records of the query batch kernel (`glsl/query.comp`): one [`QueryItem`] in, one
//! [`QueryAnswer`] out per query, in octree space.

/// `QUERY_*` codes of a [`QueryItem`], and the fault status of a [`QueryAnswer`].
pub use crate::constants::{
    QUERY_CAPPED, QUERY_FAULT, QUERY_NEAREST, QUERY_OCCUPIED, QUERY_OVERLAP, QUERY_SEGMENT, QUERY_SWEEP,
};

/// One query (`struct QueryItem` in `glsl/query.comp`; std430, 32 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct QueryItem {
    /// The point (occupancy) or the segment's start, octree space.
    pub a: [f32; 3],
    /// `QUERY_*` code.
    pub op: u32,
    /// The segment's direction (end minus start), octree space; unused for occupancy.
    pub b: [f32; 3],
    /// Deepest level of an occupancy query (1..=23).
    pub level: u32,
}

/// One answer (two `uvec4`).
///
/// - occupancy: `a = [status, node, child | level << 3 | leaf << 8, 0]`, `b = 0`, with
///   status 0 (empty or outside), 1 (a voxel: the deepest one reached) or
///   [`QUERY_FAULT`];
/// - segment: `a` the G-buffer record of the cast (`pack_hit`: t bits, node,
///   child | scale << 3 | face << 8, iterations), `b = [pos.x, pos.y, pos.z, status]` as
///   float bits (the hit position of spec §7.5 E3), status 1 or [`QUERY_FAULT`];
/// - overlap (`a`, `b`: the box's first and last finest-grid cells as i32 bits, `level`
///   1 for "any" only): `a = [any, count low, count high, reads]`, `b = [0, 0, 0, status]`;
/// - nearest (`a`: the local point, `b.x` the local radius): `a = [x, y, z, node]` of the
///   leaf, `b = [child | level << 3 | found << 8, distance bits, reads, status]`;
/// - sweep (`a`: the local start, `b` the local end, `level` the local radius's bits):
///   `a = [x, y, z, node]` of the leaf, `b = [child | level << 3 | found << 8, t bits,
///   reads, status]`;
///
/// status 1, [`QUERY_FAULT`] or [`QUERY_CAPPED`] (the search met its cap of reads).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct QueryAnswer {
    /// The first `uvec4`.
    pub a: [u32; 4],
    /// The second `uvec4`.
    pub b: [u32; 4],
}

/// Bytes of a [`QueryItem`].
pub const QUERY_ITEM_BYTES: u64 = core::mem::size_of::<QueryItem>() as u64;
/// Bytes of a [`QueryAnswer`].
pub const QUERY_ANSWER_BYTES: u64 = core::mem::size_of::<QueryAnswer>() as u64;
