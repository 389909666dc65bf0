//! CPU reference ray cast throughput: primary rays of a pinhole camera, one thread.
//!
//! `cargo bench --bench raycast [-- --scene NAME --depth N --size WxH --passes K]`
//!
//! Scenes: a built-in scene (`esvo::scene`, default `default`) built by
//! `esvo::format::build`, or `sphere-shell`: the shell of a sphere of radius 0.4 (octree
//! units) at the cube's centre, written by the tests' own tree writer from an exact
//! box-versus-sphere test. Default depth 12. The camera is the scene's suggested camera
//! (`sphere-shell`: a close view of the sphere). Rays are generated before timing; each
//! pass casts every ray once. The iteration cap (10000) stays on, as in every kernel of
//! the project (spec §7.4). Prints a human summary and, last, one JSON line.

#[path = "../tests/common/raycast.rs"]
mod raycast_util;

use esvo::format::raycast::{cast_ray, CastOptions, Ray};
use std::time::Instant;

struct Args {
    scene: String,
    depth: u32,
    width: u32,
    height: u32,
    passes: u32,
}

fn parse_args() -> Args {
    let mut a = Args { scene: "default".into(), depth: 12, width: 640, height: 480, passes: 5 };
    let argv: Vec<String> = std::env::args().skip(1).collect();
    let mut i = 0;
    while i < argv.len() {
        let value = argv.get(i + 1).cloned().unwrap_or_default();
        match argv[i].as_str() {
            "--scene" => a.scene = value,
            "--depth" => a.depth = value.parse().unwrap_or(a.depth),
            "--passes" => a.passes = value.parse().unwrap_or(a.passes),
            "--size" => {
                if let Some((w, h)) = value.split_once('x') {
                    a.width = w.parse().unwrap_or(a.width);
                    a.height = h.parse().unwrap_or(a.height);
                }
            }
            // `cargo bench` passes `--bench`; ignore anything unknown.
            _ => {
                i += 1;
                continue;
            }
        }
        i += 2;
    }
    a.depth = a.depth.clamp(1, 16);
    a
}

/// Does the closed cell at `level` meet the sphere surface |p - (0.5,0.5,0.5)| = r?
/// Cell corners are dyadic, so the squared distances are exact in f64 and a parent
/// meets the surface exactly when one of its children does.
fn meets_sphere(level: u32, c: [u32; 3], r: f64) -> bool {
    let e = 1.0 / (1u64 << level) as f64;
    let (mut near, mut far) = (0.0f64, 0.0f64);
    for &ca in &c {
        let lo = ca as f64 * e - 0.5;
        let hi = lo + e;
        let n = if lo > 0.0 {
            lo
        } else if hi < 0.0 {
            -hi
        } else {
            0.0
        };
        let f = lo.abs().max(hi.abs());
        near += n * n;
        far += f * f;
    }
    near <= r * r && r * r <= far
}

/// Nanoseconds this thread has run on a CPU (Linux schedstat), so that throughput can
/// also be given per CPU second on a machine shared with other work.
fn thread_cpu_ns() -> Option<u64> {
    std::fs::read_to_string("/proc/thread-self/schedstat").ok()?.split_whitespace().next()?.parse().ok()
}

fn normalize(v: [f64; 3]) -> [f64; 3] {
    let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    [v[0] / l, v[1] / l, v[2] / l]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// Primary rays in octree space from `eye` towards `target` (octree space), vertical field
/// of view `fov_deg`, up +y, pixel centres, row 0 on top; t in [0,1] spans the whole cube
/// crossing.
fn camera_rays(eye: [f64; 3], target: [f64; 3], fov_deg: f64, width: u32, height: u32) -> Vec<Ray> {
    let fwd = normalize([target[0] - eye[0], target[1] - eye[1], target[2] - eye[2]]);
    let right = normalize(cross(fwd, [0.0, 1.0, 0.0]));
    let up = cross(right, fwd);
    let tan = (fov_deg / 2.0).to_radians().tan();
    let aspect = width as f64 / height as f64;
    let span = {
        let d = [eye[0] - 1.5, eye[1] - 1.5, eye[2] - 1.5];
        (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() + 3f64.sqrt()
    };
    let mut rays = Vec::with_capacity((width * height) as usize);
    for j in 0..height {
        for i in 0..width {
            let sx = (2.0 * (i as f64 + 0.5) / width as f64 - 1.0) * tan * aspect;
            let sy = (1.0 - 2.0 * (j as f64 + 0.5) / height as f64) * tan;
            let dir = normalize(std::array::from_fn(|a| fwd[a] + sx * right[a] + sy * up[a]));
            let o = eye.map(|v| v as f32);
            let d = dir.map(|v| (v * span) as f32);
            rays.push(Ray::new(o, d));
        }
    }
    rays
}

fn main() {
    let args = parse_args();
    let t0 = Instant::now();
    let (words, root, eye, target, fov) = if args.scene == "sphere-shell" {
        let words = raycast_util::write_tree(args.depth, &|l, c| meets_sphere(l, c, 0.4), false);
        (words, 0, [2.1, 1.95, 2.2], [1.5; 3], 60.0)
    } else {
        let scene = match esvo::scene::by_name(&args.scene, args.depth) {
            Ok(s) => s,
            Err(e) => {
                eprintln!("raycast bench: {e}");
                std::process::exit(2);
            }
        };
        let cube = scene.cube();
        let options =
            esvo::format::BuildOptions { cube, source_name: args.scene.clone(), ..Default::default() };
        let octree = match esvo::format::build(scene.as_ref(), &options) {
            Ok(o) => o,
            Err(e) => {
                eprintln!("raycast bench: build failed: {e}");
                std::process::exit(2);
            }
        };
        let cam = scene.camera();
        let to_oct = |p: [f32; 3]| cube.to_octree(p).map(|v| v as f64);
        (
            octree.words,
            octree.root,
            to_oct(cam.eye.to_array()),
            to_oct(cam.target.to_array()),
            cam.fov_deg as f64,
        )
    };
    let build_s = t0.elapsed().as_secs_f64();
    let rays = camera_rays(eye, target, fov, args.width, args.height);
    let options = CastOptions { contours: false, ..CastOptions::default() };

    // One untimed pass warms the caches and counts hits and iterations.
    let (mut hits, mut iterations, mut max_iter) = (0u64, 0u64, 0u32);
    for ray in &rays {
        let r = cast_ray(&words, root, ray, &options).expect("well-formed tree");
        hits += r.hit as u64;
        iterations += r.iterations as u64;
        max_iter = max_iter.max(r.iterations);
    }
    let cpu_start = thread_cpu_ns();
    let mut best = f64::INFINITY;
    let mut total = 0.0;
    let mut checksum = 0u64;
    for _ in 0..args.passes {
        let start = Instant::now();
        for ray in &rays {
            let r = cast_ray(&words, root, std::hint::black_box(ray), &options).expect("well-formed tree");
            checksum = checksum.wrapping_add(r.t.to_bits() as u64);
        }
        let s = start.elapsed().as_secs_f64();
        best = best.min(s);
        total += s;
    }
    let n = rays.len() as f64;
    let cpu_s = cpu_start.zip(thread_cpu_ns()).map(|(a, b)| (b - a) as f64 * 1e-9);
    let mean_rays_s = n * args.passes as f64 / total;
    let cpu_rays_s = cpu_s.map(|c| n * args.passes as f64 / c);
    let best_rays_s = n / best;
    let mean_iter = iterations as f64 / n;
    println!(
        "scene {} depth {}: {} words ({:.1} MiB), built in {:.2} s",
        args.scene,
        args.depth,
        words.len(),
        words.len() as f64 * 4.0 / (1 << 20) as f64,
        build_s
    );
    println!(
        "{}x{} primary rays, {} passes, 1 thread: {:.3} M rays/s mean, {:.3} M rays/s best; \
         hit rate {:.1} %, mean {:.1} iterations/ray (max {max_iter}), {:.1} ns/iteration",
        args.width,
        args.height,
        args.passes,
        mean_rays_s / 1e6,
        best_rays_s / 1e6,
        100.0 * hits as f64 / n,
        mean_iter,
        1e9 / (mean_rays_s * mean_iter)
    );
    if let Some(c) = cpu_rays_s {
        println!("per CPU second of this thread: {:.3} M rays/s", c / 1e6);
    }
    let json = serde_json::json!({
        "bench": "raycast_cpu",
        "scene": args.scene,
        "depth": args.depth,
        "width": args.width,
        "height": args.height,
        "rays": rays.len(),
        "passes": args.passes,
        "threads": 1,
        "rays_per_s": mean_rays_s,
        "rays_per_s_best": best_rays_s,
        "rays_per_cpu_s": cpu_rays_s,
        "mean_iterations": mean_iter,
        "max_iterations": max_iter,
        "hit_rate": hits as f64 / n,
        "iteration_cap": options.max_iterations,
        "checksum": checksum,
    });
    println!("{json}");
}
