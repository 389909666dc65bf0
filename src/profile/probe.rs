//! The synthetic kernel with planted divergence (`glsl/divergence_probe.comp`): lane i of
//! each subgroup loops i + 1 times, so the loop event's SIMD efficiency is exactly
//! (W + 1) / (2W) at subgroup size W.

use super::counters::EventCounts;
use super::error::{to_gpu, ProfileResult};
use crate::abi::push::DivergenceProbePush;
use crate::abi::Kernel;
use crate::constants::{COUNTER_WORDS, WORKGROUP_SIZE};
use crate::gpu::ash::vk;
use crate::gpu::{GpuContext, MemoryKind, Resource};
use crate::render::RenderError;

/// Runs the probe over `invocations` invocations and returns its counters.
pub fn run_divergence_probe(ctx: &GpuContext, invocations: u32) -> ProfileResult<EventCounts> {
    let kernel = ctx.kernel(Kernel::DivergenceProbe)?;
    let counters = ctx.create_buffer(
        "probe counters",
        COUNTER_WORDS as u64 * 4,
        vk::BufferUsageFlags::STORAGE_BUFFER,
        MemoryKind::Readback,
    )?;
    let set = kernel.descriptor_set_named(&[("Counters", Resource::Buffer(&counters))])?;
    let groups = invocations.div_ceil(WORKGROUP_SIZE).max(1);
    ctx.one_shot("divergence probe", |rec| {
        rec.fill_buffer(&counters, 0)?;
        rec.transfer_to_compute_barrier();
        rec.dispatch_pass(
            "divergence probe",
            &kernel.pipeline,
            &[&set],
            bytemuck::bytes_of(&DivergenceProbePush { invocations }),
            [groups, 1, 1],
        )?;
        rec.to_host_barrier();
        Ok(())
    })
    .map_err(|e| to_gpu(RenderError::Gpu(e)))?;
    let words: Vec<u32> = counters.read()?;
    Ok(EventCounts::from_words(&words, false))
}

/// The loop efficiency the probe must show at subgroup size `width`: (W + 1) / (2W).
pub fn expected_probe_efficiency(width: u32) -> f64 {
    (width as f64 + 1.0) / (2.0 * width as f64)
}
