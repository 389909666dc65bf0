//! Rendered images against the CPU twin (CPU ray cast + CPU attribute lookup + the
//! shading functions of `render::shade`), and the default scene against a stored
//! reference PNG. Validation (with synchronization validation) must stay silent.
//!
//! Tolerances:
//! - albedo, normal, depth, iterations modes: every channel within 2/255 on ≥ 99.8 % of
//!   pixels (hits are bit-identical to the CPU cast; the slack covers GPU `pow`/`normalize`
//!   rounding at the 8-bit step);
//! - full shading: within 2/255 on ≥ 99 % of pixels (AO directions use GPU `sin`/`cos`, so
//!   a grazing AO ray may flip) and mean absolute error ≤ 0.5/255;
//! - default scene vs `tests/data/default_160x120_d8.png` (regenerate with
//!   `ESVO_UPDATE_REFERENCE=1`): mean absolute error ≤ 1.0/255 and 99th percentile of the
//!   per-pixel max channel error ≤ 8/255, in sRGB space.

// GPU tests: the Vulkan renderer is behind the `vulkan` feature.
#![cfg(feature = "vulkan")]

use crate::common::gpu as gpu_common;
use crate::common::render as render_common;

use esvo::format::{build, AttributeMode, BuildOptions};
use esvo::render::{cpu, render_to_rgba8, FrameSettings, GpuScene, RenderOutput, ShadingMode};

struct Diff {
    within: f64,
    mae: f64,
    p99: u8,
}

fn diff(a: &[u8], b: &[u8], tol: u8) -> Diff {
    let mut per_pixel: Vec<u8> = a
        .chunks_exact(4)
        .zip(b.chunks_exact(4))
        .map(|(p, q)| (0..3).map(|c| p[c].abs_diff(q[c])).max().unwrap_or(0))
        .collect();
    let n = per_pixel.len() as f64;
    let within = per_pixel.iter().filter(|&&d| d <= tol).count() as f64 / n;
    let mae = a
        .iter()
        .zip(b)
        .enumerate()
        .filter(|(i, _)| i % 4 != 3)
        .map(|(_, (x, y))| x.abs_diff(*y) as f64)
        .sum::<f64>()
        / (n * 3.0);
    per_pixel.sort_unstable();
    let p99 = per_pixel[((n * 0.99) as usize).min(per_pixel.len() - 1)];
    Diff { within, mae, p99 }
}

fn check_modes(ctx: &esvo::gpu::GpuContext, name: &str, attributes: AttributeMode, modes: &[ShadingMode]) {
    check_build(ctx, name, attributes, false, modes)
}

/// [`check_modes`] on a contour build of the scene's mesh: contour hits, contour normals
/// and the secondary-ray offset along them.
fn check_contour_modes(
    ctx: &esvo::gpu::GpuContext,
    name: &str,
    attributes: AttributeMode,
    modes: &[ShadingMode],
) {
    check_build(ctx, name, attributes, true, modes)
}

fn check_build(
    ctx: &esvo::gpu::GpuContext,
    name: &str,
    attributes: AttributeMode,
    contours: bool,
    modes: &[ShadingMode],
) {
    let depth = match name {
        "checkerboard" | "full-cube" => 3,
        _ => 5,
    };
    let scene = esvo::scene::by_name(name, depth).expect("scene");
    let octree = if contours {
        let mesh = scene.mesh().expect("a scene with a mesh");
        let opts = esvo::voxelize::contours::ContourOptions { depth: depth + 1, ..Default::default() };
        let o = esvo::voxelize::build_contours(
            &mesh,
            std::path::Path::new(name),
            scene.cube(),
            &opts,
            attributes,
            None,
        )
        .expect("contour build");
        assert!(o.has_contours);
        o
    } else {
        let options = BuildOptions { cube: scene.cube(), attributes, ..Default::default() };
        build(scene.as_ref(), &options).expect("build")
    };
    let name = &format!("{name}{}", if contours { " with contours" } else { "" });
    let gpu_scene = GpuScene::upload(ctx, &octree).expect("upload");
    let (w, h) = (48, 36);
    for &mode in modes {
        let mut settings = FrameSettings::new(scene.camera());
        settings.shading = mode;
        // The CPU twin traces the plain primary rays.
        settings.beam = false;
        let gpu: RenderOutput = render_to_rgba8(ctx, &gpu_scene, &settings, w, h).expect("render");
        let cpu = cpu::render_cpu(&octree, &settings, w, h).expect("cpu twin");
        let hits = cpu.hits.iter().filter(|h| h.hit()).count();
        assert!(hits > 30, "{name}: only {hits} pixels hit");
        // The G-buffer and AOVs first: same hits, same face, depth within float noise.
        for (k, (g, c)) in gpu.hits.iter().zip(&cpu.hits).enumerate() {
            assert_eq!(g.hit(), c.hit(), "{name} pixel {k}");
            if c.hit() {
                assert_eq!(
                    (g.node, g.child, g.scale, g.face),
                    (c.node, c.child, c.scale, c.face),
                    "{name} pixel {k}"
                );
                let (dg, dc) = (gpu.depth[k], cpu.depth[k]);
                assert!((dg - dc).abs() <= 1e-5 * dc.max(1.0), "{name} pixel {k}: depth {dg} vs {dc}");
            } else {
                assert_eq!(gpu.depth[k], f32::INFINITY);
            }
        }
        let d = diff(&gpu.rgba, &cpu.rgba, 2);
        eprintln!(
            "{name} {attributes:?} {mode:?}: {:.4} within 2/255, mae {:.3}, p99 {}",
            d.within, d.mae, d.p99
        );
        if mode == ShadingMode::Full {
            assert!(
                d.within >= 0.99 && d.mae <= 0.5,
                "{name} {mode:?}: {:.4} within, mae {:.3}",
                d.within,
                d.mae
            );
        } else {
            assert!(d.within >= 0.998, "{name} {mode:?}: {:.4} within", d.within);
        }
    }
    gpu_common::assert_clean(ctx);
}

#[test]
fn tiny_scenes_match_the_cpu_twin_in_every_mode() {
    let ctx = gpu_common::context();
    let all = [
        ShadingMode::Albedo,
        ShadingMode::Normal,
        ShadingMode::Depth,
        ShadingMode::Iterations,
        ShadingMode::Full,
    ];
    check_modes(&ctx, "sphere", AttributeMode::Palette, &all);
    check_modes(&ctx, "checkerboard", AttributeMode::Palette, &[ShadingMode::Albedo, ShadingMode::Full]);
    check_modes(&ctx, "wall", AttributeMode::Palette, &[ShadingMode::Normal, ShadingMode::Full]);
    check_modes(&ctx, "default", AttributeMode::Palette, &[ShadingMode::Albedo, ShadingMode::Full]);
    // The compact 5-byte records: GLSL decode against format::attrib::decode_compact.
    check_modes(&ctx, "sphere", AttributeMode::Compact, &[ShadingMode::Albedo, ShadingMode::Normal]);
    check_modes(&ctx, "default", AttributeMode::Compact, &[ShadingMode::Albedo, ShadingMode::Full]);
    // Contour builds: contour normals (Normal, Full) and secondary rays stepping off them.
    check_contour_modes(&ctx, "sphere", AttributeMode::Palette, &all);
    check_contour_modes(&ctx, "default", AttributeMode::Palette, &[ShadingMode::Normal, ShadingMode::Full]);
    check_contour_modes(&ctx, "default", AttributeMode::Compact, &[ShadingMode::Full]);
}

/// The 6-byte records (`compact6`): GLSL decode against `format::attrib::decode_compact6`
/// through the whole frame, plain and with contours.
#[test]
fn compact6_scenes_match_the_cpu_twin() {
    let ctx = gpu_common::context();
    check_modes(&ctx, "sphere", AttributeMode::Compact6, &[ShadingMode::Albedo, ShadingMode::Normal]);
    check_modes(&ctx, "default", AttributeMode::Compact6, &[ShadingMode::Albedo, ShadingMode::Full]);
    check_contour_modes(&ctx, "default", AttributeMode::Compact6, &[ShadingMode::Full]);
}

#[test]
fn default_scene_matches_the_reference_png() {
    let ctx = gpu_common::context();
    let (octree, cam) = render_common::build_scene("default", 8);
    let scene = GpuScene::upload(&ctx, &octree).expect("upload");
    let mut settings = FrameSettings::new(cam);
    // The reference shows the plain primary rays (the beam pre-pass is checked below).
    settings.beam = false;
    let (w, h) = (160, 120);
    let out = render_to_rgba8(&ctx, &scene, &settings, w, h).expect("render");
    gpu_common::assert_clean(&ctx);
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/default_160x120_d8.png");
    if std::env::var("ESVO_UPDATE_REFERENCE").is_ok_and(|v| v == "1") {
        esvo::render::image_io::write_png(&path, w, h, &out.rgba).expect("write reference");
        eprintln!("wrote {}", path.display());
    }
    let reference = image::open(&path).expect("reference PNG (ESVO_UPDATE_REFERENCE=1 writes it)").to_rgba8();
    assert_eq!(reference.dimensions(), (w, h));
    let d = diff(&out.rgba, reference.as_raw(), 2);
    eprintln!("default vs reference: {:.4} within 2/255, mae {:.3}/255, p99 {}/255", d.within, d.mae, d.p99);
    assert!(d.mae <= 1.0 && d.p99 <= 8, "mae {:.3}, p99 {}", d.mae, d.p99);
    // The picture is not blank: sky and lit terrain differ.
    let distinct: std::collections::HashSet<_> =
        out.rgba.chunks_exact(4).map(|p| [p[0] / 16, p[1] / 16, p[2] / 16]).collect();
    assert!(distinct.len() > 20, "only {} colours", distinct.len());
}

/// The beam pre-pass (spec §8.4) changes where primary rays start, not what they hit:
/// the same voxel on ≥ 99.5 % of pixels (a coarse ray can step past a feature thinner than
/// its footprint: NVIDIA's conservative bound is a heuristic) and the image within the
/// full-shading tolerance.
#[test]
fn beam_pre_pass_keeps_the_hits() {
    let ctx = gpu_common::context();
    let (octree, cam) = render_common::build_scene("default", 8);
    let scene = GpuScene::upload(&ctx, &octree).expect("upload");
    let mut settings = FrameSettings::new(cam);
    settings.beam = false;
    let off = render_to_rgba8(&ctx, &scene, &settings, 160, 120).expect("render");
    settings.beam = true;
    let on = render_to_rgba8(&ctx, &scene, &settings, 160, 120).expect("render beam");
    gpu_common::assert_clean(&ctx);
    let same = off
        .hits
        .iter()
        .zip(&on.hits)
        .filter(|(a, b)| {
            a.hit() == b.hit() && (!a.hit() || (a.node, a.child, a.scale) == (b.node, b.child, b.scale))
        })
        .count() as f64
        / off.hits.len() as f64;
    let less = on.iterations.iter().sum::<u32>() as f64 / off.iterations.iter().sum::<u32>() as f64;
    let d = diff(&on.rgba, &off.rgba, 2);
    eprintln!(
        "beam: same voxel {same:.4}, iterations ratio {less:.3}, image {:.4} within 2/255, mae {:.3}",
        d.within, d.mae
    );
    assert!(same >= 0.995, "same voxel on {same:.4}");
    assert!(less < 1.0, "the beam pass saves no iterations ({less:.3})");
    assert!(d.within >= 0.99 && d.mae <= 0.5);
    for (k, (a, b)) in off.depth.iter().zip(&on.depth).enumerate() {
        if off.hits[k].hit()
            && on.hits[k].hit()
            && (off.hits[k].node, off.hits[k].child) == (on.hits[k].node, on.hits[k].child)
        {
            assert!((a - b).abs() <= 1e-4 * a.max(1.0), "pixel {k}: depth {a} vs {b}");
        }
    }
}

/// Binning reorders the rays of every trace dispatch and scatters the hits back: the frame
/// is the same in every mode, pixel for pixel and hit for hit, validation-clean.
#[test]
fn binned_frames_equal_the_unbinned_frame() {
    use esvo::render::binning::{BinningConfig, BinningMode};
    let ctx = gpu_common::context();
    let (octree, cam) = render_common::build_scene("default", 7);
    let scene = GpuScene::upload(&ctx, &octree).expect("upload");
    let mut settings = FrameSettings::new(cam);
    let (w, h) = (72, 48);
    let reference = render_to_rgba8(&ctx, &scene, &settings, w, h).expect("render");
    assert!(reference.hits.iter().any(|h| h.hit()), "the frame shows the scene");
    for mode in [BinningMode::Octant, BinningMode::Direction, BinningMode::Sort, BinningMode::Tile] {
        settings.binning = Some(BinningConfig::new(mode, 8).expect("config"));
        let binned = render_to_rgba8(&ctx, &scene, &settings, w, h).expect("render");
        assert_eq!(binned.hits, reference.hits, "{mode:?}: primary hits differ");
        assert_eq!(binned.rgba, reference.rgba, "{mode:?}: pixels differ");
    }
    gpu_common::assert_clean(&ctx);
}
