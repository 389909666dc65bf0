//! The structure kernels of `esvo compare` on the GPU (docs/COMPARE.md): upload of a
//! structure, one dispatch per batch of rays, GPU-timestamped passes. Each kernel has its
//! CPU twin in `structures`: the dense grid [`DenseGrid::cast`], the brickmap
//! [`Brickmap::cast`], the VDB-style tree [`Vdb::cast`] and Revelles' traversal
//! [`crate::structures::revelles::cast_words`]; tests compare them.
//!
//! The kernels write one record of two `uvec4` per ray ([`decode_hit`]): `(t bits, x, y,
//! z)`, `(level | hit << 31, iterations, 0, 0)`.

use super::error::{RenderError, RenderResult};
use super::gpu_scene::GpuScene;
use super::trace::{trace_groups, GpuRay};
use crate::abi::push::{BrickmapTracePush, GridTracePush, RevellesTracePush, VdbTracePush};
use crate::abi::{address_words, Kernel};
use crate::constants::MAX_RAYCAST_ITERATIONS;
use crate::gpu::ash::vk;
use crate::gpu::{
    Buffer, ComputeKernel, DescriptorSet, GpuContext, GpuError, MemoryKind, QueryKind, Recorder, Resource,
};
use crate::structures::vdb::Vdb;
use crate::structures::{Brickmap, DenseGrid, Hit, MAX_DDA_ITERATIONS};
use std::marker::PhantomData;
use std::time::Duration;

/// Bytes of one structure hit record.
pub const STRUCTURE_HIT_BYTES: u64 = 32;

/// Longest submission of a timed trace (lavapipe on a loaded machine is slow).
const TIMED_SUBMIT_TIMEOUT: Duration = Duration::from_secs(900);

/// A kernel's record as a [`Hit`].
pub fn decode_hit(record: [u32; 8]) -> Hit {
    if record[4] >> 31 == 0 {
        return Hit::miss(record[5]);
    }
    Hit {
        hit: true,
        t: f32::from_bits(record[0]),
        voxel: [record[1], record[2], record[3]],
        level: record[4] & 0x1F,
        iterations: record[5],
    }
}

fn count_of(len: usize, what: &str) -> RenderResult<u32> {
    u32::try_from(len).map_err(|_| RenderError::InvalidArgument(format!("{what}: {len} entries")))
}

/// A storage buffer of `data`, or of one `fill` word when `data` is empty (Vulkan has no
/// empty buffers; the kernels check every index against the real count).
fn upload_words(ctx: &GpuContext, name: &str, data: &[u32], fill: u32) -> RenderResult<Buffer> {
    let data = if data.is_empty() { std::slice::from_ref(&fill) } else { data };
    Ok(ctx.upload_buffer(name, data, vk::BufferUsageFlags::STORAGE_BUFFER)?)
}

/// A structure uploaded for its kernel: which kernel, what it binds after the rays and
/// hits, and its push constants for a batch.
pub trait GpuStructure {
    /// The kernel that traces it.
    const KERNEL: Kernel;
    /// Label of its passes and buffers.
    const LABEL: &'static str;
    /// Bindings 2.. by GLSL block name.
    fn resources(&self) -> Vec<(&'static str, Resource<'_>)>;
    /// Push-constant bytes of a dispatch of `ray_count` rays.
    fn push(&self, ray_count: u32) -> Vec<u8>;
}

/// A dense bit grid on the GPU: its words as 32-bit words (bit `i` of the grid is bit
/// `i % 32` of word `i / 32`, the little-endian view of the CPU's 64-bit words).
pub struct GpuGrid {
    bits: Buffer,
    words: u32,
    depth: u32,
}

impl GpuGrid {
    /// Uploads `grid`.
    pub fn upload(ctx: &GpuContext, grid: &DenseGrid) -> RenderResult<Self> {
        let words: &[u32] = bytemuck::cast_slice(grid.words());
        let count = count_of(words.len(), "grid words")?;
        let bits = upload_words(ctx, "structure grid bits", words, 0)?;
        Ok(GpuGrid { bits, words: count, depth: grid.depth() })
    }

    /// Levels of the grid.
    pub fn depth(&self) -> u32 {
        self.depth
    }
}

impl GpuStructure for GpuGrid {
    const KERNEL: Kernel = Kernel::GridTrace;
    const LABEL: &'static str = "grid trace";

    fn resources(&self) -> Vec<(&'static str, Resource<'_>)> {
        vec![("Grid", Resource::Buffer(&self.bits))]
    }

    fn push(&self, ray_count: u32) -> Vec<u8> {
        let push = GridTracePush {
            ray_count,
            depth: self.depth,
            word_count: self.words,
            max_iterations: MAX_DDA_ITERATIONS,
        };
        bytemuck::bytes_of(&push).to_vec()
    }
}

/// A brickmap on the GPU: the top grid and the bricks' bits as 32-bit words (16 a brick).
pub struct GpuBrickmap {
    top: Buffer,
    bricks: Buffer,
    top_count: u32,
    brick_count: u32,
    depth: u32,
}

impl GpuBrickmap {
    /// Uploads `map`.
    pub fn upload(ctx: &GpuContext, map: &Brickmap) -> RenderResult<Self> {
        let bits: &[u32] = bytemuck::cast_slice(map.brick_words());
        Ok(GpuBrickmap {
            top: upload_words(ctx, "structure brickmap top", map.top(), u32::MAX)?,
            bricks: upload_words(ctx, "structure brickmap bricks", bits, 0)?,
            top_count: count_of(map.top().len(), "brickmap top grid")?,
            brick_count: count_of(map.bricks(), "brickmap bricks")?,
            depth: map.depth(),
        })
    }
}

impl GpuStructure for GpuBrickmap {
    const KERNEL: Kernel = Kernel::BrickmapTrace;
    const LABEL: &'static str = "brickmap trace";

    fn resources(&self) -> Vec<(&'static str, Resource<'_>)> {
        vec![("Top", Resource::Buffer(&self.top)), ("Bricks", Resource::Buffer(&self.bricks))]
    }

    fn push(&self, ray_count: u32) -> Vec<u8> {
        let push = BrickmapTracePush {
            ray_count,
            depth: self.depth,
            top_count: self.top_count,
            brick_count: self.brick_count,
            max_iterations: MAX_DDA_ITERATIONS,
        };
        bytemuck::bytes_of(&push).to_vec()
    }
}

/// A VDB-style tree on the GPU: its three child tables and the leaves' bits (16 words a leaf).
pub struct GpuVdb {
    tables: [Buffer; 3],
    leaves: Buffer,
    counts: [u32; 4],
    depth: u32,
}

impl GpuVdb {
    /// Uploads `tree`.
    pub fn upload(ctx: &GpuContext, tree: &Vdb) -> RenderResult<Self> {
        let [root, upper, lower] = tree.tables();
        let bits: &[u32] = bytemuck::cast_slice(tree.leaf_words());
        Ok(GpuVdb {
            tables: [
                upload_words(ctx, "structure vdb root", root, u32::MAX)?,
                upload_words(ctx, "structure vdb upper", upper, u32::MAX)?,
                upload_words(ctx, "structure vdb lower", lower, u32::MAX)?,
            ],
            leaves: upload_words(ctx, "structure vdb leaves", bits, 0)?,
            counts: [
                count_of(root.len(), "vdb root table")?,
                count_of(upper.len(), "vdb upper tables")?,
                count_of(lower.len(), "vdb lower tables")?,
                count_of(tree.leaf_words().len() / 8, "vdb leaves")?,
            ],
            depth: tree.depth(),
        })
    }
}

impl GpuStructure for GpuVdb {
    const KERNEL: Kernel = Kernel::VdbTrace;
    const LABEL: &'static str = "vdb trace";

    fn resources(&self) -> Vec<(&'static str, Resource<'_>)> {
        vec![
            ("Root", Resource::Buffer(&self.tables[0])),
            ("Upper", Resource::Buffer(&self.tables[1])),
            ("Lower", Resource::Buffer(&self.tables[2])),
            ("Leaves", Resource::Buffer(&self.leaves)),
        ]
    }

    fn push(&self, ray_count: u32) -> Vec<u8> {
        let [root_count, upper_count, lower_count, leaf_count] = self.counts;
        let push = VdbTracePush {
            ray_count,
            depth: self.depth,
            root_count,
            upper_count,
            lower_count,
            leaf_count,
            max_iterations: MAX_DDA_ITERATIONS,
        };
        bytemuck::bytes_of(&push).to_vec()
    }
}

/// Revelles' traversal on an uploaded octree: the node buffer the ESVO kernel reads, by
/// its device address (nothing else is uploaded).
pub struct GpuRevelles<'a>(pub &'a GpuScene);

impl GpuStructure for GpuRevelles<'_> {
    const KERNEL: Kernel = Kernel::RevellesTrace;
    const LABEL: &'static str = "revelles trace";

    fn resources(&self) -> Vec<(&'static str, Resource<'_>)> {
        Vec::new()
    }

    fn push(&self, ray_count: u32) -> Vec<u8> {
        let push = RevellesTracePush {
            words_addr: address_words(self.0.words_address()),
            root: self.0.root(),
            ray_count,
            word_count: self.0.bounds()[0],
            max_iterations: MAX_RAYCAST_ITERATIONS,
        };
        bytemuck::bytes_of(&push).to_vec()
    }
}

/// The kernel of structure `S`.
pub struct StructureTracer<S: GpuStructure> {
    kernel: ComputeKernel,
    // Covariant: a tracer made once serves structures of any shorter lifetime.
    structure: PhantomData<fn() -> S>,
}

/// The `grid_trace` kernel.
pub type GridTracer = StructureTracer<GpuGrid>;
/// The `brickmap_trace` kernel.
pub type BrickmapTracer = StructureTracer<GpuBrickmap>;
/// The `vdb_trace` kernel.
pub type VdbTracer = StructureTracer<GpuVdb>;
/// The `revelles_trace` kernel.
pub type RevellesTracer<'a> = StructureTracer<GpuRevelles<'a>>;

impl<S: GpuStructure> StructureTracer<S> {
    /// The pipeline.
    pub fn new(ctx: &GpuContext) -> RenderResult<Self> {
        Ok(StructureTracer { kernel: ctx.kernel(S::KERNEL)?, structure: PhantomData })
    }

    /// A set binding `rays` (read), `hits` (written) and the structure.
    pub fn bind(&self, structure: &S, rays: &Buffer, hits: &Buffer) -> RenderResult<DescriptorSet> {
        let mut resources = vec![("Rays", Resource::Buffer(rays)), ("Hits", Resource::Buffer(hits))];
        resources.extend(structure.resources());
        Ok(self.kernel.descriptor_set_named(&resources)?)
    }

    /// Records one dispatch of `ray_count` rays through `set`.
    pub fn record(
        &self,
        rec: &mut Recorder<'_>,
        structure: &S,
        set: &DescriptorSet,
        ray_count: u32,
    ) -> RenderResult<()> {
        if ray_count == 0 {
            return Ok(());
        }
        rec.dispatch_pass(
            S::LABEL,
            &self.kernel.pipeline,
            &[set],
            &structure.push(ray_count),
            trace_groups(ray_count),
        )?;
        Ok(())
    }

    /// Traces `rays` `passes` times in one submission; the records of the last pass and the
    /// GPU seconds of every pass (timestamps around each dispatch).
    pub fn trace_timed(
        &self,
        ctx: &GpuContext,
        structure: &S,
        rays: &[GpuRay],
        passes: u32,
    ) -> RenderResult<(Vec<Hit>, Vec<f64>)> {
        let (words, seconds) = timed_passes(
            ctx,
            S::LABEL,
            rays,
            STRUCTURE_HIT_BYTES,
            passes,
            |r, h| self.bind(structure, r, h),
            |rec, set, count| self.record(rec, structure, set, count),
        )?;
        let hits = words
            .chunks_exact(8)
            .map(|c| decode_hit([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
            .collect();
        Ok((hits, seconds))
    }
}

/// Any trace kernel over `rays`, `passes` times in one submission, timestamps around every
/// dispatch: the words of the records of the last pass (`record_bytes` a ray) and the GPU
/// seconds of every pass. `bind` makes the set of the ray and record buffers, `record`
/// records one dispatch (the ESVO and DAG kernels are timed through it as well).
pub fn timed_passes(
    ctx: &GpuContext,
    label: &str,
    rays: &[GpuRay],
    record_bytes: u64,
    passes: u32,
    bind: impl Fn(&Buffer, &Buffer) -> RenderResult<DescriptorSet>,
    record: impl Fn(&mut Recorder<'_>, &DescriptorSet, u32) -> RenderResult<()>,
) -> RenderResult<(Vec<u32>, Vec<f64>)> {
    if rays.is_empty() {
        return Ok((Vec::new(), Vec::new()));
    }
    let count = u32::try_from(rays.len())
        .map_err(|_| RenderError::InvalidArgument(format!("{} rays in one trace", rays.len())))?;
    let passes = passes.clamp(1, 1000);
    let ray_buf = ctx.upload_buffer(&format!("{label} rays"), rays, vk::BufferUsageFlags::STORAGE_BUFFER)?;
    let hit_buf = ctx.create_buffer(
        &format!("{label} hits"),
        count as u64 * record_bytes,
        vk::BufferUsageFlags::STORAGE_BUFFER,
        MemoryKind::Readback,
    )?;
    let set = bind(&ray_buf, &hit_buf)?;
    let pool = ctx.create_query_pool(&format!("{label} timestamps"), QueryKind::Timestamp, 2 * passes)?;
    ctx.one_shot_with_timeout(label, TIMED_SUBMIT_TIMEOUT, |rec| {
        rec.reset_queries(&pool)?;
        for p in 0..passes {
            rec.write_timestamp(&pool, 2 * p)?;
            record(rec, &set, count).map_err(|e| match e {
                RenderError::Gpu(g) => g,
                other => GpuError::InvalidArgument(other.to_string()),
            })?;
            rec.write_timestamp(&pool, 2 * p + 1)?;
            // Each pass rewrites the same records.
            rec.compute_to_compute_barrier();
        }
        rec.to_host_barrier();
        Ok(())
    })?;
    let ns = pool.read_timestamps_ns()?;
    let seconds = ns.chunks_exact(2).map(|c| (c[1] - c[0]).max(0.0) * 1e-9).collect();
    Ok((hit_buf.read()?, seconds))
}
