//! The structure kernels of `esvo compare` on the GPU (docs/COMPARE.md): upload of a
//! structure, one dispatch per batch of rays, GPU-timestamped passes. Each kernel has its
//! CPU twin in `structures` (the dense grid: [`DenseGrid::cast`]); tests compare them.
//!
//! The kernels write one record per ray ([`decode_hit`]): t bits, `x | y << 16`,
//! `z | hit << 31`, iterations.

use super::error::{RenderError, RenderResult};
use super::trace::{trace_groups, GpuRay};
use crate::abi::push::GridTracePush;
use crate::abi::Kernel;
use crate::gpu::ash::vk;
use crate::gpu::{
    Buffer, ComputeKernel, DescriptorSet, GpuContext, MemoryKind, QueryKind, Recorder, Resource,
};
use crate::structures::{DenseGrid, Hit, MAX_DDA_ITERATIONS};

/// Bytes of one structure hit record.
pub const STRUCTURE_HIT_BYTES: u64 = 16;

/// A kernel's record as a [`Hit`] at `level` (the structure's depth).
pub fn decode_hit(record: [u32; 4], level: u32) -> Hit {
    if record[2] >> 31 == 0 {
        return Hit::miss(record[3]);
    }
    Hit {
        hit: true,
        t: f32::from_bits(record[0]),
        voxel: [record[1] & 0xFFFF, record[1] >> 16, record[2] & 0xFFFF],
        level,
        iterations: record[3],
    }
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
        let count = u32::try_from(words.len())
            .map_err(|_| RenderError::InvalidArgument(format!("a grid of {} words", words.len())))?;
        let bits = ctx.upload_buffer("structure grid bits", words, vk::BufferUsageFlags::STORAGE_BUFFER)?;
        Ok(GpuGrid { bits, words: count, depth: grid.depth() })
    }

    /// Levels of the grid.
    pub fn depth(&self) -> u32 {
        self.depth
    }
}

/// The `grid_trace` kernel.
pub struct GridTracer {
    kernel: ComputeKernel,
}

impl GridTracer {
    /// The pipeline.
    pub fn new(ctx: &GpuContext) -> RenderResult<Self> {
        Ok(GridTracer { kernel: ctx.kernel(Kernel::GridTrace)? })
    }

    /// A set binding `rays` (read), `hits` (written) and the grid.
    pub fn bind(&self, grid: &GpuGrid, rays: &Buffer, hits: &Buffer) -> RenderResult<DescriptorSet> {
        Ok(self.kernel.descriptor_set_named(&[
            ("Rays", Resource::Buffer(rays)),
            ("Hits", Resource::Buffer(hits)),
            ("Grid", Resource::Buffer(&grid.bits)),
        ])?)
    }

    /// Records one dispatch of `ray_count` rays through `set`.
    pub fn record(
        &self,
        rec: &mut Recorder<'_>,
        grid: &GpuGrid,
        set: &DescriptorSet,
        ray_count: u32,
    ) -> RenderResult<()> {
        if ray_count == 0 {
            return Ok(());
        }
        let push = GridTracePush {
            ray_count,
            depth: grid.depth,
            word_count: grid.words,
            max_iterations: MAX_DDA_ITERATIONS,
        };
        rec.dispatch_pass(
            "grid trace",
            &self.kernel.pipeline,
            &[set],
            bytemuck::bytes_of(&push),
            trace_groups(ray_count),
        )?;
        Ok(())
    }

    /// Traces `rays` `passes` times in one submission; the records of the last pass and the
    /// GPU seconds of every pass (timestamps around each dispatch).
    pub fn trace_timed(
        &self,
        ctx: &GpuContext,
        grid: &GpuGrid,
        rays: &[GpuRay],
        passes: u32,
    ) -> RenderResult<(Vec<Hit>, Vec<f64>)> {
        if rays.is_empty() {
            return Ok((Vec::new(), Vec::new()));
        }
        let count = u32::try_from(rays.len())
            .map_err(|_| RenderError::InvalidArgument(format!("{} rays in one trace", rays.len())))?;
        let passes = passes.clamp(1, 1000);
        let ray_buf = ctx.upload_buffer("grid trace rays", rays, vk::BufferUsageFlags::STORAGE_BUFFER)?;
        let hit_buf = ctx.create_buffer(
            "grid trace hits",
            count as u64 * STRUCTURE_HIT_BYTES,
            vk::BufferUsageFlags::STORAGE_BUFFER,
            MemoryKind::Readback,
        )?;
        let set = self.bind(grid, &ray_buf, &hit_buf)?;
        let pool = ctx.create_query_pool("grid trace timestamps", QueryKind::Timestamp, 2 * passes)?;
        ctx.one_shot("grid trace", |rec| {
            rec.reset_queries(&pool)?;
            for p in 0..passes {
                rec.write_timestamp(&pool, 2 * p)?;
                self.record(rec, grid, &set, count).map_err(|e| match e {
                    RenderError::Gpu(g) => g,
                    other => crate::gpu::GpuError::InvalidArgument(other.to_string()),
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
        let words: Vec<u32> = hit_buf.read()?;
        let hits = words.chunks_exact(4).map(|c| decode_hit([c[0], c[1], c[2], c[3]], grid.depth)).collect();
        Ok((hits, seconds))
    }
}
