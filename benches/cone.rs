//! Cone-traced ambient occlusion against ray-traced AO (docs/CONE.md): one scene, one
//! camera, one run. The reference is AO with 64 rays per pixel; each configuration's AO
//! factor (open fraction, per hit pixel) is compared with it (RMSE), and so is its image
//! (RMSE over the sRGB channels, 0..255), and its frames are timed on the GPU
//! (timestamps, `Renderer::time_frames`; median and range over the frames). Shadows are
//! ray-traced in every configuration so that AO is the only difference; a last row adds
//! the cone shadow.
//!
//! `cargo bench --bench cone [-- --scene NAME --depth N --size WxH --frames K]`
//! (default: `default`, depth 10, 256x192 (64 AO rays per pixel fit one storage binding on lavapipe), 5 timed frames after 1 warm-up). The GPU times
//! are the device's; the Rust profile does not change them. Prints a table and, last, one
//! JSON line.

use esvo::format::{build, BuildOptions};
use esvo::render::{FrameSettings, GpuScene, Renderer, Tracing};

struct Args {
    scene: String,
    depth: u32,
    width: u32,
    height: u32,
    frames: u32,
}

fn parse_args() -> Args {
    let mut a = Args { scene: "default".into(), depth: 10, width: 256, height: 192, frames: 5 };
    let argv: Vec<String> = std::env::args().skip(1).collect();
    let mut i = 0;
    while i < argv.len() {
        let value = argv.get(i + 1).cloned().unwrap_or_default();
        match argv[i].as_str() {
            "--scene" => a.scene = value,
            "--depth" => a.depth = value.parse().unwrap_or(a.depth),
            "--frames" => a.frames = value.parse().unwrap_or(a.frames),
            "--size" => {
                if let Some((w, h)) = value.split_once('x') {
                    a.width = w.parse().unwrap_or(a.width);
                    a.height = h.parse().unwrap_or(a.height);
                }
            }
            _ => {
                i += 1;
                continue;
            }
        }
        i += 2;
    }
    a.depth = a.depth.clamp(1, 14);
    a.frames = a.frames.max(1);
    a
}

/// One frame's AO factor per primary ray slot (None for a miss) and its image.
struct Frame {
    ao: Vec<Option<f32>>,
    rgba: Vec<u8>,
}

fn frame(ctx: &esvo::gpu::GpuContext, scene: &GpuScene, r: &mut Renderer, s: &FrameSettings) -> Frame {
    let out = r.render(scene, s).expect("render");
    let hits: Vec<[u32; 4]> = ctx.read_buffer(r.primary_hits_buffer()).expect("hits");
    let ao: Vec<Option<f32>> = if s.ao == Tracing::Cone {
        let f: Vec<[f32; 2]> = ctx.read_buffer(r.cone_buffer()).expect("cone factors");
        hits.iter().zip(&f).map(|(h, f)| (f32::from_bits(h[0]) <= 1.0).then_some(f[1])).collect()
    } else {
        let n = s.lighting.ao_rays as usize;
        let ao_hits: Vec<[u32; 4]> = ctx.read_buffer(r.ao_hits_buffer()).expect("ao hits");
        hits.iter()
            .enumerate()
            .map(|(i, h)| {
                (f32::from_bits(h[0]) <= 1.0).then(|| {
                    let open =
                        ao_hits[i * n..(i + 1) * n].iter().filter(|a| f32::from_bits(a[0]) > 1.0).count();
                    open as f32 / n as f32
                })
            })
            .collect()
    };
    Frame { ao, rgba: out.rgba }
}

fn rmse_ao(a: &Frame, reference: &Frame) -> f64 {
    let (mut sum, mut n) = (0.0f64, 0usize);
    for (x, y) in a.ao.iter().zip(&reference.ao) {
        if let (Some(x), Some(y)) = (x, y) {
            sum += ((x - y) as f64).powi(2);
            n += 1;
        }
    }
    (sum / n.max(1) as f64).sqrt()
}

fn rmse_image(a: &Frame, reference: &Frame) -> f64 {
    let (mut sum, mut n) = (0.0f64, 0usize);
    for (k, (x, y)) in a.rgba.iter().zip(&reference.rgba).enumerate() {
        if k % 4 != 3 {
            sum += (*x as f64 - *y as f64).powi(2);
            n += 1;
        }
    }
    (sum / n.max(1) as f64).sqrt()
}

fn main() {
    let args = parse_args();
    let ctx = esvo::gpu::GpuContext::new(&Default::default()).expect("a Vulkan device");
    let scene = esvo::scene::by_name(&args.scene, args.depth).expect("scene");
    let octree =
        build(scene.as_ref(), &BuildOptions { cube: scene.cube(), ..Default::default() }).expect("build");
    let gpu_scene = GpuScene::upload(&ctx, &octree).expect("upload");
    let (w, h) = (args.width, args.height);
    let mut renderer = Renderer::new(&ctx, &gpu_scene, w, h, 64).expect("renderer");
    let base = FrameSettings::new(scene.camera());
    let config = |name: &'static str, ao: Tracing, rays: u32, shadows: Tracing| {
        let mut s = base;
        s.ao = ao;
        s.shadows = shadows;
        s.lighting.ao_rays = rays;
        (name, s)
    };
    let configs = [
        config("64-ray AO (reference)", Tracing::Rays, 64, Tracing::Rays),
        config("4-ray AO", Tracing::Rays, 4, Tracing::Rays),
        config("8-ray AO", Tracing::Rays, 8, Tracing::Rays),
        config("cone AO (6 cones)", Tracing::Cone, 0, Tracing::Rays),
        config("cone AO + cone shadow", Tracing::Cone, 0, Tracing::Cone),
    ];
    eprintln!(
        "{} depth {}, {w}x{h}, {} timed frames per row on {}",
        args.scene,
        args.depth,
        args.frames,
        ctx.info().name
    );
    let reference = frame(&ctx, &gpu_scene, &mut renderer, &configs[0].1);
    println!("{:<24} {:>10} {:>12} {:>28}", "AO", "AO RMSE", "image RMSE", "frame ms (median, min..max)");
    let mut json = Vec::new();
    for (name, s) in &configs {
        let f = frame(&ctx, &gpu_scene, &mut renderer, s);
        let frames = if s.lighting.ao_rays == 64 { 1 } else { args.frames };
        let mut ms: Vec<f64> = renderer
            .time_frames(&gpu_scene, s, 1, frames)
            .expect("timed frames")
            .iter()
            .map(|t| t.total_ms)
            .collect();
        ms.sort_by(f64::total_cmp);
        let (med, lo, hi) = (ms[ms.len() / 2], ms[0], ms[ms.len() - 1]);
        let (ao, img) = (rmse_ao(&f, &reference), rmse_image(&f, &reference));
        println!("{name:<24} {ao:>10.4} {img:>12.2} {:>28}", format!("{med:.1} ({lo:.1}..{hi:.1})"));
        json.push(serde_json::json!({
            "config": name, "ao_rmse": ao, "image_rmse": img, "frame_ms": med, "frame_ms_min": lo,
            "frame_ms_max": hi, "frames": frames,
        }));
    }
    println!(
        "{}",
        serde_json::json!({
            "scene": args.scene, "depth": args.depth, "size": [w, h], "device": ctx.info().name, "rows": json,
        })
    );
}
