//! `esvo profile [FILE | --scene NAME] --out DIR [--rays TYPES] [--binning MODES]
//! [--camera-set NAME | --camera-path FILE] [--size WxH] [--depth N]`: the divergence study of docs/PROFILING.md.
//! Writes DIR/report.json, DIR/report.csv, heatmaps and plots.

use super::render::{gpu_context, load_scene, parse_size, SceneArgs};
use anyhow::{bail, Context};
use clap::Args;
use esvo::profile::plots::{write_heatmaps, write_plots};
use esvo::profile::report::SceneSection;
use esvo::profile::simulate::MAX_SIMULATED_WIDTH;
use esvo::profile::{ProfileOptions, Profiler, RayType, Report};
use esvo::render::binning::BinningMode;
use esvo::render::camera_path::{self, CameraSource};
use esvo::render::{GpuScene, Lighting};
use std::path::PathBuf;

#[derive(Args, Debug)]
#[command(after_help = "Ray types: primary, shadow, ao, diffuse. Binning modes: none, octant, direction, \
                  sort, tile, fused (`none` is always measured first: speedups are against it). \
                  Camera sets: orbit:K (K cameras around the scene's camera target), default; \
                  --camera-path FILE: one camera per JSON line.")]
pub struct ProfileArgs {
    #[command(flatten)]
    pub scene: SceneArgs,
    /// Output folder (created when missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Comma-separated ray types.
    #[arg(long, default_value = "primary,shadow,ao,diffuse")]
    pub rays: String,
    /// Comma-separated binning modes.
    #[arg(long, default_value = "none,octant,direction,sort,tile,fused")]
    pub binning: String,
    /// Camera set NAME (orbit:K or default).
    #[arg(long = "camera-set", default_value = "orbit:10")]
    pub camera_set: String,
    /// Camera path instead of a set: a JSON-lines file, one camera per line:
    /// {"eye": [X,Y,Z], "target": [X,Y,Z], "up": [X,Y,Z], "fov": DEG} (up and fov optional).
    #[arg(long = "camera-path", value_name = "FILE", conflicts_with = "camera_set")]
    pub camera_path: Option<PathBuf>,
    /// Image size WxH.
    #[arg(long, default_value = "320x240")]
    pub size: String,
    /// Octahedral direction bins per side of the direction-keyed modes (power of two <= 16).
    #[arg(long = "dir-res", default_value_t = 8)]
    pub dir_res: u32,
    /// Timed repetitions per measurement (the minimum is reported).
    #[arg(long, default_value_t = 3)]
    pub repetitions: u32,
    /// LOD footprint of the primary rays in pixels (0: off, always the leaves).
    #[arg(long = "lod-scale", default_value_t = 1.0, value_parser = super::render::parse_lod_scale)]
    pub lod_scale: f32,
    /// Comma-separated warp widths to predict from the CPU twin's per-ray events (e.g.
    /// 8,32,64): SIMD efficiency and trace speedup over `none` at each width.
    #[arg(long = "simulate-width")]
    pub simulate_width: Option<String>,
    /// Comma-separated subgroup widths to require of every kernel, one study each (in
    /// OUT/subgroup-N when more than one); a width outside the device's range is an error.
    #[arg(long = "subgroup-size")]
    pub subgroup_size: Option<String>,
}

fn parse_list<T: std::str::FromStr>(s: &str, what: &str) -> anyhow::Result<Vec<T>>
where
    T::Err: std::fmt::Display,
{
    let mut v = Vec::new();
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        v.push(part.parse::<T>().map_err(|e| anyhow::anyhow!("--{what}: {e}"))?);
    }
    if v.is_empty() {
        bail!("--{what}: empty list");
    }
    Ok(v)
}

pub fn run(args: &ProfileArgs, global: &super::Global) -> anyhow::Result<()> {
    let (width, height) = parse_size(&args.size)?;
    let ray_types: Vec<RayType> = parse_list(&args.rays, "rays")?;
    let mut modes: Vec<BinningMode> = parse_list(&args.binning, "binning")?;
    modes.retain(|m| *m != BinningMode::None);
    modes.insert(0, BinningMode::None);
    modes.dedup();
    if args.out.exists() && !args.out.is_dir() {
        bail!("{}: exists and is not a folder", args.out.display());
    }
    let simulate_widths: Vec<u32> = match &args.simulate_width {
        Some(list) => parse_list(list, "simulate-width")?,
        None => Vec::new(),
    };
    if let Some(w) = simulate_widths.iter().find(|&&w| w == 0 || w > MAX_SIMULATED_WIDTH) {
        bail!("--simulate-width: {w} is not a width in 1..={MAX_SIMULATED_WIDTH}");
    }
    let source = CameraSource::from_options(Some(&args.camera_set), args.camera_path.as_deref())?;
    // A path is read (every line checked) before the scene is built.
    let path = match &source {
        CameraSource::Path(p) => Some(camera_path::read_camera_path(p)?),
        _ => None,
    };
    let (octree, default_camera) = load_scene(&args.scene)?;
    let cameras = match path {
        Some(cams) => cams,
        None => camera_path::cameras(&source, &default_camera)?,
    };
    let ctx = gpu_context(global)?;
    let info = ctx.info();
    let mut sizes: Vec<Option<u32>> = match &args.subgroup_size {
        Some(list) => parse_list::<u32>(list, "subgroup-size")?.into_iter().map(Some).collect(),
        None => vec![None],
    };
    sizes.dedup();
    // Every width is checked before the first study runs.
    for &size in &sizes {
        ctx.require_subgroup_size(size).map_err(|e| anyhow::anyhow!("--subgroup-size: {e}"))?;
    }
    if args.subgroup_size.is_some() && info.min_subgroup_size == info.max_subgroup_size {
        errln!(
            "note: device '{}' runs compute shaders at {} lanes only: the sweep has one value",
            info.name,
            info.min_subgroup_size
        );
    }
    let scene = GpuScene::upload(&ctx, &octree)?;
    let opts = ProfileOptions {
        width,
        height,
        ray_types: ray_types.clone(),
        modes: modes.clone(),
        dir_res: args.dir_res,
        camera_set: source.name(),
        cameras,
        repetitions: args.repetitions.clamp(1, 100),
        sun_dir: Lighting::default().sun_dir,
        seed: 1,
        lod_scale: args.lod_scale,
        simulate_widths: simulate_widths.clone(),
    };
    let mut lost = false;
    for &size in &sizes {
        let out = match size {
            Some(n) if sizes.len() > 1 => args.out.join(format!("subgroup-{n}")),
            _ => args.out.clone(),
        };
        ctx.require_subgroup_size(size)?;
        lost |= study(&ctx, &scene, &octree, &opts, &out, size, &args.scene)?;
    }
    if lost {
        bail!("a binning mode changed some ray's hit or lost a ray (see report.json)");
    }
    Ok(())
}

/// One study at the required subgroup `size` into `out`; whether a mode lost or changed a hit.
fn study(
    ctx: &esvo::gpu::GpuContext,
    scene: &GpuScene,
    octree: &esvo::format::Octree,
    opts: &ProfileOptions,
    out: &std::path::Path,
    size: Option<u32>,
    scene_args: &SceneArgs,
) -> anyhow::Result<bool> {
    let (ray_types, modes, simulate_widths) = (&opts.ray_types, &opts.modes, &opts.simulate_widths);
    let (width, height) = (opts.width, opts.height);
    let profiler = Profiler::new(ctx, scene, opts)?.with_words(&octree.words)?;
    std::fs::create_dir_all(out).with_context(|| format!("{}: cannot create", out.display()))?;

    let total = (opts.cameras.len() * ray_types.len() * modes.len()) as u64;
    let bar = indicatif::ProgressBar::new(total);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} {msg} ({elapsed}, eta {eta})")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let measurements = profiler.run(opts, &mut |m| {
        bar.set_message(format!("camera {} {} {}", m.camera, m.ray_type, m.binning));
        bar.inc(1);
    })?;
    bar.finish_and_clear();

    let scene_name = match (&scene_args.file, &scene_args.scene) {
        (Some(f), _) => f.display().to_string(),
        (None, Some(s)) => s.clone(),
        (None, None) => "default".to_string(),
    };
    let section = SceneSection {
        name: scene_name,
        depth: octree.depth,
        contours: octree.has_contours,
        words: octree.words.len(),
    };
    super::validation_clean(ctx)?;
    // The report states the width the kernels ran at, required or default.
    let mut info = ctx.info().clone();
    info.subgroup_size = ctx.subgroup_size();
    let mut report = Report::new(&info, section, opts, &measurements, profiler.has_clock());
    report.device.subgroup_size_requested = size;
    report.write(out)?;
    let heat = write_heatmaps(out, width, height, &measurements)?;
    let plots = write_plots(out, &report)?;
    if plots.is_empty() {
        errln!("note: no chart font found (install fonts-dejavu-core); plots skipped");
    }

    outln!(
        "{} measurements at subgroup size {} on {}: {}/report.json, report.csv, {} heatmaps, {} plots",
        measurements.len(),
        report.device.subgroup_size,
        report.device.name,
        out.display(),
        heat.len(),
        plots.len()
    );
    let mut header = format!(
        "{:<8} {:<10} {:>8} {:>10} {:>10} {:>9} {:>9}",
        "rays", "binning", "SIMD%", "Mrays/s", "e2e Mr/s", "speedup", "match"
    );
    for w in simulate_widths {
        header.push_str(&format!(" {:>9} {:>9}", format!("W{w} SIMD%"), format!("W{w} pred")));
    }
    outln!("{header}");
    for r in &report.aggregate {
        let mut line = format!(
            "{:<8} {:<10} {:>8.1} {:>10.2} {:>10.2} {:>9} {:>9}",
            r.ray_type.name(),
            r.binning.name(),
            report.loop_simd(r.ray_type, r.binning).unwrap_or(0.0),
            r.mrays_per_s_trace,
            r.mrays_per_s_end_to_end,
            r.speedup_vs_none.map_or("-".into(), |s| format!("{s:.2}x")),
            r.hits_match_none.map_or("-".into(), |m| m.to_string())
        );
        for s in &r.simulated {
            line.push_str(&format!(
                " {:>9.1} {:>9}",
                s.simd_percent.unwrap_or(0.0),
                s.predicted_trace_speedup_vs_none.map_or("-".into(), |v| format!("{v:.2}x"))
            ));
        }
        outln!("{line}");
    }
    Ok(report.aggregate.iter().any(|r| r.hits_match_none == Some(false) || !r.permutation_ok))
}
