//! Cone tracing over the octree as a mip pyramid (docs/CONE.md): ambient occlusion by a few
//! wide cones over the hemisphere and soft sun shadows by one narrow cone, the CPU twin of
//! `glsl/include/cone.glsl` (same steps, same operation order).
//!
//! The pyramid is the octree itself: a voxel at level L stands for its subtree. Its
//! opacity is derived from the child masks on the way down, with no extra data: a leaf is
//! opaque (1), an internal voxel is as opaque as the fraction of its eight children that
//! exist (`popc(validMask) / 8` of its own descriptor, one word past the descent), an empty
//! slot is clear (0). A cone of diameter D samples, at each step, the voxel with the
//! largest edge not above D, front to back: `occlusion += (1 - occlusion) * opacity`, and
//! steps one voxel edge on (an empty cell larger than that is crossed whole). Near the
//! surface it starts from, the footprint is also kept below the height above the surface's
//! plane, so that a coarse voxel never holds the surface itself (no self-occlusion).
//!
//! Malformed words give [`RaycastError`] here; the kernel ends the cone instead.

use crate::abi::descriptor::{child_ptr, is_far, non_leaf_mask, valid_mask};
use crate::constants::{CONE_AO_CONES, CONE_MAX_STEPS, S_MAX};
use crate::format::raycast::RaycastError;

/// Cone axes of the ambient-occlusion hemisphere in the frame `(b1, b2, n)`: one along
/// the normal, five at 60° from it, 72° apart (the same literals as `cone.glsl`).
pub const AO_CONES: [[f32; 3]; CONE_AO_CONES as usize] = [
    [0.0, 0.0, 1.0],
    [0.866_025_4, 0.0, 0.5],
    [0.267_616_57, 0.823_639_1, 0.5],
    [-0.700_629_3, 0.509_036_96, 0.5],
    [-0.700_629_3, -0.509_036_96, 0.5],
    [0.267_616_57, -0.823_639_1, 0.5],
];

/// Weight of each AO cone: the cosine-weighted solid angle of the part of the hemisphere
/// it stands for, as the AO rays are cosine-distributed. The axial cone stands for the
/// cap within 30° of the normal (sin² 30° = 1/4), each of the others for a fifth of the
/// ring around it (3/20).
pub const AO_WEIGHTS: [f32; CONE_AO_CONES as usize] = [0.25, 0.15, 0.15, 0.15, 0.15, 0.15];

/// Occlusion at which a cone stops: what lies behind is hidden.
pub const OPAQUE: f32 = 0.99;

/// The extra distance past the exit of an empty cell (2^-20 octree units), so that the
/// next sample lies in the next cell.
pub const EXIT_EPS: f32 = 1.0 / 1_048_576.0;

/// Apertures of the cones, as tangents of their half angles.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ConeParams {
    /// AO cones (default tan 30°: six cones tile the hemisphere).
    pub ao_tan: f32,
    /// The sun cone (default 0.02: a sun about 2.3° wide, a soft penumbra).
    pub shadow_tan: f32,
}

impl Default for ConeParams {
    fn default() -> Self {
        ConeParams { ao_tan: 0.577_350_3, shadow_tan: 0.02 }
    }
}

/// One cone in octree space.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cone {
    /// Apex (start point).
    pub origin: [f32; 3],
    /// Unit axis.
    pub dir: [f32; 3],
    /// Tangent of the half angle.
    pub tan: f32,
    /// Length along the axis (octree units).
    pub length: f32,
    /// Diameter at the apex (octree units), at least a voxel of the surface it leaves.
    pub start_diameter: f32,
    /// A point of the surface the cone leaves, and the unit normal of its plane: the
    /// footprint is kept at most the height above that plane.
    pub plane_point: [f32; 3],
    /// Unit normal of that plane.
    pub plane_normal: [f32; 3],
}

/// What a cone sees at one point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// Opacity of the voxel (0 empty, 1 a leaf, the child fraction for an internal one).
    pub opacity: f32,
    /// Level of the empty slot on the point's path (0: none, the voxel exists).
    pub empty_level: u32,
}

#[inline(always)]
fn word(words: &[u32], index: u32) -> Result<u32, RaycastError> {
    words
        .get(index as usize)
        .copied()
        .ok_or(RaycastError::OutOfBounds { index: index as u64, len: words.len() })
}

/// Edge of a voxel at `level` in octree units.
#[inline(always)]
pub fn edge(level: u32) -> f32 {
    f32::from_bits((127 - level.min(S_MAX)) << 23)
}

/// The level whose voxel edge is the largest power of two not above `footprint` (1..=23;
/// 23 for a footprint of zero or less), from the exponent bits alone.
#[inline(always)]
pub fn footprint_level(footprint: f32) -> u32 {
    if footprint.is_nan() || footprint <= 0.0 {
        return S_MAX;
    }
    let e = (footprint.to_bits() >> 23) as i32 - 127;
    (-e).clamp(1, S_MAX as i32) as u32
}

/// The voxel at `level` (1..=23) on the path of octree point `p` (in `[1, 2)^3`), as a
/// cone sees it. A leaf above `level` covers the point: opaque.
pub fn sample(words: &[u32], root: u32, p: [f32; 3], level: u32) -> Result<Sample, RaycastError> {
    let m = p.map(|v| v.to_bits().wrapping_sub(0x3F80_0000));
    let mut node = root;
    let last = level.clamp(1, S_MAX);
    for l in 1..=last {
        let s = S_MAX - l;
        let c = ((m[0] >> s) & 1) | ((m[1] >> s) & 1) << 1 | ((m[2] >> s) & 1) << 2;
        let x = word(words, node)?;
        if (valid_mask(x) >> c) & 1 == 0 {
            return Ok(Sample { opacity: 0.0, empty_level: l });
        }
        if (non_leaf_mask(x) >> c) & 1 == 0 {
            return Ok(Sample { opacity: 1.0, empty_level: 0 });
        }
        let mut ofs = child_ptr(x);
        if is_far(x) {
            ofs = word(words, node.wrapping_add(ofs.wrapping_mul(2)))?;
        }
        let rank = (non_leaf_mask(x) & ((1 << c) - 1)).count_ones();
        node = node.wrapping_add(ofs.wrapping_add(rank).wrapping_mul(2));
        if l == last {
            let y = word(words, node)?;
            return Ok(Sample { opacity: valid_mask(y).count_ones() as f32 / 8.0, empty_level: 0 });
        }
    }
    Ok(Sample { opacity: 0.0, empty_level: 0 })
}

/// Distance along unit `d` from `p` to the exit of the cell at `level` that holds `p`.
pub fn cell_exit(p: [f32; 3], d: [f32; 3], level: u32) -> f32 {
    let sh = S_MAX - level.clamp(1, S_MAX);
    let e = edge(level);
    let mut t = f32::INFINITY;
    for k in 0..3 {
        let lo = f32::from_bits((p[k].to_bits() >> sh) << sh);
        let tk = if d[k] > 0.0 {
            (lo + e - p[k]) / d[k]
        } else if d[k] < 0.0 {
            (lo - p[k]) / d[k]
        } else {
            f32::INFINITY
        };
        t = t.min(tk);
    }
    t.max(0.0)
}

/// Occlusion (0..1) along one cone: front-to-back accumulation of the voxels' opacities,
/// at most [`CONE_MAX_STEPS`] steps; the cone ends where it leaves the cube, at its length,
/// or once [`OPAQUE`]. A sample whose step (one voxel edge) reaches past the length counts
/// with the part of the step inside it: an AO ray only sees what lies within its length.
pub fn occlusion(words: &[u32], root: u32, cone: &Cone) -> Result<f32, RaycastError> {
    let (o, d, s, n) = (cone.origin, cone.dir, cone.plane_point, cone.plane_normal);
    let mut occ = 0.0f32;
    let mut t = 0.0f32;
    for _ in 0..CONE_MAX_STEPS {
        if t >= cone.length || occ >= OPAQUE {
            break;
        }
        let p: [f32; 3] = std::array::from_fn(|k| o[k] + d[k] * t);
        if !p.iter().all(|&v| (1.0..2.0).contains(&v)) {
            break;
        }
        let height = (p[0] - s[0]) * n[0] + (p[1] - s[1]) * n[1] + (p[2] - s[2]) * n[2];
        let diameter = cone.start_diameter + t * (2.0 * cone.tan);
        let level = footprint_level(diameter.min(height));
        let v = sample(words, root, p, level)?;
        let e = edge(level);
        let inside = ((cone.length - t) / e).clamp(0.0, 1.0);
        occ += (1.0 - occ) * (v.opacity * inside);
        t += if v.empty_level > 0 { cell_exit(p, d, v.empty_level) + EXIT_EPS } else { e };
    }
    Ok(occ)
}

/// Where the cones of one surface point start and the frame they open in (octree space);
/// the renderer fills it from its secondary-ray frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Surface {
    /// Apex of every cone: off the surface.
    pub origin: [f32; 3],
    /// The point hit on the surface.
    pub point: [f32; 3],
    /// Hemisphere axis (unit) and its tangent basis.
    pub normal: [f32; 3],
    /// First tangent.
    pub b1: [f32; 3],
    /// Second tangent.
    pub b2: [f32; 3],
    /// Outward normal of the entered face (zero when unknown): cones are mirrored above it.
    pub face_normal: [f32; 3],
    /// Edge of the hit voxel (the cones' starting diameter).
    pub edge: f32,
}

impl Surface {
    /// The normal of the plane the footprint rule measures heights from: the face's,
    /// else the hemisphere axis.
    pub fn plane_normal(&self) -> [f32; 3] {
        if self.face_normal == [0.0; 3] {
            self.normal
        } else {
            self.face_normal
        }
    }

    /// A cone from this surface along unit `dir`.
    pub fn cone(&self, dir: [f32; 3], tan: f32, length: f32) -> Cone {
        Cone {
            origin: self.origin,
            dir,
            tan,
            length,
            start_diameter: self.edge,
            plane_point: self.point,
            plane_normal: self.plane_normal(),
        }
    }

    /// Axis of AO cone `k` ([`AO_CONES`]), mirrored above the face plane.
    pub fn ao_dir(&self, k: usize) -> [f32; 3] {
        let [x, y, z] = AO_CONES[k];
        let (b1, b2, n, f) = (self.b1, self.b2, self.normal, self.face_normal);
        let mut dir: [f32; 3] = std::array::from_fn(|i| b1[i] * x + b2[i] * y + n[i] * z);
        let below = dir[0] * f[0] + dir[1] * f[1] + dir[2] * f[2];
        if below < 0.0 {
            dir = std::array::from_fn(|i| dir[i] - 2.0 * below * f[i]);
        }
        dir
    }
}

/// Open fraction (1 = unoccluded) of the hemisphere of `surface` within `length`: the
/// mean of `1 - occlusion` over the [`AO_CONES`], weighted by [`AO_WEIGHTS`].
pub fn ambient(
    words: &[u32],
    root: u32,
    surface: &Surface,
    params: &ConeParams,
    length: f32,
) -> Result<f32, RaycastError> {
    let (mut occluded, mut weight) = (0.0f32, 0.0f32);
    for (k, w) in AO_WEIGHTS.iter().enumerate() {
        let cone = surface.cone(surface.ao_dir(k), params.ao_tan, length);
        occluded += w * occlusion(words, root, &cone)?;
        weight += w;
    }
    Ok(1.0 - occluded / weight)
}

/// Sun visibility (0..1) of `surface` toward unit `sun_dir`: one narrow cone, `length`
/// long, soft where it grazes an edge.
pub fn sun_visibility(
    words: &[u32],
    root: u32,
    surface: &Surface,
    sun_dir: [f32; 3],
    params: &ConeParams,
    length: f32,
) -> Result<f32, RaycastError> {
    Ok(1.0 - occlusion(words, root, &surface.cone(sun_dir, params.shadow_tan, length))?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::format::{build, BuildOptions};

    #[test]
    fn footprint_levels_and_edges() {
        assert_eq!(footprint_level(1.0), 1);
        assert_eq!(footprint_level(0.5), 1);
        assert_eq!(footprint_level(0.3), 2);
        assert_eq!(footprint_level(0.25), 2);
        assert_eq!(footprint_level(0.0), S_MAX);
        assert_eq!(footprint_level(-1.0), S_MAX);
        assert_eq!(footprint_level(f32::NAN), S_MAX);
        for f in [0.7f32, 0.1, 0.013, 1e-5] {
            let e = edge(footprint_level(f));
            assert!(e <= f && 2.0 * e > f, "{f}: edge {e}");
        }
        let t = cell_exit([1.3, 1.3, 1.3], [1.0, 0.0, 0.0], 1);
        assert!((t - 0.2).abs() < 1e-6, "{t}");
        let t = cell_exit([1.3, 1.3, 1.3], [0.0, -1.0, 0.0], 2);
        assert!((t - 0.05).abs() < 1e-6, "{t}");
    }

    #[test]
    fn opacity_is_the_child_fraction_and_cones_see_walls() {
        let scene = crate::scene::by_name("full-cube", 4).expect("scene");
        let o =
            build(scene.as_ref(), &BuildOptions { cube: scene.cube(), ..Default::default() }).expect("build");
        // A full cube: every voxel at every level is opaque.
        for level in 1..=6 {
            let s = sample(&o.words, o.root, [1.3, 1.6, 1.2], level).expect("sample");
            assert_eq!(s, Sample { opacity: 1.0, empty_level: 0 });
        }
        let scene = crate::scene::by_name("one-voxel", 3).expect("scene");
        let o =
            build(scene.as_ref(), &BuildOptions { cube: scene.cube(), ..Default::default() }).expect("build");
        // One leaf: its level-1 ancestor has one child of eight at level 2.
        let mut found = false;
        for c in 0..8u32 {
            let p = [0, 1, 2].map(|a| 1.25 + 0.5 * ((c >> a) & 1) as f32);
            let s = sample(&o.words, o.root, p, 1).expect("sample");
            if s.empty_level == 0 {
                assert_eq!(s.opacity, 1.0 / 8.0);
                found = true;
            } else {
                assert_eq!(s, Sample { opacity: 0.0, empty_level: 1 });
            }
        }
        assert!(found);
    }

    #[test]
    fn weights_are_cosine_weighted_solid_angles_and_the_length_cuts_the_last_step() {
        // Cosine-weighted measure of the cap within θ of the normal: sin² θ.
        let cap = 30f32.to_radians().sin().powi(2);
        assert!((AO_WEIGHTS[0] - cap).abs() < 1e-6);
        for w in &AO_WEIGHTS[1..] {
            assert!((w - (1.0 - cap) / 5.0).abs() < 1e-6);
        }
        // Into a full cube: the first sample is one opaque voxel of edge 1/16, but the cone
        // is only a quarter of that long, so a quarter of it counts.
        let scene = crate::scene::by_name("full-cube", 4).expect("scene");
        let o =
            build(scene.as_ref(), &BuildOptions { cube: scene.cube(), ..Default::default() }).expect("build");
        let cone = Cone {
            origin: [1.5, 1.5, 1.5],
            dir: [0.0, 1.0, 0.0],
            tan: 0.0,
            length: 1.0 / 64.0,
            start_diameter: 1.0 / 16.0,
            plane_point: [1.5, 1.0, 1.5],
            plane_normal: [0.0, 1.0, 0.0],
        };
        assert_eq!(occlusion(&o.words, o.root, &cone).expect("cone"), 0.25);
        let full = Cone { length: 1.0 / 16.0, ..cone };
        assert_eq!(occlusion(&o.words, o.root, &full).expect("cone"), 1.0);
    }

    #[test]
    fn a_cone_into_a_full_cube_is_occluded_and_one_away_is_not() {
        let scene = crate::scene::by_name("full-cube", 4).expect("scene");
        let o =
            build(scene.as_ref(), &BuildOptions { cube: scene.cube(), ..Default::default() }).expect("build");
        let cone = |dir: [f32; 3]| Cone {
            origin: [1.5, 1.5, 1.5],
            dir,
            tan: 0.3,
            length: 3.0,
            start_diameter: 1.0 / 16.0,
            plane_point: [1.5, 1.4, 1.5],
            plane_normal: [0.0, 1.0, 0.0],
        };
        assert!(occlusion(&o.words, o.root, &cone([0.0, 1.0, 0.0])).expect("cone") >= OPAQUE);
        let scene = crate::scene::by_name("one-voxel", 3).expect("scene");
        let o =
            build(scene.as_ref(), &BuildOptions { cube: scene.cube(), ..Default::default() }).expect("build");
        let far =
            Cone { origin: [1.01, 1.99, 1.01], plane_point: [1.01, 1.98, 1.01], ..cone([0.0, 1.0, 0.0]) };
        assert_eq!(occlusion(&o.words, o.root, &far).expect("cone"), 0.0);
    }
}
