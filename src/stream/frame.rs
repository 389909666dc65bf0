//! A streamed frame's rays and its picture, on the CPU: primary rays of a camera in pixel
//! order (row-major), and a simple shading of the hits from the pool's palette values
//! (colour, raw normal; spec §4.6) with one directional light. GPU-free, so tests and the
//! CPU twin share it.

use crate::abi::{Hit, Ray as GpuRay};
use crate::format::block::lookup_palette_decoded;
use crate::format::Cube;
use crate::scene::camera::{Camera, RayGen};

/// Direction towards the light of [`shade`] (normalised there).
const LIGHT: [f32; 3] = [0.4, 0.8, 0.45];
/// Colour of pixels whose ray hit nothing.
const SKY: [u8; 4] = [150, 180, 220, 255];

/// The primary rays of `camera` over `width`×`height` pixels of `cube`, row-major, with a
/// footprint of `lod_scale` pixels (0: always the leaves).
pub fn primary_rays(camera: &Camera, cube: &Cube, width: u32, height: u32, lod_scale: f32) -> Vec<GpuRay> {
    let gen = RayGen::new(camera, cube, width, height);
    let mut rays = Vec::with_capacity(width as usize * height as usize);
    for j in 0..height {
        for i in 0..width {
            let (o, d) = gen.ray(i, j);
            rays.push(GpuRay::new(o, d, 0.0, gen.dir_sz * lod_scale));
        }
    }
    rays
}

/// The picture of a frame: RGBA8 and the depth AOV (world distance, +inf on a miss).
#[derive(Clone, Debug, PartialEq)]
pub struct Picture {
    /// Row-major RGBA bytes.
    pub rgba: Vec<u8>,
    /// Row-major world distances.
    pub depth: Vec<f32>,
}

/// Shade `hits` (records of `rays`) with the palette values of `pool`, the words their
/// `node` fields index: albedo × (0.25 + 0.75·max(0, n·l)).
pub fn shade(pool: &[u32], rays: &[GpuRay], hits: &[[u32; 4]], cube: &Cube) -> Picture {
    let len = LIGHT.iter().map(|v| v * v).sum::<f32>().sqrt();
    let light = LIGHT.map(|v| v / len);
    let mut rgba = Vec::with_capacity(hits.len() * 4);
    let mut depth = Vec::with_capacity(hits.len());
    for (ray, &rec) in rays.iter().zip(hits) {
        let h = Hit::unpack(rec);
        if !h.hit() {
            rgba.extend_from_slice(&SKY);
            depth.push(f32::INFINITY);
            continue;
        }
        let d = &ray.dir_sz;
        let dir_len = ((d[0] as f64).powi(2) + (d[1] as f64).powi(2) + (d[2] as f64).powi(2)).sqrt();
        depth.push((h.t as f64 * dir_len * cube.size as f64) as f32);
        let (colour, normal) = match lookup_palette_decoded(pool, h.node, h.child) {
            Ok(Some(v)) => v,
            _ => ([255, 0, 255, 255], [0.0, 1.0, 0.0]),
        };
        let lambert = (normal[0] * light[0] + normal[1] * light[1] + normal[2] * light[2]).max(0.0);
        let k = 0.25 + 0.75 * lambert;
        rgba.extend(colour[..3].iter().map(|&c| (c as f32 * k).round().min(255.0) as u8));
        rgba.push(255);
    }
    Picture { rgba, depth }
}
