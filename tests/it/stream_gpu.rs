//! The paged trace kernel against its CPU twin, and the streaming frame loop on lavapipe:
//! convergence to the fully resident picture, and the faults.

#![cfg(feature = "vulkan")]

use crate::common::gpu::{assert_clean, context};
use crate::stream_index::{multi_block, pool};
use esvo::abi::Hit;
use esvo::constants::PAGE_BYTES;
use esvo::format::raycast::{cast_ray, CastOptions, Ray};
use esvo::render::{FrameSettings, GpuScene, RenderOutput, Renderer, ShadingMode};
use esvo::scene::camera::Camera;
use esvo::stream::frame::{primary_rays, shade, Picture};
use esvo::stream::gpu::{paged_settings, trace_once, FrameStats, StreamSettings, Streamer};
use esvo::stream::pages::block_pages;
use esvo::stream::{cast_paged, write_indexed, BlockFile, BlockIndex, StreamError};
use std::collections::BTreeSet;
use std::path::Path;

fn camera(tree: &esvo::format::Octree) -> Camera {
    esvo::scene::by_name("default", tree.depth).expect("scene").camera()
}

#[test]
fn gpu_paged_trace_equals_the_cpu_twin_on_a_partial_pool() {
    let ctx = context();
    let tree = multi_block(8);
    let index = BlockIndex::build(&tree).unwrap();
    // Block 0 and every other block, by id.
    let resident: Vec<u32> = (0..tree.blocks.len() as u32).filter(|b| b % 2 == 0).collect();
    let (words, map) = pool(&tree, &resident);
    let mem = map.memory(&words);
    let rays = primary_rays(&camera(&tree), &tree.cube, 48, 32, 0.0);
    let blocks = tree.blocks.len() as u32;
    let (hits, fb) =
        trace_once(&ctx, &words, &map, tree.root, blocks, tree.has_contours, 4096, &rays).unwrap();
    assert_clean(&ctx);
    let options = CastOptions { contours: tree.has_contours, ..Default::default() };
    let mut want_blocks = BTreeSet::new();
    let (mut stops, mut differ) = (0, 0);
    for (i, (r, rec)) in rays.iter().zip(&hits).enumerate() {
        let ray = Ray {
            o: [r.origin_sz[0], r.origin_sz[1], r.origin_sz[2]],
            d: [r.dir_sz[0], r.dir_sz[1], r.dir_sz[2]],
            orig_sz: r.origin_sz[3],
            dir_sz: r.dir_sz[3],
        };
        let cpu = cast_paged(&mem, tree.root, &ray, &options).unwrap();
        let gpu = Hit::unpack(*rec);
        if let Some(b) = cpu.absent {
            want_blocks.insert(b);
            stops += 1;
        }
        // Spec §10: discrete outcomes identical but for rare float ties, t within 1e-5.
        let same = gpu.hit() == cpu.cast.hit
            && (!cpu.cast.hit
                || (gpu.node, gpu.child, gpu.scale) == (cpu.cast.node, cpu.cast.child, cpu.cast.scale));
        if !same {
            differ += 1;
            continue;
        }
        if cpu.cast.hit {
            assert!((gpu.t - cpu.cast.t).abs() <= 1e-5, "ray {i}: t {} vs {}", gpu.t, cpu.cast.t);
        }
    }
    assert!(differ <= 1 + rays.len() / 1000, "{differ} rays differ");
    assert!(stops > 0 && !want_blocks.is_empty());
    let got: BTreeSet<u32> = fb.requests.iter().map(|&(b, _)| b).collect();
    assert!(
        got.symmetric_difference(&want_blocks).count() <= differ,
        "requested {got:?}, CPU twin {want_blocks:?}"
    );
    assert_eq!(fb.count as usize, got.len());
    assert_eq!(fb.overflow, 0);
    // Every request names an absent block; counts add up to the rays that stopped.
    assert!(got.iter().all(|b| !resident.contains(b) && (*b as usize) < index.entries.len()));
    assert!(fb.requests.iter().map(|&(_, n)| n as usize).sum::<usize>().abs_diff(stops) <= differ);

    // A list of one: the others are counted as overflow, not lost.
    let (_, small) = trace_once(&ctx, &words, &map, tree.root, blocks, tree.has_contours, 1, &rays).unwrap();
    assert_eq!(small.requests.len(), 1);
    assert_eq!(small.count as usize, got.len());
    assert_eq!(small.overflow as usize, got.len() - 1);
    assert_clean(&ctx);
}

/// Frames until one is converged (at most `max`); the last frame's picture and all stats.
fn converge(
    streamer: &mut Streamer,
    rays: &[esvo::abi::Ray],
    cube: &esvo::format::Cube,
    max: u32,
) -> (Picture, Vec<FrameStats>, Vec<[u32; 4]>) {
    let mut stats = Vec::new();
    for _ in 0..max {
        let (hits, s) = streamer.frame(rays).unwrap();
        let done = s.converged;
        stats.push(s);
        if done {
            return (shade(streamer.host_pool(), rays, &hits, cube), stats, hits);
        }
        streamer.wait_for_loads(std::time::Duration::from_millis(200));
    }
    panic!("not converged after {max} frames: {:?}", stats.last());
}

fn indexed_file(dir: &Path) -> (esvo::format::ValidOctree, std::path::PathBuf) {
    let tree = multi_block(8);
    let path = dir.join("multi.esvo");
    write_indexed(&tree, &path).unwrap();
    (tree, path)
}

#[test]
fn quarter_budget_converges_to_the_resident_picture() {
    let ctx = context();
    let dir = tempfile::tempdir().unwrap();
    let (tree, path) = indexed_file(dir.path());
    let total = 4 * tree.words.len() as u64;
    // The blocks are subtrees (root to leaves), so a view needs every block its rays
    // enter: narrow the field of view until the view's blocks fit a quarter of the file,
    // measured on a cold pool with room for everything (nothing is evicted there).
    let mut chosen = None;
    for fov in [60.0, 30.0, 15.0, 8.0, 4.0, 2.0] {
        let cam = Camera { fov_deg: fov, ..camera(&tree) };
        let rays = primary_rays(&cam, &tree.cube, 64, 48, 1.0);
        let mut full =
            Streamer::new(&ctx, BlockFile::open(&path).unwrap(), StreamSettings::with_budget(2 * total))
                .unwrap();
        let (want, stats, want_hits) = converge(&mut full, &rays, &tree.cube, 200);
        let pages: u64 = (0..tree.blocks.len())
            .filter(|&b| full.residency().is_resident(b as u32))
            .map(|b| block_pages(&tree.blocks[b]) as u64)
            .sum();
        assert_eq!(stats.iter().map(|s| s.evicted).sum::<u32>(), 0);
        if (pages + 1) * PAGE_BYTES as u64 <= total / 4 && full.residency().resident() > 2 {
            chosen = Some((rays, full, want, want_hits));
            break;
        }
    }
    let (rays, full, want, want_hits) = chosen.expect("a view whose blocks fit a quarter of the file");
    let mut paged =
        Streamer::new(&ctx, BlockFile::open(&path).unwrap(), StreamSettings::with_budget(total / 4)).unwrap();
    let (got, stats, _) = converge(&mut paged, &rays, &tree.cube, 400);
    assert_clean(&ctx);
    assert!(stats.len() > 1 && stats[0].misses > 0, "the first frame had missing blocks");
    assert!(paged.residency().resident() < tree.blocks.len(), "a quarter budget holds only part of the file");
    assert!(stats.iter().all(|s| s.resident_bytes <= total / 4));
    assert_eq!(
        got.depth.iter().map(|d| d.to_bits()).collect::<Vec<_>>(),
        want.depth.iter().map(|d| d.to_bits()).collect::<Vec<_>>()
    );
    assert_eq!(got.rgba, want.rgba);
    // The resident render itself agrees with the reference cast (spec §10; node read back
    // to the file's dwords).
    let options = CastOptions { contours: tree.has_contours, ..Default::default() };
    let mem = full.residency().map.memory(full.host_pool());
    let mut differ = 0;
    for (r, rec) in rays.iter().zip(&want_hits) {
        let ray = Ray {
            o: [r.origin_sz[0], r.origin_sz[1], r.origin_sz[2]],
            d: [r.dir_sz[0], r.dir_sz[1], r.dir_sz[2]],
            orig_sz: r.origin_sz[3],
            dir_sz: r.dir_sz[3],
        };
        let cpu = cast_ray(&tree.words, tree.root, &ray, &options).unwrap();
        let h = Hit::unpack(*rec);
        let same = h.hit() == cpu.hit
            && (!cpu.hit || (mem.virtual_of(h.node), h.child) == (Some(cpu.node), cpu.child));
        if !same {
            differ += 1;
        } else if cpu.hit {
            assert!((h.t - cpu.t).abs() <= 1e-5);
        }
    }
    assert!(differ <= 1 + rays.len() / 1000, "{differ} rays differ from the reference");
}

#[test]
fn faults_are_reported_once_and_the_render_goes_on() {
    let ctx = context();
    let dir = tempfile::tempdir().unwrap();
    let (tree, path) = indexed_file(dir.path());
    let total = 4 * tree.words.len() as u64;
    // Below the root block: a clean error.
    let root_bytes = 4 * tree.blocks[0].len as u64;
    let err =
        Streamer::new(&ctx, BlockFile::open(&path).unwrap(), StreamSettings::with_budget(root_bytes / 2))
            .err()
            .unwrap();
    assert!(matches!(err, StreamError::Budget(_)), "{err}");
    assert!(err.to_string().contains("smaller than the root block"), "{err}");

    // Blocks this view needs: from a clean run.
    let rays = primary_rays(&camera(&tree), &tree.cube, 64, 48, 0.0);
    let mut clean =
        Streamer::new(&ctx, BlockFile::open(&path).unwrap(), StreamSettings::with_budget(2 * total)).unwrap();
    converge(&mut clean, &rays, &tree.cube, 300);
    let needed: Vec<usize> =
        (1..tree.blocks.len()).filter(|&b| clean.residency().is_resident(b as u32)).collect();
    assert!(needed.len() >= 2, "{needed:?}");
    let (victim, last) = (needed[0], needed[needed.len() - 1]);

    let (_, layout) = esvo::format::file::read_with_layout(&path).unwrap();
    let blks = layout.sections.iter().find(|s| &s.tag == b"BLKS").unwrap().offset as usize;
    let original = std::fs::read(&path).unwrap();

    // A flipped bit in a needed block, then a file cut inside the last needed block,
    // each after the file was opened.
    let corrupt = |bytes: &mut Vec<u8>| bytes[blks + 4 * tree.blocks[victim].start as usize + 12] ^= 0x10;
    let cut = |bytes: &mut Vec<u8>| bytes.truncate(blks + 4 * tree.blocks[last].start as usize + 16);
    for (what, change, bad) in
        [("checksum", &corrupt as &dyn Fn(&mut Vec<u8>), victim), ("read failed", &cut, last)]
    {
        std::fs::write(&path, &original).unwrap();
        let file = BlockFile::open(&path).unwrap();
        let mut bytes = original.clone();
        change(&mut bytes);
        std::fs::write(&path, &bytes).unwrap();
        let mut s = Streamer::new(&ctx, file, StreamSettings::with_budget(2 * total)).unwrap();
        let mut faults = Vec::new();
        let mut done = false;
        for _ in 0..300 {
            let (_, st) = s.frame(&rays).unwrap();
            faults.extend(s.take_faults());
            if st.converged {
                done = true;
                break;
            }
            s.wait_for_loads(std::time::Duration::from_millis(200));
        }
        assert!(done, "{what}: the render goes on around the bad block and converges");
        assert_clean(&ctx);
        assert!(
            faults
                .iter()
                .all(|f| f.contains("multi.esvo") && f.contains(what) && f.contains("treated as absent")),
            "{faults:?}"
        );
        assert_eq!(
            faults.iter().filter(|f| f.contains(&format!("block {bad}:"))).count(),
            1,
            "{what}: {faults:?}"
        );
        let unique: BTreeSet<&String> = faults.iter().collect();
        assert_eq!(unique.len(), faults.len(), "each block reported once: {faults:?}");
        assert!(!s.residency().is_resident(bad as u32));
    }
}

/// Shaded frames until one is converged (at most `max`): its outputs and all stats.
/// Renders whole frames until `streamer` converges (at most `max`): the last frame, each frame's
/// stats and the faults reported on the way.
pub(crate) fn converge_shaded(
    streamer: &mut Streamer,
    renderer: &mut Renderer,
    settings: &FrameSettings,
    max: u32,
) -> (RenderOutput, Vec<FrameStats>, Vec<String>) {
    let (mut stats, mut faults) = (Vec::new(), Vec::new());
    for _ in 0..max {
        let (out, s) = streamer.render_frame(renderer, settings).unwrap();
        faults.extend(streamer.take_faults());
        let done = s.converged;
        stats.push(s);
        if done {
            return (out, stats, faults);
        }
        streamer.wait_for_loads(std::time::Duration::from_millis(200));
    }
    panic!("not converged after {max} frames: {:?}", stats.last());
}

pub(crate) fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|d| d.to_bits()).collect()
}

/// A converged `paged` streamer renders each of `shadings` exactly as the `resident`
/// renderer does (image, depth, normal and iterations, bit for bit) without an upload, on
/// a view where at least a quarter of the pixels hit.
pub(crate) fn assert_converged_frames_equal(
    paged: &mut Streamer,
    renderer: &mut Renderer,
    resident: &mut Renderer,
    scene: &GpuScene,
    settings: &FrameSettings,
    shadings: &[ShadingMode],
) {
    for &shading in shadings {
        let s = FrameSettings { shading, ..*settings };
        let want = resident.render(scene, &s).unwrap();
        let (got, st) = paged.render_frame(renderer, &s).unwrap();
        assert!(st.converged && st.blocks_uploaded == 0, "{shading:?}: {st:?}");
        assert!(want.hits.iter().filter(|h| h.hit()).count() > want.hits.len() / 4);
        assert_eq!(bits(&got.depth), bits(&want.depth), "{shading:?}: depth AOV");
        let normals =
            |o: &RenderOutput| o.normal.iter().flat_map(|n| n.map(f32::to_bits)).collect::<Vec<_>>();
        assert_eq!(normals(&got), normals(&want), "{shading:?}: normal AOV");
        assert_eq!(got.iterations, want.iterations, "{shading:?}: iterations");
        assert!(got.rgba == want.rgba, "{shading:?}: image");
    }
}

#[test]
fn quarter_budget_shaded_frames_equal_the_resident_render() {
    let ctx = context();
    let dir = tempfile::tempdir().unwrap();
    let (tree, path) = indexed_file(dir.path());
    let total = 4 * tree.words.len() as u64;
    let (w, h) = (64, 48);
    let scene = GpuScene::upload(&ctx, &tree).unwrap();
    let mut resident = Renderer::new(&ctx, &scene, w, h, 2).unwrap();
    let settings_at = |fov: f32| {
        let mut s = FrameSettings::new(Camera { fov_deg: fov, ..camera(&tree) });
        s.lighting.ao_rays = 2;
        paged_settings(&s)
    };
    // Shadow and AO rays reach blocks too: narrow the view until every block a shaded
    // frame needs fits a quarter of the file (measured on a cold pool with room for all).
    let mut chosen = None;
    for fov in [30.0, 15.0, 8.0, 4.0, 2.0, 1.0] {
        let settings = settings_at(fov);
        let mut full =
            Streamer::new(&ctx, BlockFile::open(&path).unwrap(), StreamSettings::with_budget(2 * total))
                .unwrap();
        let mut r = Renderer::new(&ctx, full.scene(), w, h, 2).unwrap();
        let (_, stats, _) = converge_shaded(&mut full, &mut r, &settings, 200);
        assert_eq!(stats.iter().map(|s| s.evicted).sum::<u32>(), 0);
        let pages: u64 = (0..tree.blocks.len())
            .filter(|&b| full.residency().is_resident(b as u32))
            .map(|b| block_pages(&tree.blocks[b]) as u64)
            .sum();
        if (pages + 1) * PAGE_BYTES as u64 <= total / 4 && full.residency().resident() > 2 {
            chosen = Some(settings);
            break;
        }
    }
    let settings = chosen.expect("a view whose blocks fit a quarter of the file");
    let mut paged =
        Streamer::new(&ctx, BlockFile::open(&path).unwrap(), StreamSettings::with_budget(total / 4)).unwrap();
    let mut renderer = Renderer::new(&ctx, paged.scene(), w, h, 2).unwrap();
    let (_, stats, _) = converge_shaded(&mut paged, &mut renderer, &settings, 400);
    assert!(stats.len() > 1 && stats[0].misses > 0, "the first frame had missing blocks");
    assert!(paged.residency().resident() < tree.blocks.len(), "a quarter budget holds only part of the file");
    assert!(stats.iter().all(|s| s.resident_bytes <= total / 4));
    // Converged: every shading mode and AOV equals the resident render, bit for bit.
    let all = [
        ShadingMode::Full,
        ShadingMode::Albedo,
        ShadingMode::Normal,
        ShadingMode::Depth,
        ShadingMode::Iterations,
    ];
    assert_converged_frames_equal(&mut paged, &mut renderer, &mut resident, &scene, &settings, &all);
    assert_clean(&ctx);
}

/// A view that needs more blocks than the budget holds: once the pool is full of blocks
/// the view uses, the blocks read from the file find no room (`waiting`), nothing more is
/// placed and the frames never converge; with room for the file the same view converges
/// without a block waiting. The command names the cause.
#[test]
fn a_view_larger_than_the_budget_keeps_blocks_waiting() {
    let ctx = context();
    let dir = tempfile::tempdir().unwrap();
    let (tree, path) = indexed_file(dir.path());
    let total = 4 * tree.words.len() as u64;
    let mut settings = FrameSettings::new(camera(&tree));
    settings.lighting.ao_rays = 2;
    let settings = paged_settings(&settings);
    let (w, h) = (32, 24);
    let mut full =
        Streamer::new(&ctx, BlockFile::open(&path).unwrap(), StreamSettings::with_budget(2 * total)).unwrap();
    let mut r = Renderer::new(&ctx, full.scene(), w, h, 2).unwrap();
    let (_, stats, _) = converge_shaded(&mut full, &mut r, &settings, 300);
    assert!(stats.iter().all(|s| s.waiting == 0), "{stats:?}");
    let needed: Vec<u32> =
        (0..tree.blocks.len() as u32).filter(|&b| full.residency().is_resident(b)).collect();
    let pages: u64 = needed.iter().map(|&b| block_pages(&tree.blocks[b as usize]) as u64).sum();
    assert!(needed.len() > 8, "{} blocks needed", needed.len());
    // A quarter of what the view needs (above the root block).
    let root = block_pages(&tree.blocks[0]) as u64;
    let budget = (pages / 4).max(root + 2) * PAGE_BYTES as u64;
    let mut small =
        Streamer::new(&ctx, BlockFile::open(&path).unwrap(), StreamSettings::with_budget(budget)).unwrap();
    let mut r = Renderer::new(&ctx, small.scene(), w, h, 2).unwrap();
    let mut stats = Vec::new();
    for _ in 0..60 {
        let (_, s) = small.render_frame(&mut r, &settings).unwrap();
        stats.push(s);
        small.wait_for_loads(std::time::Duration::from_millis(50));
    }
    assert!(stats.iter().all(|s| !s.converged && s.resident_bytes <= budget), "{stats:?}");
    let stuck = &stats[stats.len() - 10..];
    assert!(stuck.iter().all(|s| s.waiting > 0 && s.blocks_uploaded == 0 && s.misses > 0), "{stuck:?}");
    assert!(small.residency().resident() < needed.len());
    assert!(small.take_faults().is_empty());
    assert_clean(&ctx);

    #[cfg(feature = "cli")]
    {
        use crate::common::cli::{run, text};
        let file = path.display().to_string();
        let png = dir.path().join("w.png").display().to_string();
        let mib = format!("{}", budget as f64 / (1u64 << 20) as f64);
        let args = ["render", &file, "--gpu-budget", &mib, "--frames", "200", "--size", "32x24"];
        let out = run(&[&args[..], &["--ao-rays", "2", "-o", &png]].concat());
        assert!(out.status.success(), "{}", text(&out.stderr));
        let (stdout, stderr) = (text(&out.stdout), text(&out.stderr));
        assert!(
            stdout.contains("not converged") && stdout.contains("frames to converge per camera: -"),
            "{stdout}"
        );
        assert!(
            stderr.contains("camera 0 not converged after 200 frames") && stderr.contains("found no room"),
            "{stderr}"
        );
    }
}

#[test]
fn hooked_frames_refuse_what_reads_the_whole_octree() {
    let ctx = context();
    let dir = tempfile::tempdir().unwrap();
    let (tree, path) = indexed_file(dir.path());
    let mut s =
        Streamer::new(&ctx, BlockFile::open(&path).unwrap(), StreamSettings::with_budget(1 << 20)).unwrap();
    let mut r = Renderer::new(&ctx, s.scene(), 16, 16, 1).unwrap();
    let mut settings = FrameSettings::new(camera(&tree));
    settings.lighting.ao_rays = 1;
    settings.ao = esvo::render::Tracing::Cone;
    let err = s.render_frame(&mut r, &settings).expect_err("cones refused");
    assert!(err.to_string().contains("cones off"), "{err}");
    // The refused frame left no frame open: the next one renders.
    settings.ao = esvo::render::Tracing::Rays;
    let (_, st) = s.render_frame(&mut r, &settings).unwrap();
    assert_eq!(st.frame, 0);
    assert!(s.end_frame().is_err(), "no frame is open");
    assert_clean(&ctx);
}

#[cfg(feature = "cli")]
#[test]
fn cli_streamed_render_equals_the_resident_render() {
    use crate::common::cli::{assert_one_line_error, run, text};
    let dir = tempfile::tempdir().unwrap();
    let (_, path) = indexed_file(dir.path());
    let p = |name: &str| dir.path().join(name).display().to_string();
    let file = path.display().to_string();
    let camera = "eye=1,7,15,target=-1.5,0.5,-2,fov=12";
    let common = ["--size", "48x32", "--camera", camera, "--ao-rays", "2"];
    let mut streamed = vec!["render", &file, "--gpu-budget", "4", "--until-converged"];
    let (png, depth, csv, plot) = (p("s.png"), p("s.exr"), p("s.csv"), p("plot.png"));
    let depth_arg = format!("depth={depth}");
    streamed.extend_from_slice(&common);
    streamed.extend_from_slice(&[
        "--aov",
        &depth_arg,
        "--stats-csv",
        &csv,
        "--stats-plot",
        &plot,
        "-o",
        &png,
    ]);
    let out = run(&streamed);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(text(&out.stdout).contains("converged"), "{}", text(&out.stdout));
    let (rpng, rdepth) = (p("r.png"), p("r.exr"));
    let rdepth_arg = format!("depth={rdepth}");
    let mut resident = vec!["render", &file, "--no-beam", "--aov", &rdepth_arg, "-o", &rpng];
    resident.extend_from_slice(&common);
    let out = run(&resident);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_eq!(std::fs::read(&png).unwrap(), std::fs::read(&rpng).unwrap(), "image");
    assert_eq!(std::fs::read(&depth).unwrap(), std::fs::read(&rdepth).unwrap(), "depth AOV");
    let rows = std::fs::read_to_string(&csv).unwrap();
    assert!(rows.lines().count() > 2 && rows.lines().last().unwrap().ends_with("true"), "{rows}");
    assert_eq!(image::image_dimensions(&plot).unwrap(), (720, 300));
    // What reads the whole octree is refused in one line; so is a budget below the root.
    let out = run(&["render", &file, "--gpu-budget", "4", "--binning", "dir", "-o", &p("x.png")]);
    assert_one_line_error(&out, "--binning");
    let out = run(&["render", &file, "--gpu-budget", "0.001", "-o", &p("y.png")]);
    assert_one_line_error(&out, "smaller than the root block");
    assert!(!dir.path().join("x.png").exists() && !dir.path().join("y.png").exists());
}
