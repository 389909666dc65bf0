//! The pixel order of the render kernels: which pixel each ray (thread) covers. The camera
//! and its primary rays live in [`crate::scene::camera`] (re-exported here).

pub use crate::scene::camera::{Camera, CameraError, RayGen};

/// The pixel a thread handles in the tiled order of the "no binning" baseline
/// (SPEC.md §8.2.7): 8x8 tiles taken row-major, pixels inside a tile in Morton
/// order, so that 8 consecutive rays (one lavapipe subgroup) cover a 4x2 block and 32 cover
/// 8x4. Returns `None` for threads past the image in partial tiles. CPU twin of
/// `pixel_of_ray` in `glsl/include/pixel_order.glsl`.
pub fn pixel_of_ray(ray: u32, width: u32, height: u32) -> Option<(u32, u32)> {
    let tiles_x = width.div_ceil(8);
    let tile = ray / 64;
    let within = ray % 64;
    let (tx, ty) = (tile % tiles_x, tile / tiles_x);
    let lx = (within & 1) | ((within >> 1) & 2) | ((within >> 2) & 4);
    let ly = ((within >> 1) & 1) | ((within >> 2) & 2) | ((within >> 3) & 4);
    let (x, y) = (tx * 8 + lx, ty * 8 + ly);
    (x < width && y < height).then_some((x, y))
}

/// Rays (threads) needed to cover the image in whole tiles.
pub fn tiled_ray_count(width: u32, height: u32) -> u32 {
    width.div_ceil(8) * height.div_ceil(8) * 64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tiled_order_is_a_permutation_of_the_pixels() {
        for (w, h) in [(8, 8), (13, 7), (64, 48), (1, 1)] {
            let mut seen = vec![false; (w * h) as usize];
            for r in 0..tiled_ray_count(w, h) {
                if let Some((x, y)) = pixel_of_ray(r, w, h) {
                    let k = (y * w + x) as usize;
                    assert!(!seen[k], "pixel ({x},{y}) twice");
                    seen[k] = true;
                }
            }
            assert!(seen.iter().all(|&s| s), "{w}x{h}: a pixel was missed");
        }
        // Eight consecutive rays cover a 4x2 block.
        let block: Vec<_> = (0..8).map(|r| pixel_of_ray(r, 64, 64).expect("inside")).collect();
        assert!(block.iter().all(|&(x, y)| x < 4 && y < 2));
    }
}
