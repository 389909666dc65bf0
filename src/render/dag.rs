//! SVDAG scenes on the GPU (spec §11): upload, the `dag_trace` kernel, and the kernel
//! flavours a frame of a DAG scene uses.
//!
//! A DAG scene is a [`GpuScene`] whose node buffer holds the DAG words and whose record
//! array (the frame block's `compact_records_addr` / `compact_record_count`) holds the
//! per-leaf attributes: two words per leaf in palette mode (ABGR colour, raw normal), the
//! packed 5-byte records in compact mode. The trace writes the leaf index as the G-buffer
//! record's `node`, so the `.dag` variants of the beam, secondary and shade kernels read
//! attributes straight from that array and never an ESVO attachment.

use super::error::{RenderError, RenderResult};
use super::gpu_scene::{nonempty, upload_aligned, GpuScene};
use super::trace::{trace_groups, GpuRay, Tracer, HIT_BYTES};
use crate::abi::push::DagTracePush;
use crate::abi::{address_words, Kernel};
use crate::constants::S_MAX;
use crate::dag::{DagAttributes, Svdag, MIN_DEPTH};
use crate::format::AttributeMode;
use crate::gpu::ash::vk;
use crate::gpu::{Buffer, ComputeKernel, DescriptorSet, GpuContext, MemoryKind, Recorder, Resource};

/// Most leaves a DAG scene may have: two attribute words per leaf stay addressable.
pub const MAX_GPU_LEAVES: u64 = (u32::MAX / 2) as u64;

impl GpuScene {
    /// Uploads an SVDAG and its attributes (one submission per buffer), after checking
    /// that it is well-formed (`dag::validate`). Needs `bufferDeviceAddress`.
    pub fn upload_dag(ctx: &GpuContext, dag: &Svdag) -> RenderResult<Self> {
        check_dag(dag)?;
        let (mode, attributes) = match &dag.attributes {
            DagAttributes::Palette { color, normal } => {
                let words: Vec<u32> = color.iter().zip(normal).flat_map(|(&c, &n)| [c, n]).collect();
                (AttributeMode::Palette, words)
            }
            DagAttributes::Compact { records } => (AttributeMode::Compact, pack_records(records)),
        };
        Self::dag_scene(
            ctx,
            &dag.words,
            dag.root,
            dag.depth,
            dag.leaf_count as usize,
            mode,
            &attributes,
            dag.cube,
        )
    }

    /// DAG words without attributes and unchecked (tests of hostile words, ray-only use):
    /// the kernels' own bounds keep any words safe to trace.
    pub fn dag_from_words(ctx: &GpuContext, words: &[u32], root: u32, depth: u32) -> RenderResult<Self> {
        if !(MIN_DEPTH..=S_MAX).contains(&depth) {
            return Err(RenderError::InvalidArgument(format!("DAG depth {depth} ({MIN_DEPTH}..={S_MAX})")));
        }
        Self::dag_scene(ctx, words, root, depth, 0, AttributeMode::Palette, &[], Default::default())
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
    ) -> RenderResult<Self> {
        if !ctx.info().has("bufferDeviceAddress") {
            return Err(RenderError::Unsupported(format!(
                "device '{}' has no bufferDeviceAddress (enabled): the ray cast reads the DAG by address",
                ctx.info().name
            )));
        }
        let nodes = upload_aligned(ctx, "esvo dag nodes", nonempty(words), 16)?;
        let attrs = upload_aligned(ctx, "esvo dag attributes", nonempty(attributes), 16)?;
        Ok(GpuScene::from_dag_parts(nodes, words.len(), attrs, leaves, root, depth, cube, mode))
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
    /// The SVDAG trace kernel.
    Dag(DagTracer),
}

impl SceneTracer {
    /// The trace kernel for the scene's kind.
    pub fn new(ctx: &GpuContext, scene: &GpuScene) -> RenderResult<Self> {
        Ok(if scene.is_dag() {
            SceneTracer::Dag(DagTracer::new(ctx)?)
        } else {
            SceneTracer::Octree(Tracer::new(ctx, scene)?)
        })
    }

    /// Fails when `scene` is not of this tracer's flavour.
    pub fn check(&self, scene: &GpuScene) -> RenderResult<()> {
        let (dag, contours) = match self {
            SceneTracer::Octree(t) => (false, t.contours()),
            SceneTracer::Dag(_) => (true, false),
        };
        if scene.is_dag() != dag || scene.has_contours() != contours {
            return Err(RenderError::InvalidArgument(format!(
                "a renderer for {} used on {}",
                flavour(dag, contours),
                flavour(scene.is_dag(), scene.has_contours())
            )));
        }
        Ok(())
    }

    /// A descriptor set binding `rays` and `hits` for this kernel.
    pub fn bind(&self, rays: &Buffer, hits: &Buffer) -> RenderResult<DescriptorSet> {
        match self {
            SceneTracer::Octree(t) => t.bind(rays, hits),
            SceneTracer::Dag(t) => t.bind(rays, hits),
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
            SceneTracer::Dag(t) => t.record(rec, label, scene, set, ray_count),
        }
    }

    /// Traces `rays` in one submission (see [`Tracer::trace`]).
    pub fn trace(&self, ctx: &GpuContext, scene: &GpuScene, rays: &[GpuRay]) -> RenderResult<Vec<[u32; 4]>> {
        match self {
            SceneTracer::Octree(t) => t.trace(ctx, scene, rays),
            SceneTracer::Dag(t) => t.trace(ctx, scene, rays),
        }
    }

    /// The beam, secondary and shade kernels of a frame of this flavour.
    pub(super) fn frame_kernels(&self) -> [Kernel; 3] {
        match self {
            SceneTracer::Octree(_) => [Kernel::Beam, Kernel::Secondary, Kernel::Shade],
            SceneTracer::Dag(_) => [Kernel::BeamDag, Kernel::SecondaryDag, Kernel::ShadeDag],
        }
    }
}

fn flavour(dag: bool, contours: bool) -> &'static str {
    match (dag, contours) {
        (true, _) => "an SVDAG",
        (false, true) => "an octree with contours",
        (false, false) => "an octree without contours",
    }
}

/// The `dag_trace` kernel: one G-buffer record per ray, `node` = leaf index.
pub struct DagTracer {
    kernel: ComputeKernel,
}

impl DagTracer {
    /// The SVDAG trace pipeline.
    pub fn new(ctx: &GpuContext) -> RenderResult<Self> {
        Ok(DagTracer { kernel: ctx.kernel(Kernel::DagTrace)? })
    }

    /// The descriptor set binding `rays` (read) and `hits` (written).
    pub fn bind(&self, rays: &Buffer, hits: &Buffer) -> RenderResult<DescriptorSet> {
        Ok(self
            .kernel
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
        let Some(depth) = scene.dag_depth() else {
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
            &self.kernel.pipeline,
            &[set],
            bytemuck::bytes_of(&push),
            trace_groups(ray_count),
        )?;
        Ok(())
    }

    /// Traces `rays` in one submission and returns their G-buffer records.
    pub fn trace(&self, ctx: &GpuContext, scene: &GpuScene, rays: &[GpuRay]) -> RenderResult<Vec<[u32; 4]>> {
        if rays.is_empty() {
            return Ok(Vec::new());
        }
        let count = u32::try_from(rays.len())
            .map_err(|_| RenderError::InvalidArgument(format!("{} rays in one trace", rays.len())))?;
        let ray_buf = ctx.upload_buffer("dag trace rays", rays, vk::BufferUsageFlags::STORAGE_BUFFER)?;
        let hit_buf = ctx.create_buffer(
            "dag trace hits",
            count as u64 * HIT_BYTES,
            vk::BufferUsageFlags::STORAGE_BUFFER,
            MemoryKind::Readback,
        )?;
        let set = self.bind(&ray_buf, &hit_buf)?;
        ctx.one_shot("dag trace", |rec| {
            self.record(rec, "dag trace", scene, &set, count).map_err(|e| match e {
                RenderError::Gpu(g) => g,
                other => crate::gpu::GpuError::InvalidArgument(other.to_string()),
            })?;
            rec.to_host_barrier();
            Ok(())
        })?;
        let words: Vec<u32> = hit_buf.read()?;
        Ok(words.chunks_exact(4).map(|c| [c[0], c[1], c[2], c[3]]).collect())
    }
}
