//! Rendering while editing (docs/EDITING.md):
//!
//! - **trace time with an overlay**: the primary rays of a 256×256 view of the `sphere`
//!   scene (depth 9) through the plain trace kernel (`trace.comp`), through the overlay
//!   trace (`overlay_trace.comp`) with an empty overlay, and with an overlay of about 1000
//!   bricks (carved, filled and painted spheres on the visible surface). Repetitions are
//!   interleaved in alternating order (plain, empty, edited without and with brick
//!   skipping; then backwards) so that load on the machine hits all alike; printed: the
//!   median, the spread (min and max) and the ratios of the medians. "Without skipping" is
//!   the trace before the occupancy grid (`GpuOverlay::set_skipping(false)`: every brick of
//!   the bricks' box probed), so before and after come from one run of one binary.
//! - **frame time with an overlay**: whole 256×256 frames of the same view (raygen,
//!   primary trace, secondary rays, shadow and 4 AO rays a pixel, shade: the default
//!   `FrameSettings` without the beam pre-pass, which an overlay frame refuses) through the
//!   plain `Renderer` frame and through `OverlayFrame` with an empty overlay and with the
//!   ~1000-brick overlay; interleaved as above. An empty overlay is timed twice: through
//!   `OverlayFrame`'s plain path (the default) and through the overlay kernels.
//! - **bytes uploaded per edit**: what `GpuOverlay::sync` copies after a 1-voxel edit and
//!   after an r = 8 sphere, into an overlay that already holds bricks.
//!
//! Usage: `cargo bench --bench edit_render` (`ESVO_EDIT_RENDER_REPS`, default 15;
//! `ESVO_EDIT_RENDER_ONLY=trace` or `=frame` runs one of the two timings;
//! `ESVO_SHADER_DIR` traces with the kernels of a GLSL folder, for kernel variants).

use esvo::edit::{Edit, EditedOctree, Shape};
use esvo::format::{build, Attributes, BuildOptions};
use esvo::gpu::{ash::vk, ContextOptions, GpuContext, MemoryKind};
use esvo::render::overlay::{GpuOverlay, OverlayFrame, OverlayTracer, ResumeList};
use esvo::render::{Camera, FrameRequest, FrameSettings, GpuRay, GpuScene, RenderTarget, Renderer, Tracer};
use rand::{Rng, SeedableRng};
use std::time::Instant;

const DEPTH: u32 = 9;
const SIZE: u32 = 256;

/// Pinhole rays (octree space) from `eye` towards the cube's centre, 4 cube sizes long.
fn camera_rays(eye: [f32; 3]) -> Vec<GpuRay> {
    let f = {
        let d = [1.5 - eye[0], 1.5 - eye[1], 1.5 - eye[2]];
        let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        d.map(|c| c / l)
    };
    let r = {
        let c = [f[2], 0.0, -f[0]];
        let l = (c[0] * c[0] + c[2] * c[2]).sqrt();
        c.map(|v| v / l)
    };
    let u = [r[1] * f[2] - r[2] * f[1], r[2] * f[0] - r[0] * f[2], r[0] * f[1] - r[1] * f[0]];
    let half = (25.0f32).to_radians().tan();
    let mut rays = Vec::with_capacity((SIZE * SIZE) as usize);
    for y in 0..SIZE {
        for x in 0..SIZE {
            let sx = ((x as f32 + 0.5) / SIZE as f32 * 2.0 - 1.0) * half;
            let sy = (1.0 - (y as f32 + 0.5) / SIZE as f32 * 2.0) * half;
            let d: [f32; 3] = std::array::from_fn(|a| f[a] + sx * r[a] + sy * u[a]);
            let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            let d = d.map(|c| c / l * 4.0);
            rays.push(GpuRay { origin_sz: [eye[0], eye[1], eye[2], 0.0], dir_sz: [d[0], d[1], d[2], 0.0] });
        }
    }
    rays
}

fn stats(mut v: Vec<f64>) -> (f64, f64, f64) {
    v.sort_by(f64::total_cmp);
    (v[v.len() / 2], v[0], v[v.len() - 1])
}

fn main() {
    let reps: usize = std::env::var("ESVO_EDIT_RENDER_REPS").ok().and_then(|v| v.parse().ok()).unwrap_or(15);
    let ctx = GpuContext::new(&ContextOptions::from_env().expect("ESVO_SHADER_DIR")).expect("GPU context");
    let s = esvo::scene::by_name("sphere", DEPTH).expect("scene");
    let options = BuildOptions { cube: s.cube(), source_name: "sphere".into(), ..BuildOptions::default() };
    let tree = build(s.as_ref(), &options).expect("build").into_valid().expect("valid");
    let cube = tree.cube;
    let scene = GpuScene::upload(&ctx, &tree).expect("upload");
    let mut ed = EditedOctree::new(tree).expect("editor");
    let vs = cube.size / (1u32 << DEPTH) as f32;
    let eye = [1.5f32, 1.9, -0.9];

    // Bytes per edit into an overlay that already holds bricks (buffers grown).
    let mut gpu = GpuOverlay::new(&ctx, DEPTH).expect("overlay");
    let world =
        |p: [f32; 3]| -> [f32; 3] { std::array::from_fn(|a| cube.origin[a] + (p[a] - 1.0) * cube.size) };
    let mut rng = rand_pcg::Pcg64::seed_from_u64(16);
    // Points on the scene's surface seen from the eye: the first hits of random camera rays.
    let rays = camera_rays(eye);
    let plain = Tracer::new(&ctx, &scene).expect("trace kernel");
    let first = plain.trace(&ctx, &scene, &rays).expect("trace");
    let surface: Vec<[f32; 3]> = first
        .iter()
        .zip(&rays)
        .filter(|(h, _)| f32::from_bits(h[0]) <= 1.0)
        .map(|(h, r)| {
            let t = f32::from_bits(h[0]);
            std::array::from_fn(|a| r.origin_sz[a] + t * r.dir_sz[a])
        })
        .collect();
    let mut edits = 0usize;
    while ed.overlay().len() < 1000 {
        let p = world(surface[rng.gen_range(0..surface.len())]);
        let radius = rng.gen_range(4.0..12.0) * vs;
        let shape = Shape::Sphere { center: p, radius };
        let e = match edits % 3 {
            0 => Edit::carve(shape),
            1 => Edit::fill(shape, Attributes { rgba: [200, 40, 40, 255], ..Attributes::default() }),
            _ => Edit::paint(shape, [40, 200, 40, 255]),
        };
        ed.apply(&[e]).expect("edit");
        edits += 1;
    }
    let mut ed_b = ed.clone();
    let t = Instant::now();
    let ch = gpu.sync(ed.overlay_mut()).expect("sync");
    println!(
        "overlay: {} bricks from {edits} spheres; first sync {} bytes in {:.1} ms (resized {})",
        ed.overlay().len(),
        gpu.last_upload_bytes(),
        t.elapsed().as_secs_f64() * 1e3,
        ch.resized
    );
    // Bytes per edit on a copy, so that the timed overlay keeps its ~1000 bricks.
    let mut gpu_b = GpuOverlay::new(&ctx, DEPTH).expect("overlay");
    gpu_b.sync(ed_b.overlay_mut()).expect("sync");
    for (name, edit) in [
        ("1-voxel", Edit::fill(Shape::Voxel(world(surface[7])), Attributes::default())),
        (
            "sphere r=8",
            Edit::fill(
                Shape::Sphere { center: world(surface[surface.len() / 2]), radius: 8.0 * vs },
                Attributes::default(),
            ),
        ),
    ] {
        // Different places on the surface each time; a sync that grows the buffers
        // (uploads them whole) is counted apart.
        let (mut bytes, mut bricks, mut resized) = (Vec::new(), 0usize, 0usize);
        let n = 20;
        for k in 0..n {
            let mut e = edit.clone();
            let q = world(surface[(k * 7919 + 13) % surface.len()]);
            if let Shape::Voxel(p) | Shape::Sphere { center: p, .. } = &mut e.shape {
                *p = q;
            }
            ed_b.apply(&[e]).expect("edit");
            let ch = gpu_b.sync(ed_b.overlay_mut()).expect("sync");
            if ch.resized {
                resized += 1;
                continue;
            }
            bytes.push(gpu_b.last_upload_bytes() as f64);
            bricks += ch.bricks.len();
        }
        let (med, lo, hi) = stats(bytes.clone());
        println!(
            "upload per edit, {name}: median {med:.0} bytes [{lo:.0}, {hi:.0}] over {} edits \
             ({:.1} bricks of {} bytes each on average, plus 16 bytes a new table slot); \
             {resized} syncs grew the buffers",
            bytes.len(),
            bricks as f64 / bytes.len().max(1) as f64,
            esvo::constants::OVERLAY_BRICK_WORDS * 4
        );
    }

    let only = std::env::var("ESVO_EDIT_RENDER_ONLY").unwrap_or_default();
    if only != "trace" {
        let camera = Camera::new(world(eye).into(), world([1.5; 3]).into());
        frames(&ctx, &scene, &gpu, ed.overlay().len(), camera, reps);
    }
    if only == "frame" {
        return;
    }
    // Trace time: plain, overlay (empty), overlay (edited).
    let count = rays.len() as u32;
    let ray_buf = ctx.upload_buffer("bench rays", &rays, vk::BufferUsageFlags::STORAGE_BUFFER).expect("rays");
    let out = |name: &str| {
        ctx.create_buffer(
            name,
            count as u64 * 16,
            vk::BufferUsageFlags::STORAGE_BUFFER,
            MemoryKind::DeviceLocal,
        )
        .expect("buffer")
    };
    let (hits, voxels) = (out("bench hits"), out("bench voxels"));
    let overlay_tracer = OverlayTracer::new(&ctx, &scene).expect("overlay kernel");
    let empty = GpuOverlay::new(&ctx, DEPTH).expect("empty overlay");
    let plain_set = plain.bind(&ray_buf, &hits).expect("set");
    let resume = ResumeList::new(&ctx, count).expect("resume list");
    let empty_set = overlay_tracer.bind(&ray_buf, &hits, &voxels, &empty, &resume).expect("set");
    let edited_set = overlay_tracer.bind(&ray_buf, &hits, &voxels, &gpu, &resume).expect("set");
    let time = |f: &dyn Fn(&mut esvo::gpu::Recorder<'_>)| -> f64 {
        let t = Instant::now();
        ctx.one_shot("bench trace", |rec| {
            f(rec);
            Ok(())
        })
        .expect("dispatch");
        t.elapsed().as_secs_f64() * 1e3
    };
    // Four kernels a repetition, in alternating order (forwards, then backwards) so that
    // neither position in the sequence favours one: plain, empty overlay, the edited
    // overlay without brick skipping (the trace before the occupancy grid) and with it.
    let mut times: [Vec<f64>; 4] = Default::default();
    let mut gpu_before = gpu;
    for k in 0..reps + 2 {
        let mut order = [0usize, 1, 2, 3];
        if k % 2 == 1 {
            order.reverse();
        }
        for which in order {
            gpu_before.set_skipping(which != 2);
            let g = &gpu_before;
            let t = match which {
                0 => time(&|rec| plain.record(rec, "plain", &scene, &plain_set, count).expect("record")),
                1 => time(&|rec| {
                    overlay_tracer
                        .record(rec, "empty", &scene, &empty, &empty_set, &resume, count)
                        .expect("record")
                }),
                _ => time(&|rec| {
                    overlay_tracer
                        .record(rec, "edited", &scene, g, &edited_set, &resume, count)
                        .expect("record")
                }),
            };
            if k >= 2 {
                times[which].push(t);
            }
        }
    }
    let [a, b, c, d] = times;
    let (ma, la, ha) = stats(a);
    let (mb, lb, hb) = stats(b);
    let (mc, lc, hc) = stats(c);
    let (md, ld, hd) = stats(d);
    let bricks = ed.overlay().len();
    println!("trace {SIZE}x{SIZE} primary rays, depth {DEPTH}, {reps} repetitions in alternating order (ms: median [min, max]):");
    println!("  plain trace.comp                     {ma:8.2} [{la:.2}, {ha:.2}]");
    println!("  overlay, empty                       {mb:8.2} [{lb:.2}, {hb:.2}]  {:.3}x plain", mb / ma);
    println!("  overlay, {bricks} bricks, no skipping {mc:8.2} [{lc:.2}, {hc:.2}]  {:.3}x plain", mc / ma);
    println!(
        "  overlay, {bricks} bricks, skipping    {md:8.2} [{ld:.2}, {hd:.2}]  {:.3}x plain, {:.3}x no skipping",
        md / ma,
        md / mc
    );
    let grid = gpu_before.mirror().grid_dims();
    println!(
        "  grid {}x{}x{} cells of {} bricks per axis ({} bytes used); added box {:?}, bricks' box {:?}",
        grid[0],
        grid[1],
        grid[2],
        1u32 << grid[3],
        gpu_before.mirror().grid_used() * 4,
        gpu_before.mirror().added_box(),
        gpu_before.mirror().voxel_box()
    );
}

/// Whole frames: the plain renderer, and overlay frames with an empty overlay and with
/// `edited`, `reps` interleaved repetitions.
fn frames(
    ctx: &GpuContext,
    scene: &GpuScene,
    edited: &GpuOverlay,
    bricks: usize,
    camera: Camera,
    reps: usize,
) {
    let mut settings = FrameSettings::new(camera);
    settings.beam = false;
    let ao = settings.lighting.ao_rays;
    let image =
        ctx.create_storage_image("bench frame", SIZE, SIZE, esvo::gpu::ImageFormat::Rgba8).expect("image");
    ctx.one_shot("bench image", |rec| rec.image_to_general(&image)).expect("layout");
    let empty = GpuOverlay::new(ctx, DEPTH).expect("empty overlay");
    // One renderer per configuration, so that no descriptor set is made again between frames.
    let renderer = || Renderer::new(ctx, scene, SIZE, SIZE, ao).expect("renderer");
    let mut plain = renderer();
    let mut rs: Vec<(Renderer, OverlayFrame)> = (0..3)
        .map(|_| {
            let r = renderer();
            let f = OverlayFrame::new(ctx, scene, &r).expect("overlay frame");
            (r, f)
        })
        .collect();
    let names = [
        "plain Renderer frame".to_string(),
        "OverlayFrame, empty overlay (plain path)".to_string(),
        "OverlayFrame, empty overlay, overlay kernels".to_string(),
        format!("OverlayFrame, {bricks} bricks"),
    ];
    let n = names.len();
    let mut times: Vec<Vec<f64>> = vec![Vec::new(); n];
    for k in 0..reps + 2 {
        let mut order: Vec<usize> = (0..n).collect();
        if k % 2 == 1 {
            order.reverse();
        }
        for which in order {
            let t = Instant::now();
            ctx.one_shot("bench frame", |rec| {
                let request = FrameRequest::new(RenderTarget::Image(&image));
                let r = match which {
                    0 => plain.record_frame(rec, scene, &settings, &request),
                    _ => {
                        let (r, f) = &mut rs[which - 1];
                        let overlay = if which <= 2 { &empty } else { edited };
                        f.set_plain_when_empty(which == 1);
                        f.record_frame(rec, r, scene, overlay, &settings, &request)
                    }
                };
                r.expect("frame");
                Ok(())
            })
            .expect("frame");
            if k >= 2 {
                times[which].push(t.elapsed().as_secs_f64() * 1e3);
            }
        }
    }
    let (m0, _, _) = stats(times[0].clone());
    println!(
        "frames {SIZE}x{SIZE} (full shading, ray shadows, {ao} AO rays, no beam), depth {DEPTH}, \
         {reps} repetitions in alternating order (ms: median [min, max]):"
    );
    for (name, t) in names.iter().zip(times) {
        let (m, lo, hi) = stats(t);
        println!("  {name:48} {m:8.2} [{lo:.2}, {hi:.2}]  {:.3}x plain", m / m0);
    }
}
