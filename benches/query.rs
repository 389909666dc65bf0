//! Query throughput (`esvo::query`): queries/s per kind on 1 and 2 CPU threads, and the GPU
//! batch kernel (occupancy, nearest, segments and overlap) on the default Vulkan device.
//!
//! `cargo bench --bench query [-- --scene NAME --depth N --file F.esvo --count K --reps R --top L
//! --only PREFIX]`
//! (`--no-default-features` for the CPU figures alone: no Vulkan, a short build)
//!
//! The scene (default `default`, depth 12) is built first. Query points are drawn once
//! before timing (seeded): half at leaves of the scene (so that the answers are not all
//! "empty"), half anywhere in the cube. Each measurement runs every query of its kind once
//! per repetition; the median of the repetitions is reported with the spread (min..max).
//! Rates are given two ways: queries per wall-clock second, and queries per CPU second of
//! the threads that ran them (`/proc/thread-self/schedstat`), which is the per-core rate
//! even when other processes share the cores. `occupied sorted` and `nearest sorted` are
//! those batches in Morton order of the points (coherent batches: neighbouring queries
//! share cache lines). `occupied lanes` (and `sorted`) answer the same points through
//! `Query::occupancy_batch` (16 descents in flight, 1024 points per call), `nearest lanes`
//! (and `sorted`) through `Query::nearest_batch` (32 searches in flight, 1024 points per
//! call). `--only PREFIX` runs the kinds whose name starts with it. Every kind runs
//! with the dense table of level `--top` (default `top::DEFAULT_LEVEL`; `--top 0`: none).
//! `--file` reads the scene's tree from an `.esvo` file written by
//! `esvo build NAME --depth N` instead of building it (the same tree; the leaves for the
//! query points still come from the scene).
//! Prints a table and, last, one JSON line.

use esvo::format::{build, BuildOptions, Octree};
use esvo::query::ops::{answer, Op};
use esvo::query::Query;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use std::time::Instant;

struct Args {
    scene: String,
    file: Option<String>,
    depth: u32,
    count: usize,
    reps: usize,
    /// Level of the `TopLevels` table (0: none).
    top: u32,
    /// Only the kinds whose name starts with this.
    only: String,
}

fn parse_args() -> Args {
    let mut a = Args {
        scene: "default".into(),
        file: None,
        depth: 12,
        count: 200_000,
        reps: 5,
        top: esvo::query::top::DEFAULT_LEVEL,
        only: String::new(),
    };
    let argv: Vec<String> = std::env::args().skip(1).collect();
    let mut i = 0;
    while i < argv.len() {
        let value = argv.get(i + 1).cloned().unwrap_or_default();
        match argv[i].as_str() {
            "--scene" => a.scene = value,
            "--file" => a.file = Some(value),
            "--depth" => a.depth = value.parse().unwrap_or(a.depth),
            "--count" => a.count = value.parse().unwrap_or(a.count),
            "--reps" => a.reps = value.parse().unwrap_or(a.reps),
            "--top" => a.top = value.parse().unwrap_or(a.top),
            "--only" => a.only = value,
            _ => {
                i += 1;
                continue;
            }
        }
        i += 2;
    }
    a.depth = a.depth.clamp(1, 16);
    a.reps = a.reps.max(1);
    a
}

/// Queries of each kind: (name, ops).
fn workload(octree: &Octree, leaves: &[[u32; 3]], depth: u32, count: usize) -> Vec<(&'static str, Vec<Op>)> {
    let mut rng = Pcg64::seed_from_u64(1);
    let c = octree.cube;
    let leaf = c.size / (1u32 << depth) as f32;
    let near = |rng: &mut Pcg64, spread: f32| -> [f32; 3] {
        let v = leaves[rng.gen_range(0..leaves.len())];
        std::array::from_fn(|k| {
            c.origin[k] + (v[k] as f32 + 0.5) * leaf + rng.gen_range(-spread..spread) * leaf
        })
    };
    let anywhere =
        |rng: &mut Pcg64| -> [f32; 3] { std::array::from_fn(|k| c.origin[k] + c.size * rng.gen::<f32>()) };
    let mut kinds = Vec::new();
    let mut gen = |name: &'static str, f: &mut dyn FnMut(&mut Pcg64, bool) -> Op| {
        let ops: Vec<Op> = (0..count).map(|i| f(&mut rng, i % 2 == 0)).collect();
        kinds.push((name, ops));
    };
    let point = |rng: &mut Pcg64, at_leaf: bool| if at_leaf { near(rng, 1.0) } else { anywhere(rng) };
    gen("occupied", &mut |r, l| Op::Occupied { p: point(r, l), level: None });
    gen("nearest r=8", &mut |r, l| Op::Nearest {
        p: if l { near(r, 8.0) } else { anywhere(r) },
        radius: 8.0 * leaf,
    });
    gen("segment 32", &mut |r, l| {
        let a = if l { near(r, 16.0) } else { anywhere(r) };
        let d: [f32; 3] = std::array::from_fn(|_| r.gen_range(-1.0f32..1.0));
        let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-3);
        Op::Segment { a, b: std::array::from_fn(|k| a[k] + d[k] / n * 32.0 * leaf) }
    });
    gen("overlap 4^3", &mut |r, l| {
        let a = if l { near(r, 4.0) } else { anywhere(r) };
        Op::Overlap { min: a, max: a.map(|v| v + 4.0 * leaf), count: Some(true) }
    });
    gen("sweep r=2 32", &mut |r, l| {
        let a = if l { near(r, 16.0) } else { anywhere(r) };
        let d: [f32; 3] = std::array::from_fn(|_| r.gen_range(-1.0f32..1.0));
        let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-3);
        Op::Sweep { a, b: std::array::from_fn(|k| a[k] + d[k] / n * 32.0 * leaf), radius: 2.0 * leaf }
    });
    // Coherent batches: the same points in Morton order.
    let morton = |p: [f32; 3]| {
        let o = c.to_octree(p).map(|v| ((v.clamp(1.0, 1.999_999_9) - 1.0) * (1u32 << 21) as f32) as u32);
        esvo::format::morton_encode(o[0], o[1], o[2])
    };
    for (i, name) in [(0, "occupied sorted"), (1, "nearest sorted")] {
        let mut sorted = kinds[i].1.clone();
        sorted.sort_by_key(|op| match *op {
            Op::Occupied { p, .. } | Op::Nearest { p, .. } => morton(p),
            _ => 0,
        });
        kinds.push((name, sorted));
    }
    for (i, name) in [(1, "nearest lanes"), (6, "nearest lanes sorted")] {
        let ops = kinds[i].1.clone();
        kinds.push((name, ops));
    }
    for (i, name) in [(0, "occupied lanes"), (5, "occupied lanes sorted")] {
        let ops = kinds[i].1.clone();
        kinds.push((name, ops));
    }
    kinds
}

/// Median, min and max of the repetitions' rates (queries/s).
fn stats(mut rates: Vec<f64>) -> (f64, f64, f64) {
    rates.sort_by(f64::total_cmp);
    (rates[rates.len() / 2], rates[0], rates[rates.len() - 1])
}

/// Nanoseconds this thread has run on a CPU (0 where the kernel does not say).
fn thread_cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|v| v.parse().ok()))
        .unwrap_or(0)
}

type Stats = (f64, f64, f64);

/// Points answered through `Query::occupancy_batch`, per call.
const BATCH: usize = 1024;

/// Positive answers to `ops`, one query at a time (`lanes`: occupancy in batches).
fn run_ops(q: &Query, ops: &[Op], lanes: bool) -> usize {
    if !lanes {
        return ops.iter().filter(|op| answer(q, op).map(|a| positive(&a)).unwrap_or(false)).count();
    }
    let mut out = Vec::with_capacity(BATCH);
    let mut points = Vec::with_capacity(BATCH);
    let mut n = 0;
    if let Some(&Op::Nearest { radius, .. }) = ops.first() {
        let mut near = Vec::with_capacity(BATCH);
        for chunk in ops.chunks(BATCH) {
            points.clear();
            points.extend(chunk.iter().filter_map(|op| match *op {
                Op::Nearest { p, .. } => Some(p),
                _ => None,
            }));
            if q.nearest_batch(&points, radius, &mut near).is_ok() {
                n += near.iter().filter(|v| v.is_some()).count();
            }
        }
        return n;
    }
    for chunk in ops.chunks(BATCH) {
        points.clear();
        points.extend(chunk.iter().filter_map(|op| match *op {
            Op::Occupied { p, .. } => Some(p),
            _ => None,
        }));
        if q.occupancy_batch(&points, None, &mut out).is_ok() {
            n += out.iter().filter(|v| v.is_some()).count();
        }
    }
    n
}

/// Wall-clock rate, per-CPU-second rate (both over the repetitions) and positive answers.
fn cpu_rate(q: &Query, ops: &[Op], threads: usize, reps: usize, lanes: bool) -> (Stats, Stats, usize) {
    let (mut wall, mut cpu) = (Vec::new(), Vec::new());
    let mut found = 0;
    for _ in 0..reps {
        let per = ops.len().div_ceil(threads);
        let t = Instant::now();
        let (n, ns) = std::thread::scope(|s| {
            let hs: Vec<_> = ops
                .chunks(per)
                .map(|c| {
                    s.spawn(move || {
                        let t0 = thread_cpu_ns();
                        let n = run_ops(q, c, lanes);
                        (n, thread_cpu_ns().saturating_sub(t0))
                    })
                })
                .collect();
            hs.into_iter()
                .map(|h| h.join().expect("bench thread"))
                .fold((0, 0), |a, b| (a.0 + b.0, a.1 + b.1))
        });
        found = n;
        wall.push(ops.len() as f64 / t.elapsed().as_secs_f64());
        cpu.push(ops.len() as f64 / (ns.max(1) as f64 * 1e-9));
    }
    (stats(wall), stats(cpu), found)
}

fn positive(a: &esvo::query::ops::Answer) -> bool {
    use esvo::query::ops::Answer;
    match a {
        Answer::Occupied(v) => v.is_some(),
        Answer::Nearest(n) => n.is_some(),
        Answer::Segment(h) => h.is_some(),
        Answer::Overlap { any, .. } => *any,
        Answer::Sweep(h) => h.is_some(),
    }
}

fn main() {
    let args = parse_args();
    let t = Instant::now();
    let scene = esvo::scene::by_name(&args.scene, args.depth).expect("scene");
    let octree = match &args.file {
        Some(path) => {
            esvo::format::file::load(std::path::Path::new(path)).expect("the .esvo file").into_inner()
        }
        None => {
            build(scene.as_ref(), &BuildOptions { cube: scene.cube(), ..Default::default() }).expect("build")
        }
    };
    let mut leaves = Vec::new();
    scene
        .visit(&mut |v| {
            leaves.push(esvo::format::morton_decode(v.morton));
            Ok(())
        })
        .expect("visit");
    eprintln!(
        "{} depth {}: {} leaves, built in {:.1} s; {} queries per kind, {} repetitions",
        args.scene,
        args.depth,
        leaves.len(),
        t.elapsed().as_secs_f64(),
        args.count,
        args.reps
    );
    let plain = Query::new(&octree);
    let top = (args.top > 0).then(|| esvo::query::TopLevels::new(&plain, args.top).expect("top table"));
    let q = match &top {
        Some(t) => plain.with_top(t).expect("the table of this tree"),
        None => plain,
    };
    if let Some(t) = &top {
        eprintln!("top-level table: level {}, {:.1} MiB", t.level(), t.bytes() as f64 / (1 << 20) as f64);
    }
    let kinds = workload(&octree, &leaves, args.depth, args.count);
    let mut json = Vec::new();
    println!(
        "{:<16} {:>8} {:>22} {:>22} {:>22} {:>22} {:>22}",
        "kind",
        "positive",
        "1 thread wall",
        "1 thread per CPU s",
        "2 threads wall",
        "2 threads per CPU s",
        "GPU wall"
    );
    #[cfg(feature = "vulkan")]
    let gpu = Gpu::new(&octree);
    for (name, ops) in &kinds {
        if !name.starts_with(args.only.as_str()) {
            continue;
        }
        let lanes = name.contains("lanes");
        let (one, one_cpu, found) = cpu_rate(&q, ops, 1, args.reps, lanes);
        let (two, two_cpu, _) = cpu_rate(&q, ops, 2, args.reps, lanes);
        #[cfg(feature = "vulkan")]
        let gpu_rate = if lanes { None } else { gpu.as_ref().and_then(|g| g.rate(&q, ops, args.reps)) };
        #[cfg(not(feature = "vulkan"))]
        let gpu_rate: Option<Stats> = None;
        let f = |(m, lo, hi): Stats| format!("{:.2}M ({:.2}..{:.2})", m / 1e6, lo / 1e6, hi / 1e6);
        println!(
            "{:<16} {:>8} {:>22} {:>22} {:>22} {:>22} {:>22}",
            name,
            found,
            f(one),
            f(one_cpu),
            f(two),
            f(two_cpu),
            gpu_rate.map(f).unwrap_or_else(|| "-".into())
        );
        json.push(serde_json::json!({
            "kind": name, "positive": found, "cpu1_qps": one.0, "cpu1_per_cpu_s": one_cpu.0,
            "cpu2_qps": two.0, "cpu2_per_cpu_s": two_cpu.0, "gpu_qps": gpu_rate.map(|r| r.0),
        }));
    }
    #[cfg(feature = "vulkan")]
    if let Some(g) = &gpu {
        eprintln!("GPU: {} (the rate includes upload and readback per batch)", g.ctx.info().name);
    }
    println!(
        "{}",
        serde_json::json!({ "scene": args.scene, "depth": args.depth, "count": args.count, "kinds": json })
    );
}

/// The query kernel on the default Vulkan device, when there is one.
#[cfg(feature = "vulkan")]
struct Gpu {
    ctx: esvo::gpu::GpuContext,
    scene: esvo::render::GpuScene,
    kernel: esvo::query::gpu::GpuQueries,
}

#[cfg(feature = "vulkan")]
impl Gpu {
    fn new(octree: &Octree) -> Option<Self> {
        let ctx = esvo::gpu::GpuContext::new(&Default::default()).ok()?;
        let scene = esvo::render::GpuScene::upload(&ctx, octree).ok()?;
        let kernel = esvo::query::gpu::GpuQueries::new(&ctx).ok()?;
        Some(Gpu { ctx, scene, kernel })
    }

    /// Queries/s of the batch (None for kinds the kernel does not answer).
    fn rate(&self, q: &Query, ops: &[Op], reps: usize) -> Option<(f64, f64, f64)> {
        use esvo::query::gpu;
        if !ops.iter().all(gpu::on_gpu) {
            return None;
        }
        let items: Vec<_> = ops.iter().filter_map(|op| gpu::item(q, op).ok().flatten()).collect();
        let mut rates = Vec::new();
        for _ in 0..reps {
            let t = Instant::now();
            let recs = self.kernel.run(&self.ctx, &self.scene, &items).expect("gpu batch");
            rates.push(recs.len() as f64 / t.elapsed().as_secs_f64());
        }
        Some(stats(rates))
    }
}
