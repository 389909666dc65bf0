//! Recording into a command buffer (esvo's own or a host's) and one-shot submission with
//! a fence and a timeout.

use ash::vk;
use std::time::Duration;

use super::buffer::Buffer;
use super::context::GpuContext;
use super::debug::lock;
use super::descriptor::DescriptorSet;
use super::error::{GpuError, GpuResult};
use super::image::{ImageFormat, StorageImage};
use super::pipeline::ComputePipeline;
use super::query::{QueryKind, QueryPool};

/// Largest region of one buffer copy: larger ones are split. Lavapipe (Mesa 25) crashes
/// on one region of 3.2 GB (the whole-scene upload of a 3 GB octree); the result of a
/// split copy is the same.
const COPY_REGION_BYTES: u64 = 1 << 30;

/// Append the copy of `size` bytes from `src` to `dst` as regions of at most
/// [`COPY_REGION_BYTES`].
fn push_split(copies: &mut Vec<vk::BufferCopy>, src: u64, dst: u64, size: u64) {
    let mut done = 0;
    while done < size {
        let n = (size - done).min(COPY_REGION_BYTES);
        copies.push(vk::BufferCopy { src_offset: src + done, dst_offset: dst + done, size: n });
        done += n;
    }
}

/// Records esvo commands into one command buffer in the recording state.
///
/// Every method takes esvo objects of the same context and checks that; the caller keeps
/// those objects alive until the GPU has executed the commands.
pub struct Recorder<'a> {
    ctx: &'a GpuContext,
    cmd: vk::CommandBuffer,
    open_labels: u32,
}

impl<'a> Recorder<'a> {
    /// Wraps a host's command buffer.
    ///
    /// # Safety
    /// `cmd` must have been allocated from a pool of `ctx.device()` on the queue family
    /// `ctx.queue_family_index()`, be in the recording state, and not be recorded or
    /// submitted by anyone else while the `Recorder` lives (its pool is externally
    /// synchronised by the caller).
    pub unsafe fn from_raw(ctx: &'a GpuContext, cmd: vk::CommandBuffer) -> Self {
        Recorder { ctx, cmd, open_labels: 0 }
    }

    /// The command buffer being recorded.
    pub fn raw(&self) -> vk::CommandBuffer {
        self.cmd
    }
    /// The context it records for.
    pub fn context(&self) -> &GpuContext {
        self.ctx
    }

    /// Opens a debug label (a pass); remembered for device-loss errors.
    pub fn begin_label(&mut self, label: &str) {
        // SAFETY: `cmd` is recording on this device (constructor contract).
        unsafe { self.ctx.shared.debug.begin_label(self.cmd, label) };
        self.open_labels += 1;
    }

    /// Closes the innermost label opened by this recorder (no-op when none is open).
    pub fn end_label(&mut self) {
        if self.open_labels > 0 {
            // SAFETY: recording, and a label opened by this recorder is open.
            unsafe { self.ctx.shared.debug.end_label(self.cmd) };
            self.open_labels -= 1;
        }
    }

    /// Closes every label this recorder opened (done before ending a one-shot buffer).
    pub fn end_all_labels(&mut self) {
        while self.open_labels > 0 {
            self.end_label();
        }
    }

    /// Binds `pipeline` (of this recorder's device) for dispatches.
    pub fn bind_pipeline(&mut self, pipeline: &ComputePipeline) -> GpuResult<()> {
        self.ctx.same_device(pipeline.context())?;
        // SAFETY: recording; the pipeline is a live compute pipeline of this device.
        unsafe {
            self.ctx.device().cmd_bind_pipeline(self.cmd, vk::PipelineBindPoint::COMPUTE, pipeline.raw())
        };
        Ok(())
    }

    /// Binds `sets` as sets `first_set..` of `pipeline`'s layout.
    pub fn bind_descriptor_sets(
        &mut self,
        pipeline: &ComputePipeline,
        first_set: u32,
        sets: &[&DescriptorSet],
    ) -> GpuResult<()> {
        self.ctx.same_device(pipeline.context())?;
        let raw: Vec<vk::DescriptorSet> = sets.iter().map(|s| s.raw()).collect();
        // SAFETY: recording; live layout and sets of this device.
        unsafe {
            self.ctx.device().cmd_bind_descriptor_sets(
                self.cmd,
                vk::PipelineBindPoint::COMPUTE,
                pipeline.layout(),
                first_set,
                &raw,
                &[],
            )
        };
        Ok(())
    }

    /// Pushes `bytes` at offset 0 (must fit the pipeline's push-constant range).
    pub fn push_constants(&mut self, pipeline: &ComputePipeline, bytes: &[u8]) -> GpuResult<()> {
        if bytes.len() as u32 > pipeline.push_constant_size() || !bytes.len().is_multiple_of(4) {
            return Err(GpuError::InvalidArgument(format!(
                "{} push-constant bytes for pipeline `{}` ({} declared)",
                bytes.len(),
                pipeline.name(),
                pipeline.push_constant_size()
            )));
        }
        if bytes.is_empty() {
            return Ok(());
        }
        // SAFETY: recording; the range lies inside the layout's compute push-constant range.
        unsafe {
            self.ctx.device().cmd_push_constants(
                self.cmd,
                pipeline.layout(),
                vk::ShaderStageFlags::COMPUTE,
                0,
                bytes,
            )
        };
        Ok(())
    }

    /// `vkCmdDispatch` with the bound pipeline and sets.
    pub fn dispatch(&mut self, x: u32, y: u32, z: u32) {
        // SAFETY: recording; binding state is the caller's (validation reports gaps).
        unsafe { self.ctx.device().cmd_dispatch(self.cmd, x, y, z) };
    }

    /// One labelled pass: bind `pipeline` and `sets` (from set 0), push `push`, dispatch.
    pub fn dispatch_pass(
        &mut self,
        label: &str,
        pipeline: &ComputePipeline,
        sets: &[&DescriptorSet],
        push: &[u8],
        groups: [u32; 3],
    ) -> GpuResult<()> {
        self.labelled_pass(label, pipeline, sets, push, |rec| rec.dispatch(groups[0], groups[1], groups[2]))
    }

    /// [`Recorder::dispatch_pass`] with the workgroup counts read from `args` at byte
    /// `offset` (a `VkDispatchIndirectCommand` the GPU wrote: make it visible first with
    /// [`Recorder::compute_to_indirect_barrier`]).
    pub fn dispatch_indirect_pass(
        &mut self,
        label: &str,
        pipeline: &ComputePipeline,
        sets: &[&DescriptorSet],
        push: &[u8],
        args: &Buffer,
        offset: u64,
    ) -> GpuResult<()> {
        self.ctx.same_device(args.context())?;
        if !offset.is_multiple_of(4) || offset + 12 > args.size() {
            return Err(GpuError::InvalidArgument(format!(
                "indirect dispatch arguments at byte {offset} of a {}-byte buffer",
                args.size()
            )));
        }
        self.labelled_pass(label, pipeline, sets, push, |rec| {
            // SAFETY: recording; a live buffer of this device (checked), the 12 argument
            // bytes inside it and 4-aligned (checked); its INDIRECT_BUFFER usage is the
            // caller's (validation reports a missing one).
            unsafe { rec.ctx.device().cmd_dispatch_indirect(rec.cmd, args.raw(), offset) };
        })
    }

    /// Binds `pipeline`, `sets` (from set 0) and `push`, then runs `dispatch`, inside a
    /// debug label.
    fn labelled_pass(
        &mut self,
        label: &str,
        pipeline: &ComputePipeline,
        sets: &[&DescriptorSet],
        push: &[u8],
        dispatch: impl FnOnce(&mut Self),
    ) -> GpuResult<()> {
        self.begin_label(label);
        let result = (|| {
            self.bind_pipeline(pipeline)?;
            if !sets.is_empty() {
                self.bind_descriptor_sets(pipeline, 0, sets)?;
            }
            self.push_constants(pipeline, push)?;
            dispatch(self);
            Ok(())
        })();
        self.end_label();
        result
    }

    /// A global memory barrier.
    pub fn memory_barrier(
        &mut self,
        src_stage: vk::PipelineStageFlags,
        src_access: vk::AccessFlags,
        dst_stage: vk::PipelineStageFlags,
        dst_access: vk::AccessFlags,
    ) {
        let barrier = [vk::MemoryBarrier::default().src_access_mask(src_access).dst_access_mask(dst_access)];
        // SAFETY: recording; a plain memory barrier outside any render pass.
        unsafe {
            self.ctx.device().cmd_pipeline_barrier(
                self.cmd,
                src_stage,
                dst_stage,
                vk::DependencyFlags::empty(),
                &barrier,
                &[],
                &[],
            )
        };
    }

    /// Compute writes → later compute reads and writes.
    pub fn compute_to_compute_barrier(&mut self) {
        self.memory_barrier(
            vk::PipelineStageFlags::COMPUTE_SHADER,
            vk::AccessFlags::SHADER_WRITE,
            vk::PipelineStageFlags::COMPUTE_SHADER,
            vk::AccessFlags::SHADER_READ | vk::AccessFlags::SHADER_WRITE,
        );
    }

    /// Compute writes → indirect dispatch arguments and later compute reads and writes.
    pub fn compute_to_indirect_barrier(&mut self) {
        self.memory_barrier(
            vk::PipelineStageFlags::COMPUTE_SHADER,
            vk::AccessFlags::SHADER_WRITE,
            vk::PipelineStageFlags::DRAW_INDIRECT | vk::PipelineStageFlags::COMPUTE_SHADER,
            vk::AccessFlags::INDIRECT_COMMAND_READ
                | vk::AccessFlags::SHADER_READ
                | vk::AccessFlags::SHADER_WRITE,
        );
    }

    /// Compute and transfer writes → transfer reads and writes (before copies out).
    pub fn compute_to_transfer_barrier(&mut self) {
        self.memory_barrier(
            vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::TRANSFER,
            vk::AccessFlags::SHADER_WRITE | vk::AccessFlags::TRANSFER_WRITE,
            vk::PipelineStageFlags::TRANSFER,
            vk::AccessFlags::TRANSFER_READ | vk::AccessFlags::TRANSFER_WRITE,
        );
    }

    /// Transfer writes → compute reads and writes (after uploads and fills).
    pub fn transfer_to_compute_barrier(&mut self) {
        self.memory_barrier(
            vk::PipelineStageFlags::TRANSFER,
            vk::AccessFlags::TRANSFER_WRITE,
            vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::TRANSFER,
            vk::AccessFlags::SHADER_READ | vk::AccessFlags::SHADER_WRITE | vk::AccessFlags::TRANSFER_READ,
        );
    }

    /// Host writes → transfer and compute reads.
    pub fn host_to_transfer_barrier(&mut self) {
        self.memory_barrier(
            vk::PipelineStageFlags::HOST,
            vk::AccessFlags::HOST_WRITE,
            vk::PipelineStageFlags::TRANSFER | vk::PipelineStageFlags::COMPUTE_SHADER,
            vk::AccessFlags::TRANSFER_READ | vk::AccessFlags::SHADER_READ,
        );
    }

    /// Compute and transfer writes → host reads (before reading mapped memory).
    pub fn to_host_barrier(&mut self) {
        self.memory_barrier(
            vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::TRANSFER,
            vk::AccessFlags::SHADER_WRITE | vk::AccessFlags::TRANSFER_WRITE,
            vk::PipelineStageFlags::HOST,
            vk::AccessFlags::HOST_READ,
        );
    }

    /// Moves an image to `GENERAL` for compute or transfer (clear) use, discarding its
    /// contents.
    pub fn image_to_general(&mut self, image: &StorageImage) -> GpuResult<()> {
        self.ctx.same_device(image.context())?;
        // Earlier work on the image (compute or transfer) is in the first scope.
        self.image_barrier(
            image,
            (vk::ImageLayout::UNDEFINED, vk::ImageLayout::GENERAL),
            (
                vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::TRANSFER,
                vk::AccessFlags::empty(),
            ),
            (
                vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::TRANSFER,
                vk::AccessFlags::SHADER_READ
                    | vk::AccessFlags::SHADER_WRITE
                    | vk::AccessFlags::TRANSFER_WRITE,
            ),
        );
        Ok(())
    }

    fn image_barrier(
        &mut self,
        image: &StorageImage,
        (old, new): (vk::ImageLayout, vk::ImageLayout),
        (src_stage, src_access): (vk::PipelineStageFlags, vk::AccessFlags),
        (dst_stage, dst_access): (vk::PipelineStageFlags, vk::AccessFlags),
    ) {
        let barrier = [vk::ImageMemoryBarrier::default()
            .src_access_mask(src_access)
            .dst_access_mask(dst_access)
            .old_layout(old)
            .new_layout(new)
            .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
            .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
            .image(image.raw())
            .subresource_range(StorageImage::range())];
        // SAFETY: recording; a barrier on a live image of this device (checked by callers)
        // outside any render pass.
        unsafe {
            self.ctx.device().cmd_pipeline_barrier(
                self.cmd,
                src_stage,
                dst_stage,
                vk::DependencyFlags::empty(),
                &[],
                &[],
                &barrier,
            )
        };
    }

    /// Clears an image in `GENERAL` layout to `value` (each channel; for `R32Uint` the
    /// value's bit pattern), a transfer write.
    pub fn clear_image(&mut self, image: &StorageImage, value: f32) -> GpuResult<()> {
        self.ctx.same_device(image.context())?;
        let color = match image.format() {
            ImageFormat::R32Uint => vk::ClearColorValue { uint32: [value.to_bits(); 4] },
            ImageFormat::Rgba8 | ImageFormat::R32F => vk::ClearColorValue { float32: [value; 4] },
        };
        let ranges = [StorageImage::range()];
        // SAFETY: recording; a live image in GENERAL with TRANSFER_DST usage.
        unsafe {
            self.ctx.device().cmd_clear_color_image(
                self.cmd,
                image.raw(),
                vk::ImageLayout::GENERAL,
                &color,
                &ranges,
            )
        };
        Ok(())
    }

    /// Writes `data` (at most 65536 bytes, a multiple of 4) at `offset` (a multiple of 4)
    /// into `dst` as a transfer command (`vkCmdUpdateBuffer`): per-frame constants recorded
    /// into the command buffer itself, so no host write races the GPU.
    pub fn update_buffer(&mut self, dst: &Buffer, offset: u64, data: &[u8]) -> GpuResult<()> {
        self.ctx.same_device(dst.context())?;
        let len = data.len() as u64;
        if len == 0
            || len > 65536
            || !len.is_multiple_of(4)
            || !offset.is_multiple_of(4)
            || offset.saturating_add(len) > dst.size()
        {
            return Err(GpuError::InvalidArgument(format!(
                "update of {len} bytes at {offset} in `{}` ({} bytes)",
                dst.name(),
                dst.size()
            )));
        }
        // SAFETY: recording outside a render pass; live buffer with TRANSFER_DST usage
        // (always added); size and offset checked against the limits above.
        unsafe { self.ctx.device().cmd_update_buffer(self.cmd, dst.raw(), offset, data) };
        Ok(())
    }

    /// Copies `size` bytes from the start of `src` to the start of `dst`.
    pub fn copy_buffer(&mut self, src: &Buffer, dst: &Buffer, size: u64) -> GpuResult<()> {
        self.ctx.same_device(src.context())?;
        self.ctx.same_device(dst.context())?;
        if size == 0 || size > src.size() || size > dst.size() {
            return Err(GpuError::InvalidArgument(format!(
                "copy of {size} bytes from `{}` ({}) to `{}` ({})",
                src.name(),
                src.size(),
                dst.name(),
                dst.size()
            )));
        }
        let mut regions = Vec::new();
        push_split(&mut regions, 0, 0, size);
        // SAFETY: recording; both buffers live with TRANSFER usage; the regions fit both.
        unsafe { self.ctx.device().cmd_copy_buffer(self.cmd, src.raw(), dst.raw(), &regions) };
        Ok(())
    }

    /// Copies `size` bytes from `src` at `src_offset` to `dst` at `dst_offset`.
    pub fn copy_buffer_region(
        &mut self,
        src: &Buffer,
        src_offset: u64,
        dst: &Buffer,
        dst_offset: u64,
        size: u64,
    ) -> GpuResult<()> {
        if size == 0 {
            return Err(GpuError::InvalidArgument(format!(
                "copy of 0 bytes from `{}` to `{}`",
                src.name(),
                dst.name()
            )));
        }
        self.copy_buffer_regions(src, dst, &[(src_offset, dst_offset, size)])
    }

    /// Copies the depth aspect of a host's `D32_SFLOAT` image (one mip level and layer,
    /// `width` x `height`, in `layout`) into `buffer` (`to_image` false) or back from it
    /// (`to_image` true), tightly packed floats, row 0 first. The image is moved to
    /// `TRANSFER_SRC_OPTIMAL` for the first and through `TRANSFER_DST_OPTIMAL` back to
    /// `layout` for the second, each barrier chained to the transfer stage (the host makes
    /// its depth writes visible to `TRANSFER` before, and waits on `TRANSFER` after). By the
    /// embedding contract (`HostDepth`, docs/EMBEDDING.md) `image` is a live image of this
    /// device with that format, size and layout, with `TRANSFER_SRC | TRANSFER_DST` usage.
    pub(crate) fn copy_host_depth(
        &mut self,
        image: vk::Image,
        (width, height): (u32, u32),
        layout: vk::ImageLayout,
        buffer: &Buffer,
        to_image: bool,
    ) -> GpuResult<()> {
        self.ctx.same_device(buffer.context())?;
        if buffer.size() < width as u64 * height as u64 * 4 {
            return Err(GpuError::InvalidArgument(format!(
                "buffer `{}` ({} bytes) too small for a {width}x{height} depth image",
                buffer.name(),
                buffer.size()
            )));
        }
        if matches!(layout, vk::ImageLayout::UNDEFINED | vk::ImageLayout::PREINITIALIZED) {
            return Err(GpuError::InvalidArgument(format!("host depth image in layout {layout:?}")));
        }
        let range = vk::ImageSubresourceRange::default()
            .aspect_mask(vk::ImageAspectFlags::DEPTH)
            .level_count(1)
            .layer_count(1);
        let transfer = vk::PipelineStageFlags::TRANSFER;
        let barrier = |rec: &mut Self, (old, new), src_access, dst_access| {
            let b = [vk::ImageMemoryBarrier::default()
                .src_access_mask(src_access)
                .dst_access_mask(dst_access)
                .old_layout(old)
                .new_layout(new)
                .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                .image(image)
                .subresource_range(range)];
            // SAFETY: recording outside a render pass; the host guarantees the image and its
            // layout (embedding contract).
            unsafe {
                rec.ctx.device().cmd_pipeline_barrier(
                    rec.cmd,
                    transfer,
                    transfer,
                    vk::DependencyFlags::empty(),
                    &[],
                    &[],
                    &b,
                )
            };
        };
        let region = [vk::BufferImageCopy::default()
            .image_subresource(
                vk::ImageSubresourceLayers::default().aspect_mask(vk::ImageAspectFlags::DEPTH).layer_count(1),
            )
            .image_extent(vk::Extent3D { width, height, depth: 1 })];
        let (src, dst) = (vk::ImageLayout::TRANSFER_SRC_OPTIMAL, vk::ImageLayout::TRANSFER_DST_OPTIMAL);
        if to_image {
            barrier(self, (src, dst), vk::AccessFlags::empty(), vk::AccessFlags::TRANSFER_WRITE);
            // SAFETY: recording; the image is in TRANSFER_DST_OPTIMAL (barrier above); the
            // buffer is live with TRANSFER usage (always added) and large enough (checked).
            unsafe {
                self.ctx.device().cmd_copy_buffer_to_image(self.cmd, buffer.raw(), image, dst, &region)
            };
            barrier(self, (dst, layout), vk::AccessFlags::TRANSFER_WRITE, vk::AccessFlags::empty());
        } else {
            barrier(self, (layout, src), vk::AccessFlags::empty(), vk::AccessFlags::TRANSFER_READ);
            // SAFETY: as above, the image in TRANSFER_SRC_OPTIMAL.
            unsafe {
                self.ctx.device().cmd_copy_image_to_buffer(self.cmd, image, src, buffer.raw(), &region)
            };
        }
        Ok(())
    }

    /// Copies `(src_offset, dst_offset, size)` regions from `src` to `dst`, each checked
    /// against both buffers (a staging ring uploading to a pool).
    pub fn copy_buffer_regions(
        &mut self,
        src: &Buffer,
        dst: &Buffer,
        regions: &[(u64, u64, u64)],
    ) -> GpuResult<()> {
        self.ctx.same_device(src.context())?;
        self.ctx.same_device(dst.context())?;
        let mut copies = Vec::with_capacity(regions.len());
        for &(src_offset, dst_offset, size) in regions {
            if size == 0
                || src_offset.checked_add(size).is_none_or(|e| e > src.size())
                || dst_offset.checked_add(size).is_none_or(|e| e > dst.size())
            {
                return Err(GpuError::InvalidArgument(format!(
                    "copy of {size} bytes from `{}` at {src_offset} to `{}` at {dst_offset}",
                    src.name(),
                    dst.name()
                )));
            }
            push_split(&mut copies, src_offset, dst_offset, size);
        }
        if copies.is_empty() {
            return Ok(());
        }
        // SAFETY: recording; both buffers live with TRANSFER usage; every region fits both.
        unsafe { self.ctx.device().cmd_copy_buffer(self.cmd, src.raw(), dst.raw(), &copies) };
        Ok(())
    }

    /// Copies a whole image (in `GENERAL` layout, written by compute or transfer) into
    /// `dst`, rows tightly packed; the image is back in `GENERAL` afterwards.
    pub fn copy_image_to_buffer(&mut self, image: &StorageImage, dst: &Buffer) -> GpuResult<()> {
        self.ctx.same_device(image.context())?;
        self.ctx.same_device(dst.context())?;
        if dst.size() < image.byte_size() {
            return Err(GpuError::InvalidArgument(format!(
                "buffer `{}` ({} bytes) too small for image `{}` ({} bytes)",
                dst.name(),
                dst.size(),
                image.name(),
                image.byte_size()
            )));
        }
        let region = [vk::BufferImageCopy::default()
            .image_subresource(
                vk::ImageSubresourceLayers::default().aspect_mask(vk::ImageAspectFlags::COLOR).layer_count(1),
            )
            .image_extent(vk::Extent3D { width: image.width(), height: image.height(), depth: 1 })];
        // The copy reads TRANSFER_SRC_OPTIMAL; the image returns to GENERAL afterwards.
        self.image_barrier(
            image,
            (vk::ImageLayout::GENERAL, vk::ImageLayout::TRANSFER_SRC_OPTIMAL),
            (
                vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::TRANSFER,
                vk::AccessFlags::SHADER_WRITE | vk::AccessFlags::TRANSFER_WRITE,
            ),
            (vk::PipelineStageFlags::TRANSFER, vk::AccessFlags::TRANSFER_READ),
        );
        // SAFETY: recording; live image in TRANSFER_SRC_OPTIMAL with TRANSFER_SRC usage; the
        // buffer is large enough (checked) and has TRANSFER_DST usage.
        unsafe {
            self.ctx.device().cmd_copy_image_to_buffer(
                self.cmd,
                image.raw(),
                vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
                dst.raw(),
                &region,
            )
        };
        self.image_barrier(
            image,
            (vk::ImageLayout::TRANSFER_SRC_OPTIMAL, vk::ImageLayout::GENERAL),
            (vk::PipelineStageFlags::TRANSFER, vk::AccessFlags::empty()),
            (
                vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::TRANSFER,
                vk::AccessFlags::SHADER_READ | vk::AccessFlags::SHADER_WRITE | vk::AccessFlags::TRANSFER_READ,
            ),
        );
        Ok(())
    }

    /// Fills a whole buffer with a repeated 32-bit value.
    pub fn fill_buffer(&mut self, buffer: &Buffer, value: u32) -> GpuResult<()> {
        self.ctx.same_device(buffer.context())?;
        // SAFETY: recording; live buffer with TRANSFER_DST usage; WHOLE_SIZE rounds down to
        // a multiple of 4 as the spec allows.
        unsafe { self.ctx.device().cmd_fill_buffer(self.cmd, buffer.raw(), 0, vk::WHOLE_SIZE, value) };
        Ok(())
    }

    /// Resets every query of `pool` (before writing them in this or a later submission).
    pub fn reset_queries(&mut self, pool: &QueryPool) -> GpuResult<()> {
        self.ctx.same_device(pool.context())?;
        // SAFETY: recording outside a render pass; the range is the whole pool.
        unsafe { self.ctx.device().cmd_reset_query_pool(self.cmd, pool.raw(), 0, pool.count()) };
        Ok(())
    }

    /// Writes timestamp `index` once all previous compute work has finished.
    pub fn write_timestamp(&mut self, pool: &QueryPool, index: u32) -> GpuResult<()> {
        self.check_query(pool, QueryKind::Timestamp, index)?;
        // SAFETY: recording; a timestamp pool (feature checked at creation), index in range.
        unsafe {
            self.ctx.device().cmd_write_timestamp(
                self.cmd,
                vk::PipelineStageFlags::BOTTOM_OF_PIPE,
                pool.raw(),
                index,
            )
        };
        Ok(())
    }

    /// Starts counting compute invocations into query `index`.
    pub fn begin_statistics(&mut self, pool: &QueryPool, index: u32) -> GpuResult<()> {
        self.check_query(pool, QueryKind::ComputeInvocations, index)?;
        // SAFETY: recording; a statistics pool, index in range.
        unsafe {
            self.ctx.device().cmd_begin_query(self.cmd, pool.raw(), index, vk::QueryControlFlags::empty())
        };
        Ok(())
    }

    /// Stops counting into query `index` (after [`Recorder::begin_statistics`]).
    pub fn end_statistics(&mut self, pool: &QueryPool, index: u32) -> GpuResult<()> {
        self.check_query(pool, QueryKind::ComputeInvocations, index)?;
        // SAFETY: recording; ends a query begun on this pool and index.
        unsafe { self.ctx.device().cmd_end_query(self.cmd, pool.raw(), index) };
        Ok(())
    }

    fn check_query(&self, pool: &QueryPool, kind: QueryKind, index: u32) -> GpuResult<()> {
        self.ctx.same_device(pool.context())?;
        if pool.kind() != kind || index >= pool.count() {
            return Err(GpuError::InvalidArgument(format!(
                "query {index} of a {:?} pool of {} for a {kind:?} query",
                pool.kind(),
                pool.count()
            )));
        }
        Ok(())
    }
}

/// A transient pool with one primary command buffer; destroyed on drop unless handed to
/// the context as abandoned (after a timeout).
struct OneShot<'a> {
    ctx: &'a GpuContext,
    pool: vk::CommandPool,
    cmd: vk::CommandBuffer,
    fence: vk::Fence,
}

impl Drop for OneShot<'_> {
    fn drop(&mut self) {
        let device = self.ctx.device();
        // SAFETY: esvo created these; they are not in use (never submitted, or the fence
        // signalled); an abandoned submission nulls the handles before this runs.
        unsafe {
            if self.fence != vk::Fence::null() {
                device.destroy_fence(self.fence, None);
            }
            if self.pool != vk::CommandPool::null() {
                device.destroy_command_pool(self.pool, None);
            }
        }
    }
}

impl GpuContext {
    /// Records with `record` into a fresh command buffer, submits it with a fence and waits
    /// up to [`GpuContext::submit_timeout`]. A hang becomes [`GpuError::Timeout`] and a
    /// lost device [`GpuError::DeviceLost`], both naming the last pass label.
    pub fn one_shot<R>(
        &self,
        label: &str,
        record: impl FnOnce(&mut Recorder<'_>) -> GpuResult<R>,
    ) -> GpuResult<R> {
        self.one_shot_with_timeout(label, self.submit_timeout(), record)
    }

    /// [`GpuContext::one_shot`] with an explicit timeout.
    pub fn one_shot_with_timeout<R>(
        &self,
        label: &str,
        timeout: Duration,
        record: impl FnOnce(&mut Recorder<'_>) -> GpuResult<R>,
    ) -> GpuResult<R> {
        let device = self.device();
        let pool_info = vk::CommandPoolCreateInfo::default()
            .queue_family_index(self.queue_family_index())
            .flags(vk::CommandPoolCreateFlags::TRANSIENT);
        // SAFETY: valid create info for this device's compute family.
        let pool = unsafe { device.create_command_pool(&pool_info, None) }
            .map_err(|r| self.vk_err("vkCreateCommandPool", r))?;
        let mut shot = OneShot { ctx: self, pool, cmd: vk::CommandBuffer::null(), fence: vk::Fence::null() };
        self.name_object(pool, &format!("{label} pool"));
        let alloc = vk::CommandBufferAllocateInfo::default()
            .command_pool(pool)
            .level(vk::CommandBufferLevel::PRIMARY)
            .command_buffer_count(1);
        // SAFETY: the pool is live and used by this thread only.
        shot.cmd = unsafe { device.allocate_command_buffers(&alloc) }
            .map_err(|r| self.vk_err("vkAllocateCommandBuffers", r))?
            .first()
            .copied()
            .unwrap_or_default();
        self.name_object(shot.cmd, label);
        let begin = vk::CommandBufferBeginInfo::default().flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT);
        // SAFETY: a freshly allocated command buffer in the initial state.
        unsafe { device.begin_command_buffer(shot.cmd, &begin) }
            .map_err(|r| self.vk_err("vkBeginCommandBuffer", r))?;
        // SAFETY: `shot.cmd` is recording, from a pool of this device and family, used only
        // here.
        let mut rec = unsafe { Recorder::from_raw(self, shot.cmd) };
        rec.begin_label(label);
        let value = record(&mut rec);
        rec.end_all_labels();
        // SAFETY: recording ended here once, whatever `record` returned.
        let ended = unsafe { device.end_command_buffer(shot.cmd) };
        let value = value?;
        ended.map_err(|r| self.vk_err("vkEndCommandBuffer", r))?;

        // SAFETY: plain fence creation.
        shot.fence = unsafe { device.create_fence(&vk::FenceCreateInfo::default(), None) }
            .map_err(|r| self.vk_err("vkCreateFence", r))?;
        self.name_object(shot.fence, &format!("{label} fence"));
        let cmds = [shot.cmd];
        let submit = [vk::SubmitInfo::default().command_buffers(&cmds)];
        {
            let _queue = lock(&self.shared.queue_lock);
            // SAFETY: the queue is externally synchronised by `queue_lock` (and, borrowed,
            // by the host's contract); the command buffer is executable; the fence unsignalled.
            unsafe { device.queue_submit(self.queue(), &submit, shot.fence) }
                .map_err(|r| self.vk_err("vkQueueSubmit", r))?;
        }
        let nanos = u64::try_from(timeout.as_nanos()).unwrap_or(u64::MAX);
        // SAFETY: waiting on a live fence of this device.
        match unsafe { device.wait_for_fences(&[shot.fence], true, nanos) } {
            Ok(()) => Ok(value),
            Err(vk::Result::TIMEOUT) => {
                // Still executing: keep its fence and pool until the context goes.
                lock(&self.shared.abandoned).push((shot.fence, shot.pool));
                shot.fence = vk::Fence::null();
                shot.pool = vk::CommandPool::null();
                Err(GpuError::Timeout { seconds: timeout.as_secs_f64(), last_label: self.last_label() })
            }
            Err(r) => {
                if r == vk::Result::ERROR_DEVICE_LOST {
                    // Nothing may be destroyed safely on a lost device but the device.
                    shot.fence = vk::Fence::null();
                    shot.pool = vk::CommandPool::null();
                }
                Err(self.vk_err("vkWaitForFences", r))
            }
        }
    }
}
