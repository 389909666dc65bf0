//! The one camera of esvo: what a scene suggests, what `--camera SPEC` parses to
//! (docs/CLI.md), and primary-ray generation, the CPU twin of
//! `glsl/raygen.comp`.
//!
//! A pinhole camera with a vertical field of view; pixel (i, j) shoots through its centre
//! (i + 0.5, j + 0.5); row 0 is the top row. Rays are handed to the ray cast in octree
//! space, scaled so that t in [0, 1] spans `[0, reach]` world units from the eye, where
//! `reach` is the distance from the eye to the farthest corner of the world cube. World
//! distance along the pixel ray is therefore `t * reach * |d_world_unit|` = `t * reach`.

use crate::format::Cube;
use glam::Vec3;

/// Errors of camera parsing.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CameraError {
    #[error("camera spec: {0}")]
    /// The camera description cannot be parsed.
    Spec(String),
}

/// A pinhole camera in world space.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Eye position.
    pub eye: Vec3,
    /// Point looked at.
    pub target: Vec3,
    /// Up direction (need not be orthogonal to the view).
    pub up: Vec3,
    /// Vertical field of view in degrees.
    pub fov_deg: f32,
}

impl Camera {
    /// A camera at `eye` looking at `target`, +Y up, 60° field of view.
    pub fn new(eye: Vec3, target: Vec3) -> Self {
        Self { eye, target, up: Vec3::Y, fov_deg: 60.0 }
    }

    /// A camera looking at the centre of `cube` from a raised diagonal, 60° field of view.
    pub fn overview(cube: Cube) -> Self {
        let s = cube.size;
        let c = Vec3::from(cube.origin) + Vec3::splat(0.5 * s);
        Camera::new(c + Vec3::new(1.1, 0.8, 1.3) * s, c)
    }

    /// The camera as a command-line `SPEC` (`eye=X,Y,Z,target=X,Y,Z,up=X,Y,Z,fov=DEG`),
    /// which [`Camera::parse`] reads back exactly.
    pub fn to_spec(&self) -> String {
        let v = |a: Vec3| format!("{},{},{}", a.x, a.y, a.z);
        format!("eye={},target={},up={},fov={}", v(self.eye), v(self.target), v(self.up), self.fov_deg)
    }

    /// Parse `eye=X,Y,Z,target=X,Y,Z[,up=X,Y,Z][,fov=DEG]`.
    pub fn parse(spec: &str) -> Result<Self, CameraError> {
        let err = |m: String| {
            CameraError::Spec(format!(
                "{m} in '{spec}' (expected eye=X,Y,Z,target=X,Y,Z[,up=X,Y,Z][,fov=DEG])"
            ))
        };
        let mut eye = None;
        let mut target = None;
        let mut up = Vec3::Y;
        let mut fov = 60.0f32;
        let mut key: Option<String> = None;
        let mut nums: Vec<f32> = Vec::new();
        let mut finish = |key: &str, nums: &[f32]| -> Result<(), CameraError> {
            let vec3 = |n: &[f32]| -> Result<Vec3, CameraError> {
                if n.len() == 3 {
                    Ok(Vec3::new(n[0], n[1], n[2]))
                } else {
                    Err(err(format!("'{key}' needs 3 numbers, got {}", n.len())))
                }
            };
            match key {
                "eye" => eye = Some(vec3(nums)?),
                "target" => target = Some(vec3(nums)?),
                "up" => up = vec3(nums)?,
                "fov" => {
                    if nums.len() != 1 {
                        return Err(err(format!("'fov' needs 1 number, got {}", nums.len())));
                    }
                    fov = nums[0];
                }
                other => return Err(err(format!("unknown key '{other}'"))),
            }
            Ok(())
        };
        for part in spec.split(',') {
            let part = part.trim();
            let value = match part.split_once('=') {
                Some((k, v)) => {
                    if let Some(k0) = key.take() {
                        finish(&k0, &nums)?;
                    }
                    nums.clear();
                    key = Some(k.trim().to_string());
                    v
                }
                None => part,
            };
            if key.is_none() {
                return Err(err(format!("'{part}' has no key")));
            }
            let n: f32 = value.trim().parse().map_err(|_| err(format!("'{value}' is not a number")))?;
            if !n.is_finite() {
                return Err(err(format!("'{value}' is not finite")));
            }
            nums.push(n);
        }
        if let Some(k0) = key.take() {
            finish(&k0, &nums)?;
        }
        let (Some(eye), Some(target)) = (eye, target) else {
            return Err(err("missing eye or target".into()));
        };
        let cam = Camera { eye, target, up, fov_deg: fov };
        cam.check().map_err(err)?;
        Ok(cam)
    }

    /// Why the camera cannot make an image (eye on the target, up along the view, fov
    /// outside (0, 180)), if it cannot.
    pub(crate) fn check(&self) -> Result<(), String> {
        let fwd = self.target - self.eye;
        if fwd.length_squared() == 0.0 {
            return Err("eye and target coincide".into());
        }
        if fwd.cross(self.up).length_squared() <= 1e-12 * fwd.length_squared() * self.up.length_squared() {
            return Err("up is parallel to the view direction".into());
        }
        if !(self.fov_deg > 0.0 && self.fov_deg < 180.0) {
            return Err(format!("fov {} is not in (0, 180)", self.fov_deg));
        }
        Ok(())
    }
}

/// Everything the ray generator needs, in octree space: the CPU side computes it once per
/// frame and the GPU kernel receives it as push constants.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RayGen {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Eye in octree space.
    pub origin: [f32; 3],
    /// Direction through the image centre, scaled so t = 1 is `reach` world units away.
    pub forward: [f32; 3],
    /// Added per unit of normalised x in [-1, 1] (left to right).
    pub right: [f32; 3],
    /// Added per unit of normalised y in [-1, 1] (bottom to top).
    pub up: [f32; 3],
    /// Ray footprint growth per unit t, in octree units (one pixel at distance t).
    pub dir_sz: f32,
    /// World units per unit t along a pixel ray of unit world length.
    pub reach: f32,
}

impl RayGen {
    /// The ray generator of `camera` over a `width`×`height` image of `cube`.
    pub fn new(camera: &Camera, cube: &Cube, width: u32, height: u32) -> Self {
        let fwd = (camera.target - camera.eye).normalize();
        let right = fwd.cross(camera.up).normalize();
        let up = right.cross(fwd);
        let half_h = (camera.fov_deg.to_radians() * 0.5).tan();
        let aspect = width as f32 / height.max(1) as f32;
        let origin = Vec3::from(cube.origin);
        let mut reach: f32 = 0.0;
        for c in 0..8 {
            let corner =
                origin + Vec3::new((c & 1) as f32, ((c >> 1) & 1) as f32, ((c >> 2) & 1) as f32) * cube.size;
            reach = reach.max((corner - camera.eye).length());
        }
        // World direction w maps to octree direction w * reach / size.
        let s = reach / cube.size;
        RayGen {
            width,
            height,
            origin: cube.to_octree(camera.eye.to_array()),
            forward: (fwd * s).to_array(),
            right: (right * (half_h * aspect * s)).to_array(),
            up: (up * (half_h * s)).to_array(),
            dir_sz: 2.0 * half_h / height.max(1) as f32 * s,
            reach,
        }
    }

    /// The octree-space ray through the centre of pixel (i, j): (origin, direction). The
    /// direction is not normalised: its length is `reach / size` times the length of
    /// `forward + x*right + y*up` in units of the forward vector.
    /// Operation order matches `glsl/raygen.comp`.
    pub fn ray(&self, i: u32, j: u32) -> ([f32; 3], [f32; 3]) {
        let x = ((i as f32 + 0.5) / self.width as f32) * 2.0 - 1.0;
        let y = 1.0 - ((j as f32 + 0.5) / self.height as f32) * 2.0;
        let d = std::array::from_fn(|a| self.forward[a] + x * self.right[a] + y * self.up[a]);
        (self.origin, d)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_contract_and_rejects_bad_specs() {
        let c = Camera::parse("eye=1,2,3,target=0,0,0,fov=45").expect("valid spec");
        assert_eq!(c.eye, Vec3::new(1.0, 2.0, 3.0));
        assert_eq!(c.target, Vec3::ZERO);
        assert_eq!(c.fov_deg, 45.0);
        assert_eq!(c.up, Vec3::Y);
        let c = Camera::parse("eye=0,5,0,target=0,0,0,up=0,0,1").expect("valid spec");
        assert_eq!(c.up, Vec3::Z);
        for bad in [
            "",
            "eye=1,2",
            "eye=1,2,3",
            "eye=0,0,0,target=0,0,0",
            "eye=1,2,3,target=0,0,0,fov=0",
            "eye=0,1,0,target=0,0,0",
            "eye=a,b,c,target=0,0,0",
            "eye=1,2,3,target=0,0,0,zoom=2",
            "1,2,3",
        ] {
            assert!(Camera::parse(bad).is_err(), "accepted '{bad}'");
        }
    }

    #[test]
    fn the_spec_reads_back_and_the_overview_looks_at_the_centre() {
        let cube = Cube { origin: [-1.0, 0.0, 2.0], size: 4.0 };
        let c = Camera::overview(cube);
        assert_eq!(c.target, Vec3::new(1.0, 2.0, 4.0));
        assert!(c.eye.x > 1.0 && c.eye.y > 2.0 && c.eye.z > 4.0);
        let odd =
            Camera { eye: Vec3::new(0.1, -2.5e-3, 7.0), up: Vec3::new(0.0, 0.0, 1.0), fov_deg: 33.3, ..c };
        for cam in [c, odd] {
            assert_eq!(Camera::parse(&cam.to_spec()), Ok(cam));
        }
    }

    #[test]
    fn centre_ray_goes_to_target_and_reaches_the_far_corner() {
        let cube = Cube { origin: [0.0; 3], size: 2.0 };
        let cam = Camera::new(Vec3::new(1.0, 1.0, 6.0), Vec3::new(1.0, 1.0, 1.0));
        let g = RayGen::new(&cam, &cube, 64, 64);
        // Pixel centres straddle the image centre; the mean of the four central rays is forward.
        let (o, _) = g.ray(31, 31);
        assert_eq!(o, cube.to_octree([1.0, 1.0, 6.0]));
        let f = Vec3::from(g.forward);
        assert!((f.normalize() - Vec3::new(0.0, 0.0, -1.0)).length() < 1e-6);
        // t = 1 along forward is `reach` world units: the far corner distance.
        let far = (Vec3::new(0.0, 0.0, 0.0) - cam.eye).length();
        assert!((g.reach - far).abs() < 1e-5);
        assert!((f.length() * cube.size - g.reach).abs() < 1e-4);
        // Row 0 is the top: its ray points up (+Y here).
        let (_, d_top) = g.ray(32, 0);
        assert!(d_top[1] > 0.0);
        let (_, d_left) = g.ray(0, 32);
        assert!(d_left[0] < 0.0);
    }
}
