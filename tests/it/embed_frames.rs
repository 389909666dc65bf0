//! A host engine's resources and frames in flight: the host lends its allocator, pipeline
//! cache and descriptor pool; the scene is streamed through a staging ring in the host's
//! command buffers (no submission of esvo's own); one renderer serves three frames in
//! flight for 30 frames of a moving camera, validation and synchronization validation on.
//! The frames must equal esvo's standalone renders of the same cameras.

// GPU tests: the Vulkan renderer is behind the `vulkan` feature.
#![cfg(feature = "vulkan")]
// Plays the host application: its own Vulkan objects, in raw `ash`.
#![allow(unsafe_code)]

use crate::common::embed::HostVulkan;
use crate::common::gpu as gpu_common;

use esvo::format::{build, BuildOptions};
use esvo::gpu::ash::vk;
use esvo::gpu::{
    requirements, ContextOptions, DescriptorPoolPolicy, GpuContext, HostResources, OptionalFeatures,
    PipelineCacheSource, Recorder, StagingRing,
};
use esvo::render::{
    render_to_rgba8, Camera, FrameRequest, FrameSettings, GpuScene, RenderTarget, Renderer, RendererOptions,
};
use gpu_allocator::vulkan::{Allocator, AllocatorCreateDesc};
use std::sync::{Arc, Mutex};

const FRAMES_IN_FLIGHT: usize = 3;
const FRAMES: usize = 30;

fn host_allocator(host: &HostVulkan) -> Arc<Mutex<Allocator>> {
    let allocator = Allocator::new(&AllocatorCreateDesc {
        instance: host.instance.clone(),
        device: host.device.clone(),
        physical_device: host.physical,
        debug_settings: Default::default(),
        buffer_device_address: true,
        allocation_sizes: Default::default(),
    })
    .expect("host allocator");
    Arc::new(Mutex::new(allocator))
}

/// The camera of frame `k`: circling the scene's own camera target.
fn camera_of(base: &Camera, k: usize) -> Camera {
    let a = k as f32 * 0.04;
    let off = base.eye - base.target;
    let rotated =
        glam::Vec3::new(off.x * a.cos() - off.z * a.sin(), off.y, off.x * a.sin() + off.z * a.cos());
    Camera { eye: base.target + rotated, ..*base }
}

#[test]
fn requirements_are_known_before_any_device_and_lavapipe_meets_them() {
    let r = requirements(); // no Vulkan object exists yet
    assert!(r.required().any(|i| i.name == "bufferDeviceAddress"));
    assert!(r.target_formats.contains(&vk::Format::R16G16B16A16_SFLOAT));
    let host = HostVulkan::new(true, OptionalFeatures { buffer_device_address: true, ..Default::default() });
    let missing = r.missing(&host.instance, host.physical);
    assert!(missing.is_empty(), "{missing:?}");
    let messages = host.destroy();
    assert!(messages.is_empty(), "{messages:#?}");
}

#[test]
fn host_allocator_and_three_frames_in_flight() {
    let (w, h) = (64u32, 48u32);
    let host = HostVulkan::new(true, OptionalFeatures { buffer_device_address: true, ..Default::default() });
    let device = host.device.clone();
    let allocator = host_allocator(&host);

    // The host's pipeline cache and descriptor pool.
    // SAFETY: valid create infos on the host's device.
    let cache = unsafe { device.create_pipeline_cache(&vk::PipelineCacheCreateInfo::default(), None) }
        .expect("cache");
    let sizes = [
        vk::DescriptorPoolSize { ty: vk::DescriptorType::STORAGE_BUFFER, descriptor_count: 512 },
        vk::DescriptorPoolSize { ty: vk::DescriptorType::UNIFORM_BUFFER, descriptor_count: 64 },
        vk::DescriptorPoolSize { ty: vk::DescriptorType::STORAGE_IMAGE, descriptor_count: 64 },
    ];
    let pool_info = vk::DescriptorPoolCreateInfo::default().max_sets(64).pool_sizes(&sizes);
    // SAFETY: as above.
    let descriptor_pool = unsafe { device.create_descriptor_pool(&pool_info, None) }.expect("pool");

    // Per slot: colour image, readback buffer, command pool + buffer, fence.
    let bytes = w as u64 * h as u64 * 4;
    let usage = vk::ImageUsageFlags::STORAGE | vk::ImageUsageFlags::TRANSFER_SRC;
    let images: Vec<_> = (0..FRAMES_IN_FLIGHT)
        .map(|_| host.create_image(w, h, vk::Format::R8G8B8A8_UNORM, usage, vk::ImageAspectFlags::COLOR))
        .collect();
    let readbacks: Vec<_> = (0..FRAMES_IN_FLIGHT).map(|_| host.create_readback(bytes)).collect();
    let cmd_pool_info = vk::CommandPoolCreateInfo::default()
        .queue_family_index(host.family)
        .flags(vk::CommandPoolCreateFlags::RESET_COMMAND_BUFFER);
    // SAFETY: valid create info.
    let cmd_pool = unsafe { device.create_command_pool(&cmd_pool_info, None) }.expect("command pool");
    let alloc_info = vk::CommandBufferAllocateInfo::default()
        .command_pool(cmd_pool)
        .command_buffer_count(FRAMES_IN_FLIGHT as u32);
    // SAFETY: live pool.
    let cmds = unsafe { device.allocate_command_buffers(&alloc_info) }.expect("command buffers");
    let fences: Vec<vk::Fence> = (0..FRAMES_IN_FLIGHT)
        // SAFETY: plain fences.
        .map(|_| unsafe { device.create_fence(&vk::FenceCreateInfo::default(), None) }.expect("fence"))
        .collect();

    let source = esvo::scene::by_name("default", 6).expect("scene");
    let octree =
        build(source.as_ref(), &BuildOptions { cube: source.cube(), ..Default::default() }).expect("build");
    let base = source.camera();
    let range = vk::ImageSubresourceRange::default()
        .aspect_mask(vk::ImageAspectFlags::COLOR)
        .level_count(1)
        .layer_count(1);

    let mut frames: Vec<(usize, Vec<u8>)> = Vec::new();
    let esvo_messages;
    {
        let resources = HostResources {
            allocator: Some(allocator.clone()),
            pipeline_cache: PipelineCacheSource::Host(cache),
            descriptor_pool: DescriptorPoolPolicy::Host(descriptor_pool),
        };
        let ctx =
            GpuContext::borrowed_with(host.lend(), &ContextOptions::default(), resources).expect("borrow");
        assert!(ctx.uses_host_allocator());
        assert_eq!(ctx.pipeline_cache(), cache);
        assert_eq!(ctx.descriptor_pool_policy(), DescriptorPoolPolicy::Host(descriptor_pool));

        // A ring smaller than the scene: the upload streams over several frames.
        let scene_bytes = octree.words.len() as u64 * 4;
        let mut ring = StagingRing::new(&ctx, "host staging ring", scene_bytes / 3 + 4096, FRAMES_IN_FLIGHT)
            .expect("ring");
        let mut upload = Some(GpuScene::begin_upload(&ctx, &octree).expect("begin upload"));
        let mut scene: Option<GpuScene> = None;
        let mut renderer: Option<Renderer> = None;
        let mut in_flight = [None::<usize>; FRAMES_IN_FLIGHT];
        let mut upload_frames = 0;
        let mut rendered = 0;
        let mut frame = 0usize;
        while rendered < FRAMES {
            let slot = frame % FRAMES_IN_FLIGHT;
            let cmd = cmds[slot];
            if let Some(k) = in_flight[slot].take() {
                // SAFETY: live fence of a submitted frame.
                unsafe { device.wait_for_fences(&[fences[slot]], true, 60_000_000_000) }.expect("wait");
                // SAFETY: as above; the frame finished.
                unsafe { device.reset_fences(&[fences[slot]]) }.expect("reset");
                frames.push((k, host.read_memory(readbacks[slot].1, bytes)));
            }
            ring.begin_frame(slot).expect("slot");
            // SAFETY: the command buffer's last submission finished (fence waited).
            unsafe {
                device.reset_command_buffer(cmd, vk::CommandBufferResetFlags::empty()).expect("reset");
                device.begin_command_buffer(cmd, &vk::CommandBufferBeginInfo::default()).expect("begin");
            }
            let mut rendered_here = None;
            {
                // SAFETY: `cmd` comes from the host's pool on the lent device and family, is
                // recording, and nothing else records into it while `rec` lives.
                let mut rec = unsafe { Recorder::from_raw(&ctx, cmd) };
                if let Some(up) = upload.as_mut() {
                    upload_frames += 1;
                    if up.record(&mut rec, &mut ring).expect("record upload") {
                        let s = upload.take().expect("upload").finish().expect("finish");
                        let options =
                            RendererOptions { ao_capacity: 4, frames_in_flight: FRAMES_IN_FLIGHT as u32 };
                        renderer = Some(Renderer::with_options(&ctx, &s, w, h, &options).expect("renderer"));
                        scene = Some(s);
                    }
                }
                if let (Some(r), Some(s)) = (renderer.as_mut(), scene.as_ref()) {
                    let (image, _, view) = images[slot];
                    let to_general = vk::ImageMemoryBarrier::default()
                        .src_access_mask(vk::AccessFlags::TRANSFER_READ)
                        .dst_access_mask(vk::AccessFlags::SHADER_WRITE)
                        .old_layout(vk::ImageLayout::UNDEFINED)
                        .new_layout(vk::ImageLayout::GENERAL)
                        .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                        .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                        .image(image)
                        .subresource_range(range);
                    // SAFETY: recording; the image's previous use (the copy of an earlier
                    // frame in this slot) is in the first scope.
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
                    let settings = FrameSettings::new(camera_of(&base, rendered));
                    let request = FrameRequest {
                        slot: slot as u32,
                        ..FrameRequest::new(RenderTarget::HostView { view, width: w, height: h })
                    };
                    r.record_frame(&mut rec, s, &settings, &request).expect("record frame");
                    rendered_here = Some(rendered);
                    rendered += 1;
                }
            }
            if rendered_here.is_some() {
                let (image, _, _) = images[slot];
                host.record_color_readback(cmd, image, readbacks[slot].0, w, h);
            }
            // SAFETY: recording command buffer; the host owns the queue (esvo submits nothing).
            unsafe {
                device.end_command_buffer(cmd).expect("end");
                let list = [cmd];
                let submit = [vk::SubmitInfo::default().command_buffers(&list)];
                device.queue_submit(host.queue, &submit, fences[slot]).expect("submit");
            }
            in_flight[slot] = Some(rendered_here.unwrap_or(usize::MAX));
            frame += 1;

            if frame == FRAMES_IN_FLIGHT + upload_frames {
                // Mid-run, esvo's memory is in the host allocator's report.
                let report = allocator.lock().expect("allocator").generate_report();
                let names: Vec<&str> = report.allocations.iter().map(|a| a.name.as_str()).collect();
                for want in ["esvo nodes", "esvo primary rays", "esvo frame params 2", "host staging ring"] {
                    assert!(names.contains(&want), "{want} not in the host allocator's report: {names:?}");
                }
            }
        }
        for slot in 0..FRAMES_IN_FLIGHT {
            if let Some(k) = in_flight[slot].take() {
                // SAFETY: live fence of a submitted frame.
                unsafe { device.wait_for_fences(&[fences[slot]], true, 60_000_000_000) }.expect("wait");
                frames.push((k, host.read_memory(readbacks[slot].1, bytes)));
            }
        }
        assert!(upload_frames > 1, "the upload should have needed several frames ({upload_frames})");

        esvo_messages = ctx.take_validation_messages();
        drop(renderer);
        drop(scene);
        drop(ring);
        drop(ctx);
    }
    assert!(esvo_messages.is_empty(), "esvo messenger: {esvo_messages:#?}");
    // Everything esvo allocated went back to the host allocator.
    let left = allocator.lock().expect("allocator").generate_report();
    assert!(left.allocations.is_empty(), "esvo left allocations: {:?}", left.allocations);
    drop(allocator);
    // SAFETY: every submission finished; each host object is destroyed once, children first.
    unsafe {
        for f in &fences {
            device.destroy_fence(*f, None);
        }
        device.destroy_command_pool(cmd_pool, None);
        device.destroy_descriptor_pool(descriptor_pool, None);
        device.destroy_pipeline_cache(cache, None);
        for (b, m) in &readbacks {
            device.destroy_buffer(*b, None);
            device.free_memory(*m, None);
        }
        for (i, m, v) in &images {
            device.destroy_image_view(*v, None);
            device.destroy_image(*i, None);
            device.free_memory(*m, None);
        }
    }
    let host_messages = host.destroy();
    assert!(host_messages.is_empty(), "host messenger (incl. vkDestroyDevice): {host_messages:#?}");

    // Every frame equals esvo's standalone render of its camera, and the camera moved.
    frames.retain(|(k, _)| *k != usize::MAX);
    frames.sort_by_key(|(k, _)| *k);
    assert_eq!(frames.len(), FRAMES);
    let ctx = gpu_common::context();
    let scene = GpuScene::upload(&ctx, &octree).expect("upload");
    for k in [0, 1, FRAMES / 2, FRAMES - 1] {
        let own =
            render_to_rgba8(&ctx, &scene, &FrameSettings::new(camera_of(&base, k)), w, h).expect("render");
        assert!(own.rgba == frames[k].1, "frame {k} differs from the standalone render");
    }
    assert_ne!(frames[0].1, frames[FRAMES - 1].1, "the camera moved");
    gpu_common::assert_clean(&ctx);
}

#[test]
fn pipeline_cache_file_is_saved_and_hostile_files_are_ignored() {
    let dir = std::env::temp_dir().join(format!("esvo-embed-cache-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let path = dir.join("esvo.pipelines");
    let host = HostVulkan::new(true, OptionalFeatures { buffer_device_address: true, ..Default::default() });
    let with_file =
        || HostResources { pipeline_cache: PipelineCacheSource::File(path.clone()), ..Default::default() };
    for hostile in [&b""[..], b"ESVOPCC1 but then nothing sensible", &[0xFFu8; 4096][..]] {
        std::fs::write(&path, hostile).expect("write");
        let ctx =
            GpuContext::borrowed_with(host.lend(), &ContextOptions::default(), with_file()).expect("borrow");
        ctx.kernel(esvo::abi::Kernel::Raygen).expect("a pipeline through the cache");
        assert_eq!(ctx.save_pipeline_cache().expect("save"), Some(path.clone()));
        let saved = std::fs::read(&path).expect("read");
        assert_eq!(&saved[..8], b"ESVOPCC1", "the hostile file was replaced by a valid one");
        drop(ctx);
    }
    // The saved cache is loaded again, and a truncated copy is ignored.
    let saved = std::fs::read(&path).expect("read");
    let ctx =
        GpuContext::borrowed_with(host.lend(), &ContextOptions::default(), with_file()).expect("borrow");
    ctx.kernel(esvo::abi::Kernel::Shade).expect("pipeline");
    drop(ctx);
    std::fs::write(&path, &saved[..saved.len() / 2]).expect("truncate");
    let ctx =
        GpuContext::borrowed_with(host.lend(), &ContextOptions::default(), with_file()).expect("borrow");
    ctx.kernel(esvo::abi::Kernel::Shade).expect("pipeline");
    let messages = ctx.take_validation_messages();
    assert!(messages.is_empty(), "{messages:#?}");
    drop(ctx); // saves on drop
    assert_eq!(&std::fs::read(&path).expect("read")[..8], b"ESVOPCC1");
    let messages = host.destroy();
    assert!(messages.is_empty(), "{messages:#?}");
    std::fs::remove_dir_all(&dir).expect("clean up");
}
