//! `esvo compare [SCENE|MODEL ...] --depths 8,10 --structures LIST --rays LIST --size WxH
//! --passes K -o DIR`: the structure comparison of docs/COMPARE.md. Every structure is built
//! from the same voxel set, traced with the same rays (primary rays of the scene's camera,
//! secondary rays from the ESVO primary hits) and judged against the ESVO CPU reference.
//! Writes DIR/compare.json (docs/schemas/compare.schema.json), DIR/compare.csv and
//! DIR/pareto.png, and prints a table.

use super::render::parse_size;
use super::source::{self, ModelArgs, ModelBuild};
use anyhow::{bail, Context};
use clap::Args;
use esvo::dag::Svdag;
use esvo::format::raycast::{cast_ray, CastOptions, Ray};
use esvo::format::{self, AttributeMode, BuildOptions, Octree};
use esvo::profile::rays::{primary_rays, secondary_rays_cpu};
use esvo::profile::RayType;
use esvo::render::cpu::entered_face;
use esvo::render::structures::{
    timed_passes, BrickmapTracer, GpuBrickmap, GpuGrid, GpuRevelles, GpuVdb, GridTracer, RevellesTracer,
    VdbTracer,
};
use esvo::render::{DagTracer, GpuRay, GpuScene, Lighting, TraceHit, Tracer};
use esvo::scene::Camera;
use esvo::stats::Summary;
use esvo::structures::compare::{
    apply_edits_undoable, judge, random_edits, simd_efficiency, undo_edits, voxel_set_of, Edit, SvdagTrace,
    Verdict, T_TOL,
};
use esvo::structures::grid::DEFAULT_MEMORY_LIMIT;
use esvo::structures::vdb::Vdb;
use esvo::structures::{cast_revelles, Brickmap, DenseGrid, EsvoLoop, Hit, Revelles, Traversal};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Version of compare.json (docs/schemas/compare.schema.json).
const COMPARE_VERSION: u32 = 2;
/// Warp widths of the SIMD efficiency figures.
const SIMD_WIDTHS: [usize; 2] = [8, 32];
/// Seed of the random edits (the same edits for every structure and run).
const EDIT_SEED: u64 = 0x5EED_0014;
/// Seed of the secondary rays' hemisphere samples.
const RAY_SEED: u32 = 1;
/// Default `--case-memory-limit` (MiB).
const DEFAULT_CASE_MEMORY_LIMIT_MIB: u64 = 4096;
/// Estimated peak bytes of a case per voxel: the voxel set (32 bytes a voxel), the octree
/// with its attributes, the structures and, with `--device gpu`, their device copies.
const CASE_BYTES_PER_VOXEL: f64 = 64.0;
/// Voxels gained per level when a case's count is extrapolated from a smaller depth: a
/// surface's voxels grow 4× a level (a solid's 8×: the growth measured between two depths
/// of the run is used where there are two).
const SURFACE_GROWTH: f64 = 4.0;

#[derive(Args, Debug)]
#[command(
    after_help = "Structures: esvo, revelles, grid, brickmap, vdb, svdag. Ray types: primary, shadow, \
                  ao, diffuse. Inputs: built-in scene names (see `esvo build --help`) or models \
                  (meshes, point clouds, voxel models), each built at every depth. --device cpu (the \
                  default) times the CPU traversals; --device gpu times every structure's GPU \
                  kernel as well (gpu_* columns) and judges its records too."
)]
pub struct CompareArgs {
    /// Built-in scenes or model files.
    #[arg(value_name = "SCENE|MODEL", default_value = "default")]
    pub inputs: Vec<String>,
    /// Comma-separated depths (levels below the root).
    #[arg(long, default_value = "8,10")]
    pub depths: String,
    /// Comma-separated structures.
    #[arg(long, default_value = "esvo,revelles,grid,brickmap,vdb,svdag")]
    pub structures: String,
    /// Comma-separated ray types.
    #[arg(long, default_value = "primary,shadow,diffuse")]
    pub rays: String,
    /// Primary rays: one per pixel of a WxH image of the input's camera.
    #[arg(long, default_value = "320x240")]
    pub size: String,
    /// Primary rays at one depth instead of --size (repeatable), e.g. `--size-at 12=80x60`:
    /// deep cases trace slowly through the grids, and one run can still cover every depth.
    #[arg(long = "size-at", value_name = "DEPTH=WxH")]
    pub size_at: Vec<String>,
    /// Timed passes over the rays per structure and ray type (interleaved across structures).
    #[arg(long, default_value_t = 5)]
    pub passes: u32,
    /// Random voxel edits of the edit-cost figure.
    #[arg(long, default_value_t = 10_000)]
    pub edits: usize,
    /// Memory limit of one structure in MiB: a structure that would need more is a row that
    /// says so.
    #[arg(long = "memory-limit", value_name = "MIB", default_value_t = DEFAULT_MEMORY_LIMIT >> 20)]
    pub memory_limit: u64,
    /// Memory limit of one input at one depth in MiB (its voxel set, octree and structures,
    /// estimated from its voxels at the last smaller depth of the run): a case estimated
    /// over it is not built, and each of its structures is a row that says so.
    #[arg(long = "case-memory-limit", value_name = "MIB", default_value_t = DEFAULT_CASE_MEMORY_LIMIT_MIB)]
    pub case_memory_limit: u64,
    /// Output folder (created when missing).
    #[arg(short = 'o', long = "out")]
    pub out: PathBuf,
    #[command(flatten)]
    pub model: ModelArgs,
}

/// The structures compared.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    Esvo,
    Revelles,
    Grid,
    Brickmap,
    Vdb,
    Svdag,
}

impl Kind {
    const ALL: [Kind; 6] = [Kind::Esvo, Kind::Revelles, Kind::Grid, Kind::Brickmap, Kind::Vdb, Kind::Svdag];

    fn name(self) -> &'static str {
        match self {
            Kind::Esvo => "esvo",
            Kind::Revelles => "revelles",
            Kind::Grid => "grid",
            Kind::Brickmap => "brickmap",
            Kind::Vdb => "vdb",
            Kind::Svdag => "svdag",
        }
    }

    fn parse(s: &str) -> anyhow::Result<Kind> {
        Kind::ALL.into_iter().find(|k| k.name() == s.trim()).ok_or_else(|| {
            anyhow::anyhow!(
                "--structures: unknown structure '{s}' (esvo, revelles, grid, brickmap, vdb, svdag)"
            )
        })
    }
}

fn parse_list<T>(s: &str, what: &str, parse: impl Fn(&str) -> anyhow::Result<T>) -> anyhow::Result<Vec<T>> {
    let v: Vec<T> =
        s.split(',').map(str::trim).filter(|p| !p.is_empty()).map(parse).collect::<Result<_, _>>()?;
    if v.is_empty() {
        bail!("--{what}: empty list");
    }
    Ok(v)
}

/// One line of the report: a structure on one ray type (or, when it could not be built, a
/// line without ray figures that says why).
#[derive(Clone, Debug, Default, serde::Serialize)]
struct Row {
    input: String,
    depth: u32,
    structure: &'static str,
    /// `ok`, or `too_large` / `error` with `error` saying why.
    status: &'static str,
    error: Option<String>,
    voxels: u64,
    bytes: Option<u64>,
    bytes_per_voxel: Option<f64>,
    build_s: Option<f64>,
    /// `in_place` (the structure's own set/clear) or `rebuild` (edited voxel set, rebuilt).
    edit_kind: Option<&'static str>,
    edit_s: Option<f64>,
    ray_type: Option<&'static str>,
    rays: Option<u64>,
    hits: Option<u64>,
    cast_errors: Option<u64>,
    mrays_per_s: Option<Summary>,
    iterations_per_ray: Option<f64>,
    simd_efficiency_8: Option<f64>,
    simd_efficiency_32: Option<f64>,
    identical: Option<u64>,
    ties: Option<u64>,
    differs: Option<u64>,
    identical_percent: Option<f64>,
    agreeing_percent: Option<f64>,
    /// ESVO: stack writes per ray (the PUSHes not optimised away); Revelles: frames written
    /// per ray (every descent). Other structures keep no stack.
    stack_writes_per_ray: Option<f64>,
    /// Deepest stack any ray used (Revelles: frames; ESVO: the deepest hit level, its stack
    /// holding one entry per level).
    max_stack: Option<u32>,
    /// The GPU kernel (`--device gpu`): Mrays/s of its timestamped passes.
    gpu_mrays_per_s: Option<Summary>,
    gpu_iterations_per_ray: Option<f64>,
    gpu_identical: Option<u64>,
    gpu_ties: Option<u64>,
    gpu_differs: Option<u64>,
    gpu_agreeing_percent: Option<f64>,
    /// Why the GPU figures are missing (the kernel could not run this structure).
    gpu_error: Option<String>,
}

impl Row {
    /// A row without figures.
    fn empty() -> Self {
        Row { status: "ok", ..Default::default() }
    }
}

#[derive(serde::Serialize)]
struct Settings {
    inputs: Vec<String>,
    depths: Vec<u32>,
    structures: Vec<&'static str>,
    ray_types: Vec<&'static str>,
    size: [u32; 2],
    /// Depths whose primary rays come from another image size (`--size-at`).
    size_at: Vec<SizeAt>,
    passes: u32,
    edits: usize,
    memory_limit_bytes: u64,
    case_memory_limit_bytes: u64,
    simd_widths: [usize; 2],
    t_tolerance: f64,
    /// Clock of the CPU passes: `thread_run_time` or `wall` (GPU passes: timestamps).
    cpu_clock: &'static str,
}

/// One `--size-at DEPTH=WxH`.
#[derive(Clone, Copy, Debug, serde::Serialize)]
struct SizeAt {
    depth: u32,
    size: [u32; 2],
}

/// `DEPTH=WxH` of `--size-at`.
fn parse_size_at(s: &str) -> anyhow::Result<SizeAt> {
    let (depth, size) = s
        .split_once('=')
        .ok_or_else(|| anyhow::anyhow!("--size-at {s}: expected DEPTH=WxH, e.g. 12=80x60"))?;
    let depth: u32 =
        depth.trim().parse().map_err(|_| anyhow::anyhow!("--size-at {s}: '{depth}' is not a depth"))?;
    let (w, h) = parse_size(size.trim()).with_context(|| format!("--size-at {s}"))?;
    Ok(SizeAt { depth, size: [w, h] })
}

#[derive(serde::Serialize)]
struct Report {
    compare_version: u32,
    provenance: esvo::provenance::Provenance,
    device: &'static str,
    settings: Settings,
    rows: Vec<Row>,
}

pub fn run(args: &CompareArgs, global: &super::Global) -> anyhow::Result<()> {
    // `--device` names a Vulkan device elsewhere; here `cpu` (the default) or `gpu`. Only a
    // `--device` on the command line counts (ESVO_DEVICE picks devices for GPU commands).
    let device = if global.device_from_env { None } else { global.device.as_deref() };
    let on_gpu = match device.map(str::trim) {
        None | Some("cpu") => false,
        Some("gpu") => true,
        Some(other) => bail!("--device {other}: expected cpu or gpu (ESVO_DEVICE picks the Vulkan device)"),
    };
    let (width, height) = parse_size(&args.size)?;
    let mut depths: Vec<u32> = parse_list(&args.depths, "depths", |s| {
        let d: u32 = s.parse().map_err(|_| anyhow::anyhow!("--depths: '{s}' is not a depth"))?;
        if !(1..=format::MAX_DEPTH).contains(&d) {
            bail!("--depths: {d} is out of range (1..={})", format::MAX_DEPTH);
        }
        Ok(d)
    })?;
    // Ascending, so that a deep case's memory is estimated from the smaller depths before it.
    depths.sort_unstable();
    depths.dedup();
    let mut size_at: Vec<SizeAt> = Vec::new();
    for s in &args.size_at {
        let at = parse_size_at(s)?;
        if !depths.contains(&at.depth) {
            bail!("--size-at {s}: depth {} is not one of --depths", at.depth);
        }
        if size_at.iter().any(|a| a.depth == at.depth) {
            bail!("--size-at {s}: depth {} is given twice", at.depth);
        }
        size_at.push(at);
    }
    let mut kinds: Vec<Kind> = parse_list(&args.structures, "structures", Kind::parse)?;
    kinds.dedup();
    let ray_types: Vec<RayType> =
        parse_list(&args.rays, "rays", |s| s.parse::<RayType>().map_err(anyhow::Error::from))?;
    if args.passes == 0 || args.passes > 1000 {
        bail!("--passes {}: expected 1..=1000", args.passes);
    }
    if args.edits > 10_000_000 {
        bail!("--edits {}: at most 10000000", args.edits);
    }
    let limit = args.memory_limit.checked_mul(1 << 20).context("--memory-limit: too large")?;
    let case_limit = args.case_memory_limit.checked_mul(1 << 20).context("--case-memory-limit: too large")?;
    if args.out.exists() && !args.out.is_dir() {
        bail!("{}: exists and is not a folder", args.out.display());
    }
    // Every input is checked before the first (long) build.
    for input in &args.inputs {
        if esvo::scene::entry(input).is_err() && !Path::new(input).is_file() {
            bail!(
                "{input}: neither a built-in scene nor a file (scenes: {})",
                esvo::scene::names().join(", ")
            );
        }
    }
    let settings = Settings {
        inputs: args.inputs.clone(),
        depths: depths.clone(),
        structures: kinds.iter().map(|k| k.name()).collect(),
        ray_types: ray_types.iter().map(|t| t.name()).collect(),
        size: [width, height],
        size_at: size_at.clone(),
        passes: args.passes,
        edits: args.edits,
        memory_limit_bytes: limit,
        case_memory_limit_bytes: case_limit,
        simd_widths: SIMD_WIDTHS,
        t_tolerance: T_TOL,
        cpu_clock: cpu_clock_name(),
    };
    let gpu = if on_gpu {
        let ctx = super::render::gpu_context(&super::Global { device: None, ..global.clone() })?;
        let grid = GridTracer::new(&ctx)?;
        let brickmap = BrickmapTracer::new(&ctx)?;
        let vdb = VdbTracer::new(&ctx)?;
        let esvo = Tracer::with_contours(&ctx, false)?;
        let dag = DagTracer::new(&ctx)?;
        Some(GpuTimer { ctx, grid, brickmap, vdb, esvo, dag })
    } else {
        None
    };
    let mut rows = Vec::new();
    for input in &args.inputs {
        // (depth, voxels) of the cases of this input measured so far.
        let mut measured: Vec<(u32, u64)> = Vec::new();
        for &depth in &depths {
            if let Some(why) = case_too_large(input, depth, &measured, case_limit) {
                rows.extend(kinds.iter().map(|&k| refused_case_row(input, depth, k, &why)));
                continue;
            }
            let (octree, camera) = open_input(input, depth, &args.model)?;
            let [width, height] =
                size_at.iter().find(|a| a.depth == depth).map_or([width, height], |a| a.size);
            let case = Case { input, depth, kinds: &kinds, ray_types: &ray_types, width, height, limit };
            let case_rows = case.measure(octree, camera, args.passes, args.edits, gpu.as_ref())?;
            if let Some(peak) = peak_resident_bytes() {
                errln!(
                    "compare: {input} at depth {depth} done, peak resident memory so far {} MiB",
                    peak >> 20
                );
            }
            if let Some(r) = case_rows.first() {
                measured.push((depth, r.voxels));
            }
            rows.extend(case_rows);
        }
    }
    if let Some(g) = &gpu {
        super::validation_clean(&g.ctx)?;
    }
    let report = Report {
        compare_version: COMPARE_VERSION,
        provenance: esvo::provenance::Provenance::collect(gpu.as_ref().map(|g| g.ctx.validation_enabled())),
        device: if on_gpu { "gpu" } else { "cpu" },
        settings,
        rows,
    };
    print_table(&report.rows)?;
    write_outputs(&args.out, &report)
}

/// Why `input` at `depth` is not built: its voxels, extrapolated from the cases of the input
/// measured so far (`(depth, voxels)`, ascending), would need more than `limit` bytes.
/// `None` when it fits or nothing smaller was measured (the first depth is always built;
/// a model's build checks its own estimate, `--max-memory`).
fn case_too_large(input: &str, depth: u32, measured: &[(u32, u64)], limit: u64) -> Option<(String, u64)> {
    let &(d1, v1) = measured.last()?;
    let growth = match measured.iter().rev().nth(1) {
        Some(&(d0, v0)) if v0 > 0 && v1 > v0 => {
            ((v1 as f64 / v0 as f64).powf(1.0 / (d1 - d0) as f64)).min(8.0)
        }
        _ => SURFACE_GROWTH,
    };
    let voxels = v1 as f64 * growth.powi(depth.saturating_sub(d1) as i32);
    let bytes = voxels * CASE_BYTES_PER_VOXEL;
    (bytes > limit as f64).then(|| {
        let why = format!(
            "{input} at depth {depth}: about {voxels:.2e} voxels ({growth:.1}× a level from depth {d1}), \
             ~{:.0} MiB for the case ({CASE_BYTES_PER_VOXEL} B a voxel), over the --case-memory-limit of {} MiB",
            bytes / (1u64 << 20) as f64,
            limit >> 20
        );
        (why, voxels as u64)
    })
}

/// The process's peak resident memory (`VmHWM`), where Linux reports it.
fn peak_resident_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: u64 = line.trim_start_matches("VmHWM:").trim().trim_end_matches("kB").trim().parse().ok()?;
    Some(kib * 1024)
}

/// The row of a structure whose whole case was not built ([`case_too_large`]); `voxels`
/// is the estimate.
fn refused_case_row(input: &str, depth: u32, kind: Kind, (why, voxels): &(String, u64)) -> Row {
    Row {
        input: input.to_string(),
        depth,
        structure: kind.name(),
        status: "too_large",
        error: Some(why.clone()),
        voxels: *voxels,
        ..Row::empty()
    }
}

/// The octree of a scene or model at `depth`, and the camera its primary rays come from.
fn open_input(input: &str, depth: u32, model: &ModelArgs) -> anyhow::Result<(Octree, Camera)> {
    if let Ok(entry) = esvo::scene::entry(input) {
        let scene = esvo::scene::by_name(entry.name, depth)?;
        let options =
            BuildOptions { cube: scene.cube(), source_name: input.to_string(), ..Default::default() };
        let octree = format::build(scene.as_ref(), &options)
            .with_context(|| format!("scene '{input}' at depth {depth}: build failed"))?;
        return Ok((octree, scene.camera()));
    }
    let path = Path::new(input);
    if !source::is_model(path, model) {
        bail!(
            "{input}: not a model (compare builds scenes and models at each of --depths; accepted: {})",
            esvo::voxelize::ACCEPTED
        );
    }
    let request = ModelBuild { depth: Some(depth), model: model.clone(), ..Default::default() };
    let built = source::build_model(path, &request)?;
    let camera = Camera::overview(built.octree.cube);
    Ok((built.octree, camera))
}

/// The structure kernels on the GPU, timed with GPU timestamps.
struct GpuTimer {
    ctx: esvo::gpu::GpuContext,
    grid: GridTracer,
    brickmap: BrickmapTracer,
    vdb: VdbTracer,
    esvo: Tracer,
    dag: DagTracer,
}

/// A GPU kernel's answer for one ray: a structure record, or a G-buffer record of the
/// ESVO or DAG kernel (judged through its CPU twin, whose leaf it must name).
enum GpuAnswer {
    Structure(Hit),
    Record(TraceHit),
}

/// The structures of one case uploaded for their kernels (an upload the device refuses,
/// say over its largest buffer, is that structure's `gpu_error`).
struct GpuCase<'a> {
    timer: &'a GpuTimer,
    scene: GpuScene,
    dag: Option<Result<GpuScene, String>>,
    grid: Option<Result<GpuGrid, String>>,
    brickmap: Option<Result<GpuBrickmap, String>>,
    vdb: Option<Result<GpuVdb, String>>,
}

/// An upload's result, its error kept as the structure's `gpu_error`.
fn keep<T>(r: esvo::render::RenderResult<T>) -> Result<T, String> {
    r.map_err(|e| e.to_string())
}

/// An uploaded structure, or why it is not there.
fn uploaded<T>(slot: &Option<Result<T, String>>, kind: Kind) -> anyhow::Result<&T> {
    match slot {
        Some(Ok(t)) => Ok(t),
        Some(Err(e)) => bail!("{} upload: {e}", kind.name()),
        None => bail!("{} was not uploaded", kind.name()),
    }
}

impl<'a> GpuCase<'a> {
    fn upload(
        timer: &'a GpuTimer,
        octree: &Octree,
        dag: Option<&Svdag>,
        grid: Option<&DenseGrid>,
        map: Option<&Brickmap>,
        vdb: Option<&Vdb>,
    ) -> anyhow::Result<Self> {
        let ctx = &timer.ctx;
        Ok(GpuCase {
            timer,
            scene: GpuScene::upload(ctx, octree)?,
            dag: dag.map(|d| keep(GpuScene::upload_dag(ctx, d))),
            grid: grid.map(|g| keep(GpuGrid::upload(ctx, g))),
            brickmap: map.map(|m| keep(GpuBrickmap::upload(ctx, m))),
            vdb: vdb.map(|v| keep(GpuVdb::upload(ctx, v))),
        })
    }

    /// `kind`'s kernel on `rays`: the answers of the last pass and the seconds of every pass.
    fn trace(&self, kind: Kind, rays: &[Ray], passes: u32) -> anyhow::Result<(Vec<GpuAnswer>, Vec<f64>)> {
        let t = self.timer;
        let ctx = &t.ctx;
        let gpu_rays: Vec<GpuRay> = rays.iter().map(|r| GpuRay::new(r.o, r.d, 0.0, 0.0)).collect();
        let structure =
            |(hits, s): (Vec<Hit>, Vec<f64>)| (hits.into_iter().map(GpuAnswer::Structure).collect(), s);
        Ok(match kind {
            Kind::Grid => {
                structure(t.grid.trace_timed(ctx, uploaded(&self.grid, kind)?, &gpu_rays, passes)?)
            }
            Kind::Brickmap => {
                structure(t.brickmap.trace_timed(ctx, uploaded(&self.brickmap, kind)?, &gpu_rays, passes)?)
            }
            Kind::Vdb => structure(t.vdb.trace_timed(ctx, uploaded(&self.vdb, kind)?, &gpu_rays, passes)?),
            Kind::Revelles => {
                let tracer = RevellesTracer::new(ctx)?;
                structure(tracer.trace_timed(ctx, &GpuRevelles(&self.scene), &gpu_rays, passes)?)
            }
            Kind::Esvo | Kind::Svdag => {
                let scene = if kind == Kind::Esvo { &self.scene } else { uploaded(&self.dag, kind)? };
                let (words, s) = timed_passes(
                    ctx,
                    kind.name(),
                    &gpu_rays,
                    esvo::abi::HIT_BYTES,
                    passes,
                    |r, h| if kind == Kind::Esvo { t.esvo.bind(r, h) } else { t.dag.bind(r, h) },
                    |rec, set, n| {
                        if kind == Kind::Esvo {
                            t.esvo.record(rec, "esvo trace", scene, set, n)
                        } else {
                            t.dag.record(rec, "svdag trace", scene, set, n)
                        }
                    },
                )?;
                let records = words
                    .chunks_exact(4)
                    .map(|c| GpuAnswer::Record(TraceHit::unpack([c[0], c[1], c[2], c[3]])));
                (records.collect(), s)
            }
        })
    }
}

/// One input at one depth.
struct Case<'a> {
    input: &'a str,
    depth: u32,
    kinds: &'a [Kind],
    ray_types: &'a [RayType],
    width: u32,
    height: u32,
    limit: u64,
}

/// A structure built (or why not), with its build seconds.
struct Slot<'a> {
    kind: Kind,
    built: Result<Box<dyn Traversal + 'a>, (&'static str, String)>,
    build_s: f64,
    edit: Option<(&'static str, f64)>,
}

/// Shortest CPU pass: a pass casts the whole ray list again until this much time has passed,
/// so that the run-time clock's scheduler ticks (a few ms) stay a small part of it.
const MIN_PASS_SECONDS: f64 = 0.08;
/// Most repetitions of the ray list in one pass.
const MAX_PASS_REPEATS: u64 = 100_000;

/// The clock of a CPU pass: the thread's own run time where Linux reports it
/// (`/proc/thread-self/schedstat`, nanoseconds on a CPU), so that a pass preempted by other
/// work on a shared machine is not charged for the wait; wall time elsewhere.
struct PassClock {
    wall: Instant,
    run_ns: Option<u64>,
}

/// Nanoseconds this thread has run on a CPU, if the kernel says.
fn thread_run_ns() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    text.split_whitespace().next()?.parse().ok()
}

/// What [`PassClock`] measures on this machine (the report's `settings.cpu_clock`).
fn cpu_clock_name() -> &'static str {
    if thread_run_ns().is_some() {
        "thread_run_time"
    } else {
        "wall"
    }
}

impl PassClock {
    fn start() -> Self {
        PassClock { wall: Instant::now(), run_ns: thread_run_ns() }
    }

    /// Seconds since the start (run time advances in scheduler ticks: it may read 0 for a
    /// few milliseconds).
    fn seconds(&self) -> f64 {
        match (self.run_ns, thread_run_ns()) {
            (Some(a), Some(b)) => b.saturating_sub(a) as f64 * 1e-9,
            _ => self.wall.elapsed().as_secs_f64(),
        }
    }
}

fn timed<T>(f: impl FnOnce() -> T) -> (T, f64) {
    let start = Instant::now();
    let v = f();
    (v, start.elapsed().as_secs_f64())
}

/// Apply `edits` in place to a copy of `structure` (the copy is not timed); seconds and the
/// voxel count after.
fn edit_in_place<S: Clone + Traversal>(
    structure: &S,
    edits: &[Edit],
    set: impl Fn(&mut S, [u32; 3], bool) -> Result<(), esvo::structures::StructureError>,
) -> anyhow::Result<(f64, u64)> {
    let mut copy = structure.clone();
    let start = Instant::now();
    for e in edits {
        set(&mut copy, e.coords, e.on)?;
    }
    let s = start.elapsed().as_secs_f64();
    Ok((s, copy.memory().voxels))
}

impl Case<'_> {
    fn measure(
        &self,
        source_octree: Octree,
        camera: Camera,
        passes: u32,
        n_edits: usize,
        gpu: Option<&GpuTimer>,
    ) -> anyhow::Result<Vec<Row>> {
        let what = format!("{} at depth {}", self.input, self.depth);
        let set = voxel_set_of(&source_octree).with_context(|| format!("{what}: reading the leaves"))?;
        let cube = source_octree.cube;
        // Only the set is read from here on: a deep case keeps one copy of its voxels.
        drop(source_octree);
        let options = BuildOptions { cube, source_name: self.input.to_string(), ..Default::default() };
        let want = |k: Kind| self.kinds.contains(&k);
        let voxels = set.len() as u64;

        // Edit cost of the structures without in-place edits: the same edits everywhere,
        // applied to the set, which is rebuilt from and then restored. First, so that the
        // rebuilds never share the memory with the structures of the case.
        let edits = random_edits(&set, n_edits, EDIT_SEED);
        let ((edited, undo), apply_s) = timed(|| apply_edits_undoable(set, &edits));
        let (rebuilt, rebuild_s) = timed(|| format::build(&edited, &options));
        drop(rebuilt.with_context(|| format!("{what}: octree rebuild after the edits"))?);
        let (rebuilt_dag, dag_rebuild_s) = timed(|| {
            want(Kind::Svdag).then(|| esvo::dag::from_source(&edited, cube, AttributeMode::Palette, None))
        });
        if let Some(r) = rebuilt_dag {
            drop(r.with_context(|| format!("{what}: svdag rebuild after the edits"))?);
        }
        let edited_voxels = edited.len() as u64;
        let set = undo_edits(edited, undo);
        if set.len() as u64 != voxels {
            bail!("{what}: the set holds {} voxels after undoing the edits, {voxels} before", set.len());
        }
        let check = |name: &str, count: u64| -> anyhow::Result<()> {
            if count != edited_voxels {
                bail!("{what}: {name} holds {count} voxels after the edits, the edited set {edited_voxels}");
            }
            Ok(())
        };

        // Smallest first, so that a build's working memory meets as few structures as can be.
        let (dag, dag_s) = timed(|| {
            want(Kind::Svdag).then(|| esvo::dag::from_source(&set, cube, AttributeMode::Palette, None))
        });
        // The reference and both octree traversals read the octree built from the set.
        let (octree, esvo_s) = timed(|| format::build(&set, &options));
        let octree = octree.with_context(|| format!("{what}: octree build"))?;
        let (vdb, vdb_s) = timed(|| want(Kind::Vdb).then(|| Vdb::build(&set, cube, self.limit)));
        let (map, map_s) = timed(|| want(Kind::Brickmap).then(|| Brickmap::build(&set, cube, self.limit)));
        let (grid, grid_s) = timed(|| want(Kind::Grid).then(|| DenseGrid::build(&set, cube, self.limit)));
        let dag: Option<Result<Svdag, (&'static str, String)>> =
            dag.map(|d| d.map_err(|e| ("error", format!("svdag: {e}"))));
        // Every structure is built: the traces and the GPU copies need no voxel set.
        drop(set);

        let mut slots: Vec<Slot> = Vec::new();
        for &kind in self.kinds {
            let rebuild = Some(("rebuild", apply_s + rebuild_s));
            let slot = match kind {
                Kind::Esvo => {
                    Slot { kind, built: Ok(Box::new(EsvoLoop(&octree))), build_s: esvo_s, edit: rebuild }
                }
                Kind::Revelles => {
                    Slot { kind, built: Ok(Box::new(Revelles(&octree))), build_s: esvo_s, edit: rebuild }
                }
                Kind::Grid => match grid.as_ref() {
                    Some(Ok(g)) => {
                        let (s, v) = edit_in_place(g, &edits, DenseGrid::set)?;
                        check("grid", v)?;
                        Slot { kind, built: Ok(Box::new(g)), build_s: grid_s, edit: Some(("in_place", s)) }
                    }
                    Some(Err(e)) => Slot { kind, built: Err(refused_ref(e)), build_s: grid_s, edit: None },
                    None => continue,
                },
                Kind::Brickmap => match map.as_ref() {
                    Some(Ok(m)) => {
                        let (s, v) = edit_in_place(m, &edits, Brickmap::set)?;
                        check("brickmap", v)?;
                        Slot { kind, built: Ok(Box::new(m)), build_s: map_s, edit: Some(("in_place", s)) }
                    }
                    Some(Err(e)) => Slot { kind, built: Err(refused_ref(e)), build_s: map_s, edit: None },
                    None => continue,
                },
                Kind::Vdb => match vdb.as_ref() {
                    Some(Ok(t)) => {
                        let (s, v) = edit_in_place(t, &edits, Vdb::set)?;
                        check("vdb", v)?;
                        Slot { kind, built: Ok(Box::new(t)), build_s: vdb_s, edit: Some(("in_place", s)) }
                    }
                    Some(Err(e)) => Slot { kind, built: Err(refused_ref(e)), build_s: vdb_s, edit: None },
                    None => continue,
                },
                Kind::Svdag => match dag.as_ref() {
                    Some(Ok(d)) => Slot {
                        kind,
                        built: Ok(Box::new(SvdagTrace(d))),
                        build_s: dag_s,
                        edit: Some(("rebuild", apply_s + dag_rebuild_s)),
                    },
                    Some(Err(e)) => Slot { kind, built: Err(e.clone()), build_s: dag_s, edit: None },
                    None => continue,
                },
            };
            slots.push(slot);
        }

        let rays = self.rays(&octree, &camera)?;
        let reference = EsvoLoop(&octree);
        let mut rows = Vec::new();
        for slot in slots.iter().filter(|s| s.built.is_err()) {
            let Err((status, why)) = &slot.built else { continue };
            rows.push(self.row_base(slot, voxels, status, Some(why.clone())));
        }
        // On the GPU (`--device gpu`) every structure is uploaded once for all ray types.
        let dag_ref: Option<&Svdag> = built(&dag);
        let gpu_case = match gpu {
            Some(g) => Some(
                GpuCase::upload(g, &octree, dag_ref, built(&grid), built(&map), built(&vdb))
                    .with_context(|| format!("{what}: GPU upload"))?,
            ),
            None => None,
        };
        let cast_options = CastOptions { contours: false, ..CastOptions::default() };
        for (ray_type, rays) in &rays {
            let reference_hits: Vec<Hit> = rays
                .iter()
                .map(|r| reference.cast(r))
                .collect::<Result<_, _>>()
                .context("ESVO reference cast")?;
            let live: Vec<(&Slot, &dyn Traversal)> =
                slots.iter().filter_map(|s| s.built.as_ref().ok().map(|b| (s, b.as_ref()))).collect();
            // Iterations, hits and agreement, outside the timing.
            let mut figures = Vec::new();
            let mut seconds = vec![Vec::new(); live.len()];
            for (slot, structure) in &live {
                let answers: Vec<Option<Hit>> = rays.iter().map(|r| structure.cast(r).ok()).collect();
                let mut f = Figures::default();
                let mut iterations = Vec::with_capacity(rays.len());
                for ((ray, r), got) in rays.iter().zip(&reference_hits).zip(&answers) {
                    match got {
                        Some(h) => {
                            iterations.push(h.iterations);
                            f.hits += h.hit as u64;
                            f.count(judge(ray, r, h));
                        }
                        None => {
                            iterations.push(0);
                            f.errors += 1;
                            f.differs += 1;
                        }
                    }
                }
                f.iterations = iterations.iter().map(|&i| i as u64).sum();
                f.simd = SIMD_WIDTHS.map(|w| simd_efficiency(&iterations, w));
                f.stack = stack_use(slot.kind, &octree, rays, &cast_options)?;
                // The GPU kernel's last pass, judged: structure records against the ESVO
                // reference; ESVO and DAG records through their CPU twin's leaf.
                if let Some(case) = &gpu_case {
                    let mut g = Figures::default();
                    match case.trace(slot.kind, rays, passes) {
                        Ok((gpu_answers, s)) => {
                            for (((ray, r), cpu), got) in
                                rays.iter().zip(&reference_hits).zip(&answers).zip(&gpu_answers)
                            {
                                let verdict = match got {
                                    GpuAnswer::Structure(h) => {
                                        g.iterations += h.iterations as u64;
                                        judge(ray, r, h)
                                    }
                                    GpuAnswer::Record(rec) => {
                                        g.iterations += rec.iterations as u64;
                                        let twin = twin_names_leaf(
                                            slot.kind,
                                            &octree,
                                            dag_ref,
                                            ray,
                                            rec,
                                            &cast_options,
                                        );
                                        match (twin, cpu) {
                                            (true, Some(h)) => judge(ray, r, h),
                                            _ => Verdict::Differs,
                                        }
                                    }
                                };
                                g.count(verdict);
                            }
                            f.gpu = Some((Box::new(g), s));
                        }
                        Err(e) => f.gpu_error = Some(format!("{e:#}")),
                    }
                }
                figures.push((slot.kind, f));
            }
            // Trace-only timing on the CPU, the structures interleaved within every pass.
            for _ in 0..passes {
                for (k, (_, structure)) in live.iter().enumerate() {
                    let clock = PassClock::start();
                    let mut sink = 0u64;
                    let mut repeats = 0u64;
                    let elapsed = loop {
                        for r in rays {
                            sink = sink.wrapping_add(
                                structure.cast(std::hint::black_box(r)).map_or(0, |h| h.iterations as u64),
                            );
                        }
                        repeats += 1;
                        let s = clock.seconds();
                        if s >= MIN_PASS_SECONDS || repeats >= MAX_PASS_REPEATS || rays.is_empty() {
                            break s;
                        }
                    };
                    std::hint::black_box(sink);
                    // Seconds per cast of the whole list.
                    seconds[k].push(elapsed / repeats as f64);
                }
            }
            for (k, (slot, _)) in live.iter().enumerate() {
                let f = &figures[k].1;
                let n = rays.len() as f64;
                let mrays = |seconds: &[f64]| -> Option<Summary> {
                    Summary::of(&seconds.iter().map(|&s| n / s.max(1e-12) / 1e6).collect::<Vec<f64>>())
                };
                let mut row = self.row_base(slot, voxels, "ok", None);
                let percent = |v: u64| if rays.is_empty() { 100.0 } else { 100.0 * v as f64 / n };
                let per_ray = |v: u64| if rays.is_empty() { 0.0 } else { v as f64 / n };
                row.ray_type = Some(ray_type.name());
                row.rays = Some(rays.len() as u64);
                row.hits = Some(f.hits);
                row.cast_errors = Some(f.errors);
                row.mrays_per_s = mrays(&seconds[k]);
                row.iterations_per_ray = Some(per_ray(f.iterations));
                row.simd_efficiency_8 = Some(f.simd[0]);
                row.simd_efficiency_32 = Some(f.simd[1]);
                row.identical = Some(f.identical);
                row.ties = Some(f.ties);
                row.differs = Some(f.differs);
                row.identical_percent = Some(percent(f.identical));
                row.agreeing_percent = Some(percent(f.identical + f.ties));
                if let Some((writes, deepest)) = f.stack {
                    row.stack_writes_per_ray = Some(per_ray(writes));
                    row.max_stack = Some(deepest);
                }
                if let Some((g, s)) = &f.gpu {
                    row.gpu_mrays_per_s = mrays(s);
                    row.gpu_iterations_per_ray = Some(per_ray(g.iterations));
                    row.gpu_identical = Some(g.identical);
                    row.gpu_ties = Some(g.ties);
                    row.gpu_differs = Some(g.differs);
                    row.gpu_agreeing_percent = Some(percent(g.identical + g.ties));
                }
                row.gpu_error = f.gpu_error.clone();
                rows.push(row);
            }
        }
        Ok(rows)
    }

    fn row_base(&self, slot: &Slot, voxels: u64, status: &'static str, error: Option<String>) -> Row {
        let memory = slot.built.as_ref().ok().map(|b| b.memory());
        Row {
            input: self.input.to_string(),
            depth: self.depth,
            structure: slot.kind.name(),
            status,
            error,
            voxels: memory.map_or(voxels, |m| m.voxels),
            bytes: memory.map(|m| m.bytes),
            bytes_per_voxel: memory.map(|m| m.bytes_per_voxel()).filter(|v| v.is_finite()),
            build_s: Some(slot.build_s),
            edit_kind: slot.edit.map(|e| e.0),
            edit_s: slot.edit.map(|e| e.1),
            ..Row::empty()
        }
    }

    /// The rays of every ray type, in octree space and in the traced (tiled) order: primary
    /// rays of the camera (no LOD cut-off), secondary rays from the ESVO primary hits by the
    /// renderer's rule (docs/PROFILING.md); pixels whose primary ray missed have none.
    fn rays(&self, octree: &Octree, camera: &Camera) -> anyhow::Result<Vec<(RayType, Vec<Ray>)>> {
        let primary: Vec<GpuRay> = primary_rays(camera, &octree.cube, self.width, self.height);
        let options = CastOptions { contours: false, ..CastOptions::default() };
        let as_ray = |g: &GpuRay| {
            Ray::new(
                [g.origin_sz[0], g.origin_sz[1], g.origin_sz[2]],
                [g.dir_sz[0], g.dir_sz[1], g.dir_sz[2]],
            )
        };
        let mut hits = Vec::with_capacity(primary.len());
        for g in &primary {
            if g.is_empty() {
                hits.push(TraceHit::EMPTY);
                continue;
            }
            let ray = as_ray(g);
            let h = cast_ray(&octree.words, octree.root, &ray, &options).context("ESVO primary cast")?;
            let face = if h.hit { entered_face(&ray, &h) } else { esvo::constants::FACE_NONE };
            hits.push(TraceHit {
                t: h.t,
                node: h.node,
                child: h.child,
                scale: h.scale,
                face,
                iterations: h.iterations,
            });
        }
        let sun = Lighting::default().sun_dir;
        Ok(self
            .ray_types
            .iter()
            .map(|&t| {
                let rays = if t == RayType::Primary {
                    primary.clone()
                } else {
                    secondary_rays_cpu(octree, t, &primary, &hits, sun, RAY_SEED)
                };
                (t, rays.iter().filter(|g| !g.is_empty()).map(as_ray).collect())
            })
            .collect())
    }
}

/// The structure when it was asked for and built.
fn built<T, E>(r: &Option<Result<T, E>>) -> Option<&T> {
    r.as_ref().and_then(|r| r.as_ref().ok())
}

fn refused_ref(e: &esvo::structures::StructureError) -> (&'static str, String) {
    let status =
        if matches!(e, esvo::structures::StructureError::TooLarge { .. }) { "too_large" } else { "error" };
    (status, e.to_string())
}

#[derive(Default)]
struct Figures {
    hits: u64,
    errors: u64,
    iterations: u64,
    identical: u64,
    ties: u64,
    differs: u64,
    simd: [f64; 2],
    /// Stack writes of all rays and the deepest stack (ESVO and Revelles).
    stack: Option<(u64, u32)>,
    /// The GPU kernel's figures and pass seconds.
    gpu: Option<(Box<Figures>, Vec<f64>)>,
    gpu_error: Option<String>,
}

impl Figures {
    fn count(&mut self, verdict: Verdict) {
        match verdict {
            Verdict::Identical => self.identical += 1,
            Verdict::Tie => self.ties += 1,
            Verdict::Differs => self.differs += 1,
        }
    }
}

/// Stack use of the two octree traversals on `rays`: ESVO's stack writes (PUSHes not
/// optimised away) and deepest hit level (its stack holds one entry per level), Revelles'
/// frames written and deepest stack.
fn stack_use(
    kind: Kind,
    octree: &Octree,
    rays: &[Ray],
    options: &CastOptions,
) -> anyhow::Result<Option<(u64, u32)>> {
    let (mut writes, mut deepest) = (0u64, 0u32);
    match kind {
        Kind::Esvo => {
            for r in rays {
                let c = cast_ray(&octree.words, octree.root, r, options).context("ESVO cast")?;
                writes += c.counters.stack_writes as u64;
                if c.hit {
                    deepest = deepest.max(esvo::constants::S_MAX - c.scale);
                }
            }
        }
        Kind::Revelles => {
            for r in rays {
                let c = cast_revelles(octree, r).context("Revelles cast")?;
                writes += c.pushes as u64;
                deepest = deepest.max(c.max_stack);
            }
        }
        _ => return Ok(None),
    }
    Ok(Some((writes, deepest)))
}

/// Whether the ESVO or DAG kernel's record names the leaf (and t) its CPU twin finds.
fn twin_names_leaf(
    kind: Kind,
    octree: &Octree,
    dag: Option<&Svdag>,
    ray: &Ray,
    rec: &TraceHit,
    options: &CastOptions,
) -> bool {
    let gpu_hit = rec.scale < esvo::constants::S_MAX;
    let same = |hit: bool, t: f32, leaf: (u32, u32, u32)| {
        hit == gpu_hit
            && (!hit
                || (leaf == (rec.node, rec.child, rec.scale) && (t as f64 - rec.t as f64).abs() <= T_TOL))
    };
    match kind {
        Kind::Esvo => cast_ray(&octree.words, octree.root, ray, options)
            .is_ok_and(|c| same(c.hit, c.t, (c.node, c.child, c.scale))),
        Kind::Svdag => dag
            .and_then(|d| d.cast(ray, options).ok())
            .is_some_and(|c| same(c.hit, c.t, (c.leaf, c.child, c.scale))),
        _ => false,
    }
}

fn print_table(rows: &[Row]) -> anyhow::Result<()> {
    outln!(
        "{:<14} {:>5} {:<9} {:<8} {:>9} {:>7} {:>9} {:>8} {:>8} {:>7} {:>6} {:>6} {:>8} {:>9} {:>8} {:>8}",
        "input",
        "depth",
        "structure",
        "rays",
        "MiB",
        "B/vox",
        "build s",
        "edit s",
        "Mrays/s",
        "spread",
        "iter",
        "simd32",
        "agree %",
        "identical",
        "gpu Mr/s",
        "gpu agr%"
    );
    for r in rows {
        let input: String =
            Path::new(&r.input).file_name().map_or(r.input.clone(), |n| n.to_string_lossy().into());
        if r.status != "ok" {
            outln!(
                "{input:<14} {:>5} {:<9} {}",
                r.depth,
                r.structure,
                r.error.as_deref().unwrap_or(r.status)
            );
            continue;
        }
        let mib = r.bytes.map_or(f64::NAN, |b| b as f64 / (1 << 20) as f64);
        let edit = match (r.edit_kind, r.edit_s) {
            (Some("rebuild"), Some(s)) => format!("{s:.3}r"),
            (_, Some(s)) => format!("{s:.4}"),
            _ => "-".into(),
        };
        let (med, spread) =
            r.mrays_per_s.as_ref().map_or((f64::NAN, f64::NAN), |s| (s.median, s.spread_percent));
        let gpu = r.gpu_mrays_per_s.as_ref().map_or("-".into(), |s| format!("{:.3}", s.median));
        let gpu_agree = r.gpu_agreeing_percent.map_or("-".into(), |p| format!("{p:.3}"));
        outln!(
            "{input:<14} {:>5} {:<9} {:<8} {mib:>9.2} {:>7.2} {:>9.3} {edit:>8} {med:>8.3} {:>6.1}% {:>6.1} {:>6.2} {:>8.3} {:>9} {gpu:>8} {gpu_agree:>8}",
            r.depth,
            r.structure,
            r.ray_type.unwrap_or("-"),
            r.bytes_per_voxel.unwrap_or(f64::NAN),
            r.build_s.unwrap_or(f64::NAN),
            spread,
            r.iterations_per_ray.unwrap_or(f64::NAN),
            r.simd_efficiency_32.unwrap_or(f64::NAN),
            r.agreeing_percent.unwrap_or(f64::NAN),
            r.identical.unwrap_or(0),
        );
    }
    Ok(())
}

const CSV_HEADER: &str =
    "input,depth,structure,status,error,voxels,bytes,bytes_per_voxel,build_s,edit_kind,edit_s,\
ray_type,rays,hits,cast_errors,mrays_median,mrays_min,mrays_max,mrays_spread_percent,iterations_per_ray,\
simd_efficiency_8,simd_efficiency_32,identical,ties,differs,identical_percent,agreeing_percent,\
stack_writes_per_ray,max_stack,gpu_mrays_median,gpu_mrays_min,gpu_mrays_max,gpu_mrays_spread_percent,\
gpu_iterations_per_ray,gpu_identical,gpu_ties,gpu_differs,gpu_agreeing_percent,gpu_error";

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

fn csv(rows: &[Row]) -> String {
    fn opt<T: ToString>(v: Option<T>) -> String {
        v.map_or(String::new(), |v| v.to_string())
    }
    let mut out = String::from(CSV_HEADER);
    out.push('\n');
    for r in rows {
        let s = r.mrays_per_s.as_ref();
        let g = r.gpu_mrays_per_s.as_ref();
        let fields = [
            csv_field(&r.input),
            r.depth.to_string(),
            r.structure.into(),
            r.status.into(),
            csv_field(r.error.as_deref().unwrap_or("")),
            r.voxels.to_string(),
            opt(r.bytes),
            opt(r.bytes_per_voxel),
            opt(r.build_s),
            opt(r.edit_kind),
            opt(r.edit_s),
            opt(r.ray_type),
            opt(r.rays),
            opt(r.hits),
            opt(r.cast_errors),
            opt(s.map(|s| s.median)),
            opt(s.map(|s| s.min)),
            opt(s.map(|s| s.max)),
            opt(s.map(|s| s.spread_percent)),
            opt(r.iterations_per_ray),
            opt(r.simd_efficiency_8),
            opt(r.simd_efficiency_32),
            opt(r.identical),
            opt(r.ties),
            opt(r.differs),
            opt(r.identical_percent),
            opt(r.agreeing_percent),
            opt(r.stack_writes_per_ray),
            opt(r.max_stack),
            opt(g.map(|s| s.median)),
            opt(g.map(|s| s.min)),
            opt(g.map(|s| s.max)),
            opt(g.map(|s| s.spread_percent)),
            opt(r.gpu_iterations_per_ray),
            opt(r.gpu_identical),
            opt(r.gpu_ties),
            opt(r.gpu_differs),
            opt(r.gpu_agreeing_percent),
            csv_field(r.gpu_error.as_deref().unwrap_or("")),
        ];
        out.push_str(&fields.join(","));
        out.push('\n');
    }
    out
}

/// The Pareto plot: memory (bytes) against primary-ray Mrays/s, log-log, one labelled point
/// per structure, depth and input: a disc for the CPU figure, a square for the GPU kernel's
/// (`--device gpu`). `None` without a chart font.
fn pareto_png(rows: &[Row]) -> anyhow::Result<Option<Vec<u8>>> {
    use plotters::prelude::*;
    if !esvo::profile::plots::register_font() {
        return Ok(None);
    }
    let primary = || rows.iter().filter(|r| r.ray_type == Some("primary"));
    let point = |r: &Row, s: Option<&Summary>, gpu: bool| {
        let bytes = r.bytes? as f64;
        let mrays = s?.median;
        let label = format!("{} d{}{}", r.structure, r.depth, if gpu { " gpu" } else { "" });
        (bytes > 0.0 && mrays > 0.0).then_some((bytes, mrays, label, gpu))
    };
    let points: Vec<(f64, f64, String, bool)> = primary()
        .filter_map(|r| point(r, r.mrays_per_s.as_ref(), false))
        .chain(primary().filter_map(|r| point(r, r.gpu_mrays_per_s.as_ref(), true)))
        .collect();
    let any_gpu = points.iter().any(|p| p.3);
    let (w, h) = (900u32, 600u32);
    let mut pixels = vec![255u8; (w * h * 3) as usize];
    let range = |v: &mut dyn Iterator<Item = f64>| {
        let (lo, hi) = v.fold((f64::INFINITY, 0.0f64), |(lo, hi), x| (lo.min(x), hi.max(x)));
        if lo.is_finite() {
            (lo / 2.0)..(hi * 2.0)
        } else {
            1.0..10.0
        }
    };
    let xr = range(&mut points.iter().map(|p| p.0));
    let yr = range(&mut points.iter().map(|p| p.1));
    {
        let root = BitMapBackend::with_buffer(&mut pixels, (w, h)).into_drawing_area();
        let e = |e: DrawingAreaErrorKind<_>| anyhow::anyhow!("pareto plot: {e}");
        root.fill(&WHITE).map_err(e)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                if any_gpu {
                    "Memory vs primary-ray throughput (disc: CPU, one thread; square: GPU kernel)"
                } else {
                    "Memory vs primary-ray throughput (CPU, one thread)"
                },
                ("sans-serif", 22),
            )
            .margin(16)
            .x_label_area_size(44)
            .y_label_area_size(64)
            .build_cartesian_2d(xr.log_scale(), yr.log_scale())
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc("memory (bytes, log)")
            .y_desc("Mrays/s (log)")
            .x_label_formatter(&|v| format!("{:.0e}", v))
            .draw()
            .map_err(e)?;
        let colour = |label: &str| {
            const C: [RGBColor; 6] = [
                RGBColor(31, 119, 180),
                RGBColor(255, 127, 14),
                RGBColor(44, 160, 44),
                RGBColor(214, 39, 40),
                RGBColor(148, 103, 189),
                RGBColor(140, 86, 75),
            ];
            let k = Kind::ALL.iter().position(|k| label.starts_with(k.name())).unwrap_or(0);
            C[k % C.len()]
        };
        chart
            .draw_series(points.iter().filter(|p| !p.3).map(|(x, y, label, _)| {
                let c = colour(label);
                EmptyElement::at((*x, *y))
                    + Circle::new((0, 0), 5, c.filled())
                    + Text::new(label.clone(), (7, -6), ("sans-serif", 13).into_font().color(&c))
            }))
            .map_err(e)?;
        chart
            .draw_series(points.iter().filter(|p| p.3).map(|(x, y, label, _)| {
                let c = colour(label);
                EmptyElement::at((*x, *y))
                    + Rectangle::new([(-5, -5), (5, 5)], c.filled())
                    + Text::new(label.clone(), (7, -6), ("sans-serif", 13).into_font().color(&c))
            }))
            .map_err(e)?;
        root.present().map_err(e)?;
    }
    let img = image::RgbImage::from_raw(w, h, pixels).context("pareto plot: buffer size")?;
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png).context("pareto plot: PNG")?;
    Ok(Some(png))
}

fn write_outputs(dir: &Path, report: &Report) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("{}: cannot create the folder", dir.display()))?;
    let json = serde_json::to_vec_pretty(report).context("compare.json")?;
    let csv = csv(&report.rows);
    let png = pareto_png(&report.rows)?;
    let mut outputs = esvo::output::OutputSet::new();
    let j = outputs.add(&dir.join("compare.json"))?;
    let c = outputs.add(&dir.join("compare.csv"))?;
    let p = match png {
        Some(_) => Some(outputs.add(&dir.join("pareto.png"))?),
        None => {
            errln!("compare: no chart font found, pareto.png not written");
            None
        }
    };
    outputs.write(j, |w| w.write_all(&json))?;
    outputs.write(c, |w| w.write_all(csv.as_bytes()))?;
    if let (Some(p), Some(png)) = (p, png) {
        outputs.write(p, |w| w.write_all(&png))?;
    }
    outputs.commit()?;
    Ok(())
}
