//! Helpers shared by the GPU integration tests (lavapipe, validation on).

#![allow(dead_code)]

use esvo::gpu::{ash::vk, BindingKind, ContextOptions, GpuContext, MemoryKind, Resource};

/// An owned context with validation forced on.
pub fn context() -> GpuContext {
    context_with(ContextOptions::default())
}

pub fn context_with(mut options: ContextOptions) -> GpuContext {
    options.validation = Some(true);
    match GpuContext::new(&options) {
        Ok(ctx) => {
            assert!(ctx.validation_enabled(), "the validation layer is installed here and must be active");
            ctx
        }
        Err(e) => panic!("creating the GPU context: {e}"),
    }
}

/// Asserts the context collected no validation message.
pub fn assert_clean(ctx: &GpuContext) {
    let messages = ctx.take_validation_messages();
    assert!(messages.is_empty(), "validation messages:\n{}", messages.join("\n"));
}

/// Runs a constants-probe kernel (base or variant) and returns the words it wrote.
pub fn run_probe(ctx: &GpuContext, shader: &str) -> Vec<u32> {
    let count = esvo::constants::SHARED_CONSTANTS.len() as u64 + 2;
    let kernel = ctx.create_kernel(shader, &[BindingKind::StorageBuffer], 0).expect("probe kernel");
    let out = ctx
        .create_buffer("probe out", count * 4, vk::BufferUsageFlags::STORAGE_BUFFER, MemoryKind::Readback)
        .expect("probe buffer");
    let set = kernel.descriptor_set(&[Resource::Buffer(&out)]).expect("probe set");
    ctx.one_shot("probe", |rec| {
        rec.fill_buffer(&out, 0xDEAD_BEEF)?;
        rec.transfer_to_compute_barrier();
        rec.dispatch_pass(shader, &kernel.pipeline, &[&set], &[], [1, 1, 1])?;
        rec.to_host_barrier();
        Ok(())
    })
    .expect("probe dispatch");
    out.read::<u32>().expect("probe readback")
}
