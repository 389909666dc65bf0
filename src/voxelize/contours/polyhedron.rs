//! The convex polyhedron a voxel's ancestors' contours leave of its cube: half-spaces,
//! faces, clipping.

use super::*;

/// The half-space `n·x ≤ d` with a unit normal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Plane {
    pub(super) n: DVec3,
    pub(super) d: f64,
}

impl Plane {
    /// Normalised; `None` for a zero or non-finite normal.
    pub(super) fn new(n: impl Into<DVec3>, d: f64) -> Option<Self> {
        let n = n.into();
        let len = n.length();
        if !(len > 1e-300 && len.is_finite() && d.is_finite()) {
            return None;
        }
        Some(Self { n: n.map(|x| x / len), d: d / len })
    }

    /// The same half-space in child `c`'s frame: parent x = x'/2 + o with
    /// o_a = (bit_a(c) − ½)/2, so `n·x' ≤ 2(d − n·o)`.
    pub(super) fn to_child(self, c: u32) -> Self {
        let o = DVec3::from_array(std::array::from_fn(|a| (((c >> a) & 1) as f64 - 0.5) * 0.5));
        Self { n: self.n, d: 2.0 * (self.d - self.n.dot(o)) }
    }
}

#[derive(Clone, Copy, Debug)]
pub(super) struct Face {
    pub(super) start: usize,
    pub(super) len: usize,
    /// Index into [`Polyhedron::planes`]; 0..6 are the cube's faces.
    pub(super) plane: usize,
}

/// Planes 0..6 of every polyhedron are the faces of the cube [−½,½]³.
pub(super) const CUBE_PLANES: usize = 6;

/// A convex polyhedron as a list of convex faces, each a cyclic polygon with the plane
/// that made it; clipped by half-spaces face by face (Sutherland–Hodgman) plus a cap
/// polygon from the cut points.
#[derive(Clone, Debug, Default)]
pub(super) struct Polyhedron {
    pub(super) verts: Vec<DVec3>,
    pub(super) faces: Vec<Face>,
    pub(super) planes: Vec<Plane>,
    pub(super) next_verts: Vec<DVec3>,
    pub(super) next_faces: Vec<Face>,
    pub(super) cap: Vec<DVec3>,
    pub(super) dist: Vec<f64>,
}

impl Polyhedron {
    #[cfg(test)]
    pub(super) fn cube() -> Self {
        let mut p = Self::default();
        p.reset_cube();
        p
    }

    /// Reset to the cube [−½,½]³.
    pub(super) fn reset_cube(&mut self) {
        self.verts.clear();
        self.faces.clear();
        self.planes.clear();
        for a in 0..3 {
            let (u, v) = ((a + 1) % 3, (a + 2) % 3);
            for sign in [-1.0f64, 1.0] {
                let mut n = DVec3::ZERO;
                n[a] = sign;
                let start = self.verts.len();
                for (su, sv) in [(-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)] {
                    let mut p = DVec3::ZERO;
                    p[a] = sign * 0.5;
                    p[u] = su;
                    p[v] = sv;
                    self.verts.push(p);
                }
                self.faces.push(Face { start, len: 4, plane: self.planes.len() });
                self.planes.push(Plane { n, d: 0.5 });
            }
        }
    }

    pub(super) fn is_empty(&self) -> bool {
        self.faces.is_empty()
    }

    /// Keep the part with `n·x ≤ d` (within [`EPS`]).
    pub(super) fn clip(&mut self, pl: Plane) {
        if self.faces.is_empty() {
            return;
        }
        self.dist.clear();
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for &v in &self.verts {
            let d = pl.n.dot(v) - pl.d;
            lo = lo.min(d);
            hi = hi.max(d);
            self.dist.push(d);
        }
        if hi <= EPS {
            return; // nothing outside
        }
        if lo >= -EPS {
            self.verts.clear(); // nothing strictly inside
            self.faces.clear();
            return;
        }
        let id = self.planes.len();
        self.planes.push(pl);
        self.next_verts.clear();
        self.next_faces.clear();
        self.cap.clear();
        for f in &self.faces {
            let start = self.next_verts.len();
            for i in 0..f.len {
                let j = (i + 1) % f.len;
                let (p, q) = (self.verts[f.start + i], self.verts[f.start + j]);
                let (dp, dq) = (self.dist[f.start + i], self.dist[f.start + j]);
                if dp <= EPS {
                    push_distinct(&mut self.next_verts, start, p);
                    if dp >= -EPS {
                        self.cap.push(p);
                    }
                }
                if (dp < -EPS && dq > EPS) || (dp > EPS && dq < -EPS) {
                    let x = p + (q - p) * (dp / (dp - dq));
                    push_distinct(&mut self.next_verts, start, x);
                    self.cap.push(x);
                }
            }
            // The polygon is cyclic: drop a last vertex equal to the first.
            let mut len = self.next_verts.len() - start;
            if len >= 2 && close(self.next_verts[start], self.next_verts[start + len - 1]) {
                self.next_verts.pop();
                len -= 1;
            }
            if len >= 3 {
                self.next_faces.push(Face { start, len, plane: f.plane });
            } else {
                self.next_verts.truncate(start);
            }
        }
        // The cap: the distinct cut points in angular order around their centroid.
        let mut k = 0;
        while k < self.cap.len() {
            let p = self.cap[k];
            if self.cap[..k].iter().any(|&q| close(p, q)) {
                self.cap.swap_remove(k);
            } else {
                k += 1;
            }
        }
        if self.cap.len() >= 3 {
            let m = self.cap.len() as f64;
            let c = self.cap.iter().fold(DVec3::ZERO, |s, p| s + *p) / m;
            let helper = if pl.n.x.abs() < 0.6 { DVec3::X } else { DVec3::Y };
            let u = pl.n.cross(helper);
            let v = pl.n.cross(u);
            let angle = |p: &DVec3| {
                let d = *p - c;
                pseudo_angle(d.dot(u), d.dot(v))
            };
            self.cap.sort_by(|a, b| angle(a).total_cmp(&angle(b)));
            let start = self.next_verts.len();
            self.next_verts.extend_from_slice(&self.cap);
            self.next_faces.push(Face { start, len: self.cap.len(), plane: id });
        }
        std::mem::swap(&mut self.verts, &mut self.next_verts);
        std::mem::swap(&mut self.faces, &mut self.next_faces);
        if self.faces.len() < 4 {
            self.verts.clear();
            self.faces.clear();
        }
    }

    /// Volume, from the faces' areas and their distances to an interior point.
    pub(super) fn volume(&self) -> f64 {
        if self.faces.is_empty() {
            return 0.0;
        }
        let m = self.verts.len() as f64;
        let c = self.verts.iter().fold(DVec3::ZERO, |s, p| s + *p) / m;
        let mut vol = 0.0;
        for f in &self.faces {
            let pl = self.planes[f.plane];
            let h = (pl.d - pl.n.dot(c)).max(0.0);
            vol += self.face_area(f) * h / 3.0;
        }
        vol
    }

    pub(super) fn face_area(&self, f: &Face) -> f64 {
        let v0 = self.verts[f.start];
        let mut a = DVec3::ZERO;
        for i in 1..f.len.saturating_sub(1) {
            let x = (self.verts[f.start + i] - v0).cross(self.verts[f.start + i + 1] - v0);
            a += x;
        }
        0.5 * a.length()
    }

    /// The distinct vertices.
    pub(super) fn vertices(&self, out: &mut Vec<DVec3>) {
        out.clear();
        for &v in &self.verts {
            if !out.iter().any(|&q| close(v, q)) {
                out.push(v);
            }
        }
    }

    /// Append the planes, other than the cube's, that bound a face of non-zero area.
    pub(super) fn bounding_planes(&self, out: &mut Vec<Plane>) {
        for f in &self.faces {
            if f.plane >= CUBE_PLANES && self.face_area(f) > 1e-12 {
                out.push(self.planes[f.plane]);
            }
        }
    }
}

/// A monotone stand-in for `atan2(y, x)` on [0, 4): the position along the diamond
/// `|x| + |y| = 1`, counter-clockwise from +x.
pub(super) fn pseudo_angle(x: f64, y: f64) -> f64 {
    let s = x.abs() + y.abs();
    if s == 0.0 {
        return 0.0;
    }
    let (x, y) = (x / s, y / s);
    if y >= 0.0 {
        1.0 - x
    } else {
        3.0 + x
    }
}

pub(super) fn close(a: DVec3, b: DVec3) -> bool {
    let d = a - b;
    d.dot(d) <= 1e-20
}

/// Push `p` unless it equals the last vertex pushed since `start`.
pub(super) fn push_distinct(v: &mut Vec<DVec3>, start: usize, p: DVec3) {
    if v.len() > start && close(v[v.len() - 1], p) {
        return;
    }
    v.push(p);
}
