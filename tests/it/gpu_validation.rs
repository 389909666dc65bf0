//! The validation hook: a deliberate misuse is reported through
//! `take_validation_messages`, and correct work leaves the log empty.

// GPU tests: the Vulkan renderer is behind the `vulkan` feature.
#![cfg(feature = "vulkan")]

use crate::common::gpu as gpu_common;

use esvo::gpu::{ash::vk, first_light, GpuError, MemoryKind};
use gpu_common::{assert_clean, context};

#[test]
fn invalid_barrier_is_reported() {
    let ctx = context();
    // HOST_WRITE is not an access of the compute stage: invalid usage, harmless to the
    // driver. Recorded but never submitted (the closure fails).
    let result: Result<(), GpuError> = ctx.one_shot("misuse", |rec| {
        rec.memory_barrier(
            vk::PipelineStageFlags::COMPUTE_SHADER,
            vk::AccessFlags::HOST_WRITE,
            vk::PipelineStageFlags::COMPUTE_SHADER,
            vk::AccessFlags::SHADER_READ,
        );
        Err(GpuError::InvalidArgument("abandon the recording".into()))
    });
    assert!(matches!(result, Err(GpuError::InvalidArgument(_))));
    let messages = ctx.take_validation_messages();
    assert!(!messages.is_empty(), "the invalid barrier was not reported");
    assert!(messages.iter().any(|m| m.contains("vkCmdPipelineBarrier")), "{messages:#?}");
    // Taking empties the log; correct work adds nothing.
    assert!(ctx.take_validation_messages().is_empty());
    let light = first_light(&ctx, 16, 16).expect("first light");
    assert_eq!(light.mismatches, 0);
    assert_clean(&ctx);
}

#[test]
fn missing_barrier_is_a_synchronization_hazard() {
    let ctx = context();
    let usage = vk::BufferUsageFlags::STORAGE_BUFFER;
    let a = ctx.create_buffer("hazard a", 256, usage, MemoryKind::DeviceLocal).expect("buffer a");
    let b = ctx.create_buffer("hazard b", 256, usage, MemoryKind::DeviceLocal).expect("buffer b");
    // Fill then copy out with no barrier between: a read-after-write hazard that only
    // synchronization validation reports.
    ctx.one_shot("hazard", |rec| {
        rec.fill_buffer(&a, 7)?;
        rec.copy_buffer(&a, &b, 256)
    })
    .expect("submission");
    let messages = ctx.take_validation_messages();
    assert!(messages.iter().any(|m| m.contains("SYNC-HAZARD")), "no hazard reported: {messages:#?}");
    assert_clean(&ctx);
}

#[test]
fn validation_log_outlives_the_context() {
    let ctx = context();
    let log = ctx.validation_log();
    let light = first_light(&ctx, 33, 17).expect("first light");
    assert_eq!(light.mismatches, 0);
    assert_eq!(light.pixels.len(), 33 * 17 * 4);
    drop(light);
    drop(ctx);
    // Destroying the device reports leaked objects; there must be none.
    let messages = log.take();
    assert!(messages.is_empty(), "{messages:#?}");
}
