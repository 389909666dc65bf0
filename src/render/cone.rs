//! The cone pass of a frame (`glsl/cone.comp`): cone-traced ambient occlusion and sun
//! visibility of the primary hits (docs/CONE.md), and its CPU twin over [`crate::cone`].
//! The pass writes one `vec2(sun visibility, AO)` per primary ray; a factor that is
//! ray-traced instead reads -1, and the shade pass keeps the rays' value there.

use super::error::{RenderError, RenderResult};
use super::gpu_scene::GpuScene;
use super::secondary::{PrimaryHit, SecondaryFrame, FULL_LENGTH};
use super::shade::tangent_basis;
use crate::abi::push::ConePush;
use crate::abi::Kernel;
use crate::cone::{self, ConeParams, Surface};
use crate::constants::{CONE_AO, CONE_SHADOWS, S_MAX, WORKGROUP_SIZE};
use crate::format::raycast::RaycastError;
use crate::gpu::ash::vk;
use crate::gpu::{Buffer, ComputeKernel, DescriptorSet, GpuContext, MemoryKind, Recorder, Resource};
use glam::Vec3;

/// How a frame computes ambient occlusion or sun visibility (`--ao`, `--shadows`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Tracing {
    /// Secondary rays through the ray cast (AO: `--ao-rays` per pixel; shadows: one).
    #[default]
    Rays,
    /// Cones through the octree's levels (docs/CONE.md).
    Cone,
}

/// The `CONE_*` flags of a frame.
pub fn cone_flags(ao: Tracing, shadows: Tracing) -> u32 {
    let mut f = 0;
    if ao == Tracing::Cone {
        f |= CONE_AO;
    }
    if shadows == Tracing::Cone {
        f |= CONE_SHADOWS;
    }
    f
}

/// -1.0 as the fill word of the factor buffer: every factor ray-traced.
const RAYS_WORD: u32 = 0xBF80_0000;

/// The cone kernel bound to a renderer's primary buffers, and its output.
pub struct ConePass {
    kernel: ComputeKernel,
    /// One set per frame-in-flight slot (each reads its slot's frame block).
    sets: Vec<DescriptorSet>,
    factors: Buffer,
}

impl ConePass {
    /// The pass over `rays` primary rays (`primary_rays`, `primary_hits`), with one frame
    /// block per frame-in-flight slot (`frames`).
    pub fn new(
        ctx: &GpuContext,
        frames: &[&Buffer],
        primary_rays: &Buffer,
        primary_hits: &Buffer,
        rays: u32,
    ) -> RenderResult<Self> {
        let kernel = ctx.kernel(Kernel::Cone)?;
        let factors = ctx.create_buffer(
            "esvo cone factors",
            (rays as u64 * 8).max(8),
            vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::TRANSFER_DST,
            MemoryKind::DeviceLocal,
        )?;
        let b = Resource::Buffer;
        let sets = frames
            .iter()
            .map(|frame| {
                kernel.descriptor_set_named(&[
                    ("Frame", b(frame)),
                    ("Primary", b(primary_rays)),
                    ("PrimaryHits", b(primary_hits)),
                    ("Cone", b(&factors)),
                ])
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(ConePass { kernel, sets, factors })
    }

    /// Per primary ray: `[sun visibility, AO]`, -1 where ray-traced.
    pub fn factors(&self) -> &Buffer {
        &self.factors
    }

    /// Marks every factor ray-traced (a transfer; the caller orders it before the shade pass).
    pub fn record_rays_only(&self, rec: &mut Recorder<'_>) -> RenderResult<()> {
        Ok(rec.fill_buffer(&self.factors, RAYS_WORD)?)
    }

    /// The cone dispatch of frame slot `slot` over `rays` primary rays after the primary trace; `flags` must
    /// not be 0 and the scene must be an octree (SVDAG words have no ESVO descriptors).
    pub fn record(
        &self,
        rec: &mut Recorder<'_>,
        slot: usize,
        scene: &GpuScene,
        flags: u32,
        params: &ConeParams,
        rays: u32,
    ) -> RenderResult<()> {
        if scene.dag_depth().is_some() {
            return Err(RenderError::InvalidArgument(
                "cone tracing (--ao cone, --shadows cone) needs an octree scene, not an SVDAG".into(),
            ));
        }
        check_params(params)?;
        let push = ConePush { flags, pad0: 0, ao_tan: params.ao_tan, shadow_tan: params.shadow_tan };
        rec.dispatch_pass(
            "esvo cone pass",
            &self.kernel.pipeline,
            &[&self.sets[slot]],
            bytemuck::bytes_of(&push),
            [rays.div_ceil(WORKGROUP_SIZE), 1, 1],
        )?;
        Ok(())
    }
}

/// Apertures must be finite and positive.
pub fn check_params(params: &ConeParams) -> RenderResult<()> {
    for (what, v) in [("AO", params.ao_tan), ("shadow", params.shadow_tan)] {
        if !(v.is_finite() && v > 0.0) {
            return Err(RenderError::InvalidArgument(format!(
                "{what} cone aperture (tangent) {v} must be finite and > 0"
            )));
        }
    }
    Ok(())
}

/// The cones' view of a primary hit: the secondary rays' start point and frame.
pub fn surface(hit: &PrimaryHit, frame: &SecondaryFrame) -> Surface {
    let point = hit.origin + hit.t * hit.dir;
    let (b1, b2) = tangent_basis(frame.normal);
    Surface {
        origin: frame.origin.to_array(),
        point: point.to_array(),
        normal: frame.normal.to_array(),
        b1: b1.to_array(),
        b2: b2.to_array(),
        face_normal: frame.face_normal.to_array(),
        edge: cone::edge(S_MAX - hit.scale.min(S_MAX)),
    }
}

/// CPU twin of one ray of `cone.comp`: `[sun visibility, AO]` of a hit, -1 for a factor
/// whose flag is off.
#[allow(clippy::too_many_arguments)]
pub fn cpu_factors(
    words: &[u32],
    root: u32,
    hit: &PrimaryHit,
    flags: u32,
    params: &ConeParams,
    sun_dir: Vec3,
    ao_length: f32,
) -> Result<[f32; 2], RaycastError> {
    let mut out = [-1.0f32; 2];
    if flags == 0 {
        return Ok(out);
    }
    let frame = SecondaryFrame::new(hit);
    let s = surface(hit, &frame);
    if flags & CONE_SHADOWS != 0 {
        out[0] = cone::sun_visibility(words, root, &s, sun_dir.to_array(), params, FULL_LENGTH)?;
    }
    if flags & CONE_AO != 0 {
        out[1] = cone::ambient(words, root, &s, params, ao_length)?;
    }
    Ok(out)
}
