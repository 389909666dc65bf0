//! Buffers (upload, device-local, readback), push constants, timestamps, pipeline
//! statistics and the submission timeout.

// GPU tests: the Vulkan renderer is behind the `vulkan` feature.
#![cfg(feature = "vulkan")]

use crate::common::gpu as gpu_common;

use esvo::gpu::{
    ash::vk, BindingKind, ContextOptions, GpuContext, GpuError, MemoryKind, QueryKind, Resource,
};
use gpu_common::{assert_clean, context, context_with};
use std::time::Duration;

fn mix(mut v: u32, iterations: u32) -> u32 {
    for _ in 0..iterations {
        v = (v ^ (v >> 13)).wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
    }
    v
}

fn push(iterations: u32, count: u32) -> Vec<u8> {
    [iterations, count].iter().flat_map(|v| v.to_ne_bytes()).collect()
}

fn spin(ctx: &GpuContext) -> esvo::gpu::ComputeKernel {
    ctx.create_kernel("spin", &[BindingKind::StorageBuffer], 8).expect("spin kernel")
}

#[test]
fn upload_dispatch_read_back() {
    let ctx = context();
    let input: Vec<u32> = (0..300u32).map(|i| i.wrapping_mul(2_654_435_761)).collect();
    let data = ctx.upload_buffer("spin data", &input, vk::BufferUsageFlags::STORAGE_BUFFER).expect("upload");
    assert_eq!(data.kind(), MemoryKind::DeviceLocal);
    assert_eq!(ctx.read_buffer::<u32>(&data).expect("read back"), input, "upload round trip");
    let kernel = spin(&ctx);
    let set = kernel.descriptor_set(&[Resource::Buffer(&data)]).expect("set");
    ctx.one_shot("spin", |rec| {
        rec.dispatch_pass("spin", &kernel.pipeline, &[&set], &push(5, 300), [5, 1, 1])?;
        rec.compute_to_transfer_barrier();
        Ok(())
    })
    .expect("dispatch");
    let out: Vec<u32> = ctx.read_buffer(&data).expect("read back");
    let expected: Vec<u32> = input.iter().map(|&v| mix(v, 5)).collect();
    assert_eq!(out, expected);
    assert_clean(&ctx);
}

#[test]
fn host_visible_buffers_write_and_read() {
    let ctx = context();
    let mut up =
        ctx.create_buffer("up", 64, vk::BufferUsageFlags::STORAGE_BUFFER, MemoryKind::Upload).expect("up");
    up.write(8, &[1u32, 2, 3]).expect("write");
    assert_eq!(&up.read::<u32>().expect("read")[2..5], &[1, 2, 3]);
    assert!(matches!(up.write(60, &[1u32, 2]), Err(GpuError::InvalidArgument(_))), "overrun refused");
    let down =
        ctx.create_buffer("down", 64, vk::BufferUsageFlags::empty(), MemoryKind::Readback).expect("down");
    ctx.one_shot("copy", |rec| {
        rec.host_to_transfer_barrier();
        rec.copy_buffer(&up, &down, 64)?;
        rec.to_host_barrier();
        Ok(())
    })
    .expect("copy");
    assert_eq!(&down.read::<u32>().expect("read")[2..5], &[1, 2, 3]);
    let err = ctx.create_buffer("empty", 0, vk::BufferUsageFlags::STORAGE_BUFFER, MemoryKind::DeviceLocal);
    assert!(matches!(err, Err(GpuError::InvalidArgument(_))), "size 0 refused before Vulkan sees it");
    let local = ctx
        .create_buffer("local", 16, vk::BufferUsageFlags::STORAGE_BUFFER, MemoryKind::DeviceLocal)
        .expect("local");
    let wrong = esvo::gpu::ComputeKernel::descriptor_set(&spin(&ctx), &[Resource::Buffer(&down)]);
    assert!(matches!(wrong, Err(GpuError::InvalidArgument(_))), "buffer without STORAGE usage refused");
    if ctx.info().enabled.buffer_device_address {
        let bda = ctx
            .create_buffer(
                "bda",
                16,
                vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::SHADER_DEVICE_ADDRESS,
                MemoryKind::DeviceLocal,
            )
            .expect("bda");
        assert!(bda.device_address().is_some_and(|a| a != 0));
    }
    assert_eq!(local.device_address(), None);
    assert_clean(&ctx);
}

#[test]
fn timestamps_and_invocation_counts() {
    let ctx = context();
    assert!(ctx.info().timestamp_period > 0.0);
    let data = ctx
        .create_buffer("data", 256 * 4, vk::BufferUsageFlags::STORAGE_BUFFER, MemoryKind::DeviceLocal)
        .expect("data");
    let kernel = spin(&ctx);
    let set = kernel.descriptor_set(&[Resource::Buffer(&data)]).expect("set");
    let times = ctx.create_query_pool("times", QueryKind::Timestamp, 2).expect("timestamps");
    let stats = ctx.create_query_pool("stats", QueryKind::ComputeInvocations, 1).expect("statistics");
    ctx.one_shot("timed", |rec| {
        rec.reset_queries(&times)?;
        rec.reset_queries(&stats)?;
        rec.fill_buffer(&data, 1)?;
        rec.transfer_to_compute_barrier();
        rec.write_timestamp(&times, 0)?;
        rec.begin_statistics(&stats, 0)?;
        rec.dispatch_pass("spin", &kernel.pipeline, &[&set], &push(20_000, 256), [4, 1, 1])?;
        rec.end_statistics(&stats, 0)?;
        rec.write_timestamp(&times, 1)?;
        Ok(())
    })
    .expect("dispatch");
    let ns = times.read_timestamps_ns().expect("read timestamps");
    assert!(ns[1] > ns[0], "the dispatch took no time: {ns:?}");
    assert_eq!(stats.read_raw().expect("read statistics"), vec![256], "4 groups of 64 invocations");
    assert!(matches!(stats.read_timestamps_ns(), Err(GpuError::InvalidArgument(_))));
    assert_clean(&ctx);
}

#[test]
fn a_long_dispatch_times_out_with_its_label() {
    let ctx = context_with(ContextOptions { submit_timeout: Duration::from_millis(1), ..Default::default() });
    let kernel = spin(&ctx);
    // 300 groups x 64 lanes x 60 000 steps: about a second on lavapipe, far beyond 1 ms.
    // (lavapipe ends any single loop after 65 534 iterations, so the work is spread
    // over many invocations rather than one long loop.)
    let count = 300 * 64;
    let data = ctx
        .create_buffer(
            "data",
            count as u64 * 4,
            vk::BufferUsageFlags::STORAGE_BUFFER,
            MemoryKind::DeviceLocal,
        )
        .expect("data");
    let set = kernel.descriptor_set(&[Resource::Buffer(&data)]).expect("set");
    let result = ctx.one_shot("long work", |rec| {
        rec.dispatch_pass("spin forever", &kernel.pipeline, &[&set], &push(60_000, count), [300, 1, 1])
    });
    match result {
        Err(GpuError::Timeout { last_label, .. }) => assert_eq!(last_label.as_deref(), Some("spin forever")),
        other => panic!("expected a timeout, got {other:?}"),
    }
    let message = GpuError::Timeout { seconds: 0.001, last_label: Some("spin forever".into()) }.to_string();
    assert!(message.contains("spin forever"));
    // Dropping waits for the abandoned work before destroying anything.
    let log = ctx.validation_log();
    drop((set, kernel, data, ctx));
    let messages = log.take();
    assert!(messages.is_empty(), "{messages:#?}");
}

#[test]
fn require_names_the_missing_feature() {
    let ctx = context();
    assert!(ctx.require("VK_KHR_shader_clock").is_ok());
    assert!(ctx.require("subgroup ballot").is_ok());
    let err = ctx.require("VK_NV_imaginary").expect_err("must fail").to_string();
    assert!(err.contains("VK_NV_imaginary") && err.contains("llvmpipe"), "{err}");
    assert_eq!(ctx.info().subgroup_size, 8);
    assert_eq!(ctx.info().max_storage_buffer_range, 128 << 20);
    assert_clean(&ctx);
}

#[test]
fn gpu_objects_can_cross_threads() {
    fn send_sync<T: Send + Sync>() {}
    send_sync::<GpuContext>();
    send_sync::<esvo::gpu::Buffer>();
    send_sync::<esvo::gpu::StorageImage>();
    send_sync::<esvo::gpu::ComputeKernel>();
    send_sync::<esvo::gpu::QueryPool>();
    send_sync::<esvo::shaders::ShaderLibrary>();
    let ctx = context();
    let worker = ctx.clone();
    let light = std::thread::spawn(move || esvo::gpu::first_light(&worker, 8, 8).map(|l| l.mismatches))
        .join()
        .expect("thread");
    assert_eq!(light.expect("first light"), 0);
    assert_clean(&ctx);
}

#[test]
fn float_image_clear_and_read_back() {
    use esvo::gpu::ImageFormat;
    let ctx = context();
    let image = ctx.create_storage_image("depth", 13, 7, ImageFormat::R32F).expect("image");
    ctx.one_shot("clear", |rec| {
        rec.image_to_general(&image)?;
        rec.clear_image(&image, 1.5)
    })
    .expect("clear");
    let bytes = ctx.read_image(&image).expect("read back");
    let values: Vec<f32> = bytemuck::pod_collect_to_vec(&bytes);
    assert_eq!(values.len(), 13 * 7);
    assert!(values.iter().all(|&v| v == 1.5), "{values:?}");
    let bad = ctx.create_storage_image("huge", 0, 7, ImageFormat::Rgba8);
    assert!(matches!(bad, Err(GpuError::InvalidArgument(_))));
    assert_clean(&ctx);
}

/// A copy of more than 2 GiB in one call (what the whole-scene upload of a 3 GB octree
/// records) arrives whole: lavapipe crashed on it as one region (SIGSEGV), so esvo splits
/// it. About 4.5 GiB of memory: `cargo test --test it copy_over_2_gib -- --ignored`.
#[test]
#[ignore = "allocates 4.5 GiB"]
fn a_copy_over_2_gib_arrives_whole() {
    let ctx = context();
    let size: u64 = 9 << 28;
    let mut src =
        ctx.create_buffer("big source", size, vk::BufferUsageFlags::empty(), MemoryKind::Upload).unwrap();
    let chunk_words = 1usize << 24;
    let mut chunk = vec![0u32; chunk_words];
    for k in 0..(size / 4) as usize / chunk_words {
        for (i, w) in chunk.iter_mut().enumerate() {
            *w = (k * chunk_words + i) as u32;
        }
        src.write((k * chunk_words * 4) as u64, &chunk).unwrap();
    }
    drop(chunk);
    let dst =
        ctx.create_buffer("big copy", size, vk::BufferUsageFlags::empty(), MemoryKind::DeviceLocal).unwrap();
    let probe =
        ctx.create_buffer("probe", 3 * 4096, vk::BufferUsageFlags::empty(), MemoryKind::Readback).unwrap();
    // Probes at the start, across 2 GiB and at the end.
    let at = [0u64, (1 << 31) - 2048, size - 4096];
    ctx.one_shot("big copy", |rec| {
        rec.host_to_transfer_barrier();
        rec.copy_buffer(&src, &dst, size)?;
        rec.memory_barrier(
            vk::PipelineStageFlags::TRANSFER,
            vk::AccessFlags::TRANSFER_WRITE,
            vk::PipelineStageFlags::TRANSFER,
            vk::AccessFlags::TRANSFER_READ,
        );
        for (k, &o) in at.iter().enumerate() {
            rec.copy_buffer_region(&dst, o, &probe, 4096 * k as u64, 4096)?;
        }
        rec.to_host_barrier();
        Ok(())
    })
    .unwrap();
    let got = probe.read::<u32>().unwrap();
    for (k, &o) in at.iter().enumerate() {
        let want: Vec<u32> = (0..1024).map(|i| (o / 4) as u32 + i).collect();
        assert_eq!(got[1024 * k..1024 * (k + 1)], want[..], "probe at byte {o}");
    }
    assert_clean(&ctx);
}
