//! The profiling variants of `glsl/trace.comp`: the same kernel with the event counters of
//! `glsl/include/counters.glsl` in binding 2 and, where the device has
//! `VK_KHR_shader_clock`, the subgroup clock around each traversal.

use crate::abi::Kernel;
use crate::gpu::{Buffer, ComputeKernel, DescriptorSet, GpuContext, Recorder, Resource};
use crate::render::trace::{trace_groups, trace_push};
use crate::render::{GpuScene, RenderError, RenderResult};

/// The trace kernel with divergence counters (`trace.profile*`).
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
        let kernel = ctx.kernel(match (contours, clock) {
            (false, false) => Kernel::TraceProfile,
            (true, false) => Kernel::TraceProfileContours,
            (false, true) => Kernel::TraceProfileClock,
            (true, true) => Kernel::TraceProfileContoursClock,
        })?;
        Ok(ProfiledTracer { kernel, contours, clock })
    }

    /// Whether the kernel reads the subgroup clock.
    pub fn has_clock(&self) -> bool {
        self.clock
    }

    /// A set that traces `rays` into `hits` and counts into `counters`.
    pub fn bind(&self, rays: &Buffer, hits: &Buffer, counters: &Buffer) -> RenderResult<DescriptorSet> {
        Ok(self.kernel.descriptor_set_named(&[
            ("Rays", Resource::Buffer(rays)),
            ("Hits", Resource::Buffer(hits)),
            ("Counters", Resource::Buffer(counters)),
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
        record_trace_variant(&self.kernel, self.contours, "trace (profiled)", rec, scene, set, ray_count)
    }
}

/// The trace kernel that writes each hit to its original ray (`trace.unbin*`): the rays
/// come in a binned order with `perm[slot] = ray`, the scatter back is the result write.
pub struct UnbinningTracer {
    kernel: ComputeKernel,
    contours: bool,
}

impl UnbinningTracer {
    /// The variant for `scene`.
    pub fn new(ctx: &GpuContext, scene: &GpuScene) -> RenderResult<Self> {
        let contours = scene.has_contours();
        let kernel = ctx.kernel(if contours { Kernel::TraceContoursUnbin } else { Kernel::TraceUnbin })?;
        Ok(UnbinningTracer { kernel, contours })
    }

    /// A set that traces the binned `rays` into `hits` at `perm`'s original positions.
    pub fn bind(&self, rays: &Buffer, hits: &Buffer, perm: &Buffer) -> RenderResult<DescriptorSet> {
        Ok(self.kernel.descriptor_set_named(&[
            ("Rays", Resource::Buffer(rays)),
            ("Hits", Resource::Buffer(hits)),
            ("Perm", Resource::Buffer(perm)),
        ])?)
    }

    /// One trace dispatch (same push constants as the production kernel).
    pub fn record(
        &self,
        rec: &mut Recorder<'_>,
        scene: &GpuScene,
        set: &DescriptorSet,
        ray_count: u32,
    ) -> RenderResult<()> {
        record_trace_variant(&self.kernel, self.contours, "trace (unbin)", rec, scene, set, ray_count)
    }
}

/// One dispatch of a trace variant with the production kernel's push constants; refuses a
/// variant built for the other contour setting than the scene's.
fn record_trace_variant(
    kernel: &ComputeKernel,
    contours: bool,
    label: &str,
    rec: &mut Recorder<'_>,
    scene: &GpuScene,
    set: &DescriptorSet,
    ray_count: u32,
) -> RenderResult<()> {
    if scene.has_contours() != contours {
        return Err(RenderError::InvalidArgument(format!(
            "{label}: variant does not match the scene's contours"
        )));
    }
    if ray_count == 0 {
        return Ok(());
    }
    let push = trace_push(scene, ray_count);
    rec.dispatch_pass(label, &kernel.pipeline, &[set], bytemuck::bytes_of(&push), trace_groups(ray_count))?;
    Ok(())
}
