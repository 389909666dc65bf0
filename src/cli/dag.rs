//! SVDAG scenes in `esvo render`, `esvo bench` and `esvo cast` (spec §11): an SVDAG file
//! is recognised by its container (`dag::file::is_svdag`) and used exactly as an octree
//! file; `--svdag` builds a built-in scene as an SVDAG in memory.

use super::bench::{mean_iterations, median, records, BenchArgs, WARMUP};
use super::cast::{gpu_global, hit_position, to_json, to_text, with_provenance, CastArgs};
use super::render::{gpu_context, load_scene, SceneArgs};
use anyhow::{bail, Context};
use esvo::dag::trace::DagCastResult;
use esvo::dag::Svdag;
use esvo::format::raycast::{
    voxel_coords, world_ray, CastOptions, CastResult, Footprint, Ray, WorldHit, WorldRayMapping,
};
use esvo::format::ValidOctree;
use esvo::gpu::GpuContext;
use esvo::render::{
    Camera, DagTracer, FrameSettings, FrameTimings, GpuRay, GpuScene, RayGen, Renderer, ShadingMode, TraceHit,
};
use std::time::Instant;

/// An octree or an SVDAG, as loaded or built.
pub enum AnyScene {
    Octree(Box<ValidOctree>),
    Dag(Svdag),
}

impl AnyScene {
    /// Levels below the root.
    pub fn depth(&self) -> u32 {
        match self {
            AnyScene::Octree(o) => o.depth,
            AnyScene::Dag(d) => d.depth,
        }
    }

    /// The scene on the GPU (validated on the way: the octree by its type, the DAG by
    /// `GpuScene::upload_dag`).
    pub fn upload(&self, ctx: &GpuContext) -> anyhow::Result<GpuScene> {
        Ok(match self {
            AnyScene::Octree(o) => GpuScene::upload(ctx, &**o)?,
            AnyScene::Dag(d) => GpuScene::upload_dag(ctx, d)?,
        })
    }
}

/// The camera of a file built from a built-in scene (its framing), else an overview.
fn camera_for(source: &str, depth: u32, cube: esvo::format::Cube) -> Camera {
    match esvo::scene::by_name(source, depth) {
        Ok(scene) if scene.cube() == cube => scene.camera(),
        _ => Camera::overview(cube),
    }
}

/// FILE as an octree or an SVDAG, or the built-in scene (as an SVDAG with `--svdag`).
pub fn load_any(args: &SceneArgs) -> anyhow::Result<(AnyScene, Camera)> {
    if let Some(file) = &args.file {
        if args.svdag {
            bail!("--svdag applies to built-in scenes (an SVDAG file is recognised by itself)");
        }
        if esvo::dag::file::is_svdag(file) {
            if args.scene.is_some() {
                bail!("give either FILE or --scene, not both");
            }
            let f = esvo::dag::file::load_file(file)?;
            let cam = camera_for(&f.source, f.dag.depth, f.dag.cube);
            return Ok((AnyScene::Dag(f.dag), cam));
        }
    }
    if !args.svdag {
        let (octree, cam) = load_scene(args)?;
        return Ok((AnyScene::Octree(Box::new(octree)), cam));
    }
    let name = args.scene.as_deref().unwrap_or("default");
    let entry = esvo::scene::entry(name)?;
    let depth = args.depth.unwrap_or(entry.default_depth);
    let scene = esvo::scene::by_name(name, depth)?;
    let dag = esvo::dag::from_source(scene.as_ref(), scene.cube(), args.attributes, None)
        .with_context(|| format!("scene '{name}': SVDAG build failed"))?;
    Ok((AnyScene::Dag(dag), scene.camera()))
}

/// `esvo bench` on an SVDAG: the GPU passes as for an octree (beam off, then on), with the
/// CPU twin (`dag::trace`) on the same primary rays.
pub fn bench(
    args: &BenchArgs,
    global: &super::Global,
    dag: &Svdag,
    camera: Camera,
    (w, h): (u32, u32),
    build_s: f64,
) -> anyhow::Result<()> {
    let ctx = gpu_context(global)?;
    let scene = GpuScene::upload_dag(&ctx, dag)?;
    let mut settings = FrameSettings::new(camera);
    settings.shading = ShadingMode::Full;
    settings.lighting.ao_rays = args.ao_rays;
    settings.beam = false;
    let mut renderer = Renderer::new(&ctx, &scene, w, h, args.ao_rays)?;
    let timings: Vec<FrameTimings> = renderer.time_frames(&scene, &settings, WARMUP, args.frames)?;
    let m = |f: fn(&FrameTimings) -> f64| median(timings.iter().map(f).collect());
    let (primary_ms, shadow_ms, ao_ms, frame_ms) =
        (m(|t| t.primary_trace_ms), m(|t| t.shadow_trace_ms), m(|t| t.ao_trace_ms), m(|t| t.total_ms));
    let primary = records(ctx.read_buffer(renderer.primary_hits_buffer())?);
    let shadow = records(ctx.read_buffer(renderer.shadow_hits_buffer())?);
    let ao_all = records(ctx.read_buffer(renderer.ao_hits_buffer())?);
    let beam_settings = FrameSettings { beam: true, ..settings };
    let beam_timings = renderer.time_frames(&scene, &beam_settings, WARMUP, args.frames)?;
    let mb = |f: fn(&FrameTimings) -> f64| median(beam_timings.iter().map(f).collect());
    let (beam_coarse_ms, beam_primary_ms, beam_frame_ms) =
        (mb(|t| t.beam_ms), mb(|t| t.primary_trace_ms), mb(|t| t.total_ms));
    let pixels = (w * h) as f64;
    let ao = &ao_all[..(renderer.ray_count() * args.ao_rays) as usize];
    let (prim_iter, _) = mean_iterations(&primary);
    let (shadow_iter, shadow_n) = mean_iterations(&shadow);
    let (ao_iter, ao_n) = mean_iterations(ao);
    let primary_hits = primary.iter().filter(|h| h.hit()).count();
    let mrays = |n: f64, ms: f64| if ms > 0.0 { n / (ms * 1e-3) / 1e6 } else { 0.0 };

    // The CPU twin on the same primary rays (pixel order, one thread).
    let gen = RayGen::new(&settings.camera, &dag.cube, w, h);
    let rays: Vec<Ray> = (0..h)
        .flat_map(|j| (0..w).map(move |i| (i, j)))
        .map(|(i, j)| {
            let (o, d) = gen.ray(i, j);
            Ray { o, d, orig_sz: 0.0, dir_sz: gen.dir_sz }
        })
        .collect();
    let options = CastOptions { contours: false, ..CastOptions::default() };
    let t1 = Instant::now();
    let mut cpu_iters = 0u64;
    for r in &rays {
        cpu_iters += dag.cast(r, &options)?.iterations as u64;
    }
    let cpu1_s = t1.elapsed().as_secs_f64();
    super::validation_clean(&ctx)?;

    let info = ctx.info();
    let report = serde_json::json!({
        "bench_version": 2,
        "provenance": esvo::provenance::Provenance::collect(Some(ctx.validation_enabled())),
        "timing": super::bench::timing_json(&timings, &beam_timings, pixels),
        "device": info.name,
        "driver": info.driver_name,
        "driver_info": info.driver_info,
        "subgroup_size": info.subgroup_size,
        "kind": "svdag",
        "depth": dag.depth,
        "words": dag.words.len(),
        "leaves": dag.leaf_count,
        "size": [w, h],
        "iteration_cap": esvo::constants::MAX_RAYCAST_ITERATIONS,
        "warmup_frames": WARMUP,
        "timed_frames": args.frames,
        "build_s": build_s,
        "beam_pass": {
            "coarse_ms": beam_coarse_ms,
            "primary_trace_ms": beam_primary_ms,
            "primary_mrays_per_s": mrays(pixels, beam_coarse_ms + beam_primary_ms),
            "frame_gpu_ms": beam_frame_ms,
        },
        "gpu": {
            "primary": { "rays": pixels, "hit_fraction": primary_hits as f64 / pixels, "trace_ms": primary_ms,
                         "mrays_per_s": mrays(pixels, primary_ms), "iterations_per_ray": prim_iter },
            "shadow": { "rays": shadow_n, "trace_ms": shadow_ms, "mrays_per_s": mrays(shadow_n as f64, shadow_ms),
                        "iterations_per_ray": shadow_iter },
            "ao": { "rays": ao_n, "trace_ms": ao_ms, "mrays_per_s": mrays(ao_n as f64, ao_ms),
                    "iterations_per_ray": ao_iter },
            "frame": { "gpu_ms": frame_ms },
        },
        "cpu_reference": {
            "rays": rays.len(),
            "iterations_per_ray": cpu_iters as f64 / rays.len().max(1) as f64,
            "single_thread_mrays_per_s": rays.len() as f64 / cpu1_s / 1e6,
        },
    });
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    outln!("device: {} (subgroup size {})", info.name, info.subgroup_size);
    outln!(
        "SVDAG: depth {}, {} words, {} leaves, {w}x{h}, {} timed frames after {WARMUP} warm-up",
        dag.depth,
        dag.words.len(),
        dag.leaf_count,
        args.frames
    );
    outln!(
        "primary: {:.2} Mrays/s trace-only ({primary_ms:.2} ms), {prim_iter:.1} iterations/ray, {:.1}% hit",
        mrays(pixels, primary_ms),
        100.0 * primary_hits as f64 / pixels
    );
    outln!("shadow:  {:.2} Mrays/s ({shadow_n} rays, {shadow_ms:.2} ms)", mrays(shadow_n as f64, shadow_ms));
    outln!("ao:      {:.2} Mrays/s ({ao_n} rays, {ao_ms:.2} ms)", mrays(ao_n as f64, ao_ms));
    outln!("frame:   {frame_ms:.2} ms GPU");
    outln!(
        "beam pre-pass: primary {:.2} Mrays/s incl. coarse pass ({beam_coarse_ms:.2} + {beam_primary_ms:.2} ms), frame {beam_frame_ms:.2} ms",
        mrays(pixels, beam_coarse_ms + beam_primary_ms)
    );
    outln!("cpu twin: {:.2} Mrays/s single thread", rays.len() as f64 / cpu1_s / 1e6);
    Ok(())
}

/// The world-space view of a DAG cast (as `Octree::world_hit`; `node` is the leaf index).
fn world_hit(dag: &Svdag, mapping: &WorldRayMapping, r: DagCastResult) -> WorldHit {
    let octree = CastResult {
        hit: r.hit,
        t: r.t,
        pos: r.pos,
        node: r.leaf,
        child: r.child,
        scale: r.scale,
        iterations: r.iterations,
        counters: r.counters,
    };
    if !r.hit {
        return WorldHit {
            hit: false,
            t: f32::INFINITY,
            position: [f32::NAN; 3],
            voxel: [0; 3],
            level: 0,
            octree,
        };
    }
    WorldHit {
        hit: true,
        t: (r.t as f64 * mapping.world_per_t) as f32,
        position: dag.cube.to_world(r.pos),
        voxel: voxel_coords(r.pos, r.scale),
        level: 23 - r.scale,
        octree,
    }
}

/// `esvo cast` on an SVDAG file: the CPU twin, or the `dag_trace` kernel with `--device`.
pub fn cast(
    args: &CastArgs,
    global: &super::Global,
    origin: [f32; 3],
    dir: [f32; 3],
    gpu: bool,
) -> anyhow::Result<()> {
    let dag = esvo::dag::file::load(&args.file)?;
    let cannot = || format!("{}: cannot cast this ray", args.file.display());
    let mapping =
        world_ray(&dag.cube, origin, dir, Footprint::pixels(args.lod_scale)).with_context(cannot)?;
    let ray = mapping.ray;
    let mut validation = None;
    let r = if !gpu {
        dag.cast(&ray, &CastOptions { contours: false, ..CastOptions::default() }).with_context(cannot)?
    } else {
        let global = gpu_global(global);
        let ctx = gpu_context(&global)?;
        let scene = GpuScene::upload_dag(&ctx, &dag)?;
        let tracer = DagTracer::new(&ctx)?;
        let records = tracer.trace(&ctx, &scene, &[GpuRay::new(ray.o, ray.d, ray.orig_sz, ray.dir_sz)])?;
        super::validation_clean(&ctx)?;
        validation = Some(ctx.validation_enabled());
        let h = TraceHit::from_record(records[0]);
        DagCastResult {
            hit: h.hit(),
            t: h.t,
            pos: hit_position(&ray, &h),
            leaf: h.node,
            child: h.child,
            scale: h.scale,
            iterations: h.iterations,
            counters: Default::default(),
        }
    };
    let hit = world_hit(&dag, &mapping, r);
    outln!(
        "{}",
        if args.json { with_provenance(to_json(&hit), validation).to_string() } else { to_text(&hit) }
    );
    Ok(())
}
