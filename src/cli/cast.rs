//! `esvo cast FILE --origin X,Y,Z --dir X,Y,Z [--device cpu|gpu] [--json]`
//! (architecture.md §5): one world-space ray through an `.esvo` file.
//!
//! `--device` is the program's global option (a Vulkan device name or index for the GPU
//! commands). For `cast`, no value or `cpu` selects the CPU reference cast; `gpu`, or
//! any other value naming a Vulkan device, selects the GPU kernel.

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
    after_help = "Device: no --device, or --device cpu, runs the CPU reference cast; --device gpu (or a \
Vulkan device name or index) selects the GPU kernel, which is not available yet.\n\
t is the world distance from the origin along the normalised direction."
)]
pub struct CastArgs {
    /// The .esvo file.
    pub file: PathBuf,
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
}

/// Which implementation `--device` selects.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum CastDevice {
    Cpu,
    Gpu,
}

fn cast_device(global: &super::Global) -> CastDevice {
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
    if cast_device(global) == CastDevice::Gpu {
        anyhow::bail!("GPU cast is not available yet (use --device cpu)");
    }
    let octree = esvo::format::file::read(&args.file)?;
    let hit = octree
        .cast_world(origin, dir, Footprint::default())
        .with_context(|| format!("{}: cannot cast this ray", args.file.display()))?;
    if args.json {
        println!("{}", to_json(&hit));
    } else {
        println!("{}", to_text(&hit));
    }
    Ok(())
}

fn to_json(hit: &WorldHit) -> serde_json::Value {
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

fn to_text(hit: &WorldHit) -> String {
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
        let g = |d: Option<&str>| super::super::Global { device: d.map(String::from), shader_dir: None };
        assert_eq!(cast_device(&g(None)), CastDevice::Cpu);
        assert_eq!(cast_device(&g(Some("CPU"))), CastDevice::Cpu);
        assert_eq!(cast_device(&g(Some("gpu"))), CastDevice::Gpu);
        assert_eq!(cast_device(&g(Some("0"))), CastDevice::Gpu);
    }
}
