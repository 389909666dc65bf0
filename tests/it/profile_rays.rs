//! The profiler's secondary rays on the GPU (`glsl/ray_types.comp`) follow the one CPU
//! rule (`profile::rays::secondary_rays_cpu`, i.e. `render::secondary`): on the same
//! primary G-buffer, every pixel gets the same empty/live ray, the same start point and the
//! same direction, within 3 units of `f32::EPSILON` times the vector's length (about 1-2
//! ulp of its largest component; lavapipe measures at most 0.4 for start points and 2 for
//! directions). Not bit for bit: the driver's `sin`, `cos`, `sqrt` and `normalize` are not
//! Rust's, and the shader compiler may fuse multiply-adds; the hash, the sample bits, the
//! choice of normal and the offsets are the same integers and constants on both sides, so a
//! difference of rule shows as a wholly different ray, far outside the bound.

// GPU tests: the Vulkan renderer is behind the `vulkan` feature.
#![cfg(feature = "vulkan")]

use crate::common::gpu as gpu_common;

use esvo::format::{build, AttributeMode, BuildOptions, Octree};
use esvo::gpu::{ash::vk, GpuContext, GpuError, MemoryKind};
use esvo::profile::rays::{primary_rays, secondary_rays_cpu, RayType, SecondaryRays};
use esvo::render::trace::RAY_BYTES;
use esvo::render::{GpuRay, GpuScene, TraceHit, Tracer};
use glam::Vec3;

/// Allowed difference, in units of `f32::EPSILON` times the larger length of the two
/// vectors compared.
const MAX_ULPS: f32 = 3.0;

fn octree(name: &str, attributes: AttributeMode, contours: bool) -> (Octree, esvo::scene::Camera) {
    let depth = 5;
    let scene = esvo::scene::by_name(name, depth).expect("scene");
    let octree = if contours {
        let mesh = scene.mesh().expect("a scene with a mesh");
        let opts = esvo::voxelize::contours::ContourOptions { depth: depth + 1, ..Default::default() };
        esvo::voxelize::build_contours(
            &mesh,
            std::path::Path::new(name),
            scene.cube(),
            &opts,
            attributes,
            None,
        )
        .expect("contour build")
    } else {
        build(scene.as_ref(), &BuildOptions { cube: scene.cube(), attributes, ..Default::default() })
            .expect("build")
    };
    (octree, scene.camera())
}

fn gpu_rays(
    ctx: &GpuContext,
    scene: &GpuScene,
    prim: &[GpuRay],
    hits: &[[u32; 4]],
    kind: RayType,
    sun: Vec3,
    seed: u32,
) -> Vec<GpuRay> {
    let storage = vk::BufferUsageFlags::STORAGE_BUFFER;
    let generator = SecondaryRays::new(ctx, scene).expect("ray types kernel");
    let prim_buf = ctx.upload_buffer("primary rays", prim, storage).expect("upload rays");
    let hit_buf = ctx.upload_buffer("primary hits", hits, storage).expect("upload hits");
    let out = ctx
        .create_buffer("generated rays", prim.len() as u64 * RAY_BYTES, storage, MemoryKind::Readback)
        .expect("output buffer");
    let set = generator.bind(&prim_buf, &hit_buf, &out).expect("bind");
    ctx.one_shot("ray types", |rec| {
        generator
            .record(rec, &set, kind, prim.len() as u32, sun, seed)
            .map_err(|e| GpuError::InvalidArgument(e.to_string()))?;
        rec.to_host_barrier();
        Ok(())
    })
    .expect("generate");
    out.read().expect("read back")
}

/// Largest difference of `a` and `b` in units of `f32::EPSILON * max(|a|, |b|)`.
fn ulps(a: Vec3, b: Vec3) -> f32 {
    let scale = a.length().max(b.length()).max(f32::MIN_POSITIVE);
    (a - b).abs().max_element() / (scale * f32::EPSILON)
}

#[test]
fn gpu_ray_types_follow_the_cpu_rule() {
    let ctx = gpu_common::context();
    let sun = Vec3::new(0.3, 0.9, -0.4).normalize();
    let cases = [
        ("sphere", AttributeMode::Palette, false),
        ("default", AttributeMode::Compact, false),
        ("sphere", AttributeMode::Palette, true),
        ("default", AttributeMode::Compact, true),
    ];
    let mut worst = [0.0f32; 2];
    for (name, attributes, contours) in cases {
        let (octree, camera) = octree(name, attributes, contours);
        let scene = GpuScene::upload(&ctx, &octree).expect("upload");
        let prim = primary_rays(&camera, &octree.cube, 64, 48);
        let raw = Tracer::new(&ctx, &scene).expect("tracer").trace(&ctx, &scene, &prim).expect("trace");
        let hits: Vec<TraceHit> = raw.iter().map(|&r| TraceHit::unpack(r)).collect();
        let live = hits.iter().zip(&prim).filter(|(h, p)| h.hit() && p.dir_sz[..3] != [0.0; 3]).count();
        let case = format!("{name} ({attributes:?}{})", if contours { ", contours" } else { "" });
        assert!(live > 200, "{case}: only {live} hits");
        for kind in [RayType::Shadow, RayType::Ao, RayType::Diffuse] {
            let seed = 11;
            let gpu = gpu_rays(&ctx, &scene, &prim, &raw, kind, sun, seed);
            let cpu = secondary_rays_cpu(&octree, kind, &prim, &hits, sun, seed);
            assert_eq!(gpu.len(), cpu.len());
            for (i, (g, c)) in gpu.iter().zip(&cpu).enumerate() {
                let (go, gd) = (Vec3::from_slice(&g.origin_sz[..3]), Vec3::from_slice(&g.dir_sz[..3]));
                let (co, cd) = (Vec3::from_slice(&c.origin_sz[..3]), Vec3::from_slice(&c.dir_sz[..3]));
                assert_eq!(
                    gd == Vec3::ZERO,
                    cd == Vec3::ZERO,
                    "{case} {kind} ray {i}: live on one side only"
                );
                let e = [ulps(go, co), ulps(gd, cd)];
                assert!(
                    e[0] <= MAX_ULPS && e[1] <= MAX_ULPS,
                    "{case} {kind} ray {i}: GPU {go} {gd}, CPU {co} {cd} ({} / {} ulps)",
                    e[0],
                    e[1]
                );
                worst = [worst[0].max(e[0]), worst[1].max(e[1])];
            }
        }
    }
    println!("largest difference: origin {} ulps, direction {} ulps", worst[0], worst[1]);
    gpu_common::assert_clean(&ctx);
}

/// The `binned` generator (`fused` binning) writes the plain generator's rays in the order
/// of the CPU twin, the stable sort inside each workgroup of 64 by direction key: bit for bit
/// the same rays, `perm[slot] = ray`. A count that is not a multiple of the workgroup
/// leaves a short last workgroup.
#[test]
fn binned_generation_equals_the_tile_twin() {
    use esvo::render::binning::{is_permutation, keys, tile_permutation, BinningConfig, BinningMode};
    let ctx = gpu_common::context();
    let sun = Vec3::new(0.3, 0.9, -0.4).normalize();
    let (octree, camera) = octree("default", AttributeMode::Compact, false);
    let scene = GpuScene::upload(&ctx, &octree).expect("upload");
    let prim = primary_rays(&camera, &octree.cube, 64, 48);
    let raw = Tracer::new(&ctx, &scene).expect("tracer").trace(&ctx, &scene, &prim).expect("trace");
    let storage = vk::BufferUsageFlags::STORAGE_BUFFER;
    let generator = SecondaryRays::new(&ctx, &scene).expect("ray types kernel");
    let prim_buf = ctx.upload_buffer("primary rays", &prim, storage).expect("upload rays");
    let hit_buf = ctx.upload_buffer("primary hits", &raw, storage).expect("upload hits");
    let bytes = prim.len() as u64 * RAY_BYTES;
    let plain = ctx.create_buffer("plain rays", bytes, storage, MemoryKind::Readback).expect("buffer");
    let binned = ctx.create_buffer("binned rays", bytes, storage, MemoryKind::Readback).expect("buffer");
    let perm = ctx
        .create_buffer("permutation", prim.len() as u64 * 4, storage, MemoryKind::Readback)
        .expect("buffer");
    let plain_set = generator.bind(&prim_buf, &hit_buf, &plain).expect("bind");
    let binned_set = generator.bind_binned(&prim_buf, &hit_buf, &binned, &perm).expect("bind");
    let count = prim.len() as u32 - 13;
    for (kind, res) in [(RayType::Diffuse, 8), (RayType::Ao, 4), (RayType::Shadow, 8)] {
        let to_gpu = |e: esvo::render::RenderError| GpuError::InvalidArgument(e.to_string());
        ctx.one_shot("ray types", |rec| {
            generator.record(rec, &plain_set, kind, count, sun, 3).map_err(to_gpu)?;
            generator.record_binned(rec, &binned_set, kind, count, sun, 3, res).map_err(to_gpu)?;
            rec.to_host_barrier();
            Ok(())
        })
        .expect("generate");
        let n = count as usize;
        let plain_rays: Vec<GpuRay> = plain.read().expect("read")[..n].to_vec();
        let binned_rays: Vec<GpuRay> = binned.read().expect("read")[..n].to_vec();
        let order: Vec<u32> = perm.read().expect("read")[..n].to_vec();
        let cfg = BinningConfig::new(BinningMode::Fused, res).expect("config");
        assert!(is_permutation(&order), "{kind}/{res}: not a permutation");
        assert_eq!(order, tile_permutation(&keys(&plain_rays, &cfg)), "{kind}/{res}: order");
        assert!(order.iter().enumerate().any(|(s, &p)| s as u32 != p), "{kind}/{res}: nothing moved");
        for (slot, &p) in order.iter().enumerate() {
            assert_eq!(binned_rays[slot], plain_rays[p as usize], "{kind}/{res}: slot {slot}");
        }
    }
    gpu_common::assert_clean(&ctx);
}
