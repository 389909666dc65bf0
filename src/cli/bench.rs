//! `esvo bench [FILE | --scene NAME] [--size WxH] [--json] [--depth N] [--frames K]`: GPU ray
//! throughput per ray type and frame time, with the CPU reference cast on the same primary
//! rays in the same run (spec §8.2, scaled down: a few warm-up frames, then K timed ones).

use super::dag::{load_any, AnyScene};
use super::render::{gpu_context, parse_size, SceneArgs};
use anyhow::bail;
use clap::Args;
use esvo::format::raycast::{cast_ray, CastOptions, Ray};
use esvo::provenance::Provenance;
use esvo::render::{Camera, FrameSettings, FrameTimings, GpuScene, RayGen, Renderer, ShadingMode, TraceHit};
use esvo::stats::Summary;
use std::time::Instant;

#[derive(Args, Debug)]
#[command(after_help = "Times come from GPU timestamps around each pass (trace-only: the trace dispatch \
                  alone) and are medians over the timed frames. The iteration cap (10000) stays on.")]
pub struct BenchArgs {
    #[command(flatten)]
    pub scene: SceneArgs,
    /// Image size WxH.
    #[arg(long, default_value = "1024x768")]
    pub size: String,
    /// Timed frames (after 2 warm-up frames).
    #[arg(long, default_value_t = 5)]
    pub frames: u32,
    /// AO rays per pixel.
    #[arg(long = "ao-rays", default_value_t = 4)]
    pub ao_rays: u32,
    /// Camera SPEC (default: the scene's camera).
    #[arg(long)]
    pub camera: Option<String>,
    /// Print the results as JSON.
    #[arg(long)]
    pub json: bool,
    /// LOD footprint of the primary rays in pixels (0: off, always the leaves).
    #[arg(long = "lod-scale", value_name = "S", default_value_t = 1.0, value_parser = super::render::parse_lod_scale)]
    pub lod_scale: f32,
    /// Frame time streaming FILE under a GPU budget of MiB against the fully resident file,
    /// in one run (docs/STREAMING.md).
    #[arg(long = "gpu-budget", value_name = "MiB")]
    pub gpu_budget: Option<f64>,
}

pub(super) const WARMUP: u32 = 2;

pub(super) fn median(v: Vec<f64>) -> f64 {
    esvo::stats::median(&v)
}

pub(super) fn records(words: Vec<[u32; 4]>) -> Vec<TraceHit> {
    words.into_iter().map(TraceHit::from_record).collect()
}

/// Mean iterations over non-empty slots (empty slots report 0 iterations).
pub(super) fn mean_iterations(hits: &[TraceHit]) -> (f64, usize) {
    let used: Vec<&TraceHit> = hits.iter().filter(|h| h.iterations > 0).collect();
    let n = used.len();
    (used.iter().map(|h| h.iterations as f64).sum::<f64>() / n.max(1) as f64, n)
}

/// Iterations over the per-subgroup maximum: the lane utilisation of the loop when `width`
/// consecutive rays run as one SIMD group (empty slots count as idle lanes).
fn simd_efficiency(hits: &[TraceHit], width: usize) -> f64 {
    let (mut used, mut issued) = (0u64, 0u64);
    for group in hits.chunks(width.max(1)) {
        used += group.iter().map(|h| h.iterations as u64).sum::<u64>();
        issued += group.iter().map(|h| h.iterations as u64).max().unwrap_or(0) * width as u64;
    }
    used as f64 / issued.max(1) as f64
}

/// Every timed figure with its spread over the timed frames (`timing` in
/// docs/schemas/bench.schema.json).
pub(super) fn timing_json(timings: &[FrameTimings], beam: &[FrameTimings], pixels: f64) -> serde_json::Value {
    let summary = |v: Vec<f64>| serde_json::to_value(Summary::of(&v)).unwrap_or_default();
    let per_frame = |t: &[FrameTimings], f: fn(&FrameTimings) -> f64| t.iter().map(f).collect::<Vec<f64>>();
    let rate = |ms: f64| if ms > 0.0 { pixels / (ms * 1e-3) / 1e6 } else { 0.0 };
    serde_json::json!({
        "primary_trace_ms": summary(per_frame(timings, |t| t.primary_trace_ms)),
        "primary_mrays_per_s": summary(timings.iter().map(|t| rate(t.primary_trace_ms)).collect()),
        "shadow_trace_ms": summary(per_frame(timings, |t| t.shadow_trace_ms)),
        "ao_trace_ms": summary(per_frame(timings, |t| t.ao_trace_ms)),
        "frame_gpu_ms": summary(per_frame(timings, |t| t.total_ms)),
        "beam_coarse_ms": summary(per_frame(beam, |t| t.beam_ms)),
        "beam_primary_trace_ms": summary(per_frame(beam, |t| t.primary_trace_ms)),
        "beam_frame_gpu_ms": summary(per_frame(beam, |t| t.total_ms)),
    })
}

pub fn run(args: &BenchArgs, global: &super::Global) -> anyhow::Result<()> {
    let (w, h) = parse_size(&args.size)?;
    if args.frames == 0 || args.frames > 1000 {
        bail!("--frames {}: 1..=1000", args.frames);
    }
    if let Some(budget) = args.gpu_budget {
        return super::stream::bench(args, budget, (w, h), global);
    }
    if args.ao_rays > 64 {
        bail!("--ao-rays {}: at most 64", args.ao_rays);
    }
    let camera = args.camera.as_deref().map(Camera::parse).transpose()?;
    let t_build = Instant::now();
    let (octree, default_camera) = match load_any(&args.scene)? {
        (AnyScene::Octree(o), cam) => (o, cam),
        (AnyScene::Dag(d), cam) => {
            let build_s = t_build.elapsed().as_secs_f64();
            return super::dag::bench(args, global, &d, camera.unwrap_or(cam), (w, h), build_s);
        }
    };
    let build_s = t_build.elapsed().as_secs_f64();
    let ctx = gpu_context(global)?;
    let scene = GpuScene::upload(&ctx, &octree)?;
    let mut settings = FrameSettings::new(camera.unwrap_or(default_camera));
    settings.shading = ShadingMode::Full;
    settings.lighting.ao_rays = args.ao_rays;
    settings.lod_scale = args.lod_scale;
    // The single-pass run first (spec §8.2 reports both), then the beam pre-pass run.
    settings.beam = false;
    let mut renderer = Renderer::new(&ctx, &scene, w, h, args.ao_rays)?;

    // GPU: warm-up and timed frames, pass times from timestamps.
    let t_wall = Instant::now();
    let timings: Vec<FrameTimings> = renderer.time_frames(&scene, &settings, WARMUP, args.frames)?;
    let wall_per_frame = t_wall.elapsed().as_secs_f64() / (WARMUP + args.frames) as f64;
    let m = |f: fn(&FrameTimings) -> f64| median(timings.iter().map(f).collect());
    let (primary_ms, shadow_ms, ao_ms, frame_ms) =
        (m(|t| t.primary_trace_ms), m(|t| t.shadow_trace_ms), m(|t| t.ao_trace_ms), m(|t| t.total_ms));

    let primary = records(ctx.read_buffer(renderer.primary_hits_buffer())?);
    let shadow = records(ctx.read_buffer(renderer.shadow_hits_buffer())?);
    let ao_all = records(ctx.read_buffer(renderer.ao_hits_buffer())?);

    // The same frames with the beam pre-pass (§8.4); its time counts as primary time.
    let beam_settings = FrameSettings { beam: true, ..settings };
    let beam_timings = renderer.time_frames(&scene, &beam_settings, WARMUP, args.frames)?;
    let mb = |f: fn(&FrameTimings) -> f64| median(beam_timings.iter().map(f).collect());
    let (beam_coarse_ms, beam_primary_ms, beam_frame_ms) =
        (mb(|t| t.beam_ms), mb(|t| t.primary_trace_ms), mb(|t| t.total_ms));
    let beam_primary = records(ctx.read_buffer(renderer.primary_hits_buffer())?);
    let (beam_iter, _) = mean_iterations(&beam_primary);
    let same_voxel = primary
        .iter()
        .zip(&beam_primary)
        .filter(|(a, b)| {
            a.hit() == b.hit() && (!a.hit() || (a.node, a.child, a.scale) == (b.node, b.child, b.scale))
        })
        .count() as f64
        / primary.len().max(1) as f64;
    let ao = &ao_all[..(renderer.ray_count() * args.ao_rays) as usize];
    let pixels = (w * h) as f64;
    let (prim_iter, _) = mean_iterations(&primary);
    let (shadow_iter, shadow_n) = mean_iterations(&shadow);
    let (ao_iter, ao_n) = mean_iterations(ao);
    let primary_hits = primary.iter().filter(|h| h.hit()).count();
    let w_sg = ctx.info().subgroup_size.max(1) as usize;
    let (simd_p, simd_s, simd_a) =
        (simd_efficiency(&primary, w_sg), simd_efficiency(&shadow, w_sg), simd_efficiency(ao, w_sg));
    let mrays = |n: f64, ms: f64| if ms > 0.0 { n / (ms * 1e-3) / 1e6 } else { 0.0 };

    // CPU reference on the same primary rays (pixel order), 1 thread and all cores.
    let gen = RayGen::new(&settings.camera, &octree.cube, w, h);
    let rays: Vec<Ray> = (0..h)
        .flat_map(|j| (0..w).map(move |i| (i, j)))
        .map(|(i, j)| {
            let (o, d) = gen.ray(i, j);
            Ray { o, d, orig_sz: 0.0, dir_sz: gen.dir_sz * settings.lod_scale }
        })
        .collect();
    let options = CastOptions { contours: octree.has_contours, ..CastOptions::default() };
    let cast_all = |rays: &[Ray]| -> anyhow::Result<u64> {
        let mut iters = 0u64;
        for r in rays {
            iters += cast_ray(&octree.words, octree.root, r, &options)?.iterations as u64;
        }
        Ok(iters)
    };
    let t1 = Instant::now();
    let cpu_iters = cast_all(&rays)?;
    let cpu1_s = t1.elapsed().as_secs_f64();
    let threads = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let chunk = rays.len().div_ceil(threads).max(1);
    let tn = Instant::now();
    let results: Vec<anyhow::Result<u64>> = std::thread::scope(|s| {
        let handles: Vec<_> = rays.chunks(chunk).map(|c| s.spawn(move || cast_all(c))).collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_else(|_| Err(anyhow::anyhow!("CPU cast thread panicked"))))
            .collect()
    });
    let cpun_s = tn.elapsed().as_secs_f64();
    let cpun_iters: u64 = results.into_iter().sum::<anyhow::Result<u64>>()?;
    if cpun_iters != cpu_iters {
        bail!("CPU casts disagree between 1 and {threads} threads");
    }

    super::validation_clean(&ctx)?;
    let info = ctx.info();
    let primary_rate: Vec<f64> = timings.iter().map(|t| mrays(pixels, t.primary_trace_ms)).collect();
    let timing = timing_json(&timings, &beam_timings, pixels);
    let report = serde_json::json!({
        "bench_version": 1,
        "kind": "octree",
        "provenance": Provenance::collect(Some(ctx.validation_enabled())),
        "timing": timing,
        "device": info.name,
        "driver": info.driver_name,
        "driver_info": info.driver_info,
        "subgroup_size": info.subgroup_size,
        "scene": octree.source,
        "depth": octree.depth,
        "nodes": octree.stats.nodes,
        "leaves": octree.stats.leaves,
        "size": [w, h],
        "camera": format!("eye={},{},{},target={},{},{},fov={}", settings.camera.eye.x, settings.camera.eye.y,
            settings.camera.eye.z, settings.camera.target.x, settings.camera.target.y, settings.camera.target.z,
            settings.camera.fov_deg),
        "contours": octree.has_contours,
        "iteration_cap": esvo::constants::MAX_RAYCAST_ITERATIONS,
        "beam_pass": {
            "default": true,
            "coarse_ms": beam_coarse_ms,
            "primary_trace_ms": beam_primary_ms,
            "primary_mrays_per_s": mrays(pixels, beam_coarse_ms + beam_primary_ms),
            "iterations_per_ray": beam_iter,
            "frame_gpu_ms": beam_frame_ms,
            "same_hit_voxel_fraction": same_voxel,
        },
        "ray_order": "8x8 tiles, Morton inside",
        "warmup_frames": WARMUP,
        "timed_frames": args.frames,
        "build_s": build_s,
        "gpu": {
            "primary": { "rays": pixels, "hit_fraction": primary_hits as f64 / pixels, "trace_ms": primary_ms,
                         "mrays_per_s": mrays(pixels, primary_ms), "iterations_per_ray": prim_iter,
                         "simd_efficiency": simd_p },
            "shadow": { "rays": shadow_n, "trace_ms": shadow_ms, "mrays_per_s": mrays(shadow_n as f64, shadow_ms),
                        "iterations_per_ray": shadow_iter, "simd_efficiency": simd_s },
            "ao": { "rays_per_hit": args.ao_rays, "rays": ao_n, "trace_ms": ao_ms,
                    "mrays_per_s": mrays(ao_n as f64, ao_ms), "iterations_per_ray": ao_iter,
                    "simd_efficiency": simd_a },
            "frame": {
                "gpu_ms": frame_ms,
                "wall_ms": wall_per_frame * 1e3,
                "raygen_ms": m(|t| t.raygen_ms),
                "secondary_ms": m(|t| t.secondary_ms),
                "shade_ms": m(|t| t.shade_ms),
                "all_rays_mrays_per_s": mrays(pixels + shadow_n as f64 + ao_n as f64, frame_ms),
            },
        },
        "cpu_reference": {
            "rays": rays.len(),
            "iterations_per_ray": cpu_iters as f64 / rays.len() as f64,
            "single_thread_mrays_per_s": rays.len() as f64 / cpu1_s / 1e6,
            "threads": threads,
            "all_threads_mrays_per_s": rays.len() as f64 / cpun_s / 1e6,
        },
    });
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        outln!("device: {} (subgroup size {})", info.name, info.subgroup_size);
        outln!(
            "scene: {} depth {}, {}x{}, {} timed frames after {WARMUP} warm-up",
            octree.source,
            octree.depth,
            w,
            h,
            args.frames
        );
        outln!("primary: {:.2} Mrays/s trace-only ({primary_ms:.2} ms), {prim_iter:.1} iterations/ray, SIMD-{w_sg} efficiency {simd_p:.2}, {:.1}% hit", mrays(pixels, primary_ms), 100.0 * primary_hits as f64 / pixels);
        outln!(
            "shadow:  {:.2} Mrays/s ({shadow_n} rays, {shadow_ms:.2} ms), {shadow_iter:.1} iterations/ray",
            mrays(shadow_n as f64, shadow_ms)
        );
        outln!(
            "ao:      {:.2} Mrays/s ({ao_n} rays, {ao_ms:.2} ms), {ao_iter:.1} iterations/ray",
            mrays(ao_n as f64, ao_ms)
        );
        outln!("frame:   {frame_ms:.2} ms GPU (wall {:.2} ms incl. submit)", wall_per_frame * 1e3);
        if let (Some(p), Some(f)) =
            (Summary::of(&primary_rate), Summary::of(&timings.iter().map(|t| t.total_ms).collect::<Vec<_>>()))
        {
            outln!(
                "spread over the timed frames: primary {}; frame {}",
                p.display(" Mrays/s"),
                f.display(" ms")
            );
        }
        outln!(
            "beam pre-pass (on by default in render): primary {:.2} Mrays/s incl. coarse pass ({beam_coarse_ms:.2} + {beam_primary_ms:.2} ms), {beam_iter:.1} iterations/ray, frame {beam_frame_ms:.2} ms, same voxel {:.4}",
            mrays(pixels, beam_coarse_ms + beam_primary_ms),
            same_voxel
        );
        outln!(
            "cpu reference: {:.2} Mrays/s single thread, {:.2} Mrays/s on {threads} threads",
            rays.len() as f64 / cpu1_s / 1e6,
            rays.len() as f64 / cpun_s / 1e6
        );
    }
    Ok(())
}
