//! Streaming inside a host engine: the host's device (validation on), the host's command
//! buffers and submissions; esvo records each frame's block uploads and the shaded frame
//! into them under a GPU budget, and the frames converge to the resident render.

// GPU tests: the Vulkan renderer is behind the `vulkan` feature.
#![cfg(feature = "vulkan")]
// Plays the host application: its own Vulkan objects, in raw `ash`.
#![allow(unsafe_code)]

use crate::common::embed::HostVulkan;
use crate::common::gpu as gpu_common;
use crate::stream_index::multi_block;
use esvo::gpu::ash::vk;
use esvo::gpu::{ContextOptions, GpuContext, OptionalFeatures, Recorder};
use esvo::render::{render_to_rgba8, FrameRequest, FrameSettings, GpuScene, RenderTarget, Renderer};
use esvo::stream::gpu::{paged_settings, FrameStats, StreamSettings, Streamer};
use esvo::stream::{write_indexed, BlockFile};

#[test]
fn host_command_buffers_stream_to_the_resident_render() {
    let (w, h) = (64u32, 48u32);
    let tree = multi_block(8);
    let dir = tempfile::tempdir().expect("dir");
    let path = dir.path().join("multi.esvo");
    write_indexed(&tree, &path).expect("indexed file");
    let total = 4 * tree.words.len() as u64;
    let camera = esvo::scene::by_name("default", tree.depth).expect("scene").camera();
    let mut settings = FrameSettings::new(esvo::render::Camera { fov_deg: 15.0, ..camera });
    settings.lighting.ao_rays = 2;
    let settings = paged_settings(&settings);

    let host = HostVulkan::new(true, OptionalFeatures { buffer_device_address: true, ..Default::default() });
    let device = host.device.clone();
    let bytes = w as u64 * h as u64 * 4;
    let usage = vk::ImageUsageFlags::STORAGE | vk::ImageUsageFlags::TRANSFER_SRC;
    let (image, image_memory, view) =
        host.create_image(w, h, vk::Format::R8G8B8A8_UNORM, usage, vk::ImageAspectFlags::COLOR);
    let (readback, readback_memory) = host.create_readback(bytes);
    let pool_info = vk::CommandPoolCreateInfo::default()
        .queue_family_index(host.family)
        .flags(vk::CommandPoolCreateFlags::RESET_COMMAND_BUFFER);
    // SAFETY: valid create info.
    let cmd_pool = unsafe { device.create_command_pool(&pool_info, None) }.expect("command pool");
    let alloc = vk::CommandBufferAllocateInfo::default().command_pool(cmd_pool).command_buffer_count(1);
    // SAFETY: live pool.
    let cmd = unsafe { device.allocate_command_buffers(&alloc) }.expect("command buffer")[0];
    // SAFETY: a plain fence.
    let fence = unsafe { device.create_fence(&vk::FenceCreateInfo::default(), None) }.expect("fence");
    let range = vk::ImageSubresourceRange::default()
        .aspect_mask(vk::ImageAspectFlags::COLOR)
        .level_count(1)
        .layer_count(1);

    let mut stats: Vec<FrameStats> = Vec::new();
    let mut rgba = Vec::new();
    let esvo_messages;
    {
        let ctx = GpuContext::borrowed(host.lend(), &ContextOptions::default()).expect("borrow");
        // Room for the whole file (budget pressure is `stream_gpu`'s): the pool starts cold
        // and fills over several frames.
        let budget = StreamSettings { host_copy: false, ..StreamSettings::with_budget(2 * total) };
        let mut streamer =
            Streamer::new(&ctx, BlockFile::open(&path).expect("open"), budget).expect("stream");
        let mut renderer = Renderer::new(&ctx, streamer.scene(), w, h, 2).expect("renderer");
        for _ in 0..300 {
            streamer.begin_frame().expect("begin frame");
            // SAFETY: the command buffer's last submission finished (fence waited).
            unsafe {
                device.reset_command_buffer(cmd, vk::CommandBufferResetFlags::empty()).expect("reset");
                device.begin_command_buffer(cmd, &vk::CommandBufferBeginInfo::default()).expect("begin");
            }
            {
                // SAFETY: `cmd` is the host's, recording, on the lent device and family.
                let mut rec = unsafe { Recorder::from_raw(&ctx, cmd) };
                let to_general = vk::ImageMemoryBarrier::default()
                    .src_access_mask(vk::AccessFlags::TRANSFER_READ)
                    .dst_access_mask(vk::AccessFlags::SHADER_WRITE)
                    .old_layout(vk::ImageLayout::UNDEFINED)
                    .new_layout(vk::ImageLayout::GENERAL)
                    .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                    .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                    .image(image)
                    .subresource_range(range);
                // SAFETY: recording; the previous frame's copy of the image is in the first scope.
                unsafe {
                    device.cmd_pipeline_barrier(
                        cmd,
                        vk::PipelineStageFlags::TRANSFER,
                        vk::PipelineStageFlags::COMPUTE_SHADER,
                        vk::DependencyFlags::empty(),
                        &[],
                        &[],
                        &[to_general],
                    )
                };
                let request = FrameRequest::new(RenderTarget::HostView { view, width: w, height: h });
                streamer.record_frame(&mut rec, &mut renderer, &settings, &request).expect("record frame");
            }
            host.record_color_readback(cmd, image, readback, w, h);
            // SAFETY: recording; host objects live; the host owns the queue (esvo submits nothing).
            unsafe {
                device.end_command_buffer(cmd).expect("end");
                let list = [cmd];
                let submit = [vk::SubmitInfo::default().command_buffers(&list)];
                device.queue_submit(host.queue, &submit, fence).expect("submit");
                device.wait_for_fences(&[fence], true, 60_000_000_000).expect("wait");
                device.reset_fences(&[fence]).expect("reset fence");
            }
            let s = streamer.end_frame().expect("end frame");
            let done = s.converged;
            stats.push(s);
            if done {
                rgba = host.read_memory(readback_memory, bytes);
                break;
            }
            streamer.wait_for_loads(std::time::Duration::from_millis(200));
        }
        esvo_messages = ctx.take_validation_messages();
        drop(renderer);
        drop(streamer);
        drop(ctx);
    }
    assert!(esvo_messages.is_empty(), "esvo messenger: {esvo_messages:#?}");
    // SAFETY: every submission finished; each host object is destroyed once.
    unsafe {
        device.destroy_fence(fence, None);
        device.destroy_command_pool(cmd_pool, None);
        device.destroy_buffer(readback, None);
        device.free_memory(readback_memory, None);
        device.destroy_image_view(view, None);
        device.destroy_image(image, None);
        device.free_memory(image_memory, None);
    }
    let host_messages = host.destroy();
    assert!(host_messages.is_empty(), "host messenger: {host_messages:#?}");

    let last = stats.last().expect("frames");
    assert!(last.converged, "converged within 300 frames: {last:?}");
    assert!(stats.len() > 1 && stats[0].misses > 0, "the pool started cold: {stats:?}");
    assert!(stats.iter().map(|s| s.blocks_uploaded).sum::<u32>() > 1);
    assert!(stats.iter().all(|s| s.resident_bytes <= total && s.overflow == 0));
    // The converged frame equals esvo's own resident render of the whole file.
    let ctx = gpu_common::context();
    let scene = GpuScene::upload(&ctx, &tree).expect("upload");
    let want = render_to_rgba8(&ctx, &scene, &settings, w, h).expect("render");
    assert!(want.hits.iter().any(|h| h.hit()));
    assert!(rgba == want.rgba, "the converged streamed frame differs from the resident render");
    gpu_common::assert_clean(&ctx);
}
