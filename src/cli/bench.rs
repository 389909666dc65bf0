//! `esvo bench [FILE | --scene NAME] [--size WxH] [--json] [--depth N] [--frames K]
//! [--camera SPEC | --camera-set SET | --camera-path FILE]`: GPU ray throughput per ray type
//! and frame time, with the CPU reference cast on the same primary rays in the same run
//! (spec §8.2, scaled down: a few warm-up frames, then K timed ones), for each camera and
//! over the whole camera set.

use super::dag::{load_any, AnyScene};
use super::render::{gpu_context, parse_size, CameraArgs, SceneArgs};
use anyhow::bail;
use clap::Args;
use esvo::format::raycast::{cast_ray, CastOptions, Ray};
use esvo::format::ValidOctree;
use esvo::gpu::GpuContext;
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
    #[command(flatten)]
    pub cameras: CameraArgs,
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
/// Returned as (used, issued) lane iterations, so that camera sets add up.
fn simd_lanes(hits: &[TraceHit], width: usize) -> (u64, u64) {
    let (mut used, mut issued) = (0u64, 0u64);
    for group in hits.chunks(width.max(1)) {
        used += group.iter().map(|h| h.iterations as u64).sum::<u64>();
        issued += group.iter().map(|h| h.iterations as u64).max().unwrap_or(0) * width as u64;
    }
    (used, issued)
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

/// The figures of one ray type over one camera (or added over a set).
#[derive(Clone, Copy, Default)]
struct RayFigures {
    /// Rays traced (non-empty slots).
    rays: u64,
    iterations: u64,
    simd_used: u64,
    simd_issued: u64,
}

impl RayFigures {
    fn of(hits: &[TraceHit], subgroup: usize) -> Self {
        let used: Vec<&TraceHit> = hits.iter().filter(|h| h.iterations > 0).collect();
        let (simd_used, simd_issued) = simd_lanes(hits, subgroup);
        RayFigures {
            rays: used.len() as u64,
            iterations: used.iter().map(|h| h.iterations as u64).sum(),
            simd_used,
            simd_issued,
        }
    }
    fn add(self, o: Self) -> Self {
        RayFigures {
            rays: self.rays + o.rays,
            iterations: self.iterations + o.iterations,
            simd_used: self.simd_used + o.simd_used,
            simd_issued: self.simd_issued + o.simd_issued,
        }
    }
    fn per_ray(&self) -> f64 {
        self.iterations as f64 / self.rays.max(1) as f64
    }
    fn simd(&self) -> f64 {
        self.simd_used as f64 / self.simd_issued.max(1) as f64
    }
}

/// What the run of one camera measured.
struct CameraRun {
    camera: Camera,
    timings: Vec<FrameTimings>,
    beam: Vec<FrameTimings>,
    /// Wall time of the single-pass frames (warm-up and timed).
    wall_s: f64,
    pixels: u64,
    primary_hits: u64,
    primary: RayFigures,
    shadow: RayFigures,
    ao: RayFigures,
    beam_primary: RayFigures,
    /// Pixels whose hit voxel is the same with and without the beam pre-pass.
    same_voxel: u64,
    cpu_rays: u64,
    cpu_iterations: u64,
    cpu1_s: f64,
    cpun_s: f64,
}

/// Field by field sum of two frames' pass times (the time of a camera set's frames).
fn add_timings(a: &FrameTimings, b: &FrameTimings) -> FrameTimings {
    FrameTimings {
        beam_ms: a.beam_ms + b.beam_ms,
        raygen_ms: a.raygen_ms + b.raygen_ms,
        primary_trace_ms: a.primary_trace_ms + b.primary_trace_ms,
        secondary_ms: a.secondary_ms + b.secondary_ms,
        shadow_trace_ms: a.shadow_trace_ms + b.shadow_trace_ms,
        ao_trace_ms: a.ao_trace_ms + b.ao_trace_ms,
        shade_ms: a.shade_ms + b.shade_ms,
        total_ms: a.total_ms + b.total_ms,
    }
}

/// Timed frame r of the set: frame r of every camera, added.
fn set_timings(runs: &[&CameraRun], pick: fn(&CameraRun) -> &Vec<FrameTimings>) -> Vec<FrameTimings> {
    let frames = runs.iter().map(|r| pick(r).len()).min().unwrap_or(0);
    (0..frames)
        .map(|f| runs.iter().fold(FrameTimings::default(), |acc, r| add_timings(&acc, &pick(r)[f])))
        .collect()
}

/// Warm-up and timed frames with and without the beam pre-pass, the hit records, and the
/// CPU reference cast on the same primary rays (pixel order, 1 thread and all cores).
fn measure(
    ctx: &GpuContext,
    scene: &GpuScene,
    renderer: &mut Renderer,
    octree: &ValidOctree,
    settings: &FrameSettings,
    frames: u32,
    (w, h): (u32, u32),
) -> anyhow::Result<CameraRun> {
    let t_wall = Instant::now();
    let timings = renderer.time_frames(scene, settings, WARMUP, frames)?;
    let wall_s = t_wall.elapsed().as_secs_f64();
    let subgroup = ctx.info().subgroup_size.max(1) as usize;
    let primary = records(ctx.read_buffer(renderer.primary_hits_buffer())?);
    let shadow = records(ctx.read_buffer(renderer.shadow_hits_buffer())?);
    let ao_all = records(ctx.read_buffer(renderer.ao_hits_buffer())?);
    let ao_len = ((renderer.ray_count() * settings.lighting.ao_rays) as usize).min(ao_all.len());

    // The same frames with the beam pre-pass (§8.4); its time counts as primary time.
    let beam_settings = FrameSettings { beam: true, ..*settings };
    let beam = renderer.time_frames(scene, &beam_settings, WARMUP, frames)?;
    let beam_primary = records(ctx.read_buffer(renderer.primary_hits_buffer())?);
    let same_voxel = primary
        .iter()
        .zip(&beam_primary)
        .filter(|(a, b)| {
            a.hit() == b.hit() && (!a.hit() || (a.node, a.child, a.scale) == (b.node, b.child, b.scale))
        })
        .count() as u64;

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
    let cpu_iterations = cast_all(&rays)?;
    let cpu1_s = t1.elapsed().as_secs_f64();
    let threads = cpu_threads();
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
    if results.into_iter().sum::<anyhow::Result<u64>>()? != cpu_iterations {
        bail!("CPU casts disagree between 1 and {threads} threads");
    }
    Ok(CameraRun {
        camera: settings.camera,
        timings,
        beam,
        wall_s,
        pixels: (w as u64) * (h as u64),
        primary_hits: primary.iter().filter(|h| h.hit()).count() as u64,
        primary: RayFigures::of(&primary, subgroup),
        shadow: RayFigures::of(&shadow, subgroup),
        ao: RayFigures::of(&ao_all[..ao_len], subgroup),
        beam_primary: RayFigures::of(&beam_primary, subgroup),
        same_voxel,
        cpu_rays: rays.len() as u64,
        cpu_iterations,
        cpu1_s,
        cpun_s,
    })
}

fn cpu_threads() -> usize {
    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
}

fn mrays(n: f64, ms: f64) -> f64 {
    if ms > 0.0 {
        n / (ms * 1e-3) / 1e6
    } else {
        0.0
    }
}

/// `timing`, `beam_pass`, `gpu` and `cpu_reference` of one camera or, added up, of a set
/// (docs/schemas/bench.schema.json): times are medians over the timed frames of the set
/// (frame r of every camera added), rays and iterations are totals.
fn figures_json(runs: &[&CameraRun], ao_rays: u32) -> serde_json::Value {
    let timings = set_timings(runs, |r| &r.timings);
    let beam = set_timings(runs, |r| &r.beam);
    let total = |f: fn(&CameraRun) -> RayFigures| runs.iter().fold(RayFigures::default(), |a, r| a.add(f(r)));
    let sum = |f: fn(&CameraRun) -> f64| runs.iter().map(|r| f(r)).sum::<f64>();
    let (primary, shadow, ao, beam_primary) =
        (total(|r| r.primary), total(|r| r.shadow), total(|r| r.ao), total(|r| r.beam_primary));
    let pixels = sum(|r| r.pixels as f64);
    let m = |f: fn(&FrameTimings) -> f64| median(timings.iter().map(f).collect());
    let mb = |f: fn(&FrameTimings) -> f64| median(beam.iter().map(f).collect());
    let (primary_ms, shadow_ms, ao_ms, frame_ms) =
        (m(|t| t.primary_trace_ms), m(|t| t.shadow_trace_ms), m(|t| t.ao_trace_ms), m(|t| t.total_ms));
    let (beam_coarse_ms, beam_primary_ms, beam_frame_ms) =
        (mb(|t| t.beam_ms), mb(|t| t.primary_trace_ms), mb(|t| t.total_ms));
    let frames_run = runs.first().map_or(1, |r| r.timings.len()) as f64 + WARMUP as f64;
    let cpu_rays = sum(|r| r.cpu_rays as f64);
    let (shadow_n, ao_n) = (shadow.rays as f64, ao.rays as f64);
    serde_json::json!({
        "timing": timing_json(&timings, &beam, pixels),
        "beam_pass": {
            "default": true,
            "coarse_ms": beam_coarse_ms,
            "primary_trace_ms": beam_primary_ms,
            "primary_mrays_per_s": mrays(pixels, beam_coarse_ms + beam_primary_ms),
            "iterations_per_ray": beam_primary.per_ray(),
            "frame_gpu_ms": beam_frame_ms,
            "same_hit_voxel_fraction": sum(|r| r.same_voxel as f64) / pixels.max(1.0),
        },
        "gpu": {
            "primary": { "rays": pixels, "hit_fraction": sum(|r| r.primary_hits as f64) / pixels.max(1.0),
                         "trace_ms": primary_ms, "mrays_per_s": mrays(pixels, primary_ms),
                         "iterations_per_ray": primary.per_ray(), "simd_efficiency": primary.simd() },
            "shadow": { "rays": shadow_n, "trace_ms": shadow_ms, "mrays_per_s": mrays(shadow_n, shadow_ms),
                        "iterations_per_ray": shadow.per_ray(), "simd_efficiency": shadow.simd() },
            "ao": { "rays_per_hit": ao_rays, "rays": ao_n, "trace_ms": ao_ms,
                    "mrays_per_s": mrays(ao_n, ao_ms), "iterations_per_ray": ao.per_ray(),
                    "simd_efficiency": ao.simd() },
            "frame": {
                "gpu_ms": frame_ms,
                "wall_ms": sum(|r| r.wall_s) / frames_run * 1e3,
                "raygen_ms": m(|t| t.raygen_ms),
                "secondary_ms": m(|t| t.secondary_ms),
                "shade_ms": m(|t| t.shade_ms),
                "all_rays_mrays_per_s": mrays(pixels + shadow_n + ao_n, frame_ms),
            },
        },
        "cpu_reference": {
            "rays": cpu_rays,
            "iterations_per_ray": sum(|r| r.cpu_iterations as f64) / cpu_rays.max(1.0),
            "single_thread_mrays_per_s": cpu_rays / sum(|r| r.cpu1_s).max(1e-12) / 1e6,
            "threads": cpu_threads(),
            "all_threads_mrays_per_s": cpu_rays / sum(|r| r.cpun_s).max(1e-12) / 1e6,
        },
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
    let plan = args.cameras.plan()?;
    let t_build = Instant::now();
    let (octree, default_camera) = match load_any(&args.scene)? {
        (AnyScene::Octree(o), cam) => (*o, cam),
        (AnyScene::Dag(d), cam) => {
            let build_s = t_build.elapsed().as_secs_f64();
            let cameras = plan.cameras(cam)?;
            let [camera] = cameras[..] else {
                bail!("--camera-set/--camera-path: the SVDAG bench measures one camera (an octree measures sets)");
            };
            return super::dag::bench(args, global, &d, camera, (w, h), build_s);
        }
    };
    let build_s = t_build.elapsed().as_secs_f64();
    let cameras = plan.cameras(default_camera)?;
    let ctx = gpu_context(global)?;
    let scene = GpuScene::upload(&ctx, &octree)?;
    let mut settings = FrameSettings::new(cameras[0]);
    settings.shading = ShadingMode::Full;
    settings.lighting.ao_rays = args.ao_rays;
    settings.lod_scale = args.lod_scale;
    // The single-pass run first (spec §8.2 reports both), then the beam pre-pass run.
    settings.beam = false;
    let mut renderer = Renderer::new(&ctx, &scene, w, h, args.ao_rays)?;
    let mut runs = Vec::with_capacity(cameras.len());
    for camera in &cameras {
        settings.camera = *camera;
        runs.push(measure(&ctx, &scene, &mut renderer, &octree, &settings, args.frames, (w, h))?);
    }
    super::validation_clean(&ctx)?;

    let all: Vec<&CameraRun> = runs.iter().collect();
    let per_camera: Vec<serde_json::Value> = runs
        .iter()
        .enumerate()
        .map(|(k, r)| {
            let mut v = figures_json(&[r], args.ao_rays);
            v["index"] = k.into();
            v["camera"] = r.camera.to_spec().into();
            v
        })
        .collect();
    let info = ctx.info();
    let mut report = serde_json::json!({
        "bench_version": 2,
        "kind": "octree",
        "provenance": Provenance::collect(Some(ctx.validation_enabled())),
        "device": info.name,
        "driver": info.driver_name,
        "driver_info": info.driver_info,
        "subgroup_size": info.subgroup_size,
        "scene": octree.source,
        "depth": octree.depth,
        "nodes": octree.stats.nodes,
        "leaves": octree.stats.leaves,
        "size": [w, h],
        "camera": cameras[0].to_spec(),
        "camera_source": plan.source.name(),
        "contours": octree.has_contours,
        "iteration_cap": esvo::constants::MAX_RAYCAST_ITERATIONS,
        "ray_order": "8x8 tiles, Morton inside",
        "warmup_frames": WARMUP,
        "timed_frames": args.frames,
        "build_s": build_s,
        "cameras": per_camera,
    });
    // The headline figures are the aggregate over the camera set (one camera: its own).
    if let (Some(obj), serde_json::Value::Object(agg)) =
        (report.as_object_mut(), figures_json(&all, args.ao_rays))
    {
        obj.extend(agg);
    }
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    let f = |path: &str| report.pointer(path).and_then(|v| v.as_f64()).unwrap_or(f64::NAN);
    outln!("device: {} (subgroup size {})", info.name, info.subgroup_size);
    outln!(
        "scene: {} depth {}, {}x{}, {} timed frames after {WARMUP} warm-up, {} camera{} ({})",
        octree.source,
        octree.depth,
        w,
        h,
        args.frames,
        cameras.len(),
        if cameras.len() == 1 { "" } else { "s" },
        plan.source.name()
    );
    if cameras.len() > 1 {
        outln!("figures over the whole set (frame r of every camera added); per camera in --json");
    }
    outln!(
        "primary: {:.2} Mrays/s trace-only ({:.2} ms), {:.1} iterations/ray, SIMD-{} efficiency {:.2}, {:.1}% hit",
        f("/gpu/primary/mrays_per_s"),
        f("/gpu/primary/trace_ms"),
        f("/gpu/primary/iterations_per_ray"),
        info.subgroup_size,
        f("/gpu/primary/simd_efficiency"),
        100.0 * f("/gpu/primary/hit_fraction")
    );
    outln!(
        "shadow:  {:.2} Mrays/s ({} rays, {:.2} ms), {:.1} iterations/ray",
        f("/gpu/shadow/mrays_per_s"),
        f("/gpu/shadow/rays"),
        f("/gpu/shadow/trace_ms"),
        f("/gpu/shadow/iterations_per_ray")
    );
    outln!(
        "ao:      {:.2} Mrays/s ({} rays, {:.2} ms), {:.1} iterations/ray",
        f("/gpu/ao/mrays_per_s"),
        f("/gpu/ao/rays"),
        f("/gpu/ao/trace_ms"),
        f("/gpu/ao/iterations_per_ray")
    );
    outln!(
        "frame:   {:.2} ms GPU (wall {:.2} ms incl. submit)",
        f("/gpu/frame/gpu_ms"),
        f("/gpu/frame/wall_ms")
    );
    let set = set_timings(&all, |r| &r.timings);
    let pixels = (w as f64) * (h as f64) * cameras.len() as f64;
    let primary_rate: Vec<f64> = set.iter().map(|t| mrays(pixels, t.primary_trace_ms)).collect();
    if let (Some(p), Some(fr)) =
        (Summary::of(&primary_rate), Summary::of(&set.iter().map(|t| t.total_ms).collect::<Vec<_>>()))
    {
        outln!(
            "spread over the timed frames: primary {}; frame {}",
            p.display(" Mrays/s"),
            fr.display(" ms")
        );
    }
    outln!(
        "beam pre-pass (on by default in render): primary {:.2} Mrays/s incl. coarse pass ({:.2} + {:.2} ms), {:.1} iterations/ray, frame {:.2} ms, same voxel {:.4}",
        f("/beam_pass/primary_mrays_per_s"),
        f("/beam_pass/coarse_ms"),
        f("/beam_pass/primary_trace_ms"),
        f("/beam_pass/iterations_per_ray"),
        f("/beam_pass/frame_gpu_ms"),
        f("/beam_pass/same_hit_voxel_fraction")
    );
    outln!(
        "cpu reference: {:.2} Mrays/s single thread, {:.2} Mrays/s on {} threads",
        f("/cpu_reference/single_thread_mrays_per_s"),
        f("/cpu_reference/all_threads_mrays_per_s"),
        cpu_threads()
    );
    if cameras.len() > 1 {
        for (k, c) in report["cameras"].as_array().into_iter().flatten().enumerate() {
            let g = |p: &str| c.pointer(p).and_then(|v| v.as_f64()).unwrap_or(f64::NAN);
            outln!(
                "camera {k}: primary {:.2} Mrays/s, {:.1} iterations/ray, {:.1}% hit, frame {:.2} ms",
                g("/gpu/primary/mrays_per_s"),
                g("/gpu/primary/iterations_per_ray"),
                100.0 * g("/gpu/primary/hit_fraction"),
                g("/gpu/frame/gpu_ms")
            );
        }
    }
    Ok(())
}
