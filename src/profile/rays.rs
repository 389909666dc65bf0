//! Ray types of a study and the named, deterministic camera sets.

use super::error::{ProfileError, ProfileResult};
use crate::abi::push::RayTypesPush;
use crate::abi::Kernel;
use crate::constants::{RAY_AO, RAY_DIFFUSE, RAY_PRIMARY, RAY_SHADOW, WORKGROUP_SIZE};
use crate::format::Cube;
use crate::gpu::{Buffer, ComputeKernel, DescriptorSet, GpuContext, Recorder, Resource};
use crate::render::{pixel_of_ray, tiled_ray_count, Camera, GpuRay, RayGen, RenderResult};
use glam::Vec3;
use std::fmt;
use std::str::FromStr;

/// Which rays a measurement traces (SPEC.md §8.3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RayType {
    /// One ray through each pixel centre, in the tiled order, 1-pixel LOD footprint.
    Primary,
    /// From each primary hit toward the sun.
    Shadow,
    /// Cosine hemisphere around the hit's face normal, [`AO_LENGTH`] long.
    Ao,
    /// Cosine hemisphere around the hit's face normal, full length (a diffuse bounce).
    Diffuse,
}

/// AO ray length in octree units (the cube is 1 unit wide).
pub const AO_LENGTH: f32 = 0.05;

impl RayType {
    pub const ALL: [RayType; 4] = [RayType::Primary, RayType::Shadow, RayType::Ao, RayType::Diffuse];

    pub fn name(self) -> &'static str {
        match self {
            RayType::Primary => "primary",
            RayType::Shadow => "shadow",
            RayType::Ao => "ao",
            RayType::Diffuse => "diffuse",
        }
    }

    /// The `ray_type` push constant of `glsl/ray_types.comp`.
    fn code(self) -> u32 {
        match self {
            RayType::Primary => RAY_PRIMARY,
            RayType::Shadow => RAY_SHADOW,
            RayType::Ao => RAY_AO,
            RayType::Diffuse => RAY_DIFFUSE,
        }
    }
}

impl fmt::Display for RayType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for RayType {
    type Err = ProfileError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        RayType::ALL.into_iter().find(|t| t.name() == s.trim()).ok_or_else(|| {
            ProfileError::InvalidArgument(format!("ray type `{s}`: expected primary, shadow, ao or diffuse"))
        })
    }
}

/// A named camera set around `base`:
/// - `orbit:K` (K ≥ 1): K eyes on the horizontal circle through `base.eye` around
///   `base.target`, at angles 2πk/K (k = 0 is `base`), same target, up and field of view;
/// - `default`: `base` alone.
pub fn camera_set(name: &str, base: &Camera) -> ProfileResult<Vec<Camera>> {
    let bad = || {
        ProfileError::InvalidArgument(format!("camera set `{name}`: expected orbit:K (K >= 1) or default"))
    };
    if name.trim() == "default" {
        return Ok(vec![*base]);
    }
    let k: u32 = name.trim().strip_prefix("orbit:").ok_or_else(bad)?.parse().map_err(|_| bad())?;
    if k == 0 || k > 1000 {
        return Err(bad());
    }
    let offset = base.eye - base.target;
    Ok((0..k)
        .map(|i| {
            let a = std::f32::consts::TAU * i as f32 / k as f32;
            let (s, c) = a.sin_cos();
            let eye =
                base.target + Vec3::new(offset.x * c + offset.z * s, offset.y, -offset.x * s + offset.z * c);
            Camera { eye, ..*base }
        })
        .collect())
}

/// Primary rays of `camera` in the tiled order (empty slots past the image edge), with a
/// one-pixel footprint (the ray generation of `glsl/raygen.comp` without the beam pass).
pub fn primary_rays(camera: &Camera, cube: &Cube, width: u32, height: u32) -> Vec<GpuRay> {
    let gen = RayGen::new(camera, cube, width, height);
    (0..tiled_ray_count(width, height))
        .map(|r| match pixel_of_ray(r, width, height) {
            Some((x, y)) => {
                let (o, d) = gen.ray(x, y);
                GpuRay::new(o, d, 0.0, gen.dir_sz)
            }
            None => GpuRay::default(),
        })
        .collect()
}

/// `glsl/ray_types.comp`: secondary rays from the primary G-buffer on the GPU.
pub struct SecondaryRays {
    kernel: ComputeKernel,
}

impl SecondaryRays {
    pub fn new(ctx: &GpuContext) -> RenderResult<Self> {
        Ok(SecondaryRays { kernel: ctx.kernel(Kernel::RayTypes)? })
    }

    pub fn bind(
        &self,
        primary_rays: &Buffer,
        primary_hits: &Buffer,
        out: &Buffer,
    ) -> RenderResult<DescriptorSet> {
        Ok(self.kernel.descriptor_set(&[
            Resource::Buffer(primary_rays),
            Resource::Buffer(primary_hits),
            Resource::Buffer(out),
        ])?)
    }

    /// Records the generation of `count` rays of `kind` (not `Primary`) into the set's
    /// output buffer.
    pub fn record(
        &self,
        rec: &mut Recorder<'_>,
        set: &DescriptorSet,
        kind: RayType,
        count: u32,
        sun_dir: Vec3,
        seed: u32,
    ) -> RenderResult<()> {
        let push = RayTypesPush {
            sun_dir: sun_dir.normalize_or_zero().to_array(),
            ray_count: count,
            ray_type: kind.code(),
            seed,
            ao_length: AO_LENGTH,
            pad0: 0,
        };
        let groups = count.div_ceil(WORKGROUP_SIZE).max(1);
        rec.dispatch_pass(
            &format!("generate {kind} rays"),
            &self.kernel.pipeline,
            &[set],
            bytemuck::bytes_of(&push),
            [groups, 1, 1],
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn orbit_is_deterministic_and_keeps_distance() {
        let base = Camera::new(Vec3::new(3.0, 2.0, 1.0), Vec3::new(0.5, 0.5, 0.5));
        let set = camera_set("orbit:10", &base).unwrap();
        assert_eq!(set.len(), 10);
        assert!((set[0].eye - base.eye).length() < 1e-5);
        for c in &set {
            assert!(((c.eye - c.target).length() - (base.eye - base.target).length()).abs() < 1e-4);
        }
        assert!(camera_set("orbit:0", &base).is_err());
        assert!(camera_set("spiral", &base).is_err());
        assert!("laser".parse::<RayType>().is_err());
    }
}
