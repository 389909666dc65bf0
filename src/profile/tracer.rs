//! The profiling variants of `glsl/trace.comp`: the same kernel with the event counters of
//! `glsl/include/counters.glsl` in binding 2 and, where the device has
//! `VK_KHR_shader_clock`, the subgroup clock around each traversal.

use crate::gpu::{BindingKind, Buffer, ComputeKernel, DescriptorSet, GpuContext, Recorder, Resource};
use crate::render::params::address_words;
use crate::render::trace::trace_groups;
use crate::render::{GpuScene, RenderError, RenderResult};

pub struct ProfiledTracer {
    kernel: ComputeKernel,
    contours: bool,
    clock: bool,
}

impl ProfiledTracer {
    /// The variant for `scene` on this device.
    pub fn new(ctx: &GpuContext, scene: &GpuScene) -> RenderResult<Self> {
        let contours = scene.has_contours();
        let clock = ctx.info().enabled.shader_clock;
        let name = match (contours, clock) {
            (false, false) => "trace.profile",
            (true, false) => "trace.profile_contours",
            (false, true) => "trace.profile_clock",
            (true, true) => "trace.profile_contours_clock",
        };
        let kernel = ctx.create_kernel(name, &[BindingKind::StorageBuffer; 3], 20)?;
        Ok(ProfiledTracer { kernel, contours, clock })
    }

    /// Whether the kernel reads the subgroup clock.
    pub fn has_clock(&self) -> bool {
        self.clock
    }

    pub fn bind(&self, rays: &Buffer, hits: &Buffer, counters: &Buffer) -> RenderResult<DescriptorSet> {
        Ok(self.kernel.descriptor_set(&[
            Resource::Buffer(rays),
            Resource::Buffer(hits),
            Resource::Buffer(counters),
        ])?)
    }

    /// One profiled trace dispatch (same push constants as the production kernel).
    pub fn record(
        &self,
        rec: &mut Recorder<'_>,
        scene: &GpuScene,
        set: &DescriptorSet,
        ray_count: u32,
    ) -> RenderResult<()> {
        if scene.has_contours() != self.contours {
            return Err(RenderError::InvalidArgument(
                "profiled trace variant does not match the scene".into(),
            ));
        }
        if ray_count == 0 {
            return Ok(());
        }
        let [lo, hi] = address_words(scene.words_address());
        let push: [u32; 5] = [lo, hi, scene.root(), ray_count, scene.bounds()[0]];
        rec.dispatch_pass(
            "trace (profiled)",
            &self.kernel.pipeline,
            &[set],
            bytemuck::bytes_of(&push),
            trace_groups(ray_count),
        )?;
        Ok(())
    }
}
