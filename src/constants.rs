//! Constants shared by Rust and GLSL: the one source of truth.
//!
//! `build.rs` includes this file verbatim and turns [`SHARED_CONSTANTS`] into
//! `#define`s for every shader; the run-time shader compiler (`ESVO_SHADER_DIR`) does the
//! same through [`glsl_defines`]. A test dispatches a kernel that writes the values it
//! was compiled with and compares them with this table.
//! This file must stay free of `use crate::...` so that `build.rs` can `include!` it.

/// Scale of the root cube (`s_max`, spec §1.3): voxel edge at scale s is 2^(s-23).
pub const S_MAX: u32 = 23;
/// Entries of the traversal stack (spec §7.4): indices 0..=23.
pub const CAST_STACK_SIZE: u32 = 24;
/// Iteration cap of every ray cast (spec §7.4, §9 rule 5).
pub const MAX_RAYCAST_ITERATIONS: u32 = 10_000;
/// Page size in dwords (8 KiB, spec §4.1).
pub const PAGE_DWORDS: u32 = 2048;
/// Page size in bytes.
pub const PAGE_BYTES: u32 = 8192;
/// BlockInfo record size in dwords.
pub const BLOCK_INFO_DWORDS: u32 = 4;
/// AttachInfo record size in dwords.
pub const ATTACH_INFO_DWORDS: u32 = 2;
/// Attachment slots written by the builder (spec §4.3).
pub const NUM_ATTACH_SLOTS: u32 = 3;
/// Attachment slot of contours.
pub const ATTACH_SLOT_CONTOUR: u32 = 0;
/// Attachment slot of colour + normal.
pub const ATTACH_SLOT_ATTRIB: u32 = 1;
/// Attachment slot of ambient occlusion.
pub const ATTACH_SLOT_AO: u32 = 2;
/// Attachment type: empty slot.
pub const ATTACH_TYPE_VOID: u32 = 0;
/// Attachment type: colour + normal palette.
pub const ATTACH_TYPE_PALETTE: u32 = 3;
/// Attachment type: contours.
pub const ATTACH_TYPE_CONTOUR: u32 = 6;
/// Bit position of the 15-bit child pointer in descriptor word x.
pub const DESC_CHILD_PTR_SHIFT: u32 = 17;
/// Far bit of descriptor word x.
pub const DESC_FAR_BIT: u32 = 0x1_0000;
/// Bit position of the valid mask in descriptor word x.
pub const DESC_VALID_SHIFT: u32 = 8;
/// Bit position of the contour pointer in descriptor word y.
pub const DESC_CONTOUR_PTR_SHIFT: u32 = 8;
/// Width mask of the 8-bit child masks of a descriptor (valid, non-leaf, contour).
pub const DESC_MASK: u32 = 0xFF;
/// Dword of a page header: offset from the page start to the block's BlockInfo (spec §4.2).
pub const PAGE_HEADER_INFO_PTR: u32 = 0;
/// BlockInfo dword holding `blockPtr` (signed offset from the BlockInfo to the block start).
pub const BLOCK_INFO_BLOCK_PTR: u32 = 2;
/// BlockInfo dword holding `numAttach`.
pub const BLOCK_INFO_NUM_ATTACH: u32 = 3;
/// AttachInfo dword holding the attachment type.
pub const ATTACH_INFO_TYPE: u32 = 0;
/// AttachInfo dword holding the signed offset from the BlockInfo to the attachment data.
pub const ATTACH_INFO_PTR: u32 = 1;
/// Bit position of the value offset in a PaletteNode (bits 7..0: the value mask).
pub const PALETTE_NODE_PTR_SHIFT: u32 = 8;
/// Dwords of one palette value (colour, raw normal).
pub const PALETTE_VALUE_DWORDS: u32 = 2;
/// Size of one compact leaf record in bytes (YCoCg 8:8:8, octahedral normal 2x8, material).
pub const COMPACT_RECORD_BYTES: u32 = 5;
/// Invocations per workgroup of the render kernels (raygen, trace, secondary, shade).
pub const WORKGROUP_SIZE: u32 = 64;
/// Workgroups along x of one 2-D trace dispatch (`maxComputeWorkGroupCount[0]` is 65535 on
/// lavapipe): larger ray buffers spill into y.
pub const TRACE_GROUPS_X: u32 = 32768;
/// G-buffer record word z: child index in bits 0..2, scale from this bit (5 bits) ...
pub const GBUF_SCALE_SHIFT: u32 = 3;
/// ... and the entered face from this bit (3 bits: axis*2 + negative-normal, 6 = none).
pub const GBUF_FACE_SHIFT: u32 = 8;
/// Face code of a hit whose entry face is unknown (origin inside the voxel, contour).
pub const FACE_NONE: u32 = 6;
/// Fewest levels of an SVDAG (`dag::MIN_DEPTH`: the leaf brick spans the two finest).
pub const DAG_MIN_DEPTH: u32 = 2;
/// Words of an SVDAG interior node before its child pointers (`dag::INTERIOR_HEADER_WORDS`).
pub const DAG_INTERIOR_HEADER_WORDS: u32 = 1;
/// Pixel block edge of the beam pre-pass (spec §8.4): one coarse ray per block corner.
pub const BEAM_BLOCK: u32 = 4;

/// Divergence counter events (SPEC.md §8.1), the index of each in the counter buffer.
/// One L1 iteration.
pub const EVENT_ITERATION: u32 = 0;
/// A PUSH (descent into a child).
pub const EVENT_PUSH: u32 = 1;
/// A POP (ascent to an ancestor).
pub const EVENT_POP: u32 = 2;
/// An ADVANCE to a sibling.
pub const EVENT_ADVANCE: u32 = 3;
/// A child descriptor fetch.
pub const EVENT_NODE_FETCH: u32 = 4;
/// A contour intersection.
pub const EVENT_CONTOUR: u32 = 5;
/// A ray ending in a hit.
pub const EVENT_HIT: u32 = 6;
/// A ray ending in a miss.
pub const EVENT_MISS: u32 = 7;
/// Number of counted events.
pub const EVENT_COUNT: u32 = 8;
/// Counter buffer words: per event (active lanes, subgroup executions), then the subgroup
/// clock total of the traversal as (low, high) words.
pub const COUNTER_WORDS: u32 = EVENT_COUNT * 2 + 2;
/// Word of the counter buffer where the clock total starts.
pub const COUNTER_CLOCK_WORD: u32 = EVENT_COUNT * 2;
/// Radix sort digit width in bits.
pub const RADIX_BITS: u32 = 8;
/// Bins per radix digit: `1 << RADIX_BITS`.
pub const RADIX_BINS: u32 = 256;
/// Invocations per workgroup of the one-ray-per-invocation binning kernels (key, gather,
/// scatter back) and of the prefix sum.
pub const BIN_WORKGROUP: u32 = 256;
/// Rays per radix block: one histogram column and one scatter workgroup each. Large blocks
/// keep the histogram and its prefix sum small (bins x blocks words).
pub const BIN_BLOCK: u32 = 1024;
/// Invocations of the histogram and scatter workgroups, which walk their block in chunks
/// of this many rays.
pub const BIN_CHUNK: u32 = 64;
/// Rays per screen tile of the `tile` binning mode (one 8x8 pixel tile in the tiled order).
pub const BIN_TILE_RAYS: u32 = 64;
/// Largest octahedral direction resolution (bins per side) of the direction key.
pub const BIN_MAX_DIR_RES: u32 = 16;
/// Bits per axis of the origin Morton code of the `sort` key.
pub const BIN_MORTON_BITS: u32 = 3;

/// Shading mode (`FrameParams::shading_mode`, `render::ShadingMode`): full lighting.
pub const SHADING_FULL: u32 = 0;
/// Shading mode: albedo only.
pub const SHADING_ALBEDO: u32 = 1;
/// Shading mode: the shading normal as colour.
pub const SHADING_NORMAL: u32 = 2;
/// Shading mode: depth as grey.
pub const SHADING_DEPTH: u32 = 3;
/// Shading mode: iterations per ray as a heat map.
pub const SHADING_ITERATIONS: u32 = 4;
/// Attribute mode (`FrameParams::attribute_mode`, `format::AttributeMode`): palette attachment.
pub const ATTRIB_PALETTE: u32 = 0;
/// Attribute mode: the compact record array.
pub const ATTRIB_COMPACT: u32 = 1;
/// Attribute mode: the 6-byte record array (`compact6`).
pub const ATTRIB_COMPACT6: u32 = 2;
/// Binning mode (`BinKeyPush::mode`, `render::binning::BinningMode`): rays in dispatch order.
pub const BIN_MODE_NONE: u32 = 0;
/// Binning mode: by direction octant.
pub const BIN_MODE_OCTANT: u32 = 1;
/// Binning mode: by octahedral direction bin.
pub const BIN_MODE_DIRECTION: u32 = 2;
/// Binning mode: radix sort by direction and origin Morton code.
pub const BIN_MODE_SORT: u32 = 3;
/// Binning mode: per screen tile.
pub const BIN_MODE_TILE: u32 = 4;
/// Ray type (`RayTypesPush::ray_type`, `profile::RayType`): primary camera rays.
pub const RAY_PRIMARY: u32 = 0;
/// Ray type: shadow rays toward the sun.
pub const RAY_SHADOW: u32 = 1;
/// Ray type: short ambient-occlusion rays.
pub const RAY_AO: u32 = 2;
/// Ray type: long diffuse bounce rays.
pub const RAY_DIFFUSE: u32 = 3;
/// Depth compositing of the shade pass (`ShadePush::depth_test`): off, every pixel written.
pub const DEPTH_TEST_NONE: u32 = 0;
/// Depth compositing: a voxel is kept where its depth is less than the host's (standard Z).
pub const DEPTH_TEST_LESS: u32 = 1;
/// Depth compositing: kept where its depth is greater than the host's (reversed Z).
pub const DEPTH_TEST_GREATER: u32 = 2;

/// Query kernel op: point occupancy (`glsl/query.comp`, `abi::query`).
pub const QUERY_OCCUPIED: u32 = 0;
/// Query kernel op: segment cast.
pub const QUERY_SEGMENT: u32 = 1;
/// Query kernel status: the descent read outside the words.
pub const QUERY_FAULT: u32 = 2;
/// Query kernel status: the search stopped at its cap of descriptor reads (no answer).
pub const QUERY_CAPPED: u32 = 3;
/// Query kernel op: box overlap (any leaf, or the count).
pub const QUERY_OVERLAP: u32 = 4;
/// Query kernel op: nearest leaf within a radius.
pub const QUERY_NEAREST: u32 = 5;
/// Query kernel op: first contact of a sphere moving along a segment.
pub const QUERY_SWEEP: u32 = 6;
/// Descriptor reads one overlap or nearest query may make (`QueryPush::max_steps`).
pub const QUERY_MAX_STEPS: u32 = 1 << 20;
/// Cone pass flag: ambient occlusion by cones (`--ao cone`).
pub const CONE_AO: u32 = 1;
/// Cone pass flag: sun visibility by one cone (`--shadows cone`).
pub const CONE_SHADOWS: u32 = 2;
/// Steps one cone takes at most (empty cells are skipped whole, so few are used).
pub const CONE_MAX_STEPS: u32 = 256;
/// Cones of the ambient-occlusion hemisphere: one along the normal, the rest around it.
pub const CONE_AO_CONES: u32 = 6;
/// Paged cast (docs/STREAMING.md): a page-table entry with this bit set marks an absent
/// block; its low bits hold the block id. Otherwise the entry is a physical page index.
pub const PAGE_ABSENT_BIT: u32 = 0x8000_0000;
/// Paged cast: words in front of the block ids of the feedback buffer (count, overflow).
pub const FEEDBACK_HEADER_WORDS: u32 = 2;

/// Overlay trace (docs/EDITING.md): most slots a brick lookup probes in the hash table
/// (the host grows the table until every brick is found within them).
pub const OVERLAY_MAX_PROBES: u32 = 16;
/// Overlay trace: dwords of one brick on the GPU (added, removed, painted masks of 16
/// dwords each, then 512 colours and 512 raw normals, spec §5.3).
pub const OVERLAY_BRICK_WORDS: u32 = 1072;
/// Overlay trace: most times a ray resumes the ESVO cast past voxels the overlay removed.
pub const OVERLAY_MAX_RESUMES: u32 = 64;
/// Overlay trace: most cells one DDA (bricks, or voxels of a removed run) steps through.
pub const OVERLAY_MAX_STEPS: u32 = 4096;
/// Overlay trace: the "no brick / no attribute" marker of the table and the voxel records.
pub const OVERLAY_NONE: u32 = 0xFFFF_FFFF;
/// G-buffer scale of a hit on a voxel the overlay added (its node word is the attribute
/// slot `brick · 512 + voxel`, not a descriptor).
pub const GBUF_SCALE_OVERLAY: u32 = 30;
/// Overlay trace `frame_mode`: a standalone trace (added voxels have [`GBUF_SCALE_OVERLAY`]).
pub const OVERLAY_FRAME_NONE: u32 = 0;
/// Overlay trace `frame_mode`: a frame's primary rays (added voxels have a full-depth
/// voxel's scale; shade and secondary read their attribute slot from the voxel records).
pub const OVERLAY_FRAME_PRIMARY: u32 = 1;
/// Overlay trace `frame_mode`: a frame's shadow or AO rays (no voxel records).
pub const OVERLAY_FRAME_SECONDARY: u32 = 2;

/// Every constant above, by the name the shaders see (`#define NAME VALUEu`).
pub const SHARED_CONSTANTS: &[(&str, u32)] = &[
    ("S_MAX", S_MAX),
    ("CAST_STACK_SIZE", CAST_STACK_SIZE),
    ("MAX_RAYCAST_ITERATIONS", MAX_RAYCAST_ITERATIONS),
    ("PAGE_DWORDS", PAGE_DWORDS),
    ("PAGE_BYTES", PAGE_BYTES),
    ("BLOCK_INFO_DWORDS", BLOCK_INFO_DWORDS),
    ("ATTACH_INFO_DWORDS", ATTACH_INFO_DWORDS),
    ("NUM_ATTACH_SLOTS", NUM_ATTACH_SLOTS),
    ("ATTACH_SLOT_CONTOUR", ATTACH_SLOT_CONTOUR),
    ("ATTACH_SLOT_ATTRIB", ATTACH_SLOT_ATTRIB),
    ("ATTACH_SLOT_AO", ATTACH_SLOT_AO),
    ("ATTACH_TYPE_VOID", ATTACH_TYPE_VOID),
    ("ATTACH_TYPE_PALETTE", ATTACH_TYPE_PALETTE),
    ("ATTACH_TYPE_CONTOUR", ATTACH_TYPE_CONTOUR),
    ("DESC_CHILD_PTR_SHIFT", DESC_CHILD_PTR_SHIFT),
    ("DESC_FAR_BIT", DESC_FAR_BIT),
    ("DESC_VALID_SHIFT", DESC_VALID_SHIFT),
    ("DESC_CONTOUR_PTR_SHIFT", DESC_CONTOUR_PTR_SHIFT),
    ("COMPACT_RECORD_BYTES", COMPACT_RECORD_BYTES),
    ("WORKGROUP_SIZE", WORKGROUP_SIZE),
    ("TRACE_GROUPS_X", TRACE_GROUPS_X),
    ("GBUF_SCALE_SHIFT", GBUF_SCALE_SHIFT),
    ("GBUF_FACE_SHIFT", GBUF_FACE_SHIFT),
    ("FACE_NONE", FACE_NONE),
    ("OVERLAY_MAX_PROBES", OVERLAY_MAX_PROBES),
    ("OVERLAY_BRICK_WORDS", OVERLAY_BRICK_WORDS),
    ("OVERLAY_MAX_RESUMES", OVERLAY_MAX_RESUMES),
    ("OVERLAY_MAX_STEPS", OVERLAY_MAX_STEPS),
    ("OVERLAY_NONE", OVERLAY_NONE),
    ("GBUF_SCALE_OVERLAY", GBUF_SCALE_OVERLAY),
    ("OVERLAY_FRAME_NONE", OVERLAY_FRAME_NONE),
    ("OVERLAY_FRAME_PRIMARY", OVERLAY_FRAME_PRIMARY),
    ("OVERLAY_FRAME_SECONDARY", OVERLAY_FRAME_SECONDARY),
    ("BEAM_BLOCK", BEAM_BLOCK),
    ("DAG_MIN_DEPTH", DAG_MIN_DEPTH),
    ("DAG_INTERIOR_HEADER_WORDS", DAG_INTERIOR_HEADER_WORDS),
    ("EVENT_ITERATION", EVENT_ITERATION),
    ("EVENT_PUSH", EVENT_PUSH),
    ("EVENT_POP", EVENT_POP),
    ("EVENT_ADVANCE", EVENT_ADVANCE),
    ("EVENT_NODE_FETCH", EVENT_NODE_FETCH),
    ("EVENT_CONTOUR", EVENT_CONTOUR),
    ("EVENT_HIT", EVENT_HIT),
    ("EVENT_MISS", EVENT_MISS),
    ("EVENT_COUNT", EVENT_COUNT),
    ("COUNTER_WORDS", COUNTER_WORDS),
    ("COUNTER_CLOCK_WORD", COUNTER_CLOCK_WORD),
    ("RADIX_BITS", RADIX_BITS),
    ("RADIX_BINS", RADIX_BINS),
    ("BIN_WORKGROUP", BIN_WORKGROUP),
    ("BIN_BLOCK", BIN_BLOCK),
    ("BIN_CHUNK", BIN_CHUNK),
    ("BIN_TILE_RAYS", BIN_TILE_RAYS),
    ("BIN_MAX_DIR_RES", BIN_MAX_DIR_RES),
    ("BIN_MORTON_BITS", BIN_MORTON_BITS),
    ("DESC_MASK", DESC_MASK),
    ("PAGE_HEADER_INFO_PTR", PAGE_HEADER_INFO_PTR),
    ("BLOCK_INFO_BLOCK_PTR", BLOCK_INFO_BLOCK_PTR),
    ("BLOCK_INFO_NUM_ATTACH", BLOCK_INFO_NUM_ATTACH),
    ("ATTACH_INFO_TYPE", ATTACH_INFO_TYPE),
    ("ATTACH_INFO_PTR", ATTACH_INFO_PTR),
    ("PALETTE_NODE_PTR_SHIFT", PALETTE_NODE_PTR_SHIFT),
    ("PALETTE_VALUE_DWORDS", PALETTE_VALUE_DWORDS),
    ("SHADING_FULL", SHADING_FULL),
    ("SHADING_ALBEDO", SHADING_ALBEDO),
    ("SHADING_NORMAL", SHADING_NORMAL),
    ("SHADING_DEPTH", SHADING_DEPTH),
    ("SHADING_ITERATIONS", SHADING_ITERATIONS),
    ("ATTRIB_PALETTE", ATTRIB_PALETTE),
    ("ATTRIB_COMPACT", ATTRIB_COMPACT),
    ("ATTRIB_COMPACT6", ATTRIB_COMPACT6),
    ("BIN_MODE_NONE", BIN_MODE_NONE),
    ("BIN_MODE_OCTANT", BIN_MODE_OCTANT),
    ("BIN_MODE_DIRECTION", BIN_MODE_DIRECTION),
    ("BIN_MODE_SORT", BIN_MODE_SORT),
    ("BIN_MODE_TILE", BIN_MODE_TILE),
    ("RAY_PRIMARY", RAY_PRIMARY),
    ("RAY_SHADOW", RAY_SHADOW),
    ("RAY_AO", RAY_AO),
    ("QUERY_OCCUPIED", QUERY_OCCUPIED),
    ("QUERY_SEGMENT", QUERY_SEGMENT),
    ("QUERY_FAULT", QUERY_FAULT),
    ("QUERY_CAPPED", QUERY_CAPPED),
    ("QUERY_OVERLAP", QUERY_OVERLAP),
    ("QUERY_NEAREST", QUERY_NEAREST),
    ("QUERY_SWEEP", QUERY_SWEEP),
    ("QUERY_MAX_STEPS", QUERY_MAX_STEPS),
    ("RAY_DIFFUSE", RAY_DIFFUSE),
    ("DEPTH_TEST_NONE", DEPTH_TEST_NONE),
    ("DEPTH_TEST_LESS", DEPTH_TEST_LESS),
    ("DEPTH_TEST_GREATER", DEPTH_TEST_GREATER),
    ("CONE_AO", CONE_AO),
    ("CONE_SHADOWS", CONE_SHADOWS),
    ("CONE_MAX_STEPS", CONE_MAX_STEPS),
    ("CONE_AO_CONES", CONE_AO_CONES),
    ("PAGE_ABSENT_BIT", PAGE_ABSENT_BIT),
    ("FEEDBACK_HEADER_WORDS", FEEDBACK_HEADER_WORDS),
];

/// `(name, value)` pairs as GLSL macro definitions (`value` carries the `u` suffix).
pub fn glsl_defines() -> Vec<(String, String)> {
    SHARED_CONSTANTS.iter().map(|(name, value)| (name.to_string(), format!("{value}u"))).collect()
}
