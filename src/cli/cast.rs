//! `esvo cast FILE --origin X,Y,Z --dir X,Y,Z [--device cpu|gpu] [--json]`
//! (docs/CLI.md): one world-space ray through an `.esvo` file.
//!
//! `--device` is the program's global option (a Vulkan device name or index for the GPU
//! commands). For `cast`, no value or `cpu` selects the CPU reference cast; `gpu`, or
//! any other value naming a Vulkan device, selects the GPU kernel. `ESVO_DEVICE` alone
//! keeps `cast` on the CPU.

use anyhow::Context;
use esvo::format::raycast::{Footprint, WorldHit};
use std::path::PathBuf;
use std::str::FromStr;

/// Three comma-separated finite numbers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Vec3(pub [f32; 3]);

impl FromStr for Vec3 {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let parts: Vec<&str> = s.split(',').map(str::trim).collect();
        if parts.len() != 3 {
            return Err(format!("expected X,Y,Z (three comma-separated numbers), got '{s}'"));
        }
        let mut v = [0.0f32; 3];
        for (slot, part) in v.iter_mut().zip(&parts) {
            let x: f32 = part.parse().map_err(|_| format!("'{part}' is not a number"))?;
            if !x.is_finite() {
                return Err(format!("'{part}' is not a finite number"));
            }
            *slot = x;
        }
        Ok(Vec3(v))
    }
}

#[derive(clap::Args, Debug)]
#[command(
    after_help = "Device: no --device, or --device cpu, runs the CPU reference cast; --device gpu (the \
default Vulkan device) or a Vulkan device name or index runs the GPU trace kernel.\n\
t is the world distance from the origin along the normalised direction."
)]
pub struct CastArgs {
    /// The .esvo file, or a model built in memory as `esvo build` would.
    pub file: PathBuf,
    /// Depth of a model built in memory (default 10 for a mesh or point cloud).
    #[arg(long)]
    pub depth: Option<u32>,
    #[command(flatten)]
    pub model: super::source::ModelArgs,
    // Parsed in `run` rather than by clap, so that a bad value gives the program's
    // one-line error instead of clap's usage text.
    /// Ray origin in world space.
    #[arg(long, value_name = "X,Y,Z", allow_hyphen_values = true)]
    pub origin: String,
    /// Ray direction in world space (any non-zero length).
    #[arg(long, value_name = "X,Y,Z", allow_hyphen_values = true)]
    pub dir: String,
    /// Print one JSON object: hit, t (world distance, null on a miss), position, voxel,
    /// level, iterations.
    #[arg(long)]
    pub json: bool,
    /// LOD cut-off: stop at the first voxel narrower than S pixels of a 60°, 768-row view
    /// from the origin (0, the default: off, always the leaves).
    #[arg(long = "lod-scale", value_name = "S", default_value_t = 0.0, value_parser = super::render::parse_lod_scale)]
    pub lod_scale: f32,
}

/// Which implementation `--device` selects.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum CastDevice {
    Cpu,
    Gpu,
}

fn cast_device(global: &super::Global) -> CastDevice {
    // `ESVO_DEVICE` picks the device of the GPU commands; it does not move `cast` off the
    // CPU reference (only `--device` on the command line does).
    if global.device_from_env {
        return CastDevice::Cpu;
    }
    match global.device.as_deref().map(str::trim) {
        None | Some("") => CastDevice::Cpu,
        Some(d) if d.eq_ignore_ascii_case("cpu") => CastDevice::Cpu,
        Some(_) => CastDevice::Gpu,
    }
}

pub fn run(args: &CastArgs, global: &super::Global) -> anyhow::Result<()> {
    let origin = args.origin.parse::<Vec3>().map_err(|e| anyhow::anyhow!("--origin: {e}"))?.0;
    let dir = args.dir.parse::<Vec3>().map_err(|e| anyhow::anyhow!("--dir: {e}"))?.0;
    if dir.iter().all(|&v| v == 0.0) {
        anyhow::bail!("--dir must not be zero");
    }
    if esvo::dag::file::is_svdag(&args.file) {
        return super::dag::cast(args, global, origin, dir, cast_device(global) == CastDevice::Gpu);
    }
    let octree =
        super::source::open(&args.file, args.depth, esvo::format::AttributeMode::Palette, &args.model)?;
    let hit = match cast_device(global) {
        CastDevice::Cpu => octree.cast_world(origin, dir, Footprint::pixels(args.lod_scale)),
        CastDevice::Gpu => return gpu_cast(&octree, origin, dir, args, global),
    }
    .with_context(|| format!("{}: cannot cast this ray", args.file.display()))?;
    if args.json {
        outln!("{}", with_provenance(to_json(&hit), None));
    } else {
        outln!("{}", to_text(&hit));
    }
    Ok(())
}

/// The same ray through the GPU trace kernel; the voxel and position are rebuilt from the
/// kernel's record (t, node, child, scale, entered face) exactly as the CPU cast reports them.
fn gpu_cast(
    octree: &esvo::format::ValidOctree,
    origin: [f32; 3],
    dir: [f32; 3],
    args: &CastArgs,
    global: &super::Global,
) -> anyhow::Result<()> {
    use esvo::format::raycast::{world_ray, CastResult};
    use esvo::render::{GpuRay, GpuScene, TraceHit, Tracer};
    let mapping = world_ray(&octree.cube, origin, dir, Footprint::pixels(args.lod_scale))
        .with_context(|| format!("{}: cannot cast this ray", args.file.display()))?;
    let global = gpu_global(global);
    let ctx = super::render::gpu_context(&global)?;
    let scene = GpuScene::upload(&ctx, octree)?;
    let tracer = Tracer::new(&ctx, &scene)?;
    let ray = &mapping.ray;
    let records = tracer.trace(&ctx, &scene, &[GpuRay::new(ray.o, ray.d, ray.orig_sz, ray.dir_sz)])?;
    let h = TraceHit::from_record(records[0]);
    let r = CastResult {
        hit: h.hit(),
        t: h.t,
        pos: hit_position(ray, &h),
        node: h.node,
        child: h.child,
        scale: h.scale,
        iterations: h.iterations,
        counters: Default::default(),
    };
    let hit = octree.world_hit(&mapping, r);
    super::validation_clean(&ctx)?;
    let validation = Some(ctx.validation_enabled());
    outln!(
        "{}",
        if args.json { with_provenance(to_json(&hit), validation).to_string() } else { to_text(&hit) }
    );
    Ok(())
}

/// The hit point `o + t·d` clamped strictly inside the scale-`scale` voxel the ray entered
/// (through the face with outward normal `n`), as spec §7.5 E3 reports it.
/// The global options of a GPU cast: `--device gpu` means "the default GPU"; any other
/// value names a Vulkan device.
pub(super) fn gpu_global(global: &super::Global) -> super::Global {
    let mut global = global.clone();
    if global.device.as_deref().is_some_and(|d| d.trim().eq_ignore_ascii_case("gpu")) {
        global.device = None;
    }
    global
}

/// The hit point of a kernel record in octree space (NaN on a miss).
pub(super) fn hit_position(ray: &esvo::format::raycast::Ray, h: &esvo::render::TraceHit) -> [f32; 3] {
    if h.hit() {
        position_in_voxel(ray.o, ray.d, h.t, h.scale, h.face_normal())
    } else {
        [f32::NAN; 3]
    }
}

fn position_in_voxel(o: [f32; 3], d: [f32; 3], t: f32, scale: u32, n: [f32; 3]) -> [f32; 3] {
    let eps = f32::from_bits(0x3400_0000);
    let edge = f32::from_bits((scale + 127 - 23) << 23);
    let mask = !((1u32 << scale) - 1);
    std::array::from_fn(|a| {
        let p = o[a] + t * d[a];
        // Half an edge inward from the entered face lies inside the voxel.
        let inside = p - n[a] * (edge * 0.5);
        let lo = f32::from_bits(inside.clamp(1.0, 2.0 - eps).to_bits() & mask);
        p.max(lo + eps).min(lo + edge - eps)
    })
}

/// `cast_version` and the provenance added to a hit object (docs/schemas/cast.schema.json).
pub(super) fn with_provenance(mut v: serde_json::Value, validation: Option<bool>) -> serde_json::Value {
    v["cast_version"] = serde_json::json!(1);
    v["provenance"] = serde_json::json!(esvo::provenance::Provenance::collect(validation));
    v
}

pub(super) fn to_json(hit: &WorldHit) -> serde_json::Value {
    if hit.hit {
        serde_json::json!({
            "hit": true,
            "t": hit.t,
            "position": hit.position,
            "voxel": hit.voxel,
            "level": hit.level,
            "iterations": hit.octree.iterations,
        })
    } else {
        // JSON has no infinity: a miss has no distance, position or voxel.
        serde_json::json!({
            "hit": false,
            "t": null,
            "position": null,
            "voxel": null,
            "level": null,
            "iterations": hit.octree.iterations,
        })
    }
}

pub(super) fn to_text(hit: &WorldHit) -> String {
    if hit.hit {
        let [x, y, z] = hit.position;
        let [i, j, k] = hit.voxel;
        format!(
            "hit at t = {} (world distance), position ({x}, {y}, {z}), voxel [{i}, {j}, {k}] at level {}, \
             {} iterations",
            hit.t, hit.level, hit.octree.iterations
        )
    } else {
        format!("miss ({} iterations)", hit.octree.iterations)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vec3_parsing() {
        assert_eq!("1,-2.5, 3e2".parse::<Vec3>(), Ok(Vec3([1.0, -2.5, 300.0])));
        assert!("1,2".parse::<Vec3>().is_err());
        assert!("1,2,3,4".parse::<Vec3>().is_err());
        assert!("1,x,3".parse::<Vec3>().is_err());
        assert!("1,NaN,3".parse::<Vec3>().is_err());
        assert!("inf,0,0".parse::<Vec3>().is_err());
        assert!("".parse::<Vec3>().is_err());
    }

    #[test]
    fn device_selection() {
        let g = |d: Option<&str>| super::super::Global {
            device: d.map(String::from),
            shader_dir: None,
            device_from_env: false,
        };
        assert_eq!(cast_device(&g(None)), CastDevice::Cpu);
        assert_eq!(cast_device(&g(Some("CPU"))), CastDevice::Cpu);
        assert_eq!(cast_device(&g(Some("gpu"))), CastDevice::Gpu);
        assert_eq!(cast_device(&g(Some("0"))), CastDevice::Gpu);
        let from_env = super::super::Global { device_from_env: true, ..g(Some("llvmpipe")) };
        assert_eq!(cast_device(&from_env), CastDevice::Cpu);
    }
}
