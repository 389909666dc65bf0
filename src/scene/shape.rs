//! Solid shapes in the unit cube `[0,1]³` of a scene's voxel grid, classified against boxes.
//!
//! A shape's inside is a half-open set. [`Shape::classify`] answers, for a box
//! `[lo, hi]`, whether the half-open box `[lo, hi)` meets the inside and whether the
//! closed box meets the outside. Answers may be `true` spuriously (they are bounds), never
//! `false` spuriously: the descent prunes on `false`.

use crate::format::Attributes;

/// A point or vector in grid-normalised coordinates.
pub type V3 = glam::DVec3;

/// A solid shape of a scene; it can also give its surface as triangles.
pub trait Shape: Send + Sync + super::tessellate::Tessellate {
    /// `(meets_inside, meets_outside)` for the box `[lo, hi]`.
    fn classify(&self, lo: V3, hi: V3) -> (bool, bool);
    /// Attributes of the surface voxel centred at `p` with edge `e`.
    fn attributes(&self, p: V3, e: f64) -> Attributes;
}

/// How a shape colours its surface.
pub type Paint = fn(p: V3, n: [f32; 3]) -> [u8; 4];

fn unit(v: V3) -> [f32; 3] {
    let l = v.length();
    if l > 0.0 {
        (v / l).as_vec3().to_array()
    } else {
        [0.0, 1.0, 0.0]
    }
}

/// A ball: inside is `|p - centre| < radius`.
pub struct Sphere {
    /// Centre (unit-cube coordinates).
    pub centre: V3,
    /// Radius (unit-cube units).
    pub radius: f64,
    /// Colour at a point with a normal.
    pub paint: Paint,
    /// Material id.
    pub material: u8,
}

impl Shape for Sphere {
    fn classify(&self, lo: V3, hi: V3) -> (bool, bool) {
        // Nearest and farthest points of the box from the centre, per axis.
        let (mut near, mut far) = (0.0, 0.0);
        for a in 0..3 {
            let c = self.centre[a];
            let d = (lo[a] - c).max(0.0).max(c - hi[a]);
            let f = (c - lo[a]).abs().max((hi[a] - c).abs());
            near += d * d;
            far += f * f;
        }
        let r2 = self.radius * self.radius;
        (near < r2, far >= r2)
    }

    fn attributes(&self, p: V3, _e: f64) -> Attributes {
        let n = unit(p - self.centre);
        Attributes { rgba: (self.paint)(p, n), normal: n, material: self.material }
    }
}

/// An axis-aligned box: inside is `lo <= p < hi` on every axis. A cuboid whose extent
/// is one voxel on an axis, on voxel boundaries, yields exactly one voxel across it.
pub struct Cuboid {
    /// Minimum corner (inclusive).
    pub lo: V3,
    /// Maximum corner (exclusive).
    pub hi: V3,
    /// Colour at a point with a normal.
    pub paint: Paint,
    /// Material id.
    pub material: u8,
}

impl Shape for Cuboid {
    fn classify(&self, lo: V3, hi: V3) -> (bool, bool) {
        let meets_in = (0..3).all(|a| lo[a] < self.hi[a] && hi[a] > self.lo[a]);
        let meets_out = (0..3).any(|a| lo[a] < self.lo[a] || hi[a] >= self.hi[a]);
        (meets_in, meets_out)
    }

    fn attributes(&self, p: V3, _e: f64) -> Attributes {
        // The normal of the nearest face.
        let mut best = (f64::INFINITY, [0.0f32, 1.0, 0.0]);
        for a in 0..3 {
            for (d, sign) in [(p[a] - self.lo[a], -1.0f32), (self.hi[a] - p[a], 1.0)] {
                if d.abs() < best.0 {
                    let mut n = [0.0f32; 3];
                    n[a] = sign;
                    best = (d.abs(), n);
                }
            }
        }
        Attributes { rgba: (self.paint)(p, best.1), normal: best.1, material: self.material }
    }
}

/// Bounds of a height function over a rectangle of the xz plane.
pub trait HeightBounds: Send + Sync {
    /// `(min, max)` of the height over `[x0, x1] × [z0, z1]` (conservative).
    fn bounds(&self, x0: f64, x1: f64, z0: f64, z1: f64) -> (f64, f64);
    /// Height and gradient `(h, dh/dx, dh/dz)` at a point.
    fn eval(&self, x: f64, z: f64) -> (f64, f64, f64);
}

/// Everything below a height field: inside is `y < h(x, z)`.
pub struct HeightField<H: HeightBounds> {
    /// The height function with its bounds.
    pub height: H,
    /// Colour at a point with a normal.
    pub paint: Paint,
    /// Material id.
    pub material: u8,
}

impl<H: HeightBounds> Shape for HeightField<H> {
    fn classify(&self, lo: V3, hi: V3) -> (bool, bool) {
        let (hmin, hmax) = self.height.bounds(lo[0], hi[0], lo[2], hi[2]);
        (lo[1] < hmax, hi[1] >= hmin)
    }

    fn attributes(&self, p: V3, _e: f64) -> Attributes {
        let (_, gx, gz) = self.height.eval(p[0], p[2]);
        let n = unit(V3::new(-gx, 1.0, -gz));
        Attributes { rgba: (self.paint)(p, n), normal: n, material: self.material }
    }
}

/// A smooth height with known bounds on its gradient and curvature, so that a rectangle's
/// range follows from samples: centre ± slope·radius, and corners ± curvature·(dx²+dz²)/8
/// (the error bound of bilinear interpolation).
pub struct Smooth {
    /// Height and gradient `(h, dh/dx, dh/dz)` at `(x, z)`.
    pub f: fn(f64, f64) -> (f64, f64, f64),
    /// Bound on |∇h|.
    pub slope: f64,
    /// Bound on |∂²h/∂x²| and |∂²h/∂z²|.
    pub curvature: f64,
}

impl HeightBounds for Smooth {
    fn bounds(&self, x0: f64, x1: f64, z0: f64, z1: f64) -> (f64, f64) {
        let (dx, dz) = (x1 - x0, z1 - z0);
        let (hc, _, _) = (self.f)((x0 + x1) * 0.5, (z0 + z1) * 0.5);
        let r = 0.5 * (dx * dx + dz * dz).sqrt() * self.slope;
        let corners = [(x0, z0), (x1, z0), (x0, z1), (x1, z1)].map(|(x, z)| (self.f)(x, z).0);
        let cmin = corners.iter().copied().fold(f64::INFINITY, f64::min);
        let cmax = corners.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let k = self.curvature * (dx * dx + dz * dz) / 8.0 + 1e-12;
        ((hc - r).max(cmin - k), (hc + r).min(cmax + k))
    }

    fn eval(&self, x: f64, z: f64) -> (f64, f64, f64) {
        (self.f)(x, z)
    }
}

/// A stepped pyramid: square terraces of width `step_w` and height `step_h` around
/// `(cx, cz)`, `steps` of them, the lowest top at `base + step_h`. Exact bounds: the
/// height only depends on the Chebyshev distance to the centre, and decreases with it.
pub struct Terraces {
    /// Centre x.
    pub cx: f64,
    /// Centre z.
    pub cz: f64,
    /// Height below the lowest terrace.
    pub base: f64,
    /// Width of one terrace.
    pub step_w: f64,
    /// Height of one step.
    pub step_h: f64,
    /// Number of terraces.
    pub steps: u32,
}

impl Terraces {
    fn height_at(&self, cheb: f64) -> f64 {
        let k = (cheb / self.step_w).floor();
        if k >= self.steps as f64 {
            f64::NEG_INFINITY
        } else {
            self.base + self.step_h * (self.steps as f64 - k)
        }
    }
}

impl HeightBounds for Terraces {
    fn bounds(&self, x0: f64, x1: f64, z0: f64, z1: f64) -> (f64, f64) {
        let near = |lo: f64, hi: f64, c: f64| (lo - c).max(0.0).max(c - hi);
        let far = |lo: f64, hi: f64, c: f64| (c - lo).abs().max((hi - c).abs());
        let cmin = near(x0, x1, self.cx).max(near(z0, z1, self.cz));
        let cmax = far(x0, x1, self.cx).max(far(z0, z1, self.cz));
        (self.height_at(cmax), self.height_at(cmin))
    }

    fn eval(&self, x: f64, z: f64) -> (f64, f64, f64) {
        let (dx, dz) = (x - self.cx, z - self.cz);
        (self.height_at(dx.abs().max(dz.abs())), 0.0, 0.0)
    }
}

/// The stepped pyramid as a shape: its normals are the terrace top or the riser's.
pub struct Pyramid {
    /// The terrace heights.
    pub terraces: Terraces,
    /// Colour at a point with a normal.
    pub paint: Paint,
    /// Material id.
    pub material: u8,
}

impl Shape for Pyramid {
    fn classify(&self, lo: V3, hi: V3) -> (bool, bool) {
        let (hmin, hmax) = self.terraces.bounds(lo[0], hi[0], lo[2], hi[2]);
        (lo[1] < hmax, hi[1] >= hmin)
    }

    fn attributes(&self, p: V3, e: f64) -> Attributes {
        let t = &self.terraces;
        let (h, _, _) = t.eval(p[0], p[2]);
        // Within a voxel of the terrace top: the top; otherwise a riser facing outwards.
        let n = if (p[1] - h).abs() <= e {
            [0.0, 1.0, 0.0]
        } else {
            let (dx, dz) = (p[0] - t.cx, p[2] - t.cz);
            if dx.abs() >= dz.abs() {
                [dx.signum() as f32, 0.0, 0.0]
            } else {
                [0.0, 0.0, dz.signum() as f32]
            }
        };
        Attributes { rgba: (self.paint)(p, n), normal: n, material: self.material }
    }
}
