//! The pixel order of the render kernels: which pixel each ray (thread) covers. The camera
//! and its primary rays live in [`crate::scene::camera`] (re-exported here).

pub use crate::scene::camera::{Camera, CameraError, RayGen};

use crate::format::Cube;
use glam::{Mat4, Vec3, Vec4};

/// Where the host's depth buffer puts the near plane.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum DepthConvention {
    /// Near at 0, far at 1; nearer wins with `LESS` (cleared to 1).
    #[default]
    Standard,
    /// Reversed Z: near at 1, far at 0 (or at infinity); nearer wins with `GREATER`
    /// (cleared to 0).
    Reversed,
}

/// A host's camera as matrices: `projection * view` maps world points to Vulkan clip
/// space (depth 0..1 after the divide; the convention decides which end is near). Any
/// perspective projection works, off-centre and jittered ones included (a TAA jitter is
/// part of `projection`, see [`MatrixCamera::jittered`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MatrixCamera {
    /// World to view space.
    pub view: Mat4,
    /// View to clip space.
    pub projection: Mat4,
    /// Which end of the depth range is near.
    pub depth: DepthConvention,
    /// `false` (Vulkan's convention with a positive-height viewport): NDC y = -1 is the
    /// top image row. `true`: NDC y = +1 is the top row (a y-up projection drawn with a
    /// negative-height viewport).
    pub ndc_y_up: bool,
}

impl MatrixCamera {
    /// The matrices of an eye/target/up/fov camera for an image of `aspect` (width /
    /// height), right-handed, standard depth from `near` to `far`, NDC y up (as
    /// [`Camera`] itself draws row 0 at the top, this is `ndc_y_up: true`).
    pub fn from_camera(camera: &Camera, aspect: f32, near: f32, far: f32) -> Self {
        MatrixCamera {
            view: Mat4::look_at_rh(camera.eye, camera.target, camera.up),
            projection: Mat4::perspective_rh(camera.fov_deg.to_radians(), aspect, near, far),
            depth: DepthConvention::Standard,
            ndc_y_up: true,
        }
    }

    /// The camera with its samples moved by `(dx, dy)` pixels of a `width` x `height`
    /// image (sub-pixel jitter for temporal anti-aliasing): pixel (i, j) then samples the
    /// scene at (i + 0.5 + dx, j + 0.5 + dy), +x right, +y down.
    pub fn jittered(mut self, dx: f32, dy: f32, width: u32, height: u32) -> Self {
        let sy = if self.ndc_y_up { 1.0 } else { -1.0 };
        let shift = Mat4::from_translation(Vec3::new(
            -2.0 * dx / width.max(1) as f32,
            sy * 2.0 * dy / height.max(1) as f32,
            0.0,
        ));
        self.projection = shift * self.projection;
        self
    }

    /// The world point at NDC `(x, y)` on the near plane.
    fn unproject(&self, inverse_clip: &Mat4, x: f32, y: f32) -> Vec3 {
        let z = match self.depth {
            DepthConvention::Standard => 0.0,
            DepthConvention::Reversed => 1.0,
        };
        let p = *inverse_clip * Vec4::new(x, y, z, 1.0);
        p.truncate() / p.w
    }

    /// The ray generator of this camera over a `width` x `height` image of `cube`, where
    /// `instance` places the octree's world (the cube's space) in the host's world. `None`
    /// when the matrices are not an invertible perspective projection.
    pub fn ray_gen(&self, instance: &Mat4, cube: &Cube, width: u32, height: u32) -> Option<RayGen> {
        // A perspective projection sends the eye to w = 0 (an orthographic one has no eye).
        let eye_w = (self.projection * Vec4::W).w;
        if eye_w.is_nan() || eye_w.abs() > 1e-6 * self.projection.row(3).length() {
            return None;
        }
        // Everything happens in the octree's own world: the instance is folded into the view.
        let view = self.view * *instance;
        let inverse_clip = (self.projection * view).inverse();
        let eye4 = view.inverse() * Vec4::W;
        let eye = eye4.truncate() / eye4.w;
        let top = if self.ndc_y_up { 1.0 } else { -1.0 };
        let centre = self.unproject(&inverse_clip, 0.0, 0.0) - eye;
        let right = self.unproject(&inverse_clip, 1.0, 0.0) - eye - centre;
        let up = self.unproject(&inverse_clip, 0.0, top) - eye - centre;
        let finite = [eye, centre, right, up].iter().all(|v| v.is_finite());
        let k = centre.length();
        if !finite || k <= 0.0 || !k.is_finite() || right.length() == 0.0 || up.length() == 0.0 {
            return None;
        }
        // Same scaling as RayGen::new: the centre ray has unit world length per unit of
        // `reach`, so t in [0, 1] spans the eye's distance to the farthest cube corner.
        let origin = Vec3::from(cube.origin);
        let reach = (0..8)
            .map(|c| {
                let corner = origin
                    + Vec3::new((c & 1) as f32, ((c >> 1) & 1) as f32, ((c >> 2) & 1) as f32) * cube.size;
                (corner - eye).length()
            })
            .fold(0.0f32, f32::max);
        let s = reach / cube.size / k;
        Some(RayGen {
            width,
            height,
            origin: cube.to_octree(eye.to_array()),
            forward: (centre * s).to_array(),
            right: (right * s).to_array(),
            up: (up * s).to_array(),
            dir_sz: 2.0 * up.length() / height.max(1) as f32 * s,
            reach,
        })
    }

    /// Octree space of `cube` (placed by `instance`) to this camera's clip space: what the
    /// shade pass projects its hits with.
    pub fn clip_from_octree(&self, instance: &Mat4, cube: &Cube) -> Mat4 {
        // octree p -> cube world (p - 1) * size + origin
        let octree_to_cube = Mat4::from_translation(Vec3::from(cube.origin) - Vec3::splat(cube.size))
            * Mat4::from_scale(Vec3::splat(cube.size));
        self.projection * self.view * *instance * octree_to_cube
    }
}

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

    fn close(a: [f32; 3], b: [f32; 3], tol: f32) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol * (1.0 + y.abs()))
    }

    #[test]
    fn matrices_of_a_camera_generate_its_rays() {
        let cube = Cube { origin: [-1.0, 0.5, 2.0], size: 3.0 };
        let cam = Camera {
            eye: Vec3::new(4.0, 3.0, 9.0),
            target: Vec3::new(0.5, 2.0, 3.5),
            up: Vec3::Y,
            fov_deg: 50.0,
        };
        let (w, h) = (160, 96);
        let want = RayGen::new(&cam, &cube, w, h);
        for depth in [DepthConvention::Standard, DepthConvention::Reversed] {
            let mut m = MatrixCamera::from_camera(&cam, w as f32 / h as f32, 0.1, 100.0);
            if depth == DepthConvention::Reversed {
                m.projection =
                    Mat4::perspective_infinite_reverse_rh(cam.fov_deg.to_radians(), w as f32 / h as f32, 0.1);
                m.depth = depth;
            }
            let got = m.ray_gen(&Mat4::IDENTITY, &cube, w, h).expect("perspective");
            assert!(close(got.origin, want.origin, 1e-5), "{depth:?}: {:?} vs {:?}", got.origin, want.origin);
            for (a, b) in [(got.forward, want.forward), (got.right, want.right), (got.up, want.up)] {
                assert!(close(a, b, 1e-4), "{depth:?}: {a:?} vs {b:?}");
            }
            assert!((got.dir_sz - want.dir_sz).abs() < 1e-5 * want.dir_sz.abs().max(1.0));
            assert!((got.reach - want.reach).abs() < 1e-4 * want.reach);
        }
        // An instance transform moves the octree: the camera moved the other way sees the same.
        let shift = Mat4::from_translation(Vec3::new(10.0, -2.0, 5.0));
        let moved = MatrixCamera::from_camera(
            &Camera {
                eye: cam.eye + Vec3::new(10.0, -2.0, 5.0),
                target: cam.target + Vec3::new(10.0, -2.0, 5.0),
                ..cam
            },
            w as f32 / h as f32,
            0.1,
            100.0,
        );
        let got = moved.ray_gen(&shift, &cube, w, h).expect("perspective");
        assert!(close(got.origin, want.origin, 1e-4) && close(got.forward, want.forward, 1e-4));
        // A jitter of half a pixel to the right turns the centre ray by half a pixel.
        let j = MatrixCamera::from_camera(&cam, w as f32 / h as f32, 0.1, 100.0).jittered(0.5, 0.0, w, h);
        let g = j.ray_gen(&Mat4::IDENTITY, &cube, w, h).expect("perspective");
        let expect: [f32; 3] = std::array::from_fn(|a| want.forward[a] + want.right[a] * (1.0 / w as f32));
        let norm = |v: [f32; 3]| Vec3::from(v).normalize().to_array();
        assert!(close(norm(g.forward), norm(expect), 1e-4), "{:?} vs {:?}", g.forward, expect);
        // An orthographic projection is refused, not turned into nonsense rays.
        let ortho = MatrixCamera { projection: Mat4::orthographic_rh(-1.0, 1.0, -1.0, 1.0, 0.1, 10.0), ..j };
        assert!(ortho.ray_gen(&Mat4::IDENTITY, &cube, w, h).is_none());
    }

    #[test]
    fn the_clip_matrix_projects_octree_points_like_the_host() {
        let cube = Cube { origin: [0.0, 0.0, 0.0], size: 2.0 };
        let cam = Camera::new(Vec3::new(1.0, 1.0, 6.0), Vec3::new(1.0, 1.0, 1.0));
        let m = MatrixCamera::from_camera(&cam, 1.0, 0.5, 50.0);
        let inst = Mat4::from_translation(Vec3::new(0.0, 3.0, 0.0));
        let world = Vec3::new(1.5, 4.0, 1.0); // cube point (1.5, 1.0, 1.0) moved by the instance
        let octree = Vec3::from(cube.to_octree([1.5, 1.0, 1.0]));
        let a = m.clip_from_octree(&inst, &cube) * octree.extend(1.0);
        let b = m.projection * m.view * world.extend(1.0);
        assert!((a / a.w - b / b.w).length() < 1e-5, "{a:?} vs {b:?}");
    }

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
