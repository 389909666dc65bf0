//! A small CPU preview render of a built octree through the reference ray cast
//! ([`crate::format::raycast`]): pinhole camera, stored albedo × a simple Lambert term
//! with the stored normal. For README pictures and quick checks, not the renderer.

use crate::format::raycast::Footprint;
use crate::format::Octree;
use glam::Vec3;

/// Render `width × height` RGB8 pixels (row 0 at the top) looking from `eye` at
/// `target` with a vertical field of view of `fov_deg`. Misses get a sky gradient.
pub fn render(
    tree: &Octree,
    eye: [f32; 3],
    target: [f32; 3],
    fov_deg: f32,
    width: u32,
    height: u32,
) -> Vec<u8> {
    let eye = Vec3::from(eye);
    let fwd = (Vec3::from(target) - eye).normalize();
    let right = fwd.cross(Vec3::Y).normalize();
    let up = right.cross(fwd);
    let half = (fov_deg.to_radians() * 0.5).tan();
    let aspect = width as f32 / height.max(1) as f32;
    let light = Vec3::new(0.4, 0.8, 0.45).normalize();
    let mut img = vec![0u8; (width * height * 3) as usize];
    let rows: Vec<(usize, &mut [u8])> = img.chunks_mut((width * 3) as usize).enumerate().collect();
    let threads = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let mut parts: Vec<Vec<(usize, &mut [u8])>> = (0..threads).map(|_| Vec::new()).collect();
    for (k, r) in rows.into_iter().enumerate() {
        parts[k % threads].push(r);
    }
    std::thread::scope(|s| {
        for part in parts {
            s.spawn(move || {
                for (j, row) in part {
                    for i in 0..width as usize {
                        let x = ((i as f32 + 0.5) / width as f32 * 2.0 - 1.0) * half * aspect;
                        let y = (1.0 - (j as f32 + 0.5) / height as f32 * 2.0) * half;
                        let d = (fwd + right * x + up * y).normalize();
                        let c = shade(tree, eye, d, light);
                        row[i * 3..i * 3 + 3].copy_from_slice(&c);
                    }
                }
            });
        }
    });
    img
}

fn shade(tree: &Octree, eye: Vec3, d: Vec3, light: Vec3) -> [u8; 3] {
    let sky = |d: Vec3| {
        let t = d.y * 0.5 + 0.5;
        Vec3::new(0.85, 0.9, 1.0).lerp(Vec3::new(0.35, 0.55, 0.85), t)
    };
    let hit = tree.cast_world(eye.to_array(), d.to_array(), Footprint::default());
    let c = match hit {
        Ok(h) if h.hit => {
            let attr = tree.stored_attr(h.octree.node, h.octree.child).ok().flatten().map(|a| a.decode());
            let (albedo, n) = match attr {
                Some(a) => (Vec3::new(lin(a.rgba[0]), lin(a.rgba[1]), lin(a.rgba[2])), Vec3::from(a.normal)),
                None => (Vec3::splat(0.7), Vec3::ZERO),
            };
            // Two-sided Lambert (normals of thin surfaces may face away); unknown normal: flat.
            let lambert = if n.length_squared() > 0.0 { n.normalize().dot(light).abs() } else { 0.6 };
            albedo * (0.3 + 0.7 * lambert)
        }
        _ => sky(d),
    };
    [enc(c.x), enc(c.y), enc(c.z)]
}

fn lin(c: u8) -> f32 {
    super::texture::srgb_to_linear(c)
}

fn enc(l: f32) -> u8 {
    super::texture::linear_to_srgb(l)
}
