//! `esvo stream-index FILE -o OUT.esvo` (write a file with its block index) and
//! `esvo render FILE --gpu-budget MiB [--frames N | --until-converged]
//! [--camera-set orbit:K] [--stats-json PATH] [--stats-csv PATH]`: frames streamed from
//! the file into a GPU pool of that budget (docs/STREAMING.md).

use super::render::{parse_size, RenderArgs};
use anyhow::{bail, Context};
use clap::Args;
use esvo::output::OutputSet;
use esvo::render::{image_io, Camera};
use esvo::stream::frame::{primary_rays, shade};
use esvo::stream::gpu::{FrameStats, StreamSettings, Streamer};
use esvo::stream::{write_indexed, BlockFile};
use serde::Serialize;
use std::path::PathBuf;

/// Frames `--until-converged` renders per camera at most.
const MAX_FRAMES_PER_CAMERA: u32 = 2000;

#[derive(Args, Debug)]
pub struct StreamIndexArgs {
    /// An .esvo octree file (palette attributes).
    pub file: PathBuf,
    /// The copy with its block index.
    #[arg(short = 'o', long = "output")]
    pub output: PathBuf,
}

pub fn index(args: &StreamIndexArgs) -> anyhow::Result<()> {
    let octree = esvo::format::file::load(&args.file)?;
    if octree.attributes.mode() != esvo::format::AttributeMode::Palette {
        bail!(
            "{}: streaming needs palette attributes (compact records live outside the blocks)",
            args.file.display()
        );
    }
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

const CSV_HEADER: &str = "camera,frame,resident_blocks,resident_bytes,requests,misses,overflow,blocks_uploaded,bytes_uploaded,evicted,frame_ms,converged";

fn csv_line(r: &Row) -> String {
    let s = &r.stats;
    format!(
        "{},{},{},{},{},{},{},{},{},{},{:.3},{}",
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
        s.frame_ms,
        s.converged
    )
}

/// The budget in bytes of `--gpu-budget MiB`.
pub fn budget_bytes(mib: f64) -> anyhow::Result<u64> {
    if !(mib.is_finite() && mib > 0.0 && mib <= (1u64 << 24) as f64) {
        bail!("--gpu-budget {mib}: expected MiB, a number > 0");
    }
    Ok((mib * (1u64 << 20) as f64) as u64)
}

pub fn render(args: &RenderArgs, budget_mib: f64, global: &super::Global) -> anyhow::Result<()> {
    let budget = budget_bytes(budget_mib)?;
    let Some(path) = &args.scene.file else {
        bail!("--gpu-budget streams an .esvo file: give FILE (written by `esvo stream-index`)");
    };
    if args.scene.scene.is_some() || args.scene.svdag {
        bail!("--gpu-budget streams an .esvo file, not --scene or --svdag");
    }
    if args.aov.iter().any(|a| !a.starts_with("depth=")) {
        bail!("--gpu-budget writes the depth AOV only (--aov depth=PATH.exr)");
    }
    if args.frames == Some(0) {
        bail!("--frames 0: at least one frame");
    }
    let (w, h) = parse_size(&args.size)?;
    let plan = args.cameras.plan()?;
    let mut outputs = OutputSet::new();
    let image = outputs.add(&args.output).context("-o")?;
    let depth_out = args
        .aov
        .iter()
        .find_map(|a| a.strip_prefix("depth="))
        .map(|p| outputs.add(&PathBuf::from(p)).context("--aov depth"))
        .transpose()?;
    let json_out = args.stats_json.as_ref().map(|p| outputs.add(p).context("--stats-json")).transpose()?;
    let csv_out = args.stats_csv.as_ref().map(|p| outputs.add(p).context("--stats-csv")).transpose()?;

    let file = BlockFile::open(path)?;
    let info = file.info().clone();
    let scene_camera = match esvo::scene::by_name(&info.source, info.depth) {
        Ok(scene) if scene.cube() == info.cube => scene.camera(),
        _ => Camera::overview(info.cube),
    };
    // --camera, --camera-set orbit:K or --camera-path, as for a resident render.
    let cameras = plan.cameras(scene_camera)?;
    let ctx = super::render::gpu_context(global)?;
    let mut streamer = Streamer::new(&ctx, file, StreamSettings::with_budget(budget))?;
    let ray_sets: Vec<_> =
        cameras.iter().map(|c| primary_rays(c, &info.cube, w, h, args.lod_scale)).collect();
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
        let rays = &ray_sets[cam];
        let mut converged = false;
        for _ in 0..frames {
            let (hits, stats) = streamer.frame(rays)?;
            for f in streamer.take_faults() {
                errln!("warning: {f}");
            }
            converged = stats.converged;
            rows.push(Row { camera: cam, stats });
            last = Some((cam, hits));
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
    let Some((cam, hits)) = last else { bail!("no frame rendered") };
    let picture = shade(streamer.host_pool(), &ray_sets[cam], &hits, &info.cube);
    let mut files = vec![(image, image_io::encode_png(w, h, &picture.rgba)?)];
    if let Some(id) = depth_out {
        files.push((id, image_io::encode_depth_exr(w, h, &picture.depth)?));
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
    for (id, bytes) in &files {
        outputs.write(*id, |w| w.write_all(bytes))?;
    }
    outputs.commit()?;
    let uploaded: u64 = rows.iter().map(|r| r.stats.bytes_uploaded).sum();
    let first_converged = rows.iter().position(|r| r.stats.converged);
    outln!(
        "wrote {} ({w}x{h}, streamed under {budget_mib} MiB: {} frames, {}, {} of {} blocks resident, {:.2} MiB uploaded)",
        args.output.display(),
        rows.len(),
        match (first_converged, converged_all) {
            (Some(f), true) => format!("converged (first at frame {f})"),
            _ => "not converged".to_string(),
        },
        streamer.residency().resident(),
        info.blocks.len(),
        uploaded as f64 / (1u64 << 20) as f64
    );
    if args.until_converged && !converged_all {
        errln!("warning: {}: not converged after {MAX_FRAMES_PER_CAMERA} frames per camera", path.display());
    }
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
    let rays: Vec<_> = cameras.iter().map(|c| primary_rays(c, &info.cube, w, h, args.lod_scale)).collect();
    let ctx = super::render::gpu_context(global)?;
    let file_bytes = 4 * info.word_count;
    // Resident: every block loaded first (until converged on each camera), then timed.
    let mut resident =
        Streamer::new(&ctx, BlockFile::open(path)?, StreamSettings::with_budget(file_bytes + (8 << 20)))?;
    for r in &rays {
        for _ in 0..MAX_FRAMES_PER_CAMERA {
            if resident.frame(r)?.1.converged {
                break;
            }
            resident.wait_for_loads(std::time::Duration::from_millis(20));
        }
    }
    let mut resident_ms = Vec::new();
    for r in &rays {
        resident_ms.push(resident.frame(r)?.1.frame_ms);
    }
    drop(resident);
    // Streaming: a cold pool under the budget, one frame per camera, never waiting for loads.
    let mut streamer = Streamer::new(&ctx, BlockFile::open(path)?, StreamSettings::with_budget(budget))?;
    let mut stream_ms = Vec::new();
    let (mut misses, mut uploaded) = (0u64, 0u64);
    for r in &rays {
        let s = streamer.frame(r)?.1;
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
        "frames": rays.len(),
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
            rays.len(),
            ctx.info().name,
            sm / rm,
            max(&stream_ms) / max(&resident_ms),
            uploaded as f64 / (1u64 << 20) as f64
        );
    }
    Ok(())
}
