//! The CPU twin of a frame: the same rays (`RayGen::ray`), the CPU reference ray cast, the
//! CPU attribute lookup (palette chain or compact arrays), the same secondary rays and the
//! shading functions of [`super::shade`]. The image tests compare the GPU against it.

use super::camera::RayGen;
use super::renderer::{FrameSettings, RenderOutput};
use super::secondary::{sample_bits, PrimaryHit, SecondaryFrame};
use super::shade::{self, ShadingMode};
use super::trace::{face_normal, TraceHit};
use crate::constants::{FACE_NONE, S_MAX};
use crate::format::block::lookup_palette_decoded;
use crate::format::contour::decode_contour;
use crate::format::raycast::{cast_ray, CastOptions, CastResult, Ray, RaycastError};
use crate::format::{AttributeStore, Octree};
use glam::Vec3;

const EPS: f32 = 1.0 / 8_388_608.0;

/// The entered face of a hit, computed as `glsl/include/raycast.glsl` does after the loop.
pub fn entered_face(ray: &Ray, r: &CastResult) -> u32 {
    let mut coef = [0f32; 3];
    let mut bias = [0f32; 3];
    let mut pos_m = [0f32; 3];
    let edge = f32::from_bits((r.scale.min(S_MAX) + 127 - S_MAX) << 23);
    let mut d = ray.d;
    for a in 0..3 {
        if d[a].abs() < EPS {
            d[a] = EPS.copysign(d[a]);
        }
        coef[a] = 1.0 / -d[a].abs();
        bias[a] = coef[a] * ray.o[a];
        // The voxel's minimum corner from the (strictly inside) hit point.
        let lo = f32::from_bits(r.pos[a].to_bits() & !((1u32 << r.scale.min(S_MAX)) - 1));
        pos_m[a] = lo;
        if d[a] > 0.0 {
            bias[a] = 3.0 * coef[a] - bias[a];
            pos_m[a] = 3.0 - edge - lo;
        }
    }
    let t_in: [f32; 3] = std::array::from_fn(|a| (pos_m[a] + edge) * coef[a] - bias[a]);
    let t_max = t_in[0].max(t_in[1]).max(t_in[2]);
    if t_max < r.t {
        return FACE_NONE;
    }
    let a = if t_in[0] == t_max {
        0
    } else if t_in[1] == t_max {
        1
    } else {
        2
    };
    (a * 2 + u32::from(d[a as usize] > 0.0)) as u32
}

/// What shading reads for a hit.
pub struct HitAttributes {
    /// Linear colour.
    pub albedo: Vec3,
    /// Unit normal.
    pub normal: Vec3,
    /// The normal is the hit voxel's contour's.
    pub on_contour: bool,
}

/// Albedo and normal of a hit, as `fetch_attributes` in `attrib.glsl`: the contour's
/// normal (turned to agree with the stored one: a slab has two sides) where the hit voxel
/// has a contour, else the stored normal.
pub fn attributes(octree: &Octree, node: u32, child: u32, fallback: Vec3) -> HitAttributes {
    let (albedo, normal) = stored_attributes(octree, node, child, fallback);
    if octree.has_contours {
        if let Ok(Some(w)) = octree.contour_word(node, child) {
            let n = Vec3::from(decode_contour(w).normal);
            if n != Vec3::ZERO {
                let normal = if n.dot(normal) < 0.0 { -n } else { n }.normalize();
                return HitAttributes { albedo, normal, on_contour: true };
            }
        }
    }
    HitAttributes { albedo, normal, on_contour: false }
}

fn stored_attributes(octree: &Octree, node: u32, child: u32, fallback: Vec3) -> (Vec3, Vec3) {
    let grey = (Vec3::splat(0.8), fallback);
    match &octree.attributes {
        AttributeStore::Palette => match lookup_palette_decoded(&octree.words, node, child) {
            Ok(Some((rgba, n))) => (srgb_bytes(rgba[0], rgba[1], rgba[2]), Vec3::from(n)),
            _ => grey,
        },
        AttributeStore::Compact(_) | AttributeStore::Compact6(_) => match octree.stored_attr(node, child) {
            Ok(Some(a)) => {
                let a = a.decode();
                (srgb_bytes(a.rgba[0], a.rgba[1], a.rgba[2]), Vec3::from(a.normal))
            }
            _ => grey,
        },
    }
}

fn srgb_bytes(r: u8, g: u8, b: u8) -> Vec3 {
    Vec3::new(r as f32, g as f32, b as f32).map(|v| shade::srgb_to_linear(v / 255.0))
}

/// One pixel's primary ray, hit and face.
struct Primary {
    ray: Ray,
    hit: CastResult,
    face: u32,
}

fn cast(octree: &Octree, ray: &Ray) -> Result<CastResult, RaycastError> {
    let options = CastOptions { contours: octree.has_contours, ..CastOptions::default() };
    cast_ray(&octree.words, octree.root, ray, &options)
}

/// Renders a frame on the CPU: what the GPU frame should show.
pub fn render_cpu(
    octree: &Octree,
    settings: &FrameSettings,
    width: u32,
    height: u32,
) -> Result<RenderOutput, RaycastError> {
    let gen = RayGen::new(&settings.camera, &octree.cube, width, height);
    let l = &settings.lighting;
    let n_pix = (width * height) as usize;
    let mut out = RenderOutput {
        width,
        height,
        rgba: vec![0; n_pix * 4],
        depth: vec![f32::INFINITY; n_pix],
        normal: vec![[0.0; 3]; n_pix],
        iterations: vec![0; n_pix],
        hits: Vec::with_capacity(n_pix),
    };
    // Ray index of each pixel, for the per-ray AO seeds.
    let mut ray_index = vec![0u32; n_pix];
    for r in 0..super::camera::tiled_ray_count(width, height) {
        if let Some((x, y)) = super::camera::pixel_of_ray(r, width, height) {
            ray_index[(y * width + x) as usize] = r;
        }
    }
    for j in 0..height {
        for i in 0..width {
            let k = (j * width + i) as usize;
            let (o, d) = gen.ray(i, j);
            let ray = Ray { o, d, orig_sz: 0.0, dir_sz: gen.dir_sz * settings.lod_scale };
            let hit = cast(octree, &ray)?;
            let face = if hit.hit { entered_face(&ray, &hit) } else { FACE_NONE };
            let p = Primary { ray, hit, face };
            out.iterations[k] = hit.iterations;
            out.hits.push(TraceHit {
                t: hit.t,
                node: hit.node,
                child: hit.child,
                scale: hit.scale,
                face,
                iterations: hit.iterations,
            });
            let dv = Vec3::from(d);
            let c = if !hit.hit {
                match settings.shading {
                    ShadingMode::Iterations => shade::heatmap(hit.iterations),
                    ShadingMode::Full => shade::sky(l, dv.normalize()),
                    _ => Vec3::ZERO,
                }
            } else {
                let n_face = Vec3::from(face_normal(face));
                let a = attributes(octree, hit.node, hit.child, n_face);
                let (albedo, n) = (a.albedo, a.normal);
                let depth = hit.t * dv.length() * octree.cube.size;
                out.depth[k] = depth;
                out.normal[k] = n.to_array();
                match settings.shading {
                    ShadingMode::Albedo => albedo,
                    ShadingMode::Normal => n * 0.5 + 0.5,
                    ShadingMode::Depth => Vec3::splat(1.0 / (1.0 + depth)),
                    ShadingMode::Iterations => shade::heatmap(hit.iterations),
                    ShadingMode::Full => {
                        let (visible, ao) = secondary(octree, settings, &p, &a, ray_index[k])?;
                        shade::lighting(l, albedo, n, visible, ao)
                    }
                }
            };
            let e = shade::output_encode(c, settings.shading);
            let px = [e.x, e.y, e.z].map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8);
            out.rgba[k * 4..k * 4 + 4].copy_from_slice(&[px[0], px[1], px[2], 255]);
        }
    }
    Ok(out)
}

/// Shadow visibility and AO open fraction of a hit (CPU twin of `glsl/secondary.comp`).
fn secondary(
    octree: &Octree,
    settings: &FrameSettings,
    p: &Primary,
    a: &HitAttributes,
    ray: u32,
) -> Result<(f32, f32), RaycastError> {
    let l = &settings.lighting;
    let hit = PrimaryHit {
        origin: Vec3::from(p.ray.o),
        dir: Vec3::from(p.ray.d),
        t: p.hit.t,
        scale: p.hit.scale,
        face: p.face,
        internal: (octree.words.get(p.hit.node as usize).copied().unwrap_or(0) >> p.hit.child) & 1 != 0,
        normal: a.normal,
        on_contour: a.on_contour,
    };
    let frame = SecondaryFrame::new(&hit);
    // Cone-traced factors where asked for (render::cone, the twin of cone.comp).
    let flags = super::cone::cone_flags(settings.ao, settings.shadows);
    let [cone_visible, cone_ao] = super::cone::cpu_factors(
        &octree.words,
        octree.root,
        &hit,
        flags,
        &settings.cone,
        l.sun_dir,
        l.ao_radius,
    )?;
    if cone_visible >= 0.0 && cone_ao >= 0.0 {
        return Ok((cone_visible, cone_ao));
    }
    let visible = if cone_visible >= 0.0 {
        cone_visible
    } else if cast(octree, &frame.shadow(l.sun_dir))?.t > 1.0 {
        1.0
    } else {
        0.0
    };
    if cone_ao >= 0.0 {
        return Ok((visible, cone_ao));
    }
    let mut open = 0;
    for k in 0..l.ao_rays {
        if cast(octree, &frame.hemisphere(sample_bits(ray, k, settings.seed), l.ao_radius))?.t > 1.0 {
            open += 1;
        }
    }
    let ao = if l.ao_rays == 0 { 1.0 } else { open as f32 / l.ao_rays as f32 };
    Ok((visible, ao))
}
