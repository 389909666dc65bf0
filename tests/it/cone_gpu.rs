//! The cone pass (`glsl/cone.comp`) against its CPU twin (`render::cone::cpu_factors`
//! over `esvo::cone`), and whole cone-shaded frames against `render::cpu`.
//!
//! Tolerances (docs/CONE.md): per hit pixel, each factor (sun visibility, AO open fraction,
//! both in 0..1) within 1e-3 of the CPU twin on ≥ 99 % of the hit pixels, mean absolute
//! difference ≤ 2e-3. The cones run the same steps in the same operation order; what can
//! differ is GPU `normalize` (the shading normal, the tangent basis) at the last bit, which
//! moves a sample point across a voxel face now and then and changes that cone's steps.
//! Images: full shading within 2/255 on ≥ 99 % of pixels, mean ≤ 0.5/255, as the ray
//! frames of `render_image`.

#![cfg(feature = "vulkan")]

use crate::common::gpu as gpu_common;
use esvo::format::{build, AttributeMode, BuildOptions, Octree};
use esvo::render::cone::{cone_flags, cpu_factors};
use esvo::render::cpu;
use esvo::render::secondary::PrimaryHit;
use esvo::render::{
    pixel_of_ray, render_to_rgba8, FrameSettings, GpuScene, RayGen, Renderer, ShadingMode, TraceHit, Tracing,
};
use glam::Vec3;

fn scene(name: &str, depth: u32, attributes: AttributeMode) -> (Octree, esvo::scene::Camera) {
    let s = esvo::scene::by_name(name, depth).expect("scene");
    let o =
        build(s.as_ref(), &BuildOptions { cube: s.cube(), attributes, ..Default::default() }).expect("build");
    (o, s.camera())
}

/// The CPU twin of one ray slot, from the GPU's own primary hit.
fn twin(octree: &Octree, settings: &FrameSettings, gen: &RayGen, x: u32, y: u32, h: &TraceHit) -> [f32; 2] {
    let (o, d) = gen.ray(x, y);
    let n_face = Vec3::from(esvo::render::trace::face_normal(h.face));
    let a = cpu::attributes(octree, h.node, h.child, n_face);
    let word = octree.words.get(h.node as usize).copied().unwrap_or(0);
    let hit = PrimaryHit {
        origin: Vec3::from(o),
        dir: Vec3::from(d),
        t: h.t,
        scale: h.scale,
        face: h.face,
        internal: (word >> h.child) & 1 != 0,
        normal: a.normal,
        on_contour: a.on_contour,
    };
    let flags = cone_flags(settings.ao, settings.shadows);
    let l = &settings.lighting;
    cpu_factors(&octree.words, octree.root, &hit, flags, &settings.cone, l.sun_dir, l.ao_radius)
        .expect("cpu cones")
}

struct Agreement {
    hits: usize,
    within: f64,
    mean: f64,
    max: f32,
}

/// Renders one frame and compares the cone buffer with the twin, ray slot by ray slot.
fn compare(
    ctx: &esvo::gpu::GpuContext,
    octree: &Octree,
    settings: &FrameSettings,
    w: u32,
    h: u32,
) -> Agreement {
    let gpu_scene = GpuScene::upload(ctx, octree).expect("upload");
    let mut r = Renderer::new(ctx, &gpu_scene, w, h, settings.lighting.ao_rays).expect("renderer");
    r.render(&gpu_scene, settings).expect("render");
    let factors: Vec<[f32; 2]> = ctx.read_buffer(r.cone_buffer()).expect("cone factors");
    let records: Vec<[u32; 4]> = ctx.read_buffer(r.primary_hits_buffer()).expect("hits");
    let gen = RayGen::new(&settings.camera, &octree.cube, w, h);
    let flags = cone_flags(settings.ao, settings.shadows);
    let (mut hits, mut within, mut sum, mut max) = (0usize, 0usize, 0f64, 0f32);
    for (slot, rec) in records.iter().enumerate() {
        let Some((x, y)) = pixel_of_ray(slot as u32, w, h) else { continue };
        let hit = TraceHit::from_record(*rec);
        let g = factors[slot];
        if !hit.hit() {
            let open = |bit: u32| if flags & bit != 0 { 1.0 } else { -1.0 };
            assert_eq!(
                g,
                [open(esvo::constants::CONE_SHADOWS), open(esvo::constants::CONE_AO)],
                "miss {x},{y}"
            );
            continue;
        }
        let c = twin(octree, settings, &gen, x, y, &hit);
        for k in 0..2 {
            assert_eq!(g[k] < 0.0, c[k] < 0.0, "pixel {x},{y} factor {k}: {g:?} vs {c:?}");
            if c[k] < 0.0 {
                continue;
            }
            assert!((0.0..=1.0).contains(&g[k]), "pixel {x},{y}: {g:?}");
            let d = (g[k] - c[k]).abs();
            hits += 1;
            within += usize::from(d <= 1e-3);
            sum += d as f64;
            max = max.max(d);
        }
    }
    gpu_common::assert_clean(ctx);
    Agreement { hits, within: within as f64 / hits.max(1) as f64, mean: sum / hits.max(1) as f64, max }
}

#[test]
fn cone_factors_match_the_cpu_twin() {
    let ctx = gpu_common::context();
    for (name, depth, attributes) in [
        ("default", 7, AttributeMode::Palette),
        ("sphere", 6, AttributeMode::Palette),
        ("default", 6, AttributeMode::Compact),
    ] {
        let (octree, cam) = scene(name, depth, attributes);
        for (ao, shadows) in
            [(Tracing::Cone, Tracing::Cone), (Tracing::Cone, Tracing::Rays), (Tracing::Rays, Tracing::Cone)]
        {
            let mut settings = FrameSettings::new(cam);
            settings.beam = false;
            settings.ao = ao;
            settings.shadows = shadows;
            let a = compare(&ctx, &octree, &settings, 64, 48);
            eprintln!(
                "{name} d{depth} {attributes:?} ao {ao:?} shadows {shadows:?}: {} factors, {:.4} within 1e-3, mean {:.2e}, max {:.3}",
                a.hits, a.within, a.mean, a.max
            );
            assert!(a.hits > 100, "{name}: {} factors", a.hits);
            assert!(
                a.within >= 0.99 && a.mean <= 2e-3,
                "{name}: {:.4} within, mean {:.2e}",
                a.within,
                a.mean
            );
        }
    }
}

fn mean_abs(a: &[u8], b: &[u8]) -> (f64, f64) {
    let per: Vec<u8> = a
        .chunks_exact(4)
        .zip(b.chunks_exact(4))
        .map(|(p, q)| (0..3).map(|c| p[c].abs_diff(q[c])).max().unwrap_or(0))
        .collect();
    let within = per.iter().filter(|&&d| d <= 2).count() as f64 / per.len() as f64;
    let mae = per.iter().map(|&d| d as f64).sum::<f64>() / per.len() as f64;
    (within, mae)
}

#[test]
fn cone_frames_match_the_cpu_frame_and_other_modes_ignore_cones() {
    let ctx = gpu_common::context();
    let (octree, cam) = scene("default", 6, AttributeMode::Palette);
    let gpu_scene = GpuScene::upload(&ctx, &octree).expect("upload");
    let (w, h) = (48, 36);
    for (ao, shadows) in
        [(Tracing::Cone, Tracing::Cone), (Tracing::Cone, Tracing::Rays), (Tracing::Rays, Tracing::Cone)]
    {
        let mut settings = FrameSettings::new(cam);
        settings.beam = false;
        settings.ao = ao;
        settings.shadows = shadows;
        let gpu = render_to_rgba8(&ctx, &gpu_scene, &settings, w, h).expect("render");
        let cpu = cpu::render_cpu(&octree, &settings, w, h).expect("cpu frame");
        let (within, mae) = mean_abs(&gpu.rgba, &cpu.rgba);
        eprintln!("frame ao {ao:?} shadows {shadows:?}: {within:.4} within 2/255, mae {mae:.3}");
        assert!(within >= 0.99 && mae <= 0.5, "{within:.4} within, mae {mae:.3}");
        // Cones change the picture: they are not the rays' factors.
        settings.ao = Tracing::Rays;
        settings.shadows = Tracing::Rays;
        let rays = render_to_rgba8(&ctx, &gpu_scene, &settings, w, h).expect("render rays");
        assert_ne!(rays.rgba, gpu.rgba);
    }
    // Every other shading mode gives the same image with and without cones.
    for mode in [ShadingMode::Albedo, ShadingMode::Normal, ShadingMode::Depth, ShadingMode::Iterations] {
        let mut settings = FrameSettings::new(cam);
        settings.shading = mode;
        let rays = render_to_rgba8(&ctx, &gpu_scene, &settings, w, h).expect("render");
        settings.ao = Tracing::Cone;
        settings.shadows = Tracing::Cone;
        let cones = render_to_rgba8(&ctx, &gpu_scene, &settings, w, h).expect("render cones");
        assert_eq!(rays.rgba, cones.rgba, "{mode:?}");
        assert_eq!(rays.depth, cones.depth, "{mode:?}");
    }
    gpu_common::assert_clean(&ctx);
}
