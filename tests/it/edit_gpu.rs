//! The GPU trace of octree ∘ overlay (`glsl/overlay_trace.comp`, `render::overlay`) against
//! its CPU twin, the reference cast `EditedOctree::cast_world`: random edited scenes
//! (carve, fill, paint; brushes on brick boundaries and across the cube's faces), random
//! rays and rays aimed at the edits. Hits must name the same voxel at the same distance on
//! at least 99.9 % of the rays, and the attribute slot of every agreeing hit must hold the
//! overlay's colour exactly where the overlay decides it. Then the incremental upload:
//! the bytes a sync copies are those of the changed bricks.

#![cfg(feature = "vulkan")]

use crate::common::edits::{base, random_edit, CUBE, DEPTH};
use crate::common::gpu as gpu_common;

use esvo::constants::OVERLAY_BRICK_WORDS;
use esvo::edit::{Edit, EditedOctree, Shape, VoxelEdit};
use esvo::format::{Attributes, ValidOctree};
use esvo::render::overlay::{GpuOverlay, OverlayTraceHit, OverlayTracer};
use esvo::render::{GpuRay, GpuScene};
use rand::{Rng, SeedableRng};

/// World rays `(origin, direction)`: random, aimed at `targets`, and axis-aligned.
fn rays(rng: &mut impl Rng, targets: &[[f32; 3]], n: usize) -> Vec<([f32; 3], [f32; 3])> {
    let centre: [f32; 3] = std::array::from_fn(|a| CUBE.origin[a] + CUBE.size * 0.5);
    let mut out = Vec::with_capacity(n);
    for k in 0..n {
        let o: [f32; 3] = std::array::from_fn(|a| centre[a] + rng.gen_range(-1.5f32..1.5) * CUBE.size);
        let target: [f32; 3] = if k % 2 == 0 && !targets.is_empty() {
            let t = targets[rng.gen_range(0..targets.len())];
            std::array::from_fn(|a| t[a] + rng.gen_range(-4.0f32..4.0) * CUBE.size / 128.0)
        } else {
            std::array::from_fn(|a| CUBE.origin[a] + rng.gen_range(0.0f32..1.0) * CUBE.size)
        };
        let mut d: [f32; 3] = std::array::from_fn(|a| target[a] - o[a]);
        if k % 16 == 1 {
            // Axis-aligned through the target.
            let axis = rng.gen_range(0..3);
            d = [0.0; 3];
            d[axis] = if rng.gen() { 1.0 } else { -1.0 };
            let mut o2 = target;
            o2[axis] = centre[axis] - d[axis] * 1.6 * CUBE.size;
            out.push((o2, d));
            continue;
        }
        out.push((o, d));
    }
    out
}

/// The GPU ray of a world ray: octree space, long enough (4 cube sizes) to cross the cube.
fn gpu_ray(o: [f32; 3], d: [f32; 3]) -> (GpuRay, f64) {
    let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    let reach = 4.0 * CUBE.size;
    let oo: [f32; 3] = std::array::from_fn(|a| 1.0 + (o[a] - CUBE.origin[a]) / CUBE.size);
    let dd: [f32; 3] = std::array::from_fn(|a| d[a] / len * reach / CUBE.size);
    (GpuRay { origin_sz: [oo[0], oo[1], oo[2], 0.0], dir_sz: [dd[0], dd[1], dd[2], 0.0] }, reach as f64)
}

/// Compares the GPU trace with the CPU cast on every ray: (rays that disagree, hits, the
/// agreeing hits whose attribute slot or colour is wrong).
fn compare(
    ed: &EditedOctree,
    gpu: &GpuOverlay,
    got: &[OverlayTraceHit],
    world: &[([f32; 3], [f32; 3])],
    reach: f64,
) -> (usize, usize, usize) {
    let vs = CUBE.size as f64 / (1u64 << DEPTH) as f64;
    let (mut disagree, mut hits, mut wrong_attr) = (0, 0, 0);
    let words = gpu.mirror().words();
    let colour = |slot: u32| {
        words[(slot / 512) as usize * OVERLAY_BRICK_WORDS as usize + 48 + (slot % 512) as usize].to_le_bytes()
    };
    for (g, &(o, d)) in got.iter().zip(world) {
        let cpu = ed.cast_world(o, d).expect("cast");
        match cpu {
            Some(h) if g.hit.hit() => {
                hits += 1;
                let t = g.hit.t as f64 * reach;
                if g.voxel != Some(h.voxel) || (t - h.t).abs() > 2e-3 * vs {
                    disagree += 1;
                    continue;
                }
                let state = ed.overlay().edit_at(h.voxel);
                let ok = match state {
                    VoxelEdit::Added(a) => g.added() && g.slot.map(colour) == Some(a.rgba),
                    VoxelEdit::Painted(rgba) => !g.added() && g.slot.map(colour) == Some(rgba),
                    _ => !g.added() && g.slot.is_none(),
                };
                if !ok {
                    wrong_attr += 1;
                }
            }
            None if !g.hit.hit() => {}
            _ => disagree += 1,
        }
    }
    (disagree, hits, wrong_attr)
}

#[test]
fn gpu_overlay_trace_matches_the_cpu_cast() {
    trace_rounds(base(3, false, 1), 16);
}

#[test]
fn gpu_overlay_trace_opens_leaves_above_full_depth() {
    trace_rounds(base(5, true, 1), 17);
}

/// Three rounds of random edits on `tree`, each synced incrementally, traced on the GPU
/// and compared with the CPU cast.
fn trace_rounds(tree: ValidOctree, seed: u64) {
    let ctx = gpu_common::context();
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    let mut ed = EditedOctree::new(tree).expect("editor");
    let scene = GpuScene::upload(&ctx, ed.base()).expect("upload");
    let tracer = OverlayTracer::new(&ctx, &scene).expect("kernel");
    let mut gpu = GpuOverlay::new(&ctx, DEPTH).expect("overlay buffers");
    let mut targets = Vec::new();
    let (mut total, mut disagree_all) = (0usize, 0usize);
    // Three rounds of edits, each synced incrementally and traced.
    for round in 0..3 {
        let edits: Vec<(Edit, [f32; 3])> = (0..120).map(|_| random_edit(&mut rng, 10.0, 9.0)).collect();
        targets.extend(edits.iter().map(|e| e.1));
        ed.apply(&edits.iter().map(|e| e.0.clone()).collect::<Vec<_>>()).expect("edits");
        let changes = gpu.sync(ed.overlay_mut()).expect("sync");
        assert_eq!(gpu.mirror().len(), ed.overlay().len());
        assert!(round == 0 || !changes.bricks.is_empty());
        let world = rays(&mut rng, &targets, 4000);
        let (gpu_rays, reach): (Vec<GpuRay>, Vec<f64>) = world.iter().map(|&(o, d)| gpu_ray(o, d)).unzip();
        let got = tracer.trace(&ctx, &scene, &gpu, &gpu_rays).expect("trace");
        let (disagree, hits, wrong_attr) = compare(&ed, &gpu, &got, &world, reach[0]);
        assert!(hits > 1000, "round {round}: {hits} hits");
        assert_eq!(wrong_attr, 0, "round {round}: agreeing hits with the wrong attributes");
        total += world.len();
        disagree_all += disagree;
        // At most 1 in 1000 (rays that graze an edge may be decided differently).
        assert!(disagree * 1000 <= world.len(), "round {round}: {disagree} of {} rays disagree", world.len());
    }
    eprintln!("overlay trace: {disagree_all} of {total} rays disagree; {} bricks", ed.overlay().len());
    gpu_common::assert_clean(&ctx);
}

#[test]
fn a_sync_uploads_only_the_changed_bricks() {
    let ctx = gpu_common::context();
    let mut ed = EditedOctree::new(base(4, false, 1)).expect("editor");
    let mut gpu = GpuOverlay::new(&ctx, DEPTH).expect("overlay buffers");
    let brick = OVERLAY_BRICK_WORDS as u64 * 4;
    let vs = CUBE.size / 128.0;
    let at = |v: [f32; 3]| -> [f32; 3] { std::array::from_fn(|a| CUBE.origin[a] + v[a] * vs) };
    // 64 bricks grow the buffers (uploaded whole).
    let fill = Edit::fill(Shape::Box { min: at([0.0; 3]), max: at([32.0; 3]) }, Attributes::default());
    ed.apply(&[fill]).expect("edit");
    assert!(gpu.sync(ed.overlay_mut()).expect("sync").resized);
    assert_eq!(gpu.mirror().len(), 64);
    ed.apply(&[Edit::carve(Shape::Voxel(at([60.5, 60.5, 60.5])))]).expect("edit");
    gpu.sync(ed.overlay_mut()).expect("sync");
    // One voxel in the same brick: one brick.
    ed.apply(&[Edit::carve(Shape::Voxel(at([61.5, 60.5, 60.5])))]).expect("edit");
    let ch = gpu.sync(ed.overlay_mut()).expect("sync");
    assert_eq!((ch.resized, ch.bricks.len(), ch.table_slots.len()), (false, 1, 0));
    assert_eq!(gpu.last_upload_bytes(), brick);
    // One voxel in a new brick: the brick and one table slot.
    ed.apply(&[Edit::carve(Shape::Voxel(at([20.5, 60.5, 60.5])))]).expect("edit");
    let ch = gpu.sync(ed.overlay_mut()).expect("sync");
    assert_eq!((ch.bricks.len(), ch.table_slots.len()), (1, 1));
    // Inside the bricks' box: one word of the occupancy grid too.
    assert_eq!((ch.grid_rebuilt, ch.grid_words.len()), (false, 1));
    assert_eq!(gpu.last_upload_bytes(), brick + 16 + 4);
    // Nothing changed: nothing copied.
    gpu.sync(ed.overlay_mut()).expect("sync");
    assert_eq!(gpu.last_upload_bytes(), 0);
    // An r = 8 sphere: the bricks it touches (here 27, or fewer).
    ed.apply(&[Edit::fill(
        Shape::Sphere { center: at([84.0, 84.0, 84.0]), radius: 8.0 * vs },
        Attributes::default(),
    )])
    .expect("edit");
    let touched = ed.overlay().len();
    let ch = gpu.sync(ed.overlay_mut()).expect("sync");
    assert!((8..=27).contains(&ch.bricks.len()), "{} bricks", ch.bricks.len());
    assert!(!ch.resized && !ch.table_rebuilt);
    assert_eq!(ch.table_slots.len(), ch.bricks.len(), "every brick is new");
    // The sphere grew the bricks' box: the grid is uploaded whole.
    assert!(ch.grid_rebuilt);
    let grid = gpu.mirror().grid_used() as u64 * 4;
    assert_eq!(gpu.last_upload_bytes(), ch.bricks.len() as u64 * (brick + 16) + grid);
    assert_eq!(gpu.mirror().len(), touched);
    gpu_common::assert_clean(&ctx);
}

/// A record refuses a resume list other than the one its sets bind, and a list with fewer
/// entries than the rays (the kernel would have nowhere to park them).
#[test]
fn a_trace_refuses_a_resume_list_that_does_not_fit() {
    use esvo::gpu::{ash::vk, MemoryKind};
    use esvo::render::overlay::ResumeList;
    use esvo::render::trace::HIT_BYTES;
    let ctx = gpu_common::context();
    let ed = EditedOctree::new(base(4, false, 1)).expect("editor");
    let scene = GpuScene::upload(&ctx, ed.base()).expect("upload");
    let tracer = OverlayTracer::new(&ctx, &scene).expect("kernel");
    let gpu = GpuOverlay::new(&ctx, DEPTH).expect("overlay buffers");
    let rays = vec![GpuRay { origin_sz: [1.5, 1.5, 0.5, 0.0], dir_sz: [0.0, 0.0, 4.0, 0.0] }; 100];
    let usage = vk::BufferUsageFlags::STORAGE_BUFFER;
    let ray_buf = ctx.upload_buffer("rays", &rays, usage).expect("rays");
    let out =
        |name| ctx.create_buffer(name, 100 * HIT_BYTES, usage, MemoryKind::DeviceLocal).expect("buffer");
    let (hits, voxels) = (out("hits"), out("voxels"));
    let short = ResumeList::new(&ctx, 10).expect("list");
    let other = ResumeList::new(&ctx, 100).expect("list");
    for (bound, used, count, what) in [(&short, &short, 100, "for 10"), (&short, &other, 10, "not made with")]
    {
        let sets = tracer.bind(&ray_buf, &hits, &voxels, &gpu, bound).expect("sets");
        let mut err = None;
        let _ = ctx.one_shot("refused", |rec| {
            err = tracer.record(rec, "refused", &scene, &gpu, &sets, used, count).err();
            Ok(())
        });
        let err = err.expect("the record must fail").to_string();
        assert!(err.contains(what), "{err}");
    }
    gpu_common::assert_clean(&ctx);
}
