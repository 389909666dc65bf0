//! Ray types of a study (the camera sets live in [`crate::scene::camera_path`]).
//!
//! Secondary rays of a study are generated on the GPU by `glsl/ray_types.comp` and on the
//! CPU by [`secondary_rays_cpu`], both by the renderer's one rule: `secondary_frame` in
//! `glsl/include/sampling.glsl` and its twin [`crate::render::secondary`] (start offsets,
//! the shading normal as hemisphere axis, the mirror above the face, [`sample_bits`]).

use super::error::ProfileError;
use crate::abi::push::RayTypesPush;
use crate::abi::Kernel;
use crate::constants::{RAY_AO, RAY_DIFFUSE, RAY_PRIMARY, RAY_SHADOW, WORKGROUP_SIZE};
use crate::format::{Cube, Octree};
use crate::gpu::ash::vk;
use crate::gpu::{Buffer, ComputeKernel, DescriptorSet, GpuContext, Recorder, Resource};
use crate::render::secondary::{sample_bits, PrimaryHit, SecondaryFrame, FULL_LENGTH};
use crate::render::{
    cpu, pixel_of_ray, tiled_ray_count, Camera, FrameParams, GpuRay, GpuScene, RayGen, RenderResult, TraceHit,
};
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
    /// Cosine hemisphere around the hit's shading normal, [`AO_LENGTH`] long.
    Ao,
    /// The AO direction at full length (a diffuse bounce).
    Diffuse,
}

/// AO ray length in octree units (the cube is 1 unit wide).
pub const AO_LENGTH: f32 = 0.05;

impl RayType {
    /// Every ray type, primary first.
    pub const ALL: [RayType; 4] = [RayType::Primary, RayType::Shadow, RayType::Ao, RayType::Diffuse];

    /// The name on the command line and in reports.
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

/// Rays of `kind` (not `Primary`) from a primary G-buffer, one per primary ray, on the CPU
/// by the renderer's rule: the start point and hemisphere of [`SecondaryFrame`] (shading
/// normal, contour step), sample 0 of [`sample_bits`] (AO and diffuse rays share a
/// direction and differ in length), shadow rays toward `sun_dir`. Pixels without a hit
/// get empty rays.
pub fn secondary_rays_cpu(
    octree: &Octree,
    kind: RayType,
    primary: &[GpuRay],
    hits: &[TraceHit],
    sun_dir: Vec3,
    seed: u32,
) -> Vec<GpuRay> {
    let sun = sun_dir.normalize_or_zero();
    primary
        .iter()
        .zip(hits)
        .enumerate()
        .map(|(i, (r, h))| {
            let dir = Vec3::from_slice(&r.dir_sz[..3]);
            if !h.hit() || dir == Vec3::ZERO || kind == RayType::Primary {
                return GpuRay::default();
            }
            let n_face = Vec3::from(h.face_normal());
            let a = cpu::attributes(octree, h.node, h.child, n_face);
            let frame = SecondaryFrame::new(&PrimaryHit {
                origin: Vec3::from_slice(&r.origin_sz[..3]),
                dir,
                t: h.t,
                scale: h.scale,
                face: h.face,
                internal: (octree.words.get(h.node as usize).copied().unwrap_or(0) >> h.child) & 1 != 0,
                normal: a.normal,
                on_contour: a.on_contour,
            });
            let ray = match kind {
                RayType::Shadow => frame.shadow(sun),
                RayType::Ao => frame.hemisphere(sample_bits(i as u32, 0, seed), AO_LENGTH),
                _ => frame.hemisphere(sample_bits(i as u32, 0, seed), FULL_LENGTH),
            };
            GpuRay::new(ray.o, ray.d, 0.0, 0.0)
        })
        .collect()
}

/// `glsl/ray_types.comp`: secondary rays from the primary G-buffer on the GPU.
pub struct SecondaryRays {
    kernel: ComputeKernel,
    /// The `binned` variant: rays in `fused` binning order and their permutation.
    binned: ComputeKernel,
    /// The frame block with the scene's members ([`FrameParams::set_scene`]): the kernel
    /// reads the words and attributes for the shading normal.
    frame: Buffer,
}

impl SecondaryRays {
    /// The kernel for rays from hits in `scene` (the scene must outlive the sets it binds).
    pub fn new(ctx: &GpuContext, scene: &GpuScene) -> RenderResult<Self> {
        let mut params = FrameParams::default();
        params.set_scene(scene);
        let frame = ctx.upload_buffer(
            "ray types frame params",
            std::slice::from_ref(&params),
            vk::BufferUsageFlags::UNIFORM_BUFFER,
        )?;
        Ok(SecondaryRays {
            kernel: ctx.kernel(Kernel::RayTypes)?,
            binned: ctx.kernel(Kernel::RayTypesBinned)?,
            frame,
        })
    }

    /// A set that reads `primary_rays` and their `primary_hits` and writes `out`.
    pub fn bind(
        &self,
        primary_rays: &Buffer,
        primary_hits: &Buffer,
        out: &Buffer,
    ) -> RenderResult<DescriptorSet> {
        Ok(self.kernel.descriptor_set_named(&[
            ("Frame", Resource::Buffer(&self.frame)),
            ("Primary", Resource::Buffer(primary_rays)),
            ("PrimaryHits", Resource::Buffer(primary_hits)),
            ("Out", Resource::Buffer(out)),
        ])?)
    }

    /// A set for the binned variant: like [`SecondaryRays::bind`], the rays written to
    /// `out` in `fused` order and `perm[slot] = ray` to `perm`.
    pub fn bind_binned(
        &self,
        primary_rays: &Buffer,
        primary_hits: &Buffer,
        out: &Buffer,
        perm: &Buffer,
    ) -> RenderResult<DescriptorSet> {
        Ok(self.binned.descriptor_set_named(&[
            ("Frame", Resource::Buffer(&self.frame)),
            ("Primary", Resource::Buffer(primary_rays)),
            ("PrimaryHits", Resource::Buffer(primary_hits)),
            ("Out", Resource::Buffer(out)),
            ("Perm", Resource::Buffer(perm)),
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
        self.record_generation(rec, &self.kernel, set, kind, count, sun_dir, seed, 0)
    }

    /// [`SecondaryRays::record`] for a set of [`SecondaryRays::bind_binned`]: the rays
    /// of each workgroup sorted by their octahedral direction bin, `dir_res` per side.
    #[allow(clippy::too_many_arguments)]
    pub fn record_binned(
        &self,
        rec: &mut Recorder<'_>,
        set: &DescriptorSet,
        kind: RayType,
        count: u32,
        sun_dir: Vec3,
        seed: u32,
        dir_res: u32,
    ) -> RenderResult<()> {
        self.record_generation(rec, &self.binned, set, kind, count, sun_dir, seed, dir_res)
    }

    #[allow(clippy::too_many_arguments)]
    fn record_generation(
        &self,
        rec: &mut Recorder<'_>,
        kernel: &ComputeKernel,
        set: &DescriptorSet,
        kind: RayType,
        count: u32,
        sun_dir: Vec3,
        seed: u32,
        dir_res: u32,
    ) -> RenderResult<()> {
        let push = RayTypesPush {
            sun_dir: sun_dir.normalize_or_zero().to_array(),
            ray_count: count,
            ray_type: kind.code(),
            seed,
            ao_length: AO_LENGTH,
            dir_res,
        };
        let groups = count.div_ceil(WORKGROUP_SIZE).max(1);
        rec.dispatch_pass(
            &format!("generate {kind} rays"),
            &kernel.pipeline,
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
    fn unknown_ray_types_are_refused() {
        assert!("laser".parse::<RayType>().is_err());
    }

    #[test]
    fn cpu_secondary_rays_leave_every_hit_above_its_face() {
        use crate::format::raycast::{cast_ray, CastOptions, Ray};
        let scene = crate::scene::by_name("sphere", 5).expect("scene");
        let options = crate::format::BuildOptions { cube: scene.cube(), ..Default::default() };
        let octree = crate::format::build(scene.as_ref(), &options).expect("build");
        let prim = primary_rays(&scene.camera(), &octree.cube, 24, 16);
        let hits: Vec<TraceHit> = prim
            .iter()
            .map(|g| {
                let ray = Ray {
                    o: [g.origin_sz[0], g.origin_sz[1], g.origin_sz[2]],
                    d: [g.dir_sz[0], g.dir_sz[1], g.dir_sz[2]],
                    orig_sz: 0.0,
                    dir_sz: g.dir_sz[3],
                };
                let r = cast_ray(&octree.words, octree.root, &ray, &CastOptions::default()).expect("cast");
                let face = if r.hit { cpu::entered_face(&ray, &r) } else { crate::constants::FACE_NONE };
                TraceHit {
                    t: r.t,
                    node: r.node,
                    child: r.child,
                    scale: r.scale,
                    face,
                    iterations: r.iterations,
                }
            })
            .collect();
        let live_hits = hits.iter().zip(&prim).filter(|(h, p)| h.hit() && p.dir_sz[..3] != [0.0; 3]).count();
        assert!(live_hits > 20, "only {live_hits} hits");
        let sun = Vec3::new(0.3, 0.9, 0.3).normalize();
        for kind in [RayType::Shadow, RayType::Ao, RayType::Diffuse] {
            let rays = secondary_rays_cpu(&octree, kind, &prim, &hits, sun, 5);
            let live: Vec<_> = rays.iter().zip(&hits).filter(|(r, _)| r.dir_sz[..3] != [0.0; 3]).collect();
            assert_eq!(live.len(), live_hits, "{kind}: one ray per hit");
            for (r, h) in live {
                let d = Vec3::from_slice(&r.dir_sz[..3]);
                let len = match kind {
                    RayType::Shadow => FULL_LENGTH,
                    RayType::Ao => AO_LENGTH,
                    _ => FULL_LENGTH,
                };
                assert!((d.length() - len).abs() < 1e-4 * len.max(1.0), "{kind}: length {}", d.length());
                if kind != RayType::Shadow {
                    assert!(d.dot(Vec3::from(h.face_normal())) >= 0.0, "{kind}: below the face");
                }
            }
        }
    }
}
