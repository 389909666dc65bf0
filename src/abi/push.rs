//! The push-constant block of every kernel that has one, member for member with the
//! `layout(push_constant)` block of its GLSL (same names, std430 offsets).

/// `glsl/trace.comp` and its variants.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct TracePush {
    /// Device address of the node buffer (8 KiB aligned, spec §4.8), low and high words.
    pub words_addr: [u32; 2],
    /// Dword index of the root descriptor.
    pub root: u32,
    /// Rays to trace (threads past it return at once).
    pub ray_count: u32,
    /// Dwords in the node buffer: the kernel checks every fetch against it.
    pub word_count: u32,
    /// Rounds the block up to its std430 size (the `uvec2` aligns it to 8 bytes).
    pub pad0: u32,
}

/// `glsl/overlay_trace.comp` and its contour variant (docs/EDITING.md).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct OverlayTracePush {
    /// Device address of the node buffer (8 KiB aligned, spec §4.8), low and high words.
    pub words_addr: [u32; 2],
    /// Dword index of the root descriptor.
    pub root: u32,
    /// Rays to trace.
    pub ray_count: u32,
    /// Dwords in the node buffer: the kernel checks every fetch against it.
    pub word_count: u32,
    /// Levels of the octree (3..=21): the overlay's voxels are at full depth.
    pub depth: u32,
    /// Slots of the overlay's hash table minus one (a power of two minus one).
    pub table_mask: u32,
    /// What the records are for (`OVERLAY_FRAME_*`: standalone, a frame's primary rays,
    /// its shadow and AO rays).
    pub frame_mode: u32,
    /// The bricks' box in full-depth voxels, inclusive minimum (xyz, w unused).
    pub box_min: [u32; 4],
    /// Exclusive maximum; `box_max[0] <= box_min[0]`: no brick.
    pub box_max: [u32; 4],
    /// The box of the bricks that hold added voxels (the brick DDA's), inclusive minimum.
    pub added_min: [u32; 4],
    /// Exclusive maximum; `added_max[0] <= added_min[0]`: nothing added.
    pub added_max: [u32; 4],
    /// The occupancy grid's cells per axis (xyz) and cell size in bricks as a power of
    /// two (w); `grid[0] == 0`: no grid, every brick of the box is probed.
    pub grid: [u32; 4],
}

/// `glsl/paged_trace.comp` and its contour variant (docs/STREAMING.md).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct PagedTracePush {
    /// Device address of the pool of resident blocks (8 KiB aligned), low and high words.
    pub words_addr: [u32; 2],
    /// Virtual dword of the root descriptor.
    pub root: u32,
    /// Rays to trace.
    pub ray_count: u32,
    /// Dwords in the pool: the kernel checks every fetch against it.
    pub word_count: u32,
    /// Entries of the page table (virtual pages).
    pub page_count: u32,
    /// Entries of the reverse table (physical pages of the pool).
    pub pool_pages: u32,
    /// Blocks of the file: bounds the feedback bitset and counts.
    pub block_count: u32,
    /// Block ids the feedback list holds.
    pub feedback_capacity: u32,
    /// Rounds the block up to its std430 size.
    pub pad0: u32,
}

/// `glsl/dag_trace.comp`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct DagTracePush {
    /// Device address of the DAG words, low and high words.
    pub words_addr: [u32; 2],
    /// Word index of the root node.
    pub root: u32,
    /// Rays in the batch.
    pub ray_count: u32,
    /// Words of the DAG: the kernel checks every fetch against it.
    pub word_count: u32,
    /// Levels below the root.
    pub depth: u32,
}

/// `glsl/grid_trace.comp` (the dense bit grid of `structures::grid`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct GridTracePush {
    /// Rays in the batch.
    pub ray_count: u32,
    /// Levels of the grid (`2^depth` cells per axis, 1..=16).
    pub depth: u32,
    /// 32-bit words of the bit grid: the kernel checks every fetch against it.
    pub word_count: u32,
    /// The walk's iteration cap.
    pub max_iterations: u32,
}

/// `glsl/query.comp`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct QueryPush {
    /// Device address of the node buffer, low and high words.
    pub words_addr: [u32; 2],
    /// Dword index of the root descriptor.
    pub root: u32,
    /// Queries in the batch.
    pub count: u32,
    /// Dwords in the node buffer: the kernel checks every fetch against it.
    pub word_count: u32,
    /// Descriptor reads an overlap or nearest query may make (`QUERY_MAX_STEPS`).
    pub max_steps: u32,
}

/// `glsl/bin_key.comp`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct BinKeyPush {
    /// Rays to key.
    pub ray_count: u32,
    /// `BIN_MODE_*` code.
    pub mode: u32,
    /// Direction bins per side (power of two, <= BIN_MAX_DIR_RES).
    pub dir_res: u32,
    /// Width of the key including the empty-ray bit.
    pub key_bits: u32,
}

/// `glsl/bin_histogram.comp` and `glsl/bin_scatter.comp`: one radix pass.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct BinRadixPush {
    /// Items to sort.
    pub ray_count: u32,
    /// Bit position of this pass's digit.
    pub shift: u32,
    /// Radix blocks of BIN_BLOCK rays.
    pub blocks: u32,
    /// Digit values left in this pass (<= RADIX_BINS).
    pub bins: u32,
}

/// `glsl/bin_scan.comp`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct BinScanPush {
    /// Entries to scan.
    pub count: u32,
}

/// `glsl/bin_tile.comp`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct BinTilePush {
    /// Rays to order.
    pub ray_count: u32,
}

/// `glsl/bin_permute.comp` (both variants).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct BinPermutePush {
    /// Items to permute.
    pub count: u32,
    /// 2 for rays, 1 for G-buffer records.
    pub vec4s_per_item: u32,
}

/// `glsl/ray_types.comp`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct RayTypesPush {
    /// Unit vector toward the sun.
    pub sun_dir: [f32; 3],
    /// Rays to generate (one per primary ray).
    pub ray_count: u32,
    /// `RAY_*` code (not `RAY_PRIMARY`).
    pub ray_type: u32,
    /// Seed of the hemisphere sample sequence.
    pub seed: u32,
    /// AO ray length in octree units.
    pub ao_length: f32,
    /// `binned` variant: direction bins per side (a power of two); also rounds the block
    /// up to its std430 size (the `vec3` aligns it to 16 bytes).
    pub dir_res: u32,
}

/// `glsl/divergence_probe.comp`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct DivergenceProbePush {
    /// Invocations of the probe.
    pub invocations: u32,
}

/// `glsl/first_light.comp`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct FirstLightPush {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
}

/// `glsl/shade.comp`: depth compositing into a host's depth image.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct ShadePush {
    /// Octree space to the host's clip space (column-major `mat4`): projection * view *
    /// instance * the cube's octree-to-world map.
    pub clip_from_octree: [[f32; 4]; 4],
    /// `DEPTH_TEST_*`: off, or the comparison a voxel's depth must win against the host's.
    pub depth_test: u32,
    /// Padding (std430 block of 16-byte multiple).
    pub pad0: u32,
    /// Padding.
    pub pad1: u32,
    /// Padding.
    pub pad2: u32,
}

/// `glsl/spin.comp`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct SpinPush {
    /// Loop iterations of each invocation.
    pub iterations: u32,
    /// Invocations (words of the data buffer).
    pub count: u32,
}

/// `glsl/cone.comp`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct ConePush {
    /// `CONE_AO | CONE_SHADOWS`: which factors the pass writes (the others read -1).
    pub flags: u32,
    /// Keeps the floats at their std430 offsets.
    pub pad0: u32,
    /// Half-angle tangent of the AO cones.
    pub ao_tan: f32,
    /// Half-angle tangent of the sun cone.
    pub shadow_tan: f32,
}

/// `glsl/brickmap_trace.comp` (the two-level brickmap of `structures::brickmap`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct BrickmapTracePush {
    /// Rays in the batch.
    pub ray_count: u32,
    /// Levels of the voxel grid (1..=16).
    pub depth: u32,
    /// Entries of the top grid: the kernel checks every fetch against it.
    pub top_count: u32,
    /// Bricks (16 words each): the kernel checks every brick index against it.
    pub brick_count: u32,
    /// The walk's iteration cap (top and brick steps together).
    pub max_iterations: u32,
}

/// `glsl/vdb_trace.comp` (the 5-4-3 tree of `structures::vdb`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct VdbTracePush {
    /// Rays in the batch.
    pub ray_count: u32,
    /// Levels of the voxel grid (1..=16).
    pub depth: u32,
    /// Entries of the root table.
    pub root_count: u32,
    /// Entries of the upper tables.
    pub upper_count: u32,
    /// Entries of the lower tables.
    pub lower_count: u32,
    /// Leaves (16 words each).
    pub leaf_count: u32,
    /// The walk's iteration cap (the steps of every level together).
    pub max_iterations: u32,
}

/// `glsl/revelles_trace.comp` (Revelles' traversal on the ESVO node buffer).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct RevellesTracePush {
    /// Device address of the node buffer, low and high words.
    pub words_addr: [u32; 2],
    /// Dword index of the root descriptor.
    pub root: u32,
    /// Rays in the batch.
    pub ray_count: u32,
    /// Dwords in the node buffer: the kernel checks every fetch against it.
    pub word_count: u32,
    /// The walk's iteration cap.
    pub max_iterations: u32,
}
