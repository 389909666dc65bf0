//! Whole frames of octree ∘ edit overlay (`render::overlay::OverlayFrame`) against the
//! frame of the flushed octree of the same voxels and attributes: random edits (carve,
//! fill, paint; spheres, boxes, voxels; on brick boundaries and across the cube's faces),
//! every shading mode, the depth and normal AOVs and the G-buffer's hit pattern. LOD is
//! off (`lod_scale` 0: the flush recomputes LOD values the overlay cannot know) and so is
//! the beam pre-pass (refused with the overlay, as are binning and cones).
//!
//! Tolerances: the overlay trace finds an added voxel by a DDA and resumes the ESVO cast
//! past removed ones, so its `t` can differ from the flushed octree's cast in the last
//! bits, and on a ray that grazes an edge the two may name neighbouring voxels. Depth is
//! compared to 10⁻⁴ relative (a voxel is 1/128 of the cube) and colour to 2/255 per
//! channel; at most 1 pixel in 1000 may differ (grazing rays, and AO and shadow rays
//! whose origins moved by those last bits). Measured: no pixel differs in any mode but
//! `iterations`, and the depth AOV is bit-exact on about 80 % of the hits.

#![cfg(feature = "vulkan")]

use crate::common::edits::{base, random_edit, CUBE, DEPTH};
use crate::common::gpu as gpu_common;

use esvo::edit::{Edit, EditedOctree, Shape};
use esvo::render::overlay::{GpuOverlay, OverlayFrame};
use esvo::render::{Camera, FrameSettings, GpuScene, RenderOutput, Renderer, ShadingMode};
use glam::Vec3;
use rand::SeedableRng;

const W: u32 = 96;
const H: u32 = 72;

/// How two frames differ: pixels whose hit/miss differs, whose depth differs beyond 10⁻⁴
/// relative (or at all), whose colour differs beyond 2/255, and the largest colour step.
#[derive(Debug, Default)]
struct Diff {
    hit: usize,
    depth: usize,
    depth_bits: usize,
    normal: usize,
    colour: usize,
    max_colour: u8,
}

fn diff(a: &RenderOutput, b: &RenderOutput) -> Diff {
    let mut d = Diff::default();
    for k in 0..a.depth.len() {
        let (da, db) = (a.depth[k], b.depth[k]);
        if da.is_finite() != db.is_finite() {
            d.hit += 1;
            continue;
        }
        if da.is_finite() {
            d.depth_bits += usize::from(da != db);
            d.depth += usize::from((da - db).abs() > 1e-4 * da.max(db));
            let (na, nb) = (a.normal[k], b.normal[k]);
            d.normal += usize::from((0..3).any(|c| (na[c] - nb[c]).abs() > 1e-5));
        }
        let step = (0..4).map(|c| a.rgba[4 * k + c].abs_diff(b.rgba[4 * k + c])).max().unwrap_or(0);
        d.max_colour = d.max_colour.max(step);
        d.colour += usize::from(step > 2);
    }
    d
}

#[test]
fn overlay_frames_equal_the_flushed_octrees_frames() {
    let ctx = gpu_common::context();
    let mut rng = rand_pcg::Pcg64::seed_from_u64(41);
    let mut ed = EditedOctree::new(base(40, false, 16)).expect("editor");
    let edits: Vec<Edit> = (0..160).map(|_| random_edit(&mut rng, 12.0, 10.0).0).collect();
    ed.apply(&edits).expect("edits");
    // A flush of the same voxels: the reference frames' octree.
    let flushed = esvo::edit::flush(ed.base(), ed.overlay()).expect("flush");
    let scene = GpuScene::upload(&ctx, ed.base()).expect("upload");
    let flushed_scene = GpuScene::upload(&ctx, &flushed).expect("upload flushed");
    let mut gpu = GpuOverlay::new(&ctx, DEPTH).expect("overlay buffers");
    gpu.sync(ed.overlay_mut()).expect("sync");
    eprintln!("{} bricks", gpu.mirror().len());
    let mut renderer = Renderer::new(&ctx, &scene, W, H, 4).expect("renderer");
    let mut reference = Renderer::new(&ctx, &flushed_scene, W, H, 4).expect("reference renderer");
    let mut frame = OverlayFrame::new(&ctx, &scene, &renderer).expect("overlay frame");
    let centre = Vec3::from(CUBE.origin) + Vec3::splat(0.5 * CUBE.size);
    let cameras = [
        Camera::new(centre + Vec3::new(0.75, 0.55, 0.9) * CUBE.size, centre),
        // Low over the bottom face and the slab, into the cube's corner.
        Camera::new(centre + Vec3::new(-0.9, -0.35, -1.1) * CUBE.size, centre - Vec3::splat(0.3 * CUBE.size)),
    ];
    let total = (W * H) as usize;
    let mut results = Vec::new();
    for (c, camera) in cameras.iter().enumerate() {
        for mode in [
            ShadingMode::Full,
            ShadingMode::Albedo,
            ShadingMode::Normal,
            ShadingMode::Depth,
            ShadingMode::Iterations,
        ] {
            let mut settings = FrameSettings::new(*camera);
            settings.shading = mode;
            settings.beam = false;
            settings.lod_scale = 0.0;
            settings.lighting.ao_rays = 4;
            let got = frame.render(&mut renderer, &scene, &gpu, &settings).expect("overlay frame");
            let want = reference.render(&flushed_scene, &settings).expect("flushed frame");
            let d = diff(&got, &want);
            let hits = want.depth.iter().filter(|v| v.is_finite()).count();
            eprintln!("camera {c} {mode:?}: {hits} hits, {d:?}");
            results.push((c, mode, hits, d));
        }
    }
    for (c, mode, hits, d) in results {
        assert!(hits > total / 5, "camera {c}: {hits} hits");
        // Hit pattern, depth and normal AOVs: equal but for grazing rays (measured: none
        // differs; depth is bit-exact on about 80 % of the hits, within 10⁻⁴ on all).
        assert!(d.hit * 1000 <= total, "camera {c} {mode:?}: {d:?}");
        assert!(d.depth * 1000 <= total, "camera {c} {mode:?}: {d:?}");
        assert!(d.normal * 1000 <= total, "camera {c} {mode:?}: {d:?}");
        // Iterations differ by construction (two traversals of different trees); every
        // other mode within 2/255 (measured: identical pixels).
        if mode != ShadingMode::Iterations {
            assert!(d.colour * 1000 <= total, "camera {c} {mode:?}: {d:?}");
        }
    }
    gpu_common::assert_clean(&ctx);
}

#[test]
fn overlay_frames_refuse_what_reads_the_octree_alone() {
    let ctx = gpu_common::context();
    let mut ed = EditedOctree::new(base(42, false, 16)).expect("editor");
    ed.apply(&[Edit::carve(Shape::Sphere { center: [0.7, 1.2, 1.1], radius: 0.2 })]).expect("edit");
    let scene = GpuScene::upload(&ctx, ed.base()).expect("upload");
    let mut gpu = GpuOverlay::new(&ctx, DEPTH).expect("overlay buffers");
    gpu.sync(ed.overlay_mut()).expect("sync");
    let mut renderer = Renderer::new(&ctx, &scene, 32, 32, 2).expect("renderer");
    let mut frame = OverlayFrame::new(&ctx, &scene, &renderer).expect("overlay frame");
    let settings = FrameSettings::new(Camera::overview(CUBE));
    let err = frame.render(&mut renderer, &scene, &gpu, &settings).expect_err("beam refused").to_string();
    assert!(err.contains("beam pre-pass") && !err.contains('\n'), "{err}");
    let mut cones = settings;
    cones.beam = false;
    cones.ao = esvo::render::Tracing::Cone;
    let err = frame.render(&mut renderer, &scene, &gpu, &cones).expect_err("cones refused").to_string();
    assert!(err.contains("cone tracing"), "{err}");
    let mut ok = settings;
    ok.beam = false;
    ok.lighting.ao_rays = 2;
    let out = frame.render(&mut renderer, &scene, &gpu, &ok).expect("frame");
    assert!(out.depth.iter().any(|d| d.is_finite()));
    gpu_common::assert_clean(&ctx);
}

/// Whether two frames are the same, bit for bit: pixels, depth, normals, iterations and
/// the G-buffer records of the hits.
fn same(a: &RenderOutput, b: &RenderOutput) -> Result<(), String> {
    let depth = a.depth.iter().zip(&b.depth).filter(|(x, y)| x.to_bits() != y.to_bits()).count();
    let normal =
        a.normal.iter().zip(&b.normal).filter(|(x, y)| x.map(f32::to_bits) != y.map(f32::to_bits)).count();
    let rgba = a.rgba.chunks(4).zip(b.rgba.chunks(4)).filter(|(x, y)| x != y).count();
    let iterations = a.iterations.iter().zip(&b.iterations).filter(|(x, y)| x != y).count();
    // Records of misses may differ in fields no pass reads (the overlay trace writes its
    // own miss record); every hit's record must be equal.
    let hits = a.hits.iter().zip(&b.hits).filter(|(x, y)| (x.hit() || y.hit()) && x != y).count();
    let lens = (a.rgba.len(), a.depth.len(), a.hits.len()) == (b.rgba.len(), b.depth.len(), b.hits.len());
    if lens && depth + normal + rgba + iterations + hits == 0 {
        Ok(())
    } else {
        Err(format!("{depth} depth, {normal} normal, {rgba} colour, {iterations} iteration, {hits} record pixels differ"))
    }
}

#[test]
fn empty_overlay_frames_equal_plain_frames() {
    // An overlay without bricks renders the plain frame (its fast path), and the overlay
    // kernels on it give that frame too, bit for bit.
    let ctx = gpu_common::context();
    let tree = base(45, false, 16);
    let scene = GpuScene::upload(&ctx, &tree).expect("upload");
    let gpu = GpuOverlay::new(&ctx, DEPTH).expect("overlay buffers");
    let mut plain = Renderer::new(&ctx, &scene, W, H, 4).expect("renderer");
    let mut renderer = Renderer::new(&ctx, &scene, W, H, 4).expect("renderer");
    let mut frame = OverlayFrame::new(&ctx, &scene, &renderer).expect("overlay frame");
    let centre = Vec3::from(CUBE.origin) + Vec3::splat(0.5 * CUBE.size);
    let mut settings =
        FrameSettings::new(Camera::new(centre + Vec3::new(0.75, 0.55, 0.9) * CUBE.size, centre));
    settings.beam = false;
    settings.lighting.ao_rays = 4;
    let want = plain.render(&scene, &settings).expect("plain frame");
    assert!(want.depth.iter().any(|d| d.is_finite()), "no hit");
    for fast in [true, false] {
        frame.set_plain_when_empty(fast);
        let got = frame.render(&mut renderer, &scene, &gpu, &settings).expect("overlay frame");
        if let Err(e) = same(&got, &want) {
            panic!("plain path {fast}: {e}");
        }
    }
    gpu_common::assert_clean(&ctx);
}
