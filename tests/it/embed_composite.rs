//! Compositing with a host's raster: the host draws two rectangles with its own graphics
//! pipeline into a colour and a `D32_SFLOAT` depth image, one in front of the octree (left
//! third of the image) and one behind it (right third); esvo then renders the octree,
//! placed by an instance transform, into the same two images with the host's camera
//! matrices. Known pixels must show the nearer surface, with its depth, for standard Z
//! into RGBA8 and reversed (infinite) Z into an HDR `R16G16B16A16_SFLOAT` target.

// GPU tests: the Vulkan renderer is behind the `vulkan` feature.
#![cfg(all(feature = "vulkan", feature = "runtime-shaders"))]
// Plays the host application: its own Vulkan objects, in raw `ash`.
#![allow(unsafe_code)]

use crate::common::embed::HostVulkan;
use crate::common::gpu as gpu_common;

use esvo::format::{build, BuildOptions};
use esvo::gpu::ash::vk;
use esvo::gpu::{ContextOptions, GpuContext, OptionalFeatures, Recorder};
use esvo::render::shade::output_encode;
use esvo::render::{
    render_to_rgba8, Camera, DepthConvention, FrameRequest, FrameSettings, GpuScene, HostDepth, MatrixCamera,
    RenderOutput, RenderTarget, Renderer, ShadingMode, TargetFormat,
};
use glam::{Mat4, Vec3, Vec4};

const VERTEX: &str = r"#version 450
layout(push_constant) uniform P { vec4 pos[6]; vec4 colour; } p;
void main() { gl_Position = p.pos[gl_VertexIndex]; }
";
const FRAGMENT: &str = r"#version 450
layout(push_constant) uniform P { vec4 pos[6]; vec4 colour; } p;
layout(location = 0) out vec4 o;
void main() { o = p.colour; }
";

fn spirv(source: &str, kind: shaderc::ShaderKind, name: &str) -> Vec<u32> {
    let compiler = shaderc::Compiler::new().expect("shaderc");
    let mut options = shaderc::CompileOptions::new().expect("options");
    options.set_target_env(shaderc::TargetEnv::Vulkan, shaderc::EnvVersion::Vulkan1_2 as u32);
    compiler
        .compile_into_spirv(source, kind, name, "main", Some(&options))
        .expect("compile")
        .as_binary()
        .to_vec()
}

fn f16_to_f32(h: u16) -> f32 {
    let sign = if h & 0x8000 != 0 { -1.0 } else { 1.0 };
    let exp = (h >> 10) & 0x1f;
    let frac = (h & 0x3ff) as f32;
    sign * match exp {
        0 => frac * 2f32.powi(-24),
        31 => f32::INFINITY,
        e => (1.0 + frac / 1024.0) * 2f32.powi(e as i32 - 15),
    }
}

/// What the host read back: colour as linear-or-encoded RGBA floats, and the depth.
struct Composite {
    colour: Vec<[f32; 4]>,
    depth: Vec<f32>,
}

/// The host's camera over `base` for an image of `w` x `h`, moved by `offset`.
fn host_camera(base: &Camera, offset: Vec3, depth: DepthConvention, w: u32, h: u32) -> MatrixCamera {
    let l = (base.eye - base.target).length();
    let aspect = w as f32 / h as f32;
    let fov = base.fov_deg.to_radians();
    let projection = match depth {
        DepthConvention::Standard => Mat4::perspective_rh(fov, aspect, 0.01 * l, 100.0 * l),
        DepthConvention::Reversed => Mat4::perspective_infinite_reverse_rh(fov, aspect, 0.01 * l),
    };
    // Vulkan's NDC has y down: flip the y-up projection, draw with a positive viewport.
    MatrixCamera {
        view: Mat4::look_at_rh(base.eye + offset, base.target + offset, base.up),
        projection: Mat4::from_scale(Vec3::new(1.0, -1.0, 1.0)) * projection,
        depth,
        ndc_y_up: false,
    }
}

/// Clip-space corners (two triangles) of the NDC rectangle `x0..x1` x `-1.5..1.5` at view
/// distance `d`.
fn rect(cam: &MatrixCamera, x0: f32, x1: f32, d: f32, base: &Camera, aspect: f32) -> [Vec4; 6] {
    let t = (base.fov_deg.to_radians() * 0.5).tan();
    let at = |x: f32, y: f32| cam.projection * Vec4::new(x * d * t * aspect, y * d * t, -d, 1.0);
    let (a, b, c, e) = (at(x0, -1.5), at(x1, -1.5), at(x1, 1.5), at(x0, 1.5));
    [a, b, c, a, c, e]
}

fn ndc_depth(cam: &MatrixCamera, view_point: Vec4) -> f32 {
    let c = cam.projection * view_point;
    c.z / c.w
}

#[allow(clippy::too_many_lines)]
fn run(format: TargetFormat, depth: DepthConvention, reference: &RenderOutput, base: &Camera) -> Composite {
    let (w, h) = (reference.width, reference.height);
    let host = HostVulkan::new(true, OptionalFeatures { buffer_device_address: true, ..Default::default() });
    let device = host.device.clone();
    let vk_format = match format {
        TargetFormat::Rgba8Unorm => vk::Format::R8G8B8A8_UNORM,
        TargetFormat::Rgba16Float => vk::Format::R16G16B16A16_SFLOAT,
    };
    let texel = if format == TargetFormat::Rgba8Unorm { 4u64 } else { 8 };
    let colour_usage = vk::ImageUsageFlags::COLOR_ATTACHMENT
        | vk::ImageUsageFlags::STORAGE
        | vk::ImageUsageFlags::TRANSFER_SRC;
    let depth_usage = vk::ImageUsageFlags::DEPTH_STENCIL_ATTACHMENT
        | vk::ImageUsageFlags::TRANSFER_SRC
        | vk::ImageUsageFlags::TRANSFER_DST;
    let (colour_image, colour_memory, colour_view) =
        host.create_image(w, h, vk_format, colour_usage, vk::ImageAspectFlags::COLOR);
    let (depth_image, depth_memory, depth_view) =
        host.create_image(w, h, vk::Format::D32_SFLOAT, depth_usage, vk::ImageAspectFlags::DEPTH);
    let colour_bytes = w as u64 * h as u64 * texel;
    let depth_bytes = w as u64 * h as u64 * 4;
    let (colour_rb, colour_rb_memory) = host.create_readback(colour_bytes);
    let (depth_rb, depth_rb_memory) = host.create_readback(depth_bytes);

    // ---- The host's raster pipeline: one subpass, colour + depth, left in GENERAL. ----
    let attachments = [
        vk::AttachmentDescription::default()
            .format(vk_format)
            .samples(vk::SampleCountFlags::TYPE_1)
            .load_op(vk::AttachmentLoadOp::CLEAR)
            .store_op(vk::AttachmentStoreOp::STORE)
            .initial_layout(vk::ImageLayout::UNDEFINED)
            .final_layout(vk::ImageLayout::GENERAL),
        vk::AttachmentDescription::default()
            .format(vk::Format::D32_SFLOAT)
            .samples(vk::SampleCountFlags::TYPE_1)
            .load_op(vk::AttachmentLoadOp::CLEAR)
            .store_op(vk::AttachmentStoreOp::STORE)
            .initial_layout(vk::ImageLayout::UNDEFINED)
            .final_layout(vk::ImageLayout::GENERAL),
    ];
    let colour_ref =
        [vk::AttachmentReference { attachment: 0, layout: vk::ImageLayout::COLOR_ATTACHMENT_OPTIMAL }];
    let depth_ref =
        vk::AttachmentReference { attachment: 1, layout: vk::ImageLayout::DEPTH_STENCIL_ATTACHMENT_OPTIMAL };
    let subpass = [vk::SubpassDescription::default()
        .pipeline_bind_point(vk::PipelineBindPoint::GRAPHICS)
        .color_attachments(&colour_ref)
        .depth_stencil_attachment(&depth_ref)];
    // The raster writes (and the final layout transitions) before esvo's compute and copies.
    let dependency = [vk::SubpassDependency::default()
        .src_subpass(0)
        .dst_subpass(vk::SUBPASS_EXTERNAL)
        .src_stage_mask(
            vk::PipelineStageFlags::COLOR_ATTACHMENT_OUTPUT
                | vk::PipelineStageFlags::EARLY_FRAGMENT_TESTS
                | vk::PipelineStageFlags::LATE_FRAGMENT_TESTS,
        )
        .src_access_mask(
            vk::AccessFlags::COLOR_ATTACHMENT_WRITE | vk::AccessFlags::DEPTH_STENCIL_ATTACHMENT_WRITE,
        )
        .dst_stage_mask(vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::TRANSFER)
        .dst_access_mask(
            vk::AccessFlags::SHADER_READ
                | vk::AccessFlags::SHADER_WRITE
                | vk::AccessFlags::TRANSFER_READ
                | vk::AccessFlags::TRANSFER_WRITE,
        )];
    let rp_info = vk::RenderPassCreateInfo::default()
        .attachments(&attachments)
        .subpasses(&subpass)
        .dependencies(&dependency);
    // SAFETY: valid create info on the host's device.
    let render_pass = unsafe { device.create_render_pass(&rp_info, None) }.expect("render pass");
    let views = [colour_view, depth_view];
    let fb_info = vk::FramebufferCreateInfo::default()
        .render_pass(render_pass)
        .attachments(&views)
        .width(w)
        .height(h)
        .layers(1);
    // SAFETY: the views match the render pass's formats and the size.
    let framebuffer = unsafe { device.create_framebuffer(&fb_info, None) }.expect("framebuffer");
    let push_range = [vk::PushConstantRange::default()
        .stage_flags(vk::ShaderStageFlags::VERTEX | vk::ShaderStageFlags::FRAGMENT)
        .size(112)];
    let layout_info = vk::PipelineLayoutCreateInfo::default().push_constant_ranges(&push_range);
    // SAFETY: valid create info.
    let layout = unsafe { device.create_pipeline_layout(&layout_info, None) }.expect("layout");
    let vs = spirv(VERTEX, shaderc::ShaderKind::Vertex, "host.vert");
    let fs = spirv(FRAGMENT, shaderc::ShaderKind::Fragment, "host.frag");
    // SAFETY: SPIR-V from shaderc.
    let (vs_module, fs_module) = unsafe {
        (
            device.create_shader_module(&vk::ShaderModuleCreateInfo::default().code(&vs), None).expect("vs"),
            device.create_shader_module(&vk::ShaderModuleCreateInfo::default().code(&fs), None).expect("fs"),
        )
    };
    let stages = [
        vk::PipelineShaderStageCreateInfo::default()
            .stage(vk::ShaderStageFlags::VERTEX)
            .module(vs_module)
            .name(c"main"),
        vk::PipelineShaderStageCreateInfo::default()
            .stage(vk::ShaderStageFlags::FRAGMENT)
            .module(fs_module)
            .name(c"main"),
    ];
    let vertex_input = vk::PipelineVertexInputStateCreateInfo::default();
    let assembly =
        vk::PipelineInputAssemblyStateCreateInfo::default().topology(vk::PrimitiveTopology::TRIANGLE_LIST);
    let viewport =
        [vk::Viewport { x: 0.0, y: 0.0, width: w as f32, height: h as f32, min_depth: 0.0, max_depth: 1.0 }];
    let scissor =
        [vk::Rect2D { offset: vk::Offset2D::default(), extent: vk::Extent2D { width: w, height: h } }];
    let viewport_state =
        vk::PipelineViewportStateCreateInfo::default().viewports(&viewport).scissors(&scissor);
    let raster = vk::PipelineRasterizationStateCreateInfo::default()
        .polygon_mode(vk::PolygonMode::FILL)
        .cull_mode(vk::CullModeFlags::NONE)
        .line_width(1.0);
    let multisample =
        vk::PipelineMultisampleStateCreateInfo::default().rasterization_samples(vk::SampleCountFlags::TYPE_1);
    let (compare, clear_depth) = match depth {
        DepthConvention::Standard => (vk::CompareOp::LESS, 1.0),
        DepthConvention::Reversed => (vk::CompareOp::GREATER, 0.0),
    };
    let depth_state = vk::PipelineDepthStencilStateCreateInfo::default()
        .depth_test_enable(true)
        .depth_write_enable(true)
        .depth_compare_op(compare);
    let blend_attachment =
        [vk::PipelineColorBlendAttachmentState::default().color_write_mask(vk::ColorComponentFlags::RGBA)];
    let blend = vk::PipelineColorBlendStateCreateInfo::default().attachments(&blend_attachment);
    let pipeline_info = [vk::GraphicsPipelineCreateInfo::default()
        .stages(&stages)
        .vertex_input_state(&vertex_input)
        .input_assembly_state(&assembly)
        .viewport_state(&viewport_state)
        .rasterization_state(&raster)
        .multisample_state(&multisample)
        .depth_stencil_state(&depth_state)
        .color_blend_state(&blend)
        .layout(layout)
        .render_pass(render_pass)
        .subpass(0)];
    // SAFETY: every state the pipeline needs is given; all objects are live.
    let pipeline =
        unsafe { device.create_graphics_pipelines(vk::PipelineCache::null(), &pipeline_info, None) }
            .map_err(|(_, r)| r)
            .expect("graphics pipeline")[0];

    // ---- Camera, instance, rectangles. ----
    let offset = Vec3::new(10.0, -3.0, 7.0);
    let camera = host_camera(base, offset, depth, w, h);
    let finite: Vec<f32> = reference.depth.iter().copied().filter(|d| d.is_finite()).collect();
    let near_d = 0.5 * finite.iter().copied().fold(f32::INFINITY, f32::min);
    let far_d = 2.0 * finite.iter().copied().fold(0.0, f32::max);
    let aspect = w as f32 / h as f32;
    let draws = [
        (rect(&camera, -1.5, -1.0 / 3.0, near_d, base, aspect), [1.0f32, 0.0, 1.0, 1.0]),
        (rect(&camera, 1.0 / 3.0, 1.5, far_d, base, aspect), [0.0, 1.0, 0.0, 1.0]),
    ];

    let pool_info = vk::CommandPoolCreateInfo::default().queue_family_index(host.family);
    // SAFETY: valid create info.
    let pool = unsafe { device.create_command_pool(&pool_info, None) }.expect("pool");
    let alloc = vk::CommandBufferAllocateInfo::default().command_pool(pool).command_buffer_count(1);
    // SAFETY: live pool.
    let cmd = unsafe { device.allocate_command_buffers(&alloc) }.expect("cmd")[0];
    // SAFETY: plain fence.
    let fence = unsafe { device.create_fence(&vk::FenceCreateInfo::default(), None) }.expect("fence");

    let source = esvo::scene::by_name("default", 6).expect("scene");
    let octree =
        build(source.as_ref(), &BuildOptions { cube: source.cube(), ..Default::default() }).expect("build");
    let esvo_messages;
    {
        let ctx = GpuContext::borrowed(host.lend(), &ContextOptions::default()).expect("borrow");
        let scene = GpuScene::upload(&ctx, &octree).expect("upload");
        let mut renderer = Renderer::new(&ctx, &scene, w, h, 4).expect("renderer");
        // SAFETY: fresh command buffer.
        unsafe { device.begin_command_buffer(cmd, &vk::CommandBufferBeginInfo::default()) }.expect("begin");
        let clears = [
            vk::ClearValue { color: vk::ClearColorValue { float32: [0.0, 0.0, 0.0, 1.0] } },
            vk::ClearValue { depth_stencil: vk::ClearDepthStencilValue { depth: clear_depth, stencil: 0 } },
        ];
        let begin = vk::RenderPassBeginInfo::default()
            .render_pass(render_pass)
            .framebuffer(framebuffer)
            .render_area(scissor[0])
            .clear_values(&clears);
        // SAFETY: recording; the pass, framebuffer and pipeline are live and compatible.
        unsafe {
            device.cmd_begin_render_pass(cmd, &begin, vk::SubpassContents::INLINE);
            device.cmd_bind_pipeline(cmd, vk::PipelineBindPoint::GRAPHICS, pipeline);
            for (corners, colour) in &draws {
                let mut push = [0.0f32; 28];
                for (k, c) in corners.iter().enumerate() {
                    push[k * 4..k * 4 + 4].copy_from_slice(&c.to_array());
                }
                push[24..28].copy_from_slice(colour);
                device.cmd_push_constants(
                    cmd,
                    layout,
                    vk::ShaderStageFlags::VERTEX | vk::ShaderStageFlags::FRAGMENT,
                    0,
                    bytemuck::cast_slice(&push),
                );
                device.cmd_draw(cmd, 6, 1, 0, 0);
            }
            device.cmd_end_render_pass(cmd);
        }
        {
            // SAFETY: `cmd` is the host's, recording, on the lent device and family.
            let mut rec = unsafe { Recorder::from_raw(&ctx, cmd) };
            let request = FrameRequest {
                camera: Some(camera),
                depth: Some(HostDepth {
                    image: depth_image,
                    width: w,
                    height: h,
                    layout: vk::ImageLayout::GENERAL,
                }),
                instance: Mat4::from_translation(offset),
                ..FrameRequest::new(RenderTarget::HostImage {
                    view: colour_view,
                    width: w,
                    height: h,
                    format,
                })
            };
            renderer.record_frame(&mut rec, &scene, &FrameSettings::new(*base), &request).expect("record");
        }
        let region = |aspect| {
            vk::BufferImageCopy::default()
                .image_subresource(vk::ImageSubresourceLayers::default().aspect_mask(aspect).layer_count(1))
                .image_extent(vk::Extent3D { width: w, height: h, depth: 1 })
        };
        let to_copy = |image, aspect, src_access| {
            vk::ImageMemoryBarrier::default()
                .src_access_mask(src_access)
                .dst_access_mask(vk::AccessFlags::TRANSFER_READ)
                .old_layout(vk::ImageLayout::GENERAL)
                .new_layout(vk::ImageLayout::TRANSFER_SRC_OPTIMAL)
                .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                .image(image)
                .subresource_range(
                    vk::ImageSubresourceRange::default().aspect_mask(aspect).level_count(1).layer_count(1),
                )
        };
        // esvo leaves the colour target written by compute and the depth image by a copy.
        let after = [
            to_copy(colour_image, vk::ImageAspectFlags::COLOR, vk::AccessFlags::SHADER_WRITE),
            to_copy(depth_image, vk::ImageAspectFlags::DEPTH, vk::AccessFlags::TRANSFER_WRITE),
        ];
        let to_host = vk::MemoryBarrier::default()
            .src_access_mask(vk::AccessFlags::TRANSFER_WRITE)
            .dst_access_mask(vk::AccessFlags::HOST_READ);
        // SAFETY: recording; both images are in GENERAL after esvo's frame.
        unsafe {
            device.cmd_pipeline_barrier(
                cmd,
                vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::TRANSFER,
                vk::PipelineStageFlags::TRANSFER,
                vk::DependencyFlags::empty(),
                &[],
                &[],
                &after,
            );
            device.cmd_copy_image_to_buffer(
                cmd,
                colour_image,
                vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
                colour_rb,
                &[region(vk::ImageAspectFlags::COLOR)],
            );
            device.cmd_copy_image_to_buffer(
                cmd,
                depth_image,
                vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
                depth_rb,
                &[region(vk::ImageAspectFlags::DEPTH)],
            );
            device.cmd_pipeline_barrier(
                cmd,
                vk::PipelineStageFlags::TRANSFER,
                vk::PipelineStageFlags::HOST,
                vk::DependencyFlags::empty(),
                &[to_host],
                &[],
                &[],
            );
            device.end_command_buffer(cmd).expect("end");
            let list = [cmd];
            let submit = [vk::SubmitInfo::default().command_buffers(&list)];
            device.queue_submit(host.queue, &submit, fence).expect("submit");
            device.wait_for_fences(&[fence], true, 60_000_000_000).expect("wait");
        }
        esvo_messages = ctx.take_validation_messages();
        drop(renderer);
        drop(scene);
        drop(ctx);
    }
    let colour_raw = host.read_memory(colour_rb_memory, colour_bytes);
    let depth_raw = host.read_memory(depth_rb_memory, depth_bytes);
    // SAFETY: the work finished; each host object is destroyed once, children first.
    unsafe {
        device.destroy_fence(fence, None);
        device.destroy_command_pool(pool, None);
        device.destroy_pipeline(pipeline, None);
        device.destroy_shader_module(vs_module, None);
        device.destroy_shader_module(fs_module, None);
        device.destroy_pipeline_layout(layout, None);
        device.destroy_framebuffer(framebuffer, None);
        device.destroy_render_pass(render_pass, None);
        for (b, m) in [(colour_rb, colour_rb_memory), (depth_rb, depth_rb_memory)] {
            device.destroy_buffer(b, None);
            device.free_memory(m, None);
        }
        for (i, m, v) in [(colour_image, colour_memory, colour_view), (depth_image, depth_memory, depth_view)]
        {
            device.destroy_image_view(v, None);
            device.destroy_image(i, None);
            device.free_memory(m, None);
        }
    }
    let host_messages = host.destroy();
    assert!(esvo_messages.is_empty(), "esvo messenger: {esvo_messages:#?}");
    assert!(host_messages.is_empty(), "host messenger: {host_messages:#?}");
    let colour = match format {
        TargetFormat::Rgba8Unorm => {
            colour_raw.chunks_exact(4).map(|p| std::array::from_fn(|c| p[c] as f32 / 255.0)).collect()
        }
        TargetFormat::Rgba16Float => colour_raw
            .chunks_exact(8)
            .map(|p| std::array::from_fn(|c| f16_to_f32(u16::from_le_bytes([p[2 * c], p[2 * c + 1]]))))
            .collect(),
    };
    let depth = depth_raw.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
    Composite { colour, depth }
}

fn check(format: TargetFormat, depth_convention: DepthConvention) {
    let (w, h) = (72u32, 48u32);
    let source = esvo::scene::by_name("default", 6).expect("scene");
    let octree =
        build(source.as_ref(), &BuildOptions { cube: source.cube(), ..Default::default() }).expect("build");
    let base = source.camera();
    // The reference: esvo's standalone render of the same camera, octree where it was built.
    let ctx = gpu_common::context();
    let scene = GpuScene::upload(&ctx, &octree).expect("upload");
    let reference = render_to_rgba8(&ctx, &scene, &FrameSettings::new(base), w, h).expect("render");
    gpu_common::assert_clean(&ctx);
    let got = run(format, depth_convention, &reference, &base);

    let cam = host_camera(&base, Vec3::ZERO, depth_convention, w, h);
    let finite: Vec<f32> = reference.depth.iter().copied().filter(|d| d.is_finite()).collect();
    let near_d = 0.5 * finite.iter().copied().fold(f32::INFINITY, f32::min);
    let far_d = 2.0 * finite.iter().copied().fold(0.0, f32::max);
    let near_z = ndc_depth(&cam, Vec4::new(0.0, 0.0, -near_d, 1.0));
    let far_z = ndc_depth(&cam, Vec4::new(0.0, 0.0, -far_d, 1.0));
    let clear_z = if depth_convention == DepthConvention::Standard { 1.0 } else { 0.0 };
    let hit = |x: u32, y: u32| reference.depth[(y * w + x) as usize].is_finite();
    // Pixels whose neighbours agree on hit or miss (float rounding moves silhouettes).
    let interior = |x: u32, y: u32| {
        x > 0
            && y > 0
            && x + 1 < w
            && y + 1 < h
            && [(x - 1, y), (x + 1, y), (x, y - 1), (x, y + 1)].iter().all(|&(a, b)| hit(a, b) == hit(x, y))
    };
    let encode = |c: [f32; 4]| -> [f32; 3] {
        match format {
            TargetFormat::Rgba8Unorm => [c[0], c[1], c[2]],
            TargetFormat::Rgba16Float => {
                output_encode(Vec3::new(c[0], c[1], c[2]), ShadingMode::Full).to_array()
            }
        }
    };
    let (mut voxel_pixels, mut close_pixels, mut host_pixels, mut depth_close) = (0, 0, 0, 0);
    for y in 0..h {
        for x in 0..w {
            let i = (y * w + x) as usize;
            let (c, z) = (got.colour[i], got.depth[i]);
            let column = if x + 1 < w / 3 {
                0
            } else if x > 2 * w / 3 + 1 {
                2
            } else if x > w / 3 + 1 && x + 1 < 2 * w / 3 {
                1
            } else {
                continue; // the rectangles' edges
            };
            if column == 0 {
                assert_eq!(c, [1.0, 0.0, 1.0, 1.0], "({x},{y}): the near rectangle hides everything");
                assert!((z - near_z).abs() < 1e-6, "({x},{y}): depth {z} vs the near rectangle's {near_z}");
                host_pixels += 1;
                continue;
            }
            if !interior(x, y) {
                continue;
            }
            if !hit(x, y) {
                let (want_c, want_z) =
                    if column == 2 { ([0.0, 1.0, 0.0, 1.0], far_z) } else { ([0.0, 0.0, 0.0, 1.0], clear_z) };
                assert_eq!(c, want_c, "({x},{y}): no voxel, the host's pixel stays");
                assert!(
                    (z - want_z).abs() < 1e-6,
                    "({x},{y}): no voxel, the host's depth {want_z} stays: {z}"
                );
                host_pixels += 1;
                continue;
            }
            // A voxel, nearer than the far rectangle: esvo's colour and depth.
            voxel_pixels += 1;
            let ndc = Vec4::new(
                (x as f32 + 0.5) / w as f32 * 2.0 - 1.0,
                (y as f32 + 0.5) / h as f32 * 2.0 - 1.0,
                0.5,
                1.0,
            );
            let p = (cam.projection * cam.view).inverse() * ndc;
            let dir = (p.truncate() / p.w - base.eye).normalize();
            let world = base.eye + dir * reference.depth[i];
            let want_z = ndc_depth(&cam, cam.view * world.extend(1.0));
            let nearer = match depth_convention {
                DepthConvention::Standard => z < far_z,
                DepthConvention::Reversed => z > far_z,
            };
            assert!(nearer, "({x},{y}): voxel depth {z} is not nearer than the far rectangle's {far_z}");
            if (z - want_z).abs() < 1e-5 {
                depth_close += 1;
            }
            let want = &reference.rgba[i * 4..i * 4 + 3];
            let mine = encode(c);
            let diff = (0..3).map(|k| (mine[k] * 255.0 - want[k] as f32).abs()).fold(0.0, f32::max);
            if diff <= 3.0 {
                close_pixels += 1;
            }
        }
    }
    assert!(voxel_pixels > 100 && host_pixels > 100, "{voxel_pixels} voxel and {host_pixels} host pixels");
    assert!(depth_close * 100 >= voxel_pixels * 97, "{depth_close} of {voxel_pixels} voxel depths match");
    assert!(
        close_pixels * 100 >= voxel_pixels * 97,
        "{close_pixels} of {voxel_pixels} voxel pixels match the standalone render"
    );
}

#[test]
fn raster_and_voxels_occlude_each_other_standard_z_rgba8() {
    check(TargetFormat::Rgba8Unorm, DepthConvention::Standard);
}

#[test]
fn raster_and_voxels_occlude_each_other_reversed_z_hdr() {
    check(TargetFormat::Rgba16Float, DepthConvention::Reversed);
}
