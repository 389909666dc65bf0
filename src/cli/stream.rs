//! `esvo stream-index FILE -o OUT.esvo` (write a file with its block index) and
//! `esvo render FILE --gpu-budget MiB [--frames N | --until-converged]
//! [--camera-set orbit:K] [--stats-json PATH] [--stats-csv PATH]`: frames streamed from
//! the file into a GPU pool of that budget (docs/STREAMING.md).

use super::render::{parse_aovs, parse_size, RenderArgs};
use anyhow::{bail, Context};
use clap::Args;
use esvo::output::OutputSet;
use esvo::render::{image_io, Camera, FrameSettings, Renderer, Tracing};
use esvo::stream::gpu::{paged_settings, FrameStats, StreamSettings, Streamer};
use esvo::stream::{write_indexed, BlockFile};
use serde::Serialize;
use std::path::PathBuf;

/// Frames `--until-converged` renders per camera at most.
const MAX_FRAMES_PER_CAMERA: u32 = 2000;

#[derive(Args, Debug)]
pub struct StreamIndexArgs {
    /// An .esvo octree file.
    pub file: PathBuf,
    /// The copy with its block index.
    #[arg(short = 'o', long = "output")]
    pub output: PathBuf,
}

pub fn index(args: &StreamIndexArgs) -> anyhow::Result<()> {
    let octree = esvo::format::file::load(&args.file)?;
    let index = write_indexed(&octree, &args.output).with_context(|| args.output.display().to_string())?;
    outln!("wrote {} ({} blocks indexed)", args.output.display(), index.entries.len());
    Ok(())
}

/// One frame of the statistics file.
#[derive(Serialize)]
struct Row {
    camera: usize,
    #[serde(flatten)]
    stats: FrameStats,
}

#[derive(Serialize)]
struct Report<'a> {
    file: String,
    budget_mib: f64,
    file_block_bytes: u64,
    blocks: usize,
    width: u32,
    height: u32,
    frames: &'a [Row],
}

const CSV_HEADER: &str = "camera,frame,resident_blocks,resident_bytes,requests,misses,overflow,blocks_uploaded,bytes_uploaded,evicted,waiting,frame_ms,converged";

fn csv_line(r: &Row) -> String {
    let s = &r.stats;
    format!(
        "{},{},{},{},{},{},{},{},{},{},{},{:.3},{}",
        r.camera,
        s.frame,
        s.resident_blocks,
        s.resident_bytes,
        s.requests,
        s.misses,
        s.overflow,
        s.blocks_uploaded,
        s.bytes_uploaded,
        s.evicted,
        s.waiting,
        s.frame_ms,
        s.converged
    )
}

/// A PNG of the rays that missed a block, per frame, with the camera changes marked.
fn misses_plot(rows: &[Row], title: &str) -> anyhow::Result<Vec<u8>> {
    use plotters::prelude::*;
    const W: u32 = 720;
    const H: u32 = 300;
    let text = esvo::profile::plots::register_font();
    let ymax = rows.iter().map(|r| r.stats.misses).max().unwrap_or(0).max(1) as f64 * 1.1;
    let xmax = rows.len().max(2) as f64 - 1.0;
    let mut rgb = vec![255u8; (W * H * 3) as usize];
    {
        let fail = |e: &dyn std::fmt::Display| anyhow::anyhow!("--stats-plot: {e}");
        let root = BitMapBackend::with_buffer(&mut rgb, (W, H)).into_drawing_area();
        let mut builder = ChartBuilder::on(&root);
        builder.margin(10);
        if text {
            builder.caption(title, ("sans-serif", 15)).x_label_area_size(30).y_label_area_size(60);
        }
        let mut chart = builder.build_cartesian_2d(0.0..xmax, 0.0..ymax).map_err(|e| fail(&e))?;
        if text {
            chart
                .configure_mesh()
                .x_desc("frame")
                .y_desc("rays missing a block")
                .draw()
                .map_err(|e| fail(&e))?;
        }
        // A grey line where the camera changes.
        let changes = rows.windows(2).enumerate().filter(|(_, p)| p[0].camera != p[1].camera);
        for (i, _) in changes {
            let x = i as f64 + 1.0;
            chart
                .draw_series(LineSeries::new([(x, 0.0), (x, ymax)], RGBColor(200, 200, 200)))
                .map_err(|e| fail(&e))?;
        }
        let points = rows.iter().enumerate().map(|(i, r)| (i as f64, r.stats.misses as f64));
        chart
            .draw_series(LineSeries::new(points, RGBColor(31, 119, 180).stroke_width(2)))
            .map_err(|e| fail(&e))?;
        root.present().map_err(|e| fail(&e))?;
    }
    let rgba: Vec<u8> = rgb.chunks_exact(3).flat_map(|p| [p[0], p[1], p[2], 255]).collect();
    Ok(image_io::encode_png(W, H, &rgba)?)
}

/// The budget in bytes of `--gpu-budget MiB`.
pub fn budget_bytes(mib: f64) -> anyhow::Result<u64> {
    if !(mib.is_finite() && mib > 0.0 && mib <= (1u64 << 24) as f64) {
        bail!("--gpu-budget {mib}: expected MiB, a number > 0");
    }
    Ok((mib * (1u64 << 20) as f64) as u64)
}

/// The frame settings of `esvo render` for a streamed frame (no beam, no binning: the
/// paged trace replaces the scene's own).
fn settings_of(args: &RenderArgs, camera: Camera) -> anyhow::Result<FrameSettings> {
    if args.binning.is_some() {
        bail!("--gpu-budget does not bin rays (--binning)");
    }
    if args.ao == Tracing::Cone || args.shadows == Tracing::Cone {
        bail!("--gpu-budget traces shadows and AO with rays (cones read the whole octree)");
    }
    if args.ao_rays > 64 {
        bail!("--ao-rays {}: at most 64", args.ao_rays);
    }
    let mut settings = FrameSettings::new(camera);
    settings.shading = args.shading;
    settings.lighting.ao_rays = args.ao_rays;
    settings.lod_scale = args.lod_scale;
    Ok(paged_settings(&settings))
}

pub fn render(args: &RenderArgs, budget_mib: f64, global: &super::Global) -> anyhow::Result<()> {
    let budget = budget_bytes(budget_mib)?;
    let Some(path) = &args.scene.file else {
        bail!("--gpu-budget streams an .esvo file: give FILE (written by `esvo stream-index`)");
    };
    if args.scene.scene.is_some() || args.scene.svdag {
        bail!("--gpu-budget streams an .esvo file, not --scene or --svdag");
    }
    if args.frames == Some(0) {
        bail!("--frames 0: at least one frame");
    }
    let (w, h) = parse_size(&args.size)?;
    let aovs = parse_aovs(&args.aov)?;
    let plan = args.cameras.plan()?;
    let mut settings = settings_of(args, Camera::overview(esvo::format::Cube::default()))?;
    let mut outputs = OutputSet::new();
    let image = outputs.add(&args.output).context("-o")?;
    let mut aov = |kind: &str, path: &Option<PathBuf>| {
        path.as_ref().map(|p| outputs.add(p).with_context(|| format!("--aov {kind}"))).transpose()
    };
    let depth_out = aov("depth", &aovs.depth)?;
    let normal_out = aov("normal", &aovs.normal)?;
    let iterations_out = aov("iterations", &aovs.iterations)?;
    let json_out = args.stats_json.as_ref().map(|p| outputs.add(p).context("--stats-json")).transpose()?;
    let csv_out = args.stats_csv.as_ref().map(|p| outputs.add(p).context("--stats-csv")).transpose()?;
    let plot_out = args.stats_plot.as_ref().map(|p| outputs.add(p).context("--stats-plot")).transpose()?;

    let file = BlockFile::open(path)?;
    let info = file.info().clone();
    let scene_camera = match esvo::scene::by_name(&info.source, info.depth) {
        Ok(scene) if scene.cube() == info.cube => scene.camera(),
        _ => Camera::overview(info.cube),
    };
    // --camera, --camera-set orbit:K or --camera-path, as for a resident render.
    let cameras = plan.cameras(scene_camera)?;
    let ctx = super::render::gpu_context(global)?;
    let stream_settings = StreamSettings { host_copy: false, ..StreamSettings::with_budget(budget) };
    let mut streamer =
        Streamer::new(&ctx, file, stream_settings).with_context(|| path.display().to_string())?;
    let mut renderer = Renderer::new(&ctx, streamer.scene(), w, h, args.ao_rays)?;
    let mut rows: Vec<Row> = Vec::new();
    let mut last = None;
    let mut converged_all = true;
    let total_frames = args.frames.unwrap_or(cameras.len() as u32);
    let plan: Vec<(usize, u32)> = if args.until_converged {
        (0..cameras.len()).map(|c| (c, MAX_FRAMES_PER_CAMERA)).collect()
    } else {
        // N frames spread over the cameras in order.
        let k = cameras.len() as u64;
        let mut v: Vec<(usize, u32)> = Vec::new();
        for f in 0..total_frames as u64 {
            let c = (f * k / total_frames as u64) as usize;
            match v.last_mut() {
                Some((lc, n)) if *lc == c => *n += 1,
                _ => v.push((c, 1)),
            }
        }
        v
    };
    for (cam, frames) in plan {
        settings.camera = cameras[cam];
        let mut converged = false;
        for _ in 0..frames {
            let (out, stats) = streamer.render_frame(&mut renderer, &settings)?;
            for f in streamer.take_faults() {
                errln!("warning: {f}");
            }
            converged = stats.converged;
            rows.push(Row { camera: cam, stats });
            last = Some(out);
            if args.until_converged && converged {
                break;
            }
            if args.until_converged {
                streamer.wait_for_loads(std::time::Duration::from_millis(50));
            }
        }
        converged_all &= converged;
    }
    super::validation_clean(&ctx)?;
    let Some(out) = last else { bail!("no frame rendered") };
    let mut files = vec![(image, image_io::encode_png(w, h, &out.rgba)?)];
    if let Some(id) = depth_out {
        files.push((id, image_io::encode_depth_exr(w, h, &out.depth)?));
    }
    if let Some(id) = normal_out {
        files.push((id, image_io::encode_exr_rgb(w, h, &out.normal)?));
    }
    if let Some(id) = iterations_out {
        files.push((id, image_io::encode_iterations_png(w, h, &out.iterations)?));
    }
    if let Some(id) = json_out {
        let report = Report {
            file: path.display().to_string(),
            budget_mib,
            file_block_bytes: 4 * info.word_count,
            blocks: info.blocks.len(),
            width: w,
            height: h,
            frames: &rows,
        };
        files.push((id, serde_json::to_vec_pretty(&report)?));
    }
    if let Some(id) = csv_out {
        let mut text = String::from(CSV_HEADER);
        text.push('\n');
        for r in &rows {
            text.push_str(&csv_line(r));
            text.push('\n');
        }
        files.push((id, text.into_bytes()));
    }
    if let Some(id) = plot_out {
        let title = format!(
            "{}: {:.1} MiB of blocks, {budget_mib} MiB budget, {w}x{h}",
            path.file_name().map_or(String::new(), |n| n.to_string_lossy().into_owned()),
            (4 * info.word_count) as f64 / (1u64 << 20) as f64
        );
        files.push((id, misses_plot(&rows, &title)?));
    }
    for (id, bytes) in &files {
        outputs.write(*id, |w| w.write_all(bytes))?;
    }
    outputs.commit()?;
    let uploaded: u64 = rows.iter().map(|r| r.stats.bytes_uploaded).sum();
    let first_converged = rows.iter().position(|r| r.stats.converged);
    outln!(
        "wrote {} ({w}x{h}, {:?} shading, streamed under {budget_mib} MiB: {} frames, {}, {} of {} blocks resident, {:.2} MiB uploaded)",
        args.output.display(),
        args.shading,
        rows.len(),
        match (first_converged, converged_all) {
            (Some(f), true) => format!("converged (first at frame {f})"),
            _ => "not converged".to_string(),
        },
        streamer.residency().resident(),
        info.blocks.len(),
        uploaded as f64 / (1u64 << 20) as f64
    );
    // Per camera: the frames it took to converge (counted from its first frame), or why not.
    let mut per_camera = Vec::new();
    for cam in 0..cameras.len() {
        let own: Vec<&FrameStats> = rows.iter().filter(|r| r.camera == cam).map(|r| &r.stats).collect();
        let Some(last) = own.last() else { continue };
        per_camera.push(match own.iter().position(|s| s.converged) {
            Some(f) if last.converged => format!("{}", f + 1),
            _ => "-".to_string(),
        });
        // Blocks read but none placed: the pool is full of blocks the previous frame used.
        if !last.converged && last.waiting > 0 && last.blocks_uploaded == 0 {
            errln!(
                "warning: {}: camera {cam} not converged after {} frames: {} blocks read from the file \
                 found no room in the {budget_mib} MiB pool, full of blocks the view uses (a view that \
                 needs more than the budget never converges)",
                path.display(),
                own.len(),
                last.waiting
            );
        } else if args.until_converged && !last.converged {
            errln!("warning: {}: camera {cam} not converged after {} frames", path.display(), own.len());
        }
    }
    outln!("frames to converge per camera: {}", per_camera.join(" "));
    Ok(())
}

/// `esvo bench FILE --gpu-budget MiB`: frame times of an orbit streamed from a cold pool
/// under the budget, and of the same orbit with the whole file resident, in one run.
pub fn bench(
    args: &super::bench::BenchArgs,
    budget_mib: f64,
    (w, h): (u32, u32),
    global: &super::Global,
) -> anyhow::Result<()> {
    let budget = budget_bytes(budget_mib)?;
    let Some(path) = &args.scene.file else {
        bail!("--gpu-budget streams an .esvo file: give FILE (written by `esvo stream-index`)");
    };
    let camera = args.cameras.camera.as_deref().map(Camera::parse).transpose()?;
    let info = BlockFile::open(path)?.info().clone();
    let base = camera.unwrap_or_else(|| match esvo::scene::by_name(&info.source, info.depth) {
        Ok(scene) if scene.cube() == info.cube => scene.camera(),
        _ => Camera::overview(info.cube),
    });
    let frames = args.frames.max(2) as usize * 4;
    let cameras = esvo::profile::camera_set(&format!("orbit:{frames}"), &base)?;
    let mut settings = FrameSettings::new(base);
    settings.lighting.ao_rays = args.ao_rays.min(64);
    settings.lod_scale = args.lod_scale;
    let settings = paged_settings(&settings);
    let ctx = super::render::gpu_context(global)?;
    let file_bytes = 4 * info.word_count;
    let open = |budget: u64| -> anyhow::Result<Streamer> {
        let s = StreamSettings { host_copy: false, ..StreamSettings::with_budget(budget) };
        Streamer::new(&ctx, BlockFile::open(path)?, s).with_context(|| path.display().to_string())
    };
    // Resident: every block loaded first (until converged on each camera), then timed.
    let mut resident = open(file_bytes + (8 << 20))?;
    let mut renderer = Renderer::new(&ctx, resident.scene(), w, h, settings.lighting.ao_rays)?;
    let at = |c: &Camera| FrameSettings { camera: *c, ..settings };
    for c in &cameras {
        for _ in 0..MAX_FRAMES_PER_CAMERA {
            if resident.render_frame(&mut renderer, &at(c))?.1.converged {
                break;
            }
            resident.wait_for_loads(std::time::Duration::from_millis(20));
        }
    }
    let mut resident_ms = Vec::new();
    for c in &cameras {
        resident_ms.push(resident.render_frame(&mut renderer, &at(c))?.1.frame_ms);
    }
    drop(renderer);
    drop(resident);
    // Streaming: a cold pool under the budget, one frame per camera, never waiting for loads.
    let mut streamer = open(budget)?;
    let mut renderer = Renderer::new(&ctx, streamer.scene(), w, h, settings.lighting.ao_rays)?;
    let mut stream_ms = Vec::new();
    let (mut misses, mut uploaded) = (0u64, 0u64);
    for c in &cameras {
        let s = streamer.render_frame(&mut renderer, &at(c))?.1;
        for f in streamer.take_faults() {
            errln!("warning: {f}");
        }
        stream_ms.push(s.frame_ms);
        misses += s.misses;
        uploaded += s.bytes_uploaded;
    }
    super::validation_clean(&ctx)?;
    let (rm, sm) = (esvo::stats::median(&resident_ms), esvo::stats::median(&stream_ms));
    let max = |v: &[f64]| v.iter().copied().fold(0.0f64, f64::max);
    let report = serde_json::json!({
        "file": path.display().to_string(),
        "budget_mib": budget_mib,
        "file_block_bytes": file_bytes,
        "size": [w, h],
        "frames": cameras.len(),
        "resident_frame_ms": esvo::stats::Summary::of(&resident_ms),
        "streaming_frame_ms": esvo::stats::Summary::of(&stream_ms),
        "median_ratio": sm / rm,
        "max_ratio": max(&stream_ms) / max(&resident_ms),
        "streaming_misses": misses,
        "streaming_bytes_uploaded": uploaded,
        "device": ctx.info().name,
    });
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        outln!(
            "{} frames {w}x{h} along an orbit on {}: resident median {rm:.3} ms, streaming under {budget_mib} MiB median {sm:.3} ms (ratio {:.2}, max {:.2}); {misses} ray misses, {:.2} MiB uploaded",
            cameras.len(),
            ctx.info().name,
            sm / rm,
            max(&stream_ms) / max(&resident_ms),
            uploaded as f64 / (1u64 << 20) as f64
        );
    }
    Ok(())
}
