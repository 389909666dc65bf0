//! Conservative rasterisation of one triangle into the unit cells of a grid range.
//!
//! Candidates come from columns along the dominant axis of the triangle's normal: for
//! each cell of the other two axes, the plane's extent over that square gives a short
//! run of candidate cells, widened slightly against rounding; every candidate is then
//! decided by the closed-box separating-axis test of [`super::overlap`] (axes
//! independent of the column's axis are tested once per column). The work is thus
//! proportional to the triangle's area in cells, not to its bounding box volume, so huge
//! tilted triangles are cheap. A degenerate triangle (zero normal) falls back to its
//! bounding box, column by column.

use super::overlap::{max_abs, Prepared};
use glam::DVec3;

/// Cells per axis are `lo[a]..hi[a]`. Calls `f([x, y, z])` for every cell whose closed
/// unit cube `[x, x+1] × [y, y+1] × [z, z+1]` overlaps the triangle `v` (grid units).
pub fn raster(v: &[DVec3; 3], lo: [i64; 3], hi: [i64; 3], f: &mut dyn FnMut([i64; 3])) {
    // Closed cells touched along each axis: a coordinate exactly at k touches k-1 and k.
    let mut clo = [0i64; 3];
    let mut chi = [0i64; 3];
    for a in 0..3 {
        let mn = v[0][a].min(v[1][a]).min(v[2][a]);
        let mx = v[0][a].max(v[1][a]).max(v[2][a]);
        clo[a] = ((mn.ceil() - 1.0) as i64).max(lo[a]);
        chi[a] = (mx.floor() as i64).min(hi[a] - 1);
        if clo[a] > chi[a] {
            return;
        }
    }
    let n = (v[1] - v[0]).cross(v[2] - v[0]);
    let w = if n[0].abs() >= n[1].abs() && n[0].abs() >= n[2].abs() {
        0
    } else if n[1].abs() >= n[2].abs() {
        1
    } else {
        2
    };
    let (u, t) = ((w + 1) % 3, (w + 2) % 3);
    let d = n.dot(v[0]);
    let plane = n[w] != 0.0 && n[w].is_finite() && d.is_finite();
    // Relative slack for the plane evaluation; the exact test decides afterwards.
    let slack = 1e-9 * (1.0 + max_abs(v));
    let prep = Prepared::new(v);
    let mut cell = [0i64; 3];
    for a in clo[u]..=chi[u] {
        for b in clo[t]..=chi[t] {
            let mut centre = DVec3::ZERO;
            centre[u] = a as f64 + 0.5;
            centre[t] = b as f64 + 0.5;
            if !prep.column_ok(w, centre) {
                continue;
            }
            let (wlo, whi) = if plane {
                let mut mn = f64::INFINITY;
                let mut mx = f64::NEG_INFINITY;
                for (da, db) in [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)] {
                    let z = (d - n[u] * (a as f64 + da) - n[t] * (b as f64 + db)) / n[w];
                    mn = mn.min(z);
                    mx = mx.max(z);
                }
                let wlo = (((mn - slack).ceil() - 1.0) as i64).max(clo[w]);
                let whi = ((mx + slack).floor() as i64).min(chi[w]);
                (wlo, whi)
            } else {
                (clo[w], chi[w])
            };
            for c in wlo..=whi {
                cell[u] = a;
                cell[t] = b;
                cell[w] = c;
                centre[w] = c as f64 + 0.5;
                if prep.cell_ok(w, centre) {
                    f(cell);
                }
            }
        }
    }
}
