//! The reference ray cast of octree ∘ overlay: a voxel walk (Amanatides–Woo) through the
//! full-depth grid that asks [`EditedOctree::voxel`] at every voxel it crosses.
//!
//! It is the oracle for what an overlay-aware trace must hit, not a fast path: it costs
//! one point query per voxel crossed (at most `3·2^depth` of them). Tests check it against
//! the ESVO reference cast (spec §7) of the flushed octree.

use super::{EditError, EditedOctree};
use crate::format::Attributes;
use glam::DVec3;

/// A hit of [`EditedOctree::cast_world`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EditHit {
    /// World distance from the origin along the normalised direction to where the ray
    /// enters the voxel.
    pub t: f64,
    /// The voxel's integer coordinates at full depth.
    pub voxel: [u32; 3],
    /// Its attributes.
    pub attr: Attributes,
}

impl EditedOctree {
    /// The first voxel of octree ∘ overlay on the ray `origin + t·dir/|dir|`, `t ≥ 0`.
    pub fn cast_world(&self, origin: [f32; 3], dir: [f32; 3]) -> Result<Option<EditHit>, EditError> {
        if !origin.iter().chain(&dir).all(|v| v.is_finite()) {
            return Err(EditError::NonFinite("ray"));
        }
        let len = dir.iter().map(|&v| v as f64 * v as f64).sum::<f64>().sqrt();
        if len == 0.0 {
            return Err(EditError::NonFinite("ray direction (zero)"));
        }
        let cube = self.base().cube;
        let n = (1u64 << self.base().depth) as f64;
        let scale = n / cube.size as f64;
        // Voxel space: q(t) = q0 + t·dq, t in world units.
        let q0 = (DVec3::from(origin.map(f64::from)) - DVec3::from(cube.origin.map(f64::from))) * scale;
        let dq = DVec3::from(dir.map(f64::from)) / len * scale;
        let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
        for a in 0..3 {
            if dq[a] == 0.0 {
                if !(0.0..n).contains(&q0[a]) {
                    return Ok(None);
                }
                continue;
            }
            let (ta, tb) = ((0.0 - q0[a]) / dq[a], (n - q0[a]) / dq[a]);
            t0 = t0.max(ta.min(tb));
            t1 = t1.min(ta.max(tb));
        }
        if t0 >= t1 {
            return Ok(None);
        }
        let entry = q0 + t0 * dq;
        let mut v: [i64; 3] = std::array::from_fn(|a| {
            // On the upper face of the entry a negative direction starts in the last voxel.
            let f = entry[a].floor() as i64;
            f.clamp(0, n as i64 - 1)
        });
        let step: [i64; 3] = std::array::from_fn(|a| if dq[a] > 0.0 { 1 } else { -1 });
        let next_boundary = |v: i64, a: usize| -> f64 {
            if dq[a] == 0.0 {
                return f64::INFINITY;
            }
            let b = if dq[a] > 0.0 { v + 1 } else { v } as f64;
            (b - q0[a]) / dq[a]
        };
        let mut t_next = DVec3::from(std::array::from_fn::<f64, 3, _>(|a| next_boundary(v[a], a)));
        let mut t = t0;
        for _ in 0..3 * n as u64 + 3 {
            let c = v.map(|c| c as u32);
            if let Some(attr) = self.voxel(c)? {
                return Ok(Some(EditHit { t, voxel: c, attr }));
            }
            let a = (0..3).min_by(|&i, &j| t_next[i].total_cmp(&t_next[j])).unwrap_or(0);
            t = t_next[a];
            if t >= t1 {
                return Ok(None);
            }
            v[a] += step[a];
            if !(0..n as i64).contains(&v[a]) {
                return Ok(None);
            }
            t_next[a] = next_boundary(v[a], a);
        }
        Ok(None)
    }
}
