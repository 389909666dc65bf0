//! Stored attributes back to builder input that encodes to the same stored value, so that
//! a flush leaves the voxels it does not edit bit for bit as they were.
//!
//! The plain decoders (`StoredAttr::decode`) normalise the normal, and the raw-normal
//! encoder truncates: decode → encode can move a normal by one unit of its last bit. Here
//! the inverse is built per field and checked by encoding it again; a stored value that no
//! encoder input produces (a foreign file) falls back to the plain decoding.

use crate::format::attrib::{
    decode_compact, decode_compact6, encode_compact, encode_compact6, encode_raw_normal, oct_decode,
    oct_encode, pack_abgr, palette_attributes, unpack_abgr, unpack_compact, ycocg_decode, ycocg_encode,
};
use crate::format::{AttributeMode, Attributes, StoredAttr};

/// Builder input that stores exactly as `stored` (see the module comment).
pub fn base_attributes(stored: &StoredAttr) -> Attributes {
    match *stored {
        StoredAttr::Palette { colour, normal } => {
            let plain = palette_attributes(colour, normal);
            let n = exact_raw_normal(normal).unwrap_or(plain.normal);
            Attributes { rgba: unpack_abgr(colour), normal: n, material: 0 }
        }
        StoredAttr::Compact(r) => {
            let plain = decode_compact(r);
            let (y, co, cg, ou, ov, material) = unpack_compact(r);
            let rgb = exact_ycocg(y, co, cg).unwrap_or([plain.rgba[0], plain.rgba[1], plain.rgba[2]]);
            let n = exact_oct(ou, ov).unwrap_or(plain.normal);
            let a = Attributes { rgba: [rgb[0], rgb[1], rgb[2], 255], normal: n, material };
            if encode_compact(&a) == r {
                a
            } else {
                plain
            }
        }
        // The 6-byte record keeps 8 bits per channel: its plain decoding is the input
        // searched for (no per-field inverse yet; a record it does not reproduce moves by
        // at most one quantisation step on a flush).
        StoredAttr::Compact6(r) => decode_compact6(r),
    }
}

/// What the octree stores for builder input `a` in `mode` (the quantisation of a leaf).
pub fn stored_of(mode: AttributeMode, a: &Attributes) -> StoredAttr {
    match mode {
        AttributeMode::Palette => {
            StoredAttr::Palette { colour: pack_abgr(a.rgba), normal: encode_raw_normal(a.normal) }
        }
        AttributeMode::Compact => StoredAttr::Compact(encode_compact(a)),
        AttributeMode::Compact6 => StoredAttr::Compact6(encode_compact6(a)),
    }
}

/// A vector whose raw-normal encoding is `w` (spec §5.3: sign | axis | u15 | v14).
fn exact_raw_normal(w: u32) -> Option<[f32; 3]> {
    let axis = (w >> 29) & 3;
    if axis == 3 {
        return None;
    }
    let t = if w >> 31 != 0 { -1.0f64 } else { 1.0 };
    let fu = ((w << 3) as i32 >> 17) as f64; // 15-bit signed
    let fv = ((w << 18) as i32 >> 18) as f64; // 14-bit signed
                                              // The encoder truncates `u/|t|·16383` toward zero: aim at the middle of the interval
                                              // that truncates to the stored integer.
                                              // At the ends of the range the middle would make |u| or |v| exceed |t| and change
                                              // the axis, so a few other points of the interval (and a slightly longer t) are tried.
    let cands = |k: f64, s: f64| {
        let g = if k < 0.0 { -1.0 } else { 1.0 };
        [(k + 0.5 * g) / s, k / s, (k + 0.25 * g) / s, (k + 0.75 * g) / s, (k + 0.05 * g) / s]
    };
    for u in cands(fu, 16383.0) {
        for v in cands(fv, 8191.0) {
            let n = match axis {
                0 => [t, u, v],
                1 => [v, t, u],
                _ => [u, v, t],
            }
            .map(|c| c as f32);
            if encode_raw_normal(n) == w {
                return Some(n);
            }
        }
    }
    None
}

/// Every octahedral code (u, v): the number whose inverse does not re-encode exactly.
#[cfg(test)]
fn inexact_oct_codes() -> usize {
    (0..64u8).flat_map(|u| (0..64u8).map(move |v| (u, v))).filter(|&(u, v)| exact_oct(u, v).is_none()).count()
}

/// A direction that the octahedral encoder maps to `(u, v)`. The decoded direction
/// itself mostly is one; on the folds several codes decode to one direction, and only
/// one of them wins for it, so points a little inside the code's cell are tried too.
fn exact_oct(u: u8, v: u8) -> Option<[f32; 3]> {
    let d = oct_decode(u, v);
    if oct_encode(d) == (u, v) {
        return Some(d);
    }
    let q = |c: u8| c as f32 * (2.0 / 63.0) - 1.0;
    let step = 2.0 / 63.0;
    for k in 1..=4 {
        let e = step * 0.1 * k as f32;
        for (du, dv) in [(e, 0.0), (-e, 0.0), (0.0, e), (0.0, -e), (e, e), (e, -e), (-e, e), (-e, -e)] {
            let n = oct_unfold([(q(u) + du).clamp(-1.0, 1.0), (q(v) + dv).clamp(-1.0, 1.0)]);
            if oct_encode(n) == (u, v) {
                return Some(n);
            }
        }
    }
    None
}

/// The octahedral point back on the octahedron (as the codec unfolds it).
fn oct_unfold(p: [f32; 2]) -> [f32; 3] {
    let [mut x, mut y] = p;
    let z = 1.0 - x.abs() - y.abs();
    if z < 0.0 {
        let (ox, oy) = (x, y);
        x = (1.0 - oy.abs()) * if ox >= 0.0 { 1.0 } else { -1.0 };
        y = (1.0 - ox.abs()) * if oy >= 0.0 { 1.0 } else { -1.0 };
    }
    [x, y, z]
}

/// An RGB that the compact colour encoder maps to `(y, co, cg)`.
fn exact_ycocg(y: u8, co: u8, cg: u8) -> Option<[u8; 3]> {
    let d = ycocg_decode(y, co, cg);
    if ycocg_encode(d) == (y, co, cg) {
        return Some(d);
    }
    // Clamped corners: search the neighbourhood of the decoded colour.
    for dr in -3i32..=3 {
        for dg in -3i32..=3 {
            for db in -3i32..=3 {
                let c = [d[0] as i32 + dr, d[1] as i32 + dg, d[2] as i32 + db];
                if c.iter().all(|v| (0..=255).contains(v)) {
                    let c = c.map(|v| v as u8);
                    if ycocg_encode(c) == (y, co, cg) {
                        return Some(c);
                    }
                }
            }
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn raw_normals_round_trip_exactly() {
        let mut bad = 0;
        let mut seen = 0;
        for i in 0..20_000u32 {
            let dir = [
                ((i * 7919) % 2001) as f32 - 1000.0,
                ((i * 104_729) % 1999) as f32 - 999.0,
                (i % 997) as f32 - 498.0,
            ];
            let w = encode_raw_normal(dir);
            seen += 1;
            if exact_raw_normal(w).map(encode_raw_normal) != Some(w) {
                bad += 1;
            }
        }
        assert_eq!(bad, 0, "{bad} of {seen} raw normals do not round-trip");
    }

    #[test]
    fn octahedral_codes_have_exact_inverses_where_reachable() {
        // Codes the encoder can produce all have an inverse; count the others.
        let reachable: std::collections::HashSet<(u8, u8)> = (0..200_000u32)
            .map(|i| {
                let a = i as f32 * 0.618_034;
                let b = (i as f32 * 0.000_015_7).fract() * 2.0 - 1.0;
                oct_encode([a.cos() * (1.0 - b * b).sqrt(), a.sin() * (1.0 - b * b).sqrt(), b])
            })
            .collect();
        assert!(reachable.iter().all(|&(u, v)| exact_oct(u, v).is_some()));
        assert!(inexact_oct_codes() < 64 * 64);
    }

    #[test]
    fn compact_records_round_trip_exactly() {
        for r in (0..=255u8).step_by(3) {
            for g in (0..=255u8).step_by(5) {
                for b in (0..=255u8).step_by(7) {
                    let n = [r as f32 - 128.0, g as f32 - 100.0, b as f32 - 140.0];
                    let a = Attributes { rgba: [r, g, b, 255], normal: n, material: r ^ b };
                    let rec = encode_compact(&a);
                    assert_eq!(encode_compact(&base_attributes(&StoredAttr::Compact(rec))), rec, "{a:?}");
                }
            }
        }
    }
}
