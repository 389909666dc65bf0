//! The interface of every compiled kernel, checked against its SPIR-V at build time, and
//! the typed id ([`Kernel`]) through which the host addresses kernels.

use super::frame::FrameParams;
use super::interface::{BindingAbi, BlockAbi, DescriptorKind, FieldAbi, KernelAbi};
use super::push::{
    BinKeyPush, BinPermutePush, BinRadixPush, BinScanPush, BinTilePush, ConePush, DagTracePush,
    DivergenceProbePush, FirstLightPush, GridTracePush, OverlayTracePush, PagedTracePush, QueryPush,
    RayTypesPush, ShadePush, SpinPush, TracePush,
};
use super::push::{BrickmapTracePush, RevellesTracePush, VdbTracePush};

/// Size of a struct member, named through an accessor (the type is all that is used).
#[doc(hidden)]
pub const fn field_size<T, F>(_: fn(&T) -> &F) -> u32 {
    core::mem::size_of::<F>() as u32
}

/// The [`BlockAbi`] of a `#[repr(C)]` struct from its member names (which must be the
/// GLSL member names), with offsets and sizes taken from the struct itself.
macro_rules! block {
    ($ty:ident { $($field:ident),* $(,)? }) => {
        BlockAbi {
            rust_type: stringify!($ty),
            size: core::mem::size_of::<$ty>() as u32,
            fields: &[$(FieldAbi {
                name: stringify!($field),
                offset: core::mem::offset_of!($ty, $field) as u32,
                size: field_size(|s: &$ty| &s.$field),
            }),*],
        }
    };
}

/// Bindings of set 0 in binding order: `[(KIND, "GlslName"), ...]`.
macro_rules! bindings {
    ($(($binding:literal, $kind:ident, $name:literal)),* $(,)?) => {
        &[$(BindingAbi { set: 0, binding: $binding, kind: DescriptorKind::$kind, name: $name }),*]
    };
}

/// `Frame` of `glsl/include/frame.glsl`.
pub const FRAME_BLOCK: BlockAbi = block!(FrameParams {
    origin,
    dir_sz,
    forward,
    reach,
    right,
    cube_size,
    up,
    ao_length,
    sun_dir,
    sun_intensity,
    sun_colour,
    ambient_intensity,
    sky_colour,
    pad0,
    ground_colour,
    pad1,
    width,
    height,
    ray_count,
    ao_rays,
    shading_mode,
    attribute_mode,
    seed,
    root,
    words_addr,
    compact_base_addr,
    compact_records_addr,
    beam,
    contours,
    word_count,
    compact_base_count,
    compact_record_count,
    dag_depth,
    lod_scale,
    pad2,
    pad3,
    pad4,
});
const TRACE_PUSH: BlockAbi = block!(TracePush { words_addr, root, ray_count, word_count, pad0 });
const DAG_TRACE_PUSH: BlockAbi = block!(DagTracePush { words_addr, root, ray_count, word_count, depth });
const PAGED_TRACE_PUSH: BlockAbi = block!(PagedTracePush {
    words_addr,
    root,
    ray_count,
    word_count,
    page_count,
    pool_pages,
    block_count,
    feedback_capacity,
    pad0,
});
const OVERLAY_TRACE_PUSH: BlockAbi = block!(OverlayTracePush {
    words_addr,
    root,
    ray_count,
    word_count,
    depth,
    table_mask,
    frame_mode,
    box_min,
    box_max,
    added_min,
    added_max,
    grid,
});
const OVERLAY_TRACE_BINDINGS: &[BindingAbi] = bindings![
    (0, StorageBuffer, "Rays"),
    (1, StorageBuffer, "Hits"),
    (2, StorageBuffer, "Voxels"),
    (3, StorageBuffer, "OverlayTable"),
    (4, StorageBuffer, "OverlayWords"),
    (5, StorageBuffer, "OverlayGrid"),
    (6, StorageBuffer, "ResumeHeader"),
    (7, StorageBuffer, "ResumeList"),
];
const PAGED_TRACE_BINDINGS: &[BindingAbi] = bindings![
    (0, StorageBuffer, "Rays"),
    (1, StorageBuffer, "Hits"),
    (2, StorageBuffer, "Table"),
    (3, StorageBuffer, "Reverse"),
    (4, StorageBuffer, "Feedback"),
];
const GRID_TRACE_PUSH: BlockAbi = block!(GridTracePush { ray_count, depth, word_count, max_iterations });
const QUERY_PUSH: BlockAbi = block!(QueryPush { words_addr, root, count, word_count, max_steps });
const BIN_KEY_PUSH: BlockAbi = block!(BinKeyPush { ray_count, mode, dir_res, key_bits });
const BIN_RADIX_PUSH: BlockAbi = block!(BinRadixPush { ray_count, shift, blocks, bins });
const BIN_SCAN_PUSH: BlockAbi = block!(BinScanPush { count });
const BIN_TILE_PUSH: BlockAbi = block!(BinTilePush { ray_count });
const BIN_PERMUTE_PUSH: BlockAbi = block!(BinPermutePush { count, vec4s_per_item });
const RAY_TYPES_PUSH: BlockAbi =
    block!(RayTypesPush { sun_dir, ray_count, ray_type, seed, ao_length, dir_res });
const PROBE_PUSH: BlockAbi = block!(DivergenceProbePush { invocations });
const FIRST_LIGHT_PUSH: BlockAbi = block!(FirstLightPush { width, height });
const SHADE_PUSH: BlockAbi = block!(ShadePush { clip_from_octree, depth_test, pad0, pad1, pad2 });
const CONE_PUSH: BlockAbi = block!(ConePush { flags, pad0, ao_tan, shadow_tan });
const SPIN_PUSH: BlockAbi = block!(SpinPush { iterations, count });
const BRICKMAP_TRACE_PUSH: BlockAbi =
    block!(BrickmapTracePush { ray_count, depth, top_count, brick_count, max_iterations });
const VDB_TRACE_PUSH: BlockAbi = block!(VdbTracePush {
    ray_count,
    depth,
    root_count,
    upper_count,
    lower_count,
    leaf_count,
    max_iterations
});
const REVELLES_TRACE_PUSH: BlockAbi =
    block!(RevellesTracePush { words_addr, root, ray_count, word_count, max_iterations });

const FRAME_UNIFORM: &[(u32, BlockAbi)] = &[(0, FRAME_BLOCK)];
const TRACE_BINDINGS: &[BindingAbi] = bindings![(0, StorageBuffer, "Rays"), (1, StorageBuffer, "Hits")];
const PROFILE_BINDINGS: &[BindingAbi] =
    bindings![(0, StorageBuffer, "Rays"), (1, StorageBuffer, "Hits"), (2, StorageBuffer, "Counters"),];
const UNBIN_BINDINGS: &[BindingAbi] =
    bindings![(0, StorageBuffer, "Rays"), (1, StorageBuffer, "Hits"), (2, StorageBuffer, "Perm")];
const PERMUTE_BINDINGS: &[BindingAbi] =
    bindings![(0, StorageBuffer, "Input"), (1, StorageBuffer, "Perm"), (2, StorageBuffer, "Output")];
const PROBE_BINDINGS: &[BindingAbi] = bindings![(0, StorageBuffer, "Probe")];
const BEAM_BINDINGS: &[BindingAbi] = bindings![(0, UniformBuffer, "Frame"), (1, StorageBuffer, "Coarse")];
const SECONDARY_BINDINGS: &[BindingAbi] = bindings![
    (0, UniformBuffer, "Frame"),
    (1, StorageBuffer, "Primary"),
    (2, StorageBuffer, "PrimaryHits"),
    (3, StorageBuffer, "ShadowRays"),
    (4, StorageBuffer, "AoRays"),
];
const SHADE_BINDINGS: &[BindingAbi] = bindings![
    (0, UniformBuffer, "Frame"),
    (1, StorageBuffer, "Primary"),
    (2, StorageBuffer, "PrimaryHits"),
    (3, StorageBuffer, "ShadowHits"),
    (4, StorageBuffer, "AoHits"),
    (5, StorageBuffer, "Aov"),
    (6, StorageImage, "out_image"),
    (7, StorageBuffer, "HostDepth"),
    (8, StorageBuffer, "Cone"),
];
const SECONDARY_OVERLAY_BINDINGS: &[BindingAbi] = bindings![
    (0, UniformBuffer, "Frame"),
    (1, StorageBuffer, "Primary"),
    (2, StorageBuffer, "PrimaryHits"),
    (3, StorageBuffer, "ShadowRays"),
    (4, StorageBuffer, "AoRays"),
    (5, StorageBuffer, "OverlayWords"),
    (6, StorageBuffer, "OverlayVoxels"),
];
const SHADE_OVERLAY_BINDINGS: &[BindingAbi] = bindings![
    (0, UniformBuffer, "Frame"),
    (1, StorageBuffer, "Primary"),
    (2, StorageBuffer, "PrimaryHits"),
    (3, StorageBuffer, "ShadowHits"),
    (4, StorageBuffer, "AoHits"),
    (5, StorageBuffer, "Aov"),
    (6, StorageImage, "out_image"),
    (7, StorageBuffer, "HostDepth"),
    (8, StorageBuffer, "Cone"),
    (9, StorageBuffer, "OverlayWords"),
    (10, StorageBuffer, "OverlayVoxels"),
];

const fn kernel(
    kernel: &'static str,
    bindings: &'static [BindingAbi],
    push: Option<BlockAbi>,
    uniforms: &'static [(u32, BlockAbi)],
) -> KernelAbi {
    KernelAbi { kernel, bindings, push, uniforms }
}

/// Every compiled kernel and variant, by its shader library name.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Kernel {
    /// `beam.comp`: the coarse beam pre-pass.
    Beam,
    /// `beam.comp` (dag variant): the beam pre-pass on an SVDAG.
    BeamDag,
    /// `beam.comp` (dag_packed variant): the same on the packed GPU layout (spec §11.6).
    BeamDagPacked,
    /// `bin_histogram.comp`: digit histogram of one radix pass.
    BinHistogram,
    /// `bin_key.comp`: binning keys of the rays.
    BinKey,
    /// `bin_permute.comp`: gather items into the sorted order.
    BinPermute,
    /// `bin_permute.comp` (scatter variant): put items back in ray order.
    BinPermuteScatter,
    /// `bin_scan.comp`: exclusive scan of the histogram.
    BinScan,
    /// `bin_scatter.comp`: scatter of one radix pass.
    BinScatter,
    /// `bin_tile.comp`: the tiled (no binning) order.
    BinTile,
    /// `cone.comp`: cone-traced AO and sun visibility of the primary hits.
    Cone,
    /// `compact6_probe.comp`: decodes 6-byte compact records (the CPU-twin test).
    Compact6Probe,
    /// `constants_probe.comp`: writes the shared constants as the GLSL sees them.
    ConstantsProbe,
    /// `constants_probe.comp` built with a marker define (variant check).
    ConstantsProbeMarked,
    /// `dag_trace.comp`: the ray cast on an SVDAG (spec §11).
    DagTrace,
    /// `dag_trace.comp` (packed variant): the ray cast on the packed GPU layout (spec §11.6).
    DagTracePacked,
    /// `divergence_probe.comp`: planted divergence for the SIMD counters.
    DivergenceProbe,
    /// `first_light.comp`: the device smoke test image.
    FirstLight,
    /// `overlay_trace.comp`: the ray cast of octree ∘ edit overlay (docs/EDITING.md).
    OverlayTrace,
    /// `overlay_trace.comp` with contours.
    OverlayTraceContours,
    /// `overlay_trace.comp` (resume variant): the rays parked past removed voxels.
    OverlayTraceResume,
    /// `overlay_trace.comp` (contours_resume variant): the same with contours.
    OverlayTraceContoursResume,
    /// `paged_trace.comp`: the ray cast over a partly resident pool (docs/STREAMING.md).
    PagedTrace,
    /// `paged_trace.comp` with contours.
    PagedTraceContours,
    /// `grid_trace.comp`: the DDA through a dense bit grid (`structures::grid`).
    GridTrace,
    /// `query.comp`: batched occupancy and segment queries.
    Query,
    /// `ray_types.comp`: the profiler's secondary rays.
    RayTypes,
    /// `ray_types.comp` (binned variant): the rays written in `fused` binning order.
    RayTypesBinned,
    /// `raygen.comp`: primary rays of a frame.
    Raygen,
    /// `secondary.comp`: shadow and AO rays of a frame.
    Secondary,
    /// `secondary.comp` (dag variant): shadow and AO rays on an SVDAG scene.
    SecondaryDag,
    /// `secondary.comp` (overlay variant): shadow and AO rays of octree ∘ edit overlay.
    SecondaryOverlay,
    /// `shade.comp`: deferred shading into the output image.
    Shade,
    /// `shade.comp` (dag variant): shading with the SVDAG leaf attributes.
    ShadeDag,
    /// `shade.comp` (dag_hdr variant): SVDAG shading into an HDR (`rgba16f`) target.
    ShadeDagHdr,
    /// `shade.comp` (hdr variant): linear colour into an HDR (`rgba16f`) target.
    ShadeHdr,
    /// `shade.comp` (overlay variant): shading of octree ∘ edit overlay.
    ShadeOverlay,
    /// `shade.comp` (overlay_hdr variant): the same into an HDR target.
    ShadeOverlayHdr,
    /// `spin.comp`: a busy loop (timeouts and timing tests).
    Spin,
    /// `trace.comp`: the ray cast.
    Trace,
    /// `trace.comp` with contours.
    TraceContours,
    /// `trace.comp` (unbin variant): binned rays, hits written back to their original rays.
    TraceUnbin,
    /// `trace.comp` (contours_unbin variant): the same with contours.
    TraceContoursUnbin,
    /// `trace.comp` with divergence counters.
    TraceProfile,
    /// `trace.comp` with counters and contours.
    TraceProfileContours,
    /// `trace.comp` with counters and shader clocks.
    TraceProfileClock,
    /// `trace.comp` with counters, contours and shader clocks.
    TraceProfileContoursClock,
    /// `brickmap_trace.comp`: the DDA in DDA through a brickmap (`structures::brickmap`).
    BrickmapTrace,
    /// `vdb_trace.comp`: the hierarchical DDA through a 5-4-3 tree (`structures::vdb`).
    VdbTrace,
    /// `revelles_trace.comp`: Revelles' parametric traversal on the ESVO words.
    RevellesTrace,
}

impl Kernel {
    /// Every kernel, in the order of [`KERNELS`].
    pub const ALL: [Kernel; 50] = [
        Kernel::Beam,
        Kernel::BeamDag,
        Kernel::BeamDagPacked,
        Kernel::BinHistogram,
        Kernel::BinKey,
        Kernel::BinPermute,
        Kernel::BinPermuteScatter,
        Kernel::BinScan,
        Kernel::BinScatter,
        Kernel::BinTile,
        Kernel::Cone,
        Kernel::Compact6Probe,
        Kernel::ConstantsProbe,
        Kernel::ConstantsProbeMarked,
        Kernel::DagTrace,
        Kernel::DagTracePacked,
        Kernel::DivergenceProbe,
        Kernel::FirstLight,
        Kernel::OverlayTrace,
        Kernel::OverlayTraceContours,
        Kernel::OverlayTraceResume,
        Kernel::OverlayTraceContoursResume,
        Kernel::PagedTrace,
        Kernel::PagedTraceContours,
        Kernel::GridTrace,
        Kernel::Query,
        Kernel::RayTypes,
        Kernel::RayTypesBinned,
        Kernel::Raygen,
        Kernel::Secondary,
        Kernel::SecondaryDag,
        Kernel::SecondaryOverlay,
        Kernel::Shade,
        Kernel::ShadeDag,
        Kernel::ShadeDagHdr,
        Kernel::ShadeHdr,
        Kernel::ShadeOverlay,
        Kernel::ShadeOverlayHdr,
        Kernel::Spin,
        Kernel::Trace,
        Kernel::TraceContours,
        Kernel::TraceUnbin,
        Kernel::TraceContoursUnbin,
        Kernel::TraceProfile,
        Kernel::TraceProfileContours,
        Kernel::TraceProfileClock,
        Kernel::TraceProfileContoursClock,
        Kernel::BrickmapTrace,
        Kernel::VdbTrace,
        Kernel::RevellesTrace,
    ];

    /// Its interface (bindings, push-constant and uniform block layouts).
    pub const fn abi(self) -> &'static KernelAbi {
        &KERNELS[self as usize]
    }

    /// The shader library name (`trace.contours`: file stem, then variant).
    pub const fn name(self) -> &'static str {
        self.abi().kernel
    }

    /// Push-constant bytes (0 when the kernel has none).
    pub const fn push_size(self) -> u32 {
        match self.abi().push {
            Some(block) => block.size,
            None => 0,
        }
    }

    /// The kernel of a shader library name.
    pub fn from_name(name: &str) -> Option<Kernel> {
        Kernel::ALL.into_iter().find(|k| k.name() == name)
    }
}

/// One entry per compiled kernel (file stem or `STEM.VARIANT`), in [`Kernel`] order.
pub const KERNELS: &[KernelAbi] = &[
    kernel("beam", BEAM_BINDINGS, None, FRAME_UNIFORM),
    kernel("beam.dag", BEAM_BINDINGS, None, FRAME_UNIFORM),
    kernel("beam.dag_packed", BEAM_BINDINGS, None, FRAME_UNIFORM),
    kernel(
        "bin_histogram",
        bindings![(0, StorageBuffer, "Keys"), (1, StorageBuffer, "Hist")],
        Some(BIN_RADIX_PUSH),
        &[],
    ),
    kernel(
        "bin_key",
        bindings![(0, StorageBuffer, "Rays"), (1, StorageBuffer, "Keys"), (2, StorageBuffer, "Indices")],
        Some(BIN_KEY_PUSH),
        &[],
    ),
    kernel("bin_permute", PERMUTE_BINDINGS, Some(BIN_PERMUTE_PUSH), &[]),
    kernel("bin_permute.scatter", PERMUTE_BINDINGS, Some(BIN_PERMUTE_PUSH), &[]),
    kernel(
        "bin_scan",
        bindings![(0, StorageBuffer, "Input"), (1, StorageBuffer, "Output")],
        Some(BIN_SCAN_PUSH),
        &[],
    ),
    kernel(
        "bin_scatter",
        bindings![
            (0, StorageBuffer, "KeysIn"),
            (1, StorageBuffer, "IndicesIn"),
            (2, StorageBuffer, "Offsets"),
            (3, StorageBuffer, "KeysOut"),
            (4, StorageBuffer, "IndicesOut"),
        ],
        Some(BIN_RADIX_PUSH),
        &[],
    ),
    kernel(
        "bin_tile",
        bindings![(0, StorageBuffer, "Keys"), (1, StorageBuffer, "Perm")],
        Some(BIN_TILE_PUSH),
        &[],
    ),
    kernel(
        "cone",
        bindings![
            (0, UniformBuffer, "Frame"),
            (1, StorageBuffer, "Primary"),
            (2, StorageBuffer, "PrimaryHits"),
            (3, StorageBuffer, "Cone")
        ],
        Some(CONE_PUSH),
        FRAME_UNIFORM,
    ),
    kernel(
        "compact6_probe",
        bindings![(0, StorageBuffer, "Records"), (1, StorageBuffer, "Decoded")],
        None,
        &[],
    ),
    kernel("constants_probe", PROBE_BINDINGS, None, &[]),
    kernel("constants_probe.marked", PROBE_BINDINGS, None, &[]),
    kernel("dag_trace", TRACE_BINDINGS, Some(DAG_TRACE_PUSH), &[]),
    kernel("dag_trace.packed", TRACE_BINDINGS, Some(DAG_TRACE_PUSH), &[]),
    kernel("divergence_probe", bindings![(0, StorageBuffer, "Counters")], Some(PROBE_PUSH), &[]),
    kernel("first_light", bindings![(0, StorageImage, "target")], Some(FIRST_LIGHT_PUSH), &[]),
    kernel("overlay_trace", OVERLAY_TRACE_BINDINGS, Some(OVERLAY_TRACE_PUSH), &[]),
    kernel("overlay_trace.contours", OVERLAY_TRACE_BINDINGS, Some(OVERLAY_TRACE_PUSH), &[]),
    kernel("overlay_trace.resume", OVERLAY_TRACE_BINDINGS, Some(OVERLAY_TRACE_PUSH), &[]),
    kernel("overlay_trace.contours_resume", OVERLAY_TRACE_BINDINGS, Some(OVERLAY_TRACE_PUSH), &[]),
    kernel("paged_trace", PAGED_TRACE_BINDINGS, Some(PAGED_TRACE_PUSH), &[]),
    kernel("paged_trace.contours", PAGED_TRACE_BINDINGS, Some(PAGED_TRACE_PUSH), &[]),
    kernel(
        "grid_trace",
        bindings![(0, StorageBuffer, "Rays"), (1, StorageBuffer, "Hits"), (2, StorageBuffer, "Grid")],
        Some(GRID_TRACE_PUSH),
        &[],
    ),
    kernel(
        "query",
        bindings![(0, StorageBuffer, "Queries"), (1, StorageBuffer, "Answers")],
        Some(QUERY_PUSH),
        &[],
    ),
    kernel(
        "ray_types",
        bindings![
            (0, UniformBuffer, "Frame"),
            (1, StorageBuffer, "Primary"),
            (2, StorageBuffer, "PrimaryHits"),
            (3, StorageBuffer, "Out")
        ],
        Some(RAY_TYPES_PUSH),
        FRAME_UNIFORM,
    ),
    kernel(
        "ray_types.binned",
        bindings![
            (0, UniformBuffer, "Frame"),
            (1, StorageBuffer, "Primary"),
            (2, StorageBuffer, "PrimaryHits"),
            (3, StorageBuffer, "Out"),
            (4, StorageBuffer, "Perm")
        ],
        Some(RAY_TYPES_PUSH),
        FRAME_UNIFORM,
    ),
    kernel(
        "raygen",
        bindings![(0, UniformBuffer, "Frame"), (1, StorageBuffer, "Rays"), (2, StorageBuffer, "Coarse")],
        None,
        FRAME_UNIFORM,
    ),
    kernel("secondary", SECONDARY_BINDINGS, None, FRAME_UNIFORM),
    kernel("secondary.dag", SECONDARY_BINDINGS, None, FRAME_UNIFORM),
    kernel("secondary.overlay", SECONDARY_OVERLAY_BINDINGS, None, FRAME_UNIFORM),
    kernel("shade", SHADE_BINDINGS, Some(SHADE_PUSH), FRAME_UNIFORM),
    kernel("shade.dag", SHADE_BINDINGS, Some(SHADE_PUSH), FRAME_UNIFORM),
    kernel("shade.dag_hdr", SHADE_BINDINGS, Some(SHADE_PUSH), FRAME_UNIFORM),
    kernel("shade.hdr", SHADE_BINDINGS, Some(SHADE_PUSH), FRAME_UNIFORM),
    kernel("shade.overlay", SHADE_OVERLAY_BINDINGS, Some(SHADE_PUSH), FRAME_UNIFORM),
    kernel("shade.overlay_hdr", SHADE_OVERLAY_BINDINGS, Some(SHADE_PUSH), FRAME_UNIFORM),
    kernel("spin", bindings![(0, StorageBuffer, "Data")], Some(SPIN_PUSH), &[]),
    kernel("trace", TRACE_BINDINGS, Some(TRACE_PUSH), &[]),
    kernel("trace.contours", TRACE_BINDINGS, Some(TRACE_PUSH), &[]),
    kernel("trace.unbin", UNBIN_BINDINGS, Some(TRACE_PUSH), &[]),
    kernel("trace.contours_unbin", UNBIN_BINDINGS, Some(TRACE_PUSH), &[]),
    kernel("trace.profile", PROFILE_BINDINGS, Some(TRACE_PUSH), &[]),
    kernel("trace.profile_contours", PROFILE_BINDINGS, Some(TRACE_PUSH), &[]),
    kernel("trace.profile_clock", PROFILE_BINDINGS, Some(TRACE_PUSH), &[]),
    kernel("trace.profile_contours_clock", PROFILE_BINDINGS, Some(TRACE_PUSH), &[]),
    kernel(
        "brickmap_trace",
        bindings![
            (0, StorageBuffer, "Rays"),
            (1, StorageBuffer, "Hits"),
            (2, StorageBuffer, "Top"),
            (3, StorageBuffer, "Bricks")
        ],
        Some(BRICKMAP_TRACE_PUSH),
        &[],
    ),
    kernel(
        "vdb_trace",
        bindings![
            (0, StorageBuffer, "Rays"),
            (1, StorageBuffer, "Hits"),
            (2, StorageBuffer, "Root"),
            (3, StorageBuffer, "Upper"),
            (4, StorageBuffer, "Lower"),
            (5, StorageBuffer, "Leaves")
        ],
        Some(VDB_TRACE_PUSH),
        &[],
    ),
    kernel("revelles_trace", TRACE_BINDINGS, Some(REVELLES_TRACE_PUSH), &[]),
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernel_ids_index_the_table() {
        assert_eq!(KERNELS.len(), Kernel::ALL.len());
        for (i, k) in Kernel::ALL.into_iter().enumerate() {
            assert_eq!(k as usize, i);
            assert_eq!(Kernel::from_name(k.name()), Some(k));
        }
    }

    #[test]
    fn bindings_are_numbered_from_zero_without_gaps() {
        // The descriptor set layout is built from this table: binding i is entry i.
        for k in KERNELS {
            for (i, b) in k.bindings.iter().enumerate() {
                assert_eq!((b.set, b.binding), (0, i as u32), "{}", k.kernel);
            }
        }
    }

    #[test]
    fn blocks_cover_their_struct() {
        // Members in declaration order, each after the previous one, none past the end.
        let mut blocks: Vec<BlockAbi> = KERNELS.iter().filter_map(|k| k.push).collect();
        blocks.push(FRAME_BLOCK);
        for b in blocks {
            let mut end = 0;
            for f in b.fields {
                assert!(f.offset >= end, "{}.{}", b.rust_type, f.name);
                end = f.offset + f.size;
            }
            assert_eq!(end, b.size, "{}: members must fill the struct", b.rust_type);
        }
        assert_eq!(FRAME_BLOCK.size, 224);
        assert_eq!(Kernel::Trace.push_size(), 24);
        assert_eq!(Kernel::RayTypes.push_size(), 32);
    }
}
