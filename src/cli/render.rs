//! `esvo render [FILE | --scene NAME] [-o OUT.png] [--size WxH] [--camera SPEC]
//! [--camera-set SET | --camera-path FILE] [--aov KIND=PATH] [--shading MODE] [--depth N]
//! [--ao-rays K]`: one frame on the GPU (or one numbered frame per camera of a set or path),
//! written as PNG (and EXR / PNG AOVs). Also the scene and camera options shared with
//! `esvo bench`.

use anyhow::{bail, Context};
use clap::Args;
use esvo::format::{self, AttributeMode, BuildOptions, ValidOctree};
use esvo::gpu::{ContextOptions, GpuContext};
use esvo::output::{OutputId, OutputSet};
use esvo::render::camera_path::{self, CameraSource};
use esvo::render::{image_io, Camera, FrameSettings, Renderer, ShadingMode, Tracing};
use esvo::shaders::ShaderLibrary;
use std::path::PathBuf;

/// Where the octree comes from (shared by `render` and `bench`).
#[derive(Args, Debug, Clone)]
pub struct SceneArgs {
    /// An .esvo file, or a model built in memory as `esvo build` would (.gltf, .glb, .obj,
    /// .ply, .stl, .vox, .binvox, or a raw volume with --raw); omit it for a built-in scene.
    pub file: Option<PathBuf>,
    /// Built-in scene built in memory when no FILE is given (`default` when neither is).
    #[arg(long)]
    pub scene: Option<String>,
    /// Depth of the built-in scene or model (default: the scene's own, 10 for `default`
    /// and for a mesh).
    #[arg(long)]
    pub depth: Option<u32>,
    /// Attribute mode of the built-in scene or model.
    #[arg(long, value_enum, default_value_t = AttributeMode::Palette)]
    pub attributes: AttributeMode,
    #[command(flatten)]
    pub model: super::source::ModelArgs,
    /// Build the built-in scene as an SVDAG (spec §11) instead of an octree (render, bench).
    #[arg(long)]
    pub svdag: bool,
}

#[derive(Args, Debug)]
#[command(
    after_help = "Camera SPEC: eye=X,Y,Z,target=X,Y,Z[,up=X,Y,Z][,fov=DEG] (world space, vertical fov, \
                  default 60). Without --camera the scene's own camera is used.\n\
                  AOVs: depth=PATH.exr (world distance from the eye, every channel, +inf on a miss), \
                  normal=PATH.exr, iterations=PATH.png (heatmap).\n\
                  LOD: with --lod-scale S > 0 a ray ends on an internal voxel once it is narrower than \
                  S pixels, so depth is that voxel's entry distance, up to one of its edges in front of \
                  the leaves inside it; --lod-scale 0 gives the depth of the leaves."
)]
pub struct RenderArgs {
    #[command(flatten)]
    pub scene: SceneArgs,
    /// Output PNG.
    #[arg(short = 'o', long = "output", default_value = "render.png")]
    pub output: PathBuf,
    /// Image size WxH.
    #[arg(long, default_value = "1024x768")]
    pub size: String,
    #[command(flatten)]
    pub cameras: CameraArgs,
    /// Extra outputs: depth=PATH.exr, normal=PATH.exr, iterations=PATH.png (repeatable).
    #[arg(long = "aov")]
    pub aov: Vec<String>,
    /// Shading mode.
    #[arg(long, value_enum, default_value_t = ShadingMode::Full)]
    pub shading: ShadingMode,
    /// AO rays per pixel (full shading).
    #[arg(long = "ao-rays", default_value_t = 4)]
    pub ao_rays: u32,
    /// Trace the primary rays without the beam pre-pass (spec §8.4), exactly as the CPU
    /// reference does.
    #[arg(long = "no-beam")]
    pub no_beam: bool,
    /// Ray binning before every trace dispatch: none, octant, direction, sort, tile or fused
    /// (fused runs the tile stages here: these rays do not come from the binned generator).
    #[arg(long)]
    pub binning: Option<String>,
    /// Octahedral direction bins per side for the direction, sort and tile modes.
    #[arg(long = "dir-res", default_value_t = 8)]
    pub dir_res: u32,
    /// LOD cut-off: a primary ray stops at the first voxel narrower than S pixels
    /// (0: off, always the leaves).
    #[arg(long = "lod-scale", value_name = "S", default_value_t = 1.0, value_parser = parse_lod_scale)]
    pub lod_scale: f32,
    /// Ambient occlusion by AO rays (`--ao-rays` per pixel) or by six cones (docs/CONE.md).
    #[arg(long, value_enum, default_value_t = Tracing::Rays)]
    pub ao: Tracing,
    /// Sun shadows by one shadow ray (hard) or by one cone (soft; docs/CONE.md).
    #[arg(long, value_enum, default_value_t = Tracing::Rays)]
    pub shadows: Tracing,
    /// Stream FILE's blocks into a GPU pool of this many MiB (docs/STREAMING.md).
    #[arg(long = "gpu-budget", value_name = "MiB")]
    pub gpu_budget: Option<f64>,
    /// With --gpu-budget: frames to render, spread over the camera set (default: one per camera).
    #[arg(long, requires = "gpu_budget", conflicts_with = "until_converged")]
    pub frames: Option<u32>,
    /// With --gpu-budget: render each camera until no ray misses a block.
    #[arg(long = "until-converged", requires = "gpu_budget")]
    pub until_converged: bool,
    /// With --gpu-budget: per-frame statistics as JSON.
    #[arg(long = "stats-json", requires = "gpu_budget")]
    pub stats_json: Option<PathBuf>,
    /// With --gpu-budget: per-frame statistics as CSV.
    #[arg(long = "stats-csv", requires = "gpu_budget")]
    pub stats_csv: Option<PathBuf>,
    /// With --gpu-budget: a PNG plot of the rays missing a block per frame.
    #[arg(long = "stats-plot", requires = "gpu_budget", value_name = "PATH.png")]
    pub stats_plot: Option<PathBuf>,
}

/// The cameras of a run (shared by `render` and `bench`): one SPEC, a set around it, or a path.
#[derive(Args, Debug, Clone)]
pub struct CameraArgs {
    /// Camera SPEC (see below; default: the scene's camera).
    #[arg(long, conflicts_with = "camera_path")]
    pub camera: Option<String>,
    /// Camera set: orbit:K (K cameras around the camera's target; frame 0 is the camera) or
    /// default. One numbered frame per camera.
    #[arg(long = "camera-set", value_name = "SET", conflicts_with = "camera_path")]
    pub camera_set: Option<String>,
    /// Camera path: a JSON-lines file, one camera per line: {"eye": [X,Y,Z], "target":
    /// [X,Y,Z], "up": [X,Y,Z], "fov": DEG} (up and fov optional). One numbered frame per line.
    #[arg(long = "camera-path", value_name = "FILE")]
    pub camera_path: Option<PathBuf>,
}

/// The checked camera options: everything but the scene's own camera is known.
pub struct CameraPlan {
    /// Where the cameras come from.
    pub source: CameraSource,
    base: Option<Camera>,
    path: Option<Vec<Camera>>,
}

impl CameraArgs {
    /// Checks the SPEC, the set name and every line of a path, before any work.
    pub fn plan(&self) -> anyhow::Result<CameraPlan> {
        let base = self.camera.as_deref().map(Camera::parse).transpose()?;
        let source = CameraSource::from_options(self.camera_set.as_deref(), self.camera_path.as_deref())?;
        let path = match &source {
            CameraSource::Path(p) => Some(camera_path::read_camera_path(p)?),
            _ => None,
        };
        Ok(CameraPlan { source, base, path })
    }
}

impl CameraPlan {
    /// The cameras, around the --camera SPEC or else `scene_camera`. Never empty.
    pub fn cameras(&self, scene_camera: Camera) -> anyhow::Result<Vec<Camera>> {
        match &self.path {
            Some(cams) => Ok(cams.clone()),
            None => Ok(camera_path::cameras(&self.source, &self.base.unwrap_or(scene_camera))?),
        }
    }

    /// How many cameras [`CameraPlan::cameras`] gives.
    pub fn count(&self) -> usize {
        match (&self.source, &self.path) {
            (_, Some(cams)) => cams.len(),
            (CameraSource::Orbit(k), None) => *k as usize,
            _ => 1,
        }
    }

    /// Whether the outputs are numbered frames (a set or a path was given).
    pub fn numbered(&self) -> bool {
        self.source != CameraSource::Single
    }
}

/// `--lod-scale S`: a finite footprint multiplier >= 0.
pub fn parse_lod_scale(s: &str) -> Result<f32, String> {
    match s.trim().parse::<f32>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!("'{s}' is not a finite number >= 0")),
    }
}

pub fn parse_size(s: &str) -> anyhow::Result<(u32, u32)> {
    let bad = || anyhow::anyhow!("--size '{s}': expected WxH, e.g. 1024x768");
    let (w, h) = s.trim().split_once(['x', 'X']).ok_or_else(bad)?;
    let (w, h): (u32, u32) = (w.trim().parse().map_err(|_| bad())?, h.trim().parse().map_err(|_| bad())?);
    if w == 0 || h == 0 || w > 16384 || h > 16384 {
        bail!("--size {w}x{h}: each side must be 1..=16384");
    }
    Ok((w, h))
}

/// Which AOV files to write.
#[derive(Debug, Default, PartialEq)]
pub(super) struct Aovs {
    pub depth: Option<PathBuf>,
    pub normal: Option<PathBuf>,
    pub iterations: Option<PathBuf>,
}

pub(super) fn parse_aovs(list: &[String]) -> anyhow::Result<Aovs> {
    let mut a = Aovs::default();
    for item in list {
        let (kind, path) = item.split_once('=').filter(|(_, p)| !p.is_empty()).ok_or_else(|| {
            anyhow::anyhow!("--aov '{item}': expected KIND=PATH (depth, normal, iterations)")
        })?;
        let slot = match kind.trim() {
            "depth" => &mut a.depth,
            "normal" => &mut a.normal,
            "iterations" => &mut a.iterations,
            other => bail!("--aov '{item}': unknown kind '{other}' (depth, normal, iterations)"),
        };
        *slot = Some(PathBuf::from(path));
    }
    Ok(a)
}

/// The octree and the camera to use when none is given.
pub fn load_scene(args: &SceneArgs) -> anyhow::Result<(ValidOctree, Camera)> {
    if args.svdag {
        bail!("--svdag: this command traces octrees only");
    }
    if let Some(file) = &args.file {
        if args.scene.is_some() {
            bail!("give either FILE or --scene, not both");
        }
        let octree = super::source::open(file, args.depth, args.attributes, &args.model)?;
        // A file built from a built-in scene keeps that scene's framing; others get an overview.
        let cam = match esvo::scene::by_name(&octree.source, octree.depth) {
            Ok(scene) if scene.cube() == octree.cube => scene.camera(),
            _ => esvo::scene::Camera::overview(octree.cube),
        };
        return Ok((octree, cam));
    }
    let name = args.scene.as_deref().unwrap_or("default");
    let entry = esvo::scene::entry(name)?;
    let depth = args.depth.unwrap_or(entry.default_depth);
    let scene = esvo::scene::by_name(name, depth)?;
    let options = BuildOptions {
        attributes: args.attributes,
        cube: scene.cube(),
        source_name: name.to_string(),
        ..Default::default()
    };
    let bar = indicatif::ProgressBar::new_spinner();
    bar.set_style(
        indicatif::ProgressStyle::with_template("{spinner} {msg} {human_pos} voxels ({per_sec}, {elapsed})")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_spinner()),
    );
    bar.set_message(format!("building '{name}' at depth {depth}"));
    bar.enable_steady_tick(std::time::Duration::from_millis(120));
    let built = format::build(&super::WithProgress { inner: scene.as_ref(), bar: &bar }, &options);
    bar.finish_and_clear();
    let octree = built.with_context(|| format!("scene '{name}': build failed"))?;
    let octree = octree.into_valid().with_context(|| format!("scene '{name}': the built octree"))?;
    Ok((octree, scene.camera()))
}

pub fn gpu_context(global: &super::Global) -> anyhow::Result<GpuContext> {
    let shaders = ShaderLibrary::load(global.shader_dir.as_deref())?;
    let options =
        ContextOptions { device: global.device.clone(), shaders: Some(shaders), ..Default::default() };
    Ok(GpuContext::new(&options)?)
}

pub fn run(args: &RenderArgs, global: &super::Global) -> anyhow::Result<()> {
    if let Some(budget) = args.gpu_budget {
        return super::stream::render(args, budget, global);
    }
    let binning = match args.binning.as_deref() {
        Some(mode) => Some(
            esvo::render::binning::BinningConfig::new(mode.parse()?, args.dir_res).context("--dir-res")?,
        ),
        None => None,
    };
    let (w, h) = parse_size(&args.size)?;
    let aovs = parse_aovs(&args.aov)?;
    if args.ao_rays > 64 {
        bail!("--ao-rays {}: at most 64", args.ao_rays);
    }
    let plan = args.cameras.plan()?;
    let count = plan.count();
    // Every output of every frame is checked (and two on one file refused) before any
    // work; all of them are written, or none.
    let mut outputs = OutputSet::new();
    let mut frames = Vec::with_capacity(count);
    for k in 0..count {
        let name =
            |p: &PathBuf| if plan.numbered() { camera_path::numbered_path(p, k, count) } else { p.clone() };
        let mut aov = |kind: &str, path: &Option<PathBuf>| -> anyhow::Result<Option<OutputId>> {
            path.as_ref().map(|p| outputs.add(&name(p)).with_context(|| format!("--aov {kind}"))).transpose()
        };
        let ids = FrameOutputs {
            depth: aov("depth", &aovs.depth)?,
            normal: aov("normal", &aovs.normal)?,
            iterations: aov("iterations", &aovs.iterations)?,
            image: outputs.add(&name(&args.output)).context("-o")?,
            image_path: name(&args.output),
        };
        frames.push(ids);
    }
    let (loaded, default_camera) = super::dag::load_any(&args.scene)?;
    let cameras = plan.cameras(default_camera)?;

    let ctx = gpu_context(global)?;
    let scene = loaded.upload(&ctx)?;
    let mut settings = FrameSettings::new(cameras[0]);
    settings.shading = args.shading;
    settings.lighting.ao_rays = args.ao_rays;
    settings.beam = !args.no_beam;
    settings.binning = binning;
    settings.lod_scale = args.lod_scale;
    settings.ao = args.ao;
    settings.shadows = args.shadows;
    let mut renderer = Renderer::new(&ctx, &scene, w, h, args.ao_rays)?;
    for (camera, ids) in cameras.iter().zip(&frames) {
        settings.camera = *camera;
        let t0 = std::time::Instant::now();
        let out = renderer.render(&scene, &settings)?;
        let elapsed = t0.elapsed();
        // A frame the validation layer objected to is not written.
        super::validation_clean(&ctx)?;

        // Encode everything first, then stage each file; all frames are committed together.
        let mut files: Vec<(OutputId, Vec<u8>)> = vec![(ids.image, image_io::encode_png(w, h, &out.rgba)?)];
        if let Some(id) = ids.depth {
            files.push((id, image_io::encode_depth_exr(w, h, &out.depth)?));
        }
        if let Some(id) = ids.normal {
            files.push((id, image_io::encode_exr_rgb(w, h, &out.normal)?));
        }
        if let Some(id) = ids.iterations {
            files.push((id, image_io::encode_iterations_png(w, h, &out.iterations)?));
        }
        for (id, bytes) in &files {
            outputs.write(*id, |w| w.write_all(bytes))?;
        }
        let hits = out.hits.iter().filter(|h| h.hit()).count();
        outln!(
            "wrote {} ({w}x{h}, {:?} shading, {hits} of {} pixels hit) in {:.3} s on {}",
            ids.image_path.display(),
            args.shading,
            w * h,
            elapsed.as_secs_f64(),
            ctx.info().name
        );
        if cameras.len() == 1 {
            outln!("{}", lod_in_effect(args.lod_scale, loaded.depth(), &out.hits));
        }
    }
    outputs.commit()?;
    if plan.numbered() {
        outln!("{} frames, cameras {}", cameras.len(), plan.source.name());
    }
    Ok(())
}

/// The outputs of one frame.
struct FrameOutputs {
    image: OutputId,
    image_path: PathBuf,
    depth: Option<OutputId>,
    normal: Option<OutputId>,
    iterations: Option<OutputId>,
}

/// The LOD line of `esvo render`: the footprint and the levels the rays stopped at.
fn lod_in_effect(scale: f32, depth: u32, hits: &[esvo::render::TraceHit]) -> String {
    let levels: Vec<u32> = hits.iter().filter(|h| h.hit()).map(|h| 23u32.saturating_sub(h.scale)).collect();
    let rule = if scale == 0.0 {
        "off (--lod-scale 0: always the leaves)".to_string()
    } else {
        format!("scale {scale} (a ray stops at the first voxel narrower than {scale} pixels)")
    };
    let (Some(lo), Some(hi)) = (levels.iter().min(), levels.iter().max()) else {
        return format!("LOD {rule}; no hits");
    };
    let above = levels.iter().filter(|&&l| l < depth).count();
    format!(
        "LOD {rule}; hits at levels {lo}..={hi} (finest level {depth}), {:.1} % above it",
        100.0 * above as f64 / levels.len() as f64
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_and_aovs() {
        assert_eq!(parse_size("1024x768").ok(), Some((1024, 768)));
        assert!(parse_size("0x5").is_err() && parse_size("10").is_err() && parse_size("axb").is_err());
        let a = parse_aovs(&["depth=d.exr".into(), "iterations=i.png".into()]).expect("aovs");
        assert_eq!(a.depth, Some(PathBuf::from("d.exr")));
        assert_eq!(a.iterations, Some(PathBuf::from("i.png")));
        assert!(parse_aovs(&["colour=x.png".into()]).is_err());
        assert!(parse_aovs(&["depth=".into()]).is_err());
    }
}
