//! SVDAG scenes on the GPU (spec §11): upload, the `dag_trace` kernel, and the kernel
//! flavours a frame of a DAG scene uses.
//!
//! A DAG scene is a [`GpuScene`] whose node buffer holds the DAG words and whose record
//! array (the frame block's `compact_records_addr` / `compact_record_count`) holds the
//! per-leaf attributes: two words per leaf in palette mode (ABGR colour, raw normal), the
//! packed 5-byte records in compact mode. The trace writes the leaf index as the G-buffer
//! record's `node`, so the `.dag` variants of the beam, secondary and shade kernels read
//! attributes straight from that array and never an ESVO attachment.
//!
//! The words go up in the packed layout of spec §11.6 (`dag::gpu_layout`: each child
//! pointer carries the child's mask) when the DAG has at most 2²⁴ words, else as stored;
//! the scene records which ([`DagLayout`]) and the kernels are picked to match.

use super::error::{RenderError, RenderResult};
use super::gpu_scene::{nonempty, upload_aligned, GpuScene};
use super::trace::{records, trace_groups, GpuRay, OneShotTrace, Tracer};
use crate::abi::push::DagTracePush;
use crate::abi::{address_words, Kernel};
use crate::constants::S_MAX;
use crate::dag::gpu_layout::{packed_words, MAX_PACKED_WORDS};
use crate::dag::{DagAttributes, Svdag, MIN_DEPTH};
use crate::format::AttributeMode;
use crate::gpu::{Buffer, ComputeKernel, DescriptorSet, GpuContext, Recorder, Resource};

/// Most leaves a DAG scene may have: two attribute words per leaf stay addressable.
pub const MAX_GPU_LEAVES: u64 = (u32::MAX / 2) as u64;

/// How the words of a DAG scene are laid out on the GPU (spec §11.6).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum DagLayout {
    /// The stored words: child pointers (`dag_trace`, `beam.dag`).
    Pointers,
    /// Each child pointer as `child << 8 | child mask` (`dag_trace.packed`,
    /// `beam.dag_packed`); DAGs of at most [`MAX_PACKED_WORDS`] words.
    Packed,
}

impl DagLayout {
    fn trace_kernel(self) -> Kernel {
        match self {
            DagLayout::Pointers => Kernel::DagTrace,
            DagLayout::Packed => Kernel::DagTracePacked,
        }
    }
}

impl GpuScene {
    /// Uploads an SVDAG and its attributes (one submission per buffer), after checking
    /// that it is well-formed (`dag::validate`): in the packed layout when it fits
    /// (at most [`MAX_PACKED_WORDS`] words), else as stored. Needs `bufferDeviceAddress`.
    pub fn upload_dag(ctx: &GpuContext, dag: &Svdag) -> RenderResult<Self> {
        let layout =
            if dag.words.len() <= MAX_PACKED_WORDS { DagLayout::Packed } else { DagLayout::Pointers };
        Self::upload_dag_as(ctx, dag, layout)
    }

    /// [`GpuScene::upload_dag`] in a chosen layout; `Packed` is refused for a DAG of more
    /// than [`MAX_PACKED_WORDS`] words.
    pub fn upload_dag_as(ctx: &GpuContext, dag: &Svdag, layout: DagLayout) -> RenderResult<Self> {
        check_dag(dag)?;
        let packed;
        let words = match layout {
            DagLayout::Pointers => &dag.words,
            DagLayout::Packed => {
                packed = packed_words(dag).ok_or_else(|| {
                    RenderError::InvalidArgument(format!(
                        "{} DAG words: the packed layout holds at most {MAX_PACKED_WORDS}",
                        dag.words.len()
                    ))
                })?;
                &packed
            }
        };
        let (mode, attributes) = match &dag.attributes {
            DagAttributes::Palette { color, normal } => {
                let words: Vec<u32> = color.iter().zip(normal).flat_map(|(&c, &n)| [c, n]).collect();
                (AttributeMode::Palette, words)
            }
            DagAttributes::Compact { records } => (AttributeMode::Compact, pack_records(records)),
        };
        Self::dag_scene(
            ctx,
            words,
            dag.root,
            dag.depth,
            dag.leaf_count as usize,
            mode,
            &attributes,
            dag.cube,
            layout,
        )
    }

    /// DAG words without attributes and unchecked (tests of hostile words, ray-only use):
    /// the kernels' own bounds keep any words safe to trace.
    pub fn dag_from_words(ctx: &GpuContext, words: &[u32], root: u32, depth: u32) -> RenderResult<Self> {
        Self::dag_from_words_as(ctx, words, root, depth, DagLayout::Pointers)
    }

    /// [`GpuScene::dag_from_words`] with the words taken as `layout` (unchecked, as they
    /// are); `Packed` words are at most [`MAX_PACKED_WORDS`].
    pub fn dag_from_words_as(
        ctx: &GpuContext,
        words: &[u32],
        root: u32,
        depth: u32,
        layout: DagLayout,
    ) -> RenderResult<Self> {
        if !(MIN_DEPTH..=S_MAX).contains(&depth) {
            return Err(RenderError::InvalidArgument(format!("DAG depth {depth} ({MIN_DEPTH}..={S_MAX})")));
        }
        if layout == DagLayout::Packed && words.len() > MAX_PACKED_WORDS {
            return Err(RenderError::InvalidArgument(format!(
                "{} packed DAG words (at most {MAX_PACKED_WORDS})",
                words.len()
            )));
        }
        Self::dag_scene(ctx, words, root, depth, 0, AttributeMode::Palette, &[], Default::default(), layout)
    }

    #[allow(clippy::too_many_arguments)]
    fn dag_scene(
        ctx: &GpuContext,
        words: &[u32],
        root: u32,
        depth: u32,
        leaves: usize,
        mode: AttributeMode,
        attributes: &[u32],
        cube: crate::format::Cube,
        layout: DagLayout,
    ) -> RenderResult<Self> {
        if !ctx.info().has("bufferDeviceAddress") {
            return Err(RenderError::Unsupported(format!(
                "device '{}' has no bufferDeviceAddress (enabled): the ray cast reads the DAG by address",
                ctx.info().name
            )));
        }
        let nodes = upload_aligned(ctx, "esvo dag nodes", nonempty(words), 16)?;
        let attrs = upload_aligned(ctx, "esvo dag attributes", nonempty(attributes), 16)?;
        Ok(GpuScene::from_dag_parts(nodes, words.len(), attrs, leaves, root, depth, cube, mode, layout))
    }
}

/// The packed 5-byte records as words, with one word of slack (the shade kernel reads
/// two words per record), as the ESVO compact array is uploaded.
fn pack_records(records: &[[u8; 5]]) -> Vec<u32> {
    let mut bytes: Vec<u8> = records.iter().flatten().copied().collect();
    bytes.resize(bytes.len().div_ceil(4) * 4 + 8, 0);
    bytes.chunks_exact(4).map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect()
}

/// What a DAG must satisfy before its words reach a kernel through
/// [`GpuScene::upload_dag`]: `dag::validate`, and leaves the 32-bit leaf index addresses.
pub fn check_dag(dag: &Svdag) -> RenderResult<()> {
    crate::dag::validate(dag).map_err(|e| RenderError::InvalidArgument(format!("invalid SVDAG: {e}")))?;
    if dag.leaf_count > MAX_GPU_LEAVES {
        return Err(RenderError::InvalidArgument(format!(
            "{} leaves: the GPU trace addresses at most {MAX_GPU_LEAVES}",
            dag.leaf_count
        )));
    }
    Ok(())
}

/// The trace kernel of a scene: `trace` / `trace.contours` for octrees, `dag_trace` for
/// SVDAGs. The renderer holds one; a scene of the other flavour is refused.
pub enum SceneTracer {
    /// The ESVO trace kernel.
    Octree(Tracer),
    /// The SVDAG trace kernels, and the layout of the scene the frame kernels serve.
    Dag(DagTracer, DagLayout),
}

impl SceneTracer {
    /// The trace kernel for the scene's kind.
    pub fn new(ctx: &GpuContext, scene: &GpuScene) -> RenderResult<Self> {
        Ok(if let Some(layout) = scene.dag_layout() {
            SceneTracer::Dag(DagTracer::new(ctx)?, layout)
        } else {
            SceneTracer::Octree(Tracer::new(ctx, scene)?)
        })
    }

    /// Fails when `scene` is not of this tracer's flavour.
    pub fn check(&self, scene: &GpuScene) -> RenderResult<()> {
        let (dag, contours) = match self {
            SceneTracer::Octree(t) => (None, t.contours()),
            SceneTracer::Dag(_, layout) => (Some(*layout), false),
        };
        if scene.dag_layout() != dag || scene.has_contours() != contours {
            return Err(RenderError::InvalidArgument(format!(
                "a renderer for {} used on {}",
                flavour(dag, contours),
                flavour(scene.dag_layout(), scene.has_contours())
            )));
        }
        Ok(())
    }

    /// A descriptor set binding `rays` and `hits` for this kernel.
    pub fn bind(&self, rays: &Buffer, hits: &Buffer) -> RenderResult<DescriptorSet> {
        match self {
            SceneTracer::Octree(t) => t.bind(rays, hits),
            SceneTracer::Dag(t, _) => t.bind(rays, hits),
        }
    }

    /// Records the trace of the bound rays into `cmd`.
    pub fn record(
        &self,
        rec: &mut Recorder<'_>,
        label: &str,
        scene: &GpuScene,
        set: &DescriptorSet,
        ray_count: u32,
    ) -> RenderResult<()> {
        match self {
            SceneTracer::Octree(t) => t.record(rec, label, scene, set, ray_count),
            SceneTracer::Dag(t, _) => t.record(rec, label, scene, set, ray_count),
        }
    }

    /// Traces `rays` in one submission (see [`Tracer::trace`]).
    pub fn trace(&self, ctx: &GpuContext, scene: &GpuScene, rays: &[GpuRay]) -> RenderResult<Vec<[u32; 4]>> {
        match self {
            SceneTracer::Octree(t) => t.trace(ctx, scene, rays),
            SceneTracer::Dag(t, _) => t.trace(ctx, scene, rays),
        }
    }

    /// The beam, secondary and shade kernels of a frame of this flavour.
    pub(super) fn frame_kernels(&self) -> [Kernel; 3] {
        match self {
            SceneTracer::Octree(_) => [Kernel::Beam, Kernel::Secondary, Kernel::Shade],
            SceneTracer::Dag(_, DagLayout::Pointers) => {
                [Kernel::BeamDag, Kernel::SecondaryDag, Kernel::ShadeDag]
            }
            SceneTracer::Dag(_, DagLayout::Packed) => {
                [Kernel::BeamDagPacked, Kernel::SecondaryDag, Kernel::ShadeDag]
            }
        }
    }
}

fn flavour(dag: Option<DagLayout>, contours: bool) -> &'static str {
    match (dag, contours) {
        (Some(DagLayout::Pointers), _) => "an SVDAG (pointer layout)",
        (Some(DagLayout::Packed), _) => "an SVDAG (packed layout)",
        (None, true) => "an octree with contours",
        (None, false) => "an octree without contours",
    }
}

/// The `dag_trace` kernels: one G-buffer record per ray, `node` = leaf index. Each scene
/// is traced by the kernel of its layout (`dag_trace` or `dag_trace.packed`); both have the
/// same bindings, so a descriptor set serves both.
pub struct DagTracer {
    pointers: ComputeKernel,
    packed: ComputeKernel,
}

impl DagTracer {
    /// The SVDAG trace pipelines.
    pub fn new(ctx: &GpuContext) -> RenderResult<Self> {
        Ok(DagTracer {
            pointers: ctx.kernel(DagLayout::Pointers.trace_kernel())?,
            packed: ctx.kernel(DagLayout::Packed.trace_kernel())?,
        })
    }

    fn kernel(&self, layout: DagLayout) -> &ComputeKernel {
        match layout {
            DagLayout::Pointers => &self.pointers,
            DagLayout::Packed => &self.packed,
        }
    }

    /// The descriptor set binding `rays` (read) and `hits` (written).
    pub fn bind(&self, rays: &Buffer, hits: &Buffer) -> RenderResult<DescriptorSet> {
        Ok(self
            .packed
            .descriptor_set_named(&[("Rays", Resource::Buffer(rays)), ("Hits", Resource::Buffer(hits))])?)
    }

    /// Records one labelled dispatch of `ray_count` rays through `set` (the caller orders
    /// it against the writes of the rays and the reads of the hits).
    pub fn record(
        &self,
        rec: &mut Recorder<'_>,
        label: &str,
        scene: &GpuScene,
        set: &DescriptorSet,
        ray_count: u32,
    ) -> RenderResult<()> {
        let (Some(depth), Some(layout)) = (scene.dag_depth(), scene.dag_layout()) else {
            return Err(RenderError::InvalidArgument("the DAG trace kernel used on an octree".into()));
        };
        if ray_count == 0 {
            return Ok(());
        }
        let push = DagTracePush {
            words_addr: address_words(scene.words_address()),
            root: scene.root(),
            ray_count,
            word_count: scene.bounds()[0],
            depth,
        };
        rec.dispatch_pass(
            label,
            &self.kernel(layout).pipeline,
            &[set],
            bytemuck::bytes_of(&push),
            trace_groups(ray_count),
        )?;
        Ok(())
    }

    /// Traces `rays` in one submission and returns their G-buffer records.
    pub fn trace(&self, ctx: &GpuContext, scene: &GpuScene, rays: &[GpuRay]) -> RenderResult<Vec<[u32; 4]>> {
        let Some(shot) = OneShotTrace::new(ctx, "dag trace", rays, 1)? else {
            return Ok(Vec::new());
        };
        let set = self.bind(&shot.rays, &shot.outputs[0])?;
        let out = shot.run(ctx, |rec| self.record(rec, "dag trace", scene, &set, shot.count))?;
        Ok(records(&out[0]))
    }
}
