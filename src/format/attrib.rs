//! Attribute codecs: ABGR colour (spec §5.2), the raw 32-bit normal (§5.3), the palette
//! node (§5.4), the compact 5-byte record, its 6-byte variant at the named precision
//! ([`encode_compact6`]), and the LOD filter of internal voxels.
//!
//! # Compact record (5 bytes, little-endian 40-bit word)
//!
//! `COMPACT_RECORD_BYTES` is 5, i.e. 40 bits, which cannot hold YCoCg 8:8:8 (24), an
//! octahedral normal 2×8 (16) *and* an 8-bit material (8) = 48 bits. The material keeps
//! its full 8 bits and the colour luma its 8 bits; chroma and normal give up two bits each:
//!
//! | bits | field |
//! | --- | --- |
//! | 7..0 | Y  (luma, 0..255) |
//! | 13..8 | Co (6 bits) |
//! | 19..14 | Cg (6 bits) |
//! | 25..20 | octahedral u (6 bits) |
//! | 31..26 | octahedral v (6 bits) |
//! | 39..32 | material |
//!
//! Bytes are `record[k] = (word >> 8k) as u8`. Alpha is not stored (decodes as 255).
//!
//! **Colour transform** (on the 8-bit sRGB-encoded values, no linearisation), in exact
//! integer arithmetic; `rnd(n/d)` rounds to nearest, ties away from zero:
//! - `Co = (R − B)/2` and `Cg = (2G − R − B)/4`, each in [−127.5, 127.5], are quantised
//!   with the step `s = 127.5/31 = 255/62` as `q_co = rnd((R − B)·31/255) + 32` and
//!   `q_cg = rnd((2G − R − B)·31/510) + 32` (both in 1..=63), decoded as
//!   `Co' = (q_co − 32)·s`, `Cg' = (q_cg − 32)·s`; chroma 0 (greys) is exact.
//! - Luma is chosen *after* chroma quantisation: with `Y_R = R − Co' + Cg'`,
//!   `Y_G = G − Cg'`, `Y_B = B + Co' + Cg'`, the encoder stores
//!   `Y = clamp(rnd((max + min)/2), 0, 255)` of the three, which minimises the largest
//!   channel error.
//! - Decode: `R = Y + Co' − Cg'`, `G = Y + Cg'`, `B = Y − Co' − Cg'`, each `rnd` and
//!   clamped to 0..=255 (all evaluated ×62 in integers).
//!
//! Measured over the whole 8-bit RGB cube (test `compact_colour_error_bound`): max error
//! per channel ≤ [`COMPACT_COLOUR_MAX_ERR`]; greys round-trip exactly.
//!
//! **Normal**: octahedral map `p = (x, y)/(|x|+|y|+|z|)`, folded for z < 0 by
//! `p = ((1−|p_y|)·sgn p_x, (1−|p_x|)·sgn p_y)` (sgn 0 = +1), quantised per axis as
//! `round((p + 1)/2·63)`; the encoder then tries the four floor/ceil neighbours and keeps
//! the one whose decoded direction is closest. A zero or non-finite normal is stored as
//! +z. Measured max angular error (test `octahedral_error_bound`): ≤
//! [`COMPACT_NORMAL_MAX_ERR_DEG`] degrees.
//!
//! # 6-byte record (`compact6`, the named precision)
//!
//! `[Y, Co, Cg, oct u, oct v, material]`, one byte each: the same transforms at 8 bits per
//! field. Chroma: half range 127, centre 128, step `127.5/127 = 255/254`,
//! `q_co = rnd((R − B)·127/255) + 128`, `q_cg = rnd((2G − R − B)·127/510) + 128`, luma
//! chosen after chroma quantisation as above (all evaluated ×254 in integers). Normal: 255
//! steps per axis, `x = u·2/255 − 1`, the same fold and neighbour search. Measured bounds:
//! [`COMPACT6_COLOUR_MAX_ERR`] per channel over the whole RGB cube and
//! [`COMPACT6_NORMAL_MAX_ERR_DEG`] degrees (test `compact6_error_bounds`; the errors on real
//! scenes are in docs/FORMAT.md).

use super::voxel::Attributes;

/// Measured bound of the compact colour error per channel (0..255 units).
pub const COMPACT_COLOUR_MAX_ERR: u8 = 4;
/// Measured bound of the compact octahedral normal error (degrees).
pub const COMPACT_NORMAL_MAX_ERR_DEG: f32 = 2.6;

// ---------------------------------------------------------------------------------------
// Colour (§5.2)

/// Pack RGBA bytes as ESVO ABGR: R in bits 7..0, A in bits 31..24.
pub fn pack_abgr(rgba: [u8; 4]) -> u32 {
    u32::from_le_bytes(rgba)
}

/// Inverse of [`pack_abgr`]: `(w & 0xFF, (w >> 8) & 0xFF, (w >> 16) & 0xFF, w >> 24)`.
pub fn unpack_abgr(w: u32) -> [u8; 4] {
    w.to_le_bytes()
}

/// Encode a float colour: each channel `round(clamp(v, 0, 1)·255)`, ties up. f64 holds
/// the product of an f32 and 255 exactly, so this equals the source's fixed-point rule.
/// NaN encodes as 0.
pub fn encode_abgr_f32(rgba: [f32; 4]) -> u32 {
    let ch = |v: f32| -> u8 {
        let v = if v.is_nan() { 0.0 } else { v.clamp(0.0, 1.0) } as f64;
        (v * 255.0 + 0.5).floor() as u8
    };
    pack_abgr([ch(rgba[0]), ch(rgba[1]), ch(rgba[2]), ch(rgba[3])])
}

// ---------------------------------------------------------------------------------------
// Raw normal (§5.3)

/// Encode a normal as the 32-bit raw normal (sign | axis | u15 | v14). The input need not
/// be normalised. A zero or non-finite vector gives word 0, which decodes to +x.
pub fn encode_raw_normal(n: [f32; 3]) -> u32 {
    let [x, y, z] = n;
    if !(x.is_finite() && y.is_finite() && z.is_finite()) {
        return 0;
    }
    let (ax, ay, az) = (x.abs(), y.abs(), z.abs());
    let axis = if ax >= ay.max(az) {
        0
    } else if ay >= az {
        1
    } else {
        2
    };
    let (t, u, v) = match axis {
        0 => (x, y, z),
        1 => (y, z, x),
        _ => (z, x, y),
    };
    if t == 0.0 {
        return 0;
    }
    let at = t.abs();
    // `as i32` truncates toward zero like the source's (S32) cast.
    let fu = ((u / at * 16383.0) as i32).clamp(-16384, 16383) as u32 & 0x7FFF;
    let fv = ((v / at * 8191.0) as i32).clamp(-8192, 8191) as u32 & 0x3FFF;
    let sign = if t < 0.0 { 1u32 << 31 } else { 0 };
    sign | (axis as u32) << 29 | fu << 14 | fv
}

/// Decode a raw normal exactly as the GPU does (§5.3): magnitude ~2³¹, not normalised.
pub fn decode_raw_normal(w: u32) -> [f32; 3] {
    let t = (((w as i32) >> 31) ^ 0x7FFF_FFFF) as f32;
    let u = ((w << 3) as i32) as f32;
    let v = ((w << 18) as i32) as f32;
    if w & (1 << 29) != 0 {
        [v, t, u]
    } else if w & (1 << 30) != 0 {
        [u, v, t]
    } else {
        [t, u, v]
    }
}

/// [`decode_raw_normal`] normalised to unit length.
pub fn decode_raw_normal_unit(w: u32) -> [f32; 3] {
    normalize(decode_raw_normal(w)).unwrap_or([1.0, 0.0, 0.0])
}

fn normalize(v: [f32; 3]) -> Option<[f32; 3]> {
    // f32 holds the squares of raw-normal magnitudes (~2^31) comfortably.
    let d = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
    if d > 1e-30 && d.is_finite() {
        let r = 1.0 / d.sqrt();
        Some([v[0] * r, v[1] * r, v[2] * r])
    } else {
        None
    }
}

// ---------------------------------------------------------------------------------------
// Palette node (§5.4)

/// Largest palette value pointer (24 bits, dwords from the attachment data start).
pub const MAX_PALETTE_PTR: u32 = 0xFF_FFFF;

/// PaletteNode word: `ptr << 8 | attribMask`. `ptr` must be ≤ [`MAX_PALETTE_PTR`].
pub fn encode_palette_node(ptr: u32, attrib_mask: u8) -> u32 {
    (ptr & MAX_PALETTE_PTR) << 8 | attrib_mask as u32
}

/// `(ptr, attribMask)` of a PaletteNode word.
pub fn decode_palette_node(w: u32) -> (u32, u8) {
    (w >> 8, w as u8)
}

// ---------------------------------------------------------------------------------------
// Compact record

/// `n/d` (d > 0) rounded to nearest, ties away from zero, exactly.
fn round_div(n: i32, d: i32) -> i32 {
    if n >= 0 {
        (2 * n + d) / (2 * d)
    } else {
        -((-2 * n + d) / (2 * d))
    }
}

/// Encode RGB (8-bit sRGB) as (Y 8, Co 6, Cg 6); see the module comment.
pub fn ycocg_encode(rgb: [u8; 3]) -> (u8, u8, u8) {
    ycocg_encode_h(rgb, 31)
}

/// Decode (Y 8, Co 6, Cg 6) to RGB bytes.
pub fn ycocg_decode(y: u8, co: u8, cg: u8) -> [u8; 3] {
    ycocg_decode_h(y, co, cg, 31)
}

/// Encode RGB (8-bit sRGB) as (Y 8, Co 8, Cg 8), the colour of the 6-byte record: the
/// rule of [`ycocg_encode`] with chroma step `127.5/127 = 255/254` and centre 128.
pub fn ycocg8_encode(rgb: [u8; 3]) -> (u8, u8, u8) {
    ycocg_encode_h(rgb, 127)
}

/// Decode (Y 8, Co 8, Cg 8) to RGB bytes.
pub fn ycocg8_decode(y: u8, co: u8, cg: u8) -> [u8; 3] {
    ycocg_decode_h(y, co, cg, 127)
}

/// YCoCg with chroma fields of half range `h` (31: 6 bits, 127: 8 bits), centre `h + 1`,
/// step `127.5/h`; evaluated ×2h in integers.
fn ycocg_encode_h(rgb: [u8; 3], h: i32) -> (u8, u8, u8) {
    let [r, g, b] = rgb.map(|v| v as i32);
    let (centre, m) = (h + 1, 2 * h);
    let co = (round_div((r - b) * h, 255) + centre).clamp(0, 2 * h + 1);
    let cg = (round_div((2 * g - r - b) * h, 510) + centre).clamp(0, 2 * h + 1);
    // 2h·Co' and 2h·Cg'.
    let (c, k) = (255 * (co - centre), 255 * (cg - centre));
    let (yr, yg, yb) = (m * r - c + k, m * g - k, m * b + c + k);
    let y = round_div(yr.max(yg).max(yb) + yr.min(yg).min(yb), 2 * m).clamp(0, 255);
    (y as u8, co as u8, cg as u8)
}

fn ycocg_decode_h(y: u8, co: u8, cg: u8, h: i32) -> [u8; 3] {
    let (centre, m, mask) = (h + 1, 2 * h, 2 * h + 1);
    let (y, c, k) = (m * y as i32, 255 * ((co as i32 & mask) - centre), 255 * ((cg as i32 & mask) - centre));
    let ch = |v: i32| round_div(v, m).clamp(0, 255) as u8;
    [ch(y + c - k), ch(y + k), ch(y - c - k)]
}

/// The octahedral point back on the octahedron (unnormalised direction).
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

fn oct_decode_f(p: [f32; 2]) -> [f32; 3] {
    normalize(oct_unfold(p)).unwrap_or([0.0, 0.0, 1.0])
}

fn oct_dq(q: u32) -> f32 {
    oct_dq_l(q, 63)
}

/// A quantised octahedral coordinate back in [-1, 1]: `levels` is 63 (6 bits) or 255.
fn oct_dq_l(q: u32, levels: u32) -> f32 {
    (q & levels) as f32 * (2.0 / levels as f32) - 1.0
}

/// Decode a 6+6-bit octahedral normal to a unit vector.
pub fn oct_decode(u: u8, v: u8) -> [f32; 3] {
    oct_decode_f([oct_dq(u as u32), oct_dq(v as u32)])
}

/// Decode an 8+8-bit octahedral normal (the 6-byte record's) to a unit vector.
pub fn oct8_decode(u: u8, v: u8) -> [f32; 3] {
    oct_decode_f([oct_dq_l(u as u32, 255), oct_dq_l(v as u32, 255)])
}

/// Encode a normal (any length) as 6+6-bit octahedral coordinates; zero/non-finite → +z.
pub fn oct_encode(n: [f32; 3]) -> (u8, u8) {
    oct_encode_l(n, 63)
}

/// Encode a normal as 8+8-bit octahedral coordinates (the rule of [`oct_encode`] with 255
/// steps per axis); zero/non-finite → +z.
pub fn oct8_encode(n: [f32; 3]) -> (u8, u8) {
    oct_encode_l(n, 255)
}

fn oct_encode_l(n: [f32; 3], levels: u32) -> (u8, u8) {
    // The projection and the candidate comparison are both scale-invariant, so n need
    // not be normalised.
    let s = n[0].abs() + n[1].abs() + n[2].abs();
    if !(s.is_finite() && s > 1e-30) {
        return oct_encode_l([0.0, 0.0, 1.0], levels);
    }
    let r = 1.0 / s;
    let (mut px, mut py) = (n[0] * r, n[1] * r);
    if n[2] < 0.0 {
        let (ox, oy) = (px, py);
        px = (1.0 - oy.abs()) * if ox >= 0.0 { 1.0 } else { -1.0 };
        py = (1.0 - ox.abs()) * if oy >= 0.0 { 1.0 } else { -1.0 };
    }
    let top = levels as f32;
    let fx = ((px + 1.0) * 0.5 * top).clamp(0.0, top);
    let fy = ((py + 1.0) * 0.5 * top).clamp(0.0, top);
    // fx, fy ≥ 0, so `as u32` is the floor; the upper neighbour is clamped to `levels`.
    let (x0, y0) = (fx as u32, fy as u32);
    // Keep the candidate with the smallest angle to n: the largest dot/|d|, compared as
    // signed dot² / |d|² by cross-multiplication (no square roots).
    let mut best = (0u8, 0u8);
    let (mut best_s, mut best_l) = (f32::NEG_INFINITY, 1.0f32);
    for qx in [x0, (x0 + 1).min(levels)] {
        for qy in [y0, (y0 + 1).min(levels)] {
            let d = oct_unfold([oct_dq_l(qx, levels), oct_dq_l(qy, levels)]);
            let dot = d[0] * n[0] + d[1] * n[1] + d[2] * n[2];
            let (s, l) = (dot * dot.abs(), d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
            if s * best_l > best_s * l {
                (best_s, best_l) = (s, l);
                best = (qx as u8, qy as u8);
            }
        }
    }
    best
}

/// Pack the fields of a compact record (see the module comment for the bit layout).
pub fn pack_compact(y: u8, co: u8, cg: u8, ou: u8, ov: u8, material: u8) -> [u8; 5] {
    let w = y as u64
        | ((co as u64) & 63) << 8
        | ((cg as u64) & 63) << 14
        | ((ou as u64) & 63) << 20
        | ((ov as u64) & 63) << 26
        | (material as u64) << 32;
    let b = w.to_le_bytes();
    [b[0], b[1], b[2], b[3], b[4]]
}

/// Fields `(y, co, cg, oct_u, oct_v, material)` of a compact record.
pub fn unpack_compact(r: [u8; 5]) -> (u8, u8, u8, u8, u8, u8) {
    let w = u64::from_le_bytes([r[0], r[1], r[2], r[3], r[4], 0, 0, 0]);
    let f = |s: u32| ((w >> s) & 63) as u8;
    (w as u8, f(8), f(14), f(20), f(26), (w >> 32) as u8)
}

/// Encode source attributes as a compact record (alpha dropped).
pub fn encode_compact(a: &Attributes) -> [u8; 5] {
    let (y, co, cg) = ycocg_encode([a.rgba[0], a.rgba[1], a.rgba[2]]);
    let (ou, ov) = oct_encode(a.normal);
    pack_compact(y, co, cg, ou, ov, a.material)
}

/// Decode a compact record: alpha is 255, the normal unit length.
pub fn decode_compact(r: [u8; 5]) -> Attributes {
    let (y, co, cg, ou, ov, material) = unpack_compact(r);
    let [cr, cgr, cb] = ycocg_decode(y, co, cg);
    Attributes { rgba: [cr, cgr, cb, 255], normal: oct_decode(ou, ov), material }
}

/// Bytes of the 6-byte compact record (YCoCg 8:8:8, octahedral normal 8+8, material 8).
pub const COMPACT6_RECORD_BYTES: usize = 6;

/// Encode source attributes as a 6-byte record `[Y, Co, Cg, oct u, oct v, material]`
/// (alpha dropped): [`ycocg8_encode`] and [`oct8_encode`].
pub fn encode_compact6(a: &Attributes) -> [u8; COMPACT6_RECORD_BYTES] {
    let (y, co, cg) = ycocg8_encode([a.rgba[0], a.rgba[1], a.rgba[2]]);
    let (ou, ov) = oct8_encode(a.normal);
    [y, co, cg, ou, ov, a.material]
}

/// Decode a 6-byte record: alpha is 255, the normal unit length.
pub fn decode_compact6(r: [u8; COMPACT6_RECORD_BYTES]) -> Attributes {
    let [cr, cg, cb] = ycocg8_decode(r[0], r[1], r[2]);
    Attributes { rgba: [cr, cg, cb, 255], normal: oct8_decode(r[3], r[4]), material: r[5] }
}

/// [`filter_attributes`] on 6-byte records: the LOD value of an internal voxel in
/// `compact6` mode, from its children's decoded records.
pub fn filter_compact6(children: &[[u8; COMPACT6_RECORD_BYTES]]) -> [u8; COMPACT6_RECORD_BYTES] {
    let mut attrs = [Attributes::default(); 8];
    for (a, r) in attrs.iter_mut().zip(children) {
        *a = decode_compact6(*r);
    }
    encode_compact6(&filter_attributes(&attrs[..children.len().min(8)]))
}

/// Measured bound of the 6-byte record's colour error per channel (0..255 units).
pub const COMPACT6_COLOUR_MAX_ERR: u8 = 1;
/// Measured bound of the 6-byte record's octahedral normal error (degrees).
pub const COMPACT6_NORMAL_MAX_ERR_DEG: f32 = 0.65;

// ---------------------------------------------------------------------------------------
// LOD filter

/// sRGB-encoded byte → linear light, by the exact piecewise sRGB curve.
fn srgb_to_linear_table() -> &'static [f32; 256] {
    static TABLE: std::sync::OnceLock<[f32; 256]> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| std::array::from_fn(|i| srgb_decode(i as f64 / 255.0) as f32))
}

/// sRGB encoding of a linear value (the curve the rounding thresholds invert).
#[cfg(test)]
fn srgb_encode(l: f64) -> f64 {
    if l <= 0.0031308 {
        l * 12.92
    } else {
        1.055 * l.powf(1.0 / 2.4) - 0.055
    }
}

fn srgb_decode(c: f64) -> f64 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// `THRESHOLDS[k]`: the linear value whose sRGB encoding is exactly `(k + 0.5)/255`.
fn srgb_thresholds() -> &'static [f32; 255] {
    static TABLE: std::sync::OnceLock<[f32; 255]> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| std::array::from_fn(|k| srgb_decode((k as f64 + 0.5) / 255.0) as f32))
}

/// Cells of the coarse index into the thresholds.
const SRGB_CELLS: usize = 1024;

/// `START[i]`: the number of thresholds at or below `i/(SRGB_CELLS − 1)`.
fn srgb_start() -> &'static [u8; SRGB_CELLS] {
    static TABLE: std::sync::OnceLock<[u8; SRGB_CELLS]> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let t = srgb_thresholds();
        std::array::from_fn(|i| t.partition_point(|&x| x <= i as f32 / (SRGB_CELLS - 1) as f32) as u8)
    })
}

/// Linear light → sRGB-encoded byte: `round(srgb(l)·255)`, ties up, evaluated as the
/// number of rounding thresholds at or below `l` (no `powf`): a coarse table gives the
/// count at the cell's lower edge, then at most a few thresholds are stepped over (the
/// curve's steepest slope, 12.92, spans ≤ 4 bytes per cell).
fn linear_to_srgb_byte(l: f32) -> u8 {
    if l.is_nan() || l <= 0.0 {
        return 0;
    }
    let t = srgb_thresholds();
    let cell = ((l * (SRGB_CELLS - 1) as f32) as usize).min(SRGB_CELLS - 1);
    let mut k = srgb_start()[cell] as usize;
    while k < t.len() && t[k] <= l {
        k += 1;
    }
    k as u8
}

/// The filtered attributes of an internal voxel from those of its children (LOD):
/// - colour: RGB averaged in linear light and re-encoded to 8-bit sRGB (rounded), alpha
///   averaged linearly (rounded);
/// - normal: the unit normals summed and normalised; when they cancel out (or all are
///   zero) the first child's normal is kept;
/// - material: the most common one; ties go to the one that occurs first in child order.
///
/// Children have equal weight whatever the size of their subtrees. An empty slice gives
/// the default attributes.
pub fn filter_attributes(children: &[Attributes]) -> Attributes {
    let Some(first) = children.first() else {
        return Attributes::default();
    };
    let lut = srgb_to_linear_table();
    let mut lin = [0f32; 3];
    let mut alpha = 0u32;
    let mut nsum = [0f32; 3];
    for a in children {
        for (k, l) in lin.iter_mut().enumerate() {
            *l += lut[a.rgba[k] as usize];
        }
        alpha += a.rgba[3] as u32;
        if let Some(n) = normalize(a.normal) {
            for k in 0..3 {
                nsum[k] += n[k];
            }
        }
    }
    let k = children.len() as f32;
    let rgba = [
        linear_to_srgb_byte(lin[0] / k),
        linear_to_srgb_byte(lin[1] / k),
        linear_to_srgb_byte(lin[2] / k),
        ((alpha as f32 / k) + 0.5).floor() as u8,
    ];
    let normal = match normalize(nsum) {
        Some(n) if nsum.iter().map(|c| c * c).sum::<f32>() > 1e-8 => n,
        _ => first.normal,
    };
    Attributes { rgba, normal, material: most_common_material(children) }
}

fn most_common_material(children: &[Attributes]) -> u8 {
    let mut mats = [0u8; 8];
    for (m, a) in mats.iter_mut().zip(children) {
        *m = a.material;
    }
    if children.len() <= 8 {
        most_common(&mats[..children.len()])
    } else {
        let all: Vec<u8> = children.iter().map(|a| a.material).collect();
        most_common(&all)
    }
}

/// [`filter_attributes`] on palette values `(colour, raw normal)`, without the material
/// (the palette stores none) and without building [`Attributes`]: the builder's hot path.
/// Gives the same colour as `palette_value(&filter_attributes(..))` on the decoded
/// children, and the same normal up to float rounding (the children's normals are
/// normalised once here, twice there).
pub fn filter_palette(children: &[(u32, u32)]) -> (u32, u32) {
    let Some(&(_, first_normal)) = children.first() else {
        return palette_value(&Attributes::default());
    };
    let lut = srgb_to_linear_table();
    let (mut r, mut g, mut b, mut a) = (0f32, 0f32, 0f32, 0u32);
    let mut nsum = [0f32; 3];
    for &(colour, normal) in children {
        let [cr, cg, cb, ca] = unpack_abgr(colour);
        r += lut[cr as usize];
        g += lut[cg as usize];
        b += lut[cb as usize];
        a += ca as u32;
        if let Some(n) = normalize(decode_raw_normal(normal)) {
            nsum[0] += n[0];
            nsum[1] += n[1];
            nsum[2] += n[2];
        }
    }
    let k = children.len() as f32;
    let rgba = [
        linear_to_srgb_byte(r / k),
        linear_to_srgb_byte(g / k),
        linear_to_srgb_byte(b / k),
        ((a as f32 / k) + 0.5) as u8,
    ];
    let normal = match normalize(nsum) {
        Some(n) if nsum.iter().map(|c| c * c).sum::<f32>() > 1e-8 => encode_raw_normal(n),
        _ => encode_raw_normal(decode_raw_normal_unit(first_normal)),
    };
    (pack_abgr(rgba), normal)
}

/// [`filter_attributes`] on compact records, without building [`Attributes`]: the
/// builder's hot path in compact mode. Same colour and material as
/// `encode_compact(&filter_attributes(..))` on the decoded children; the normal agrees
/// up to float rounding.
pub fn filter_compact(children: &[[u8; 5]]) -> [u8; 5] {
    let Some(first) = children.first() else {
        return encode_compact(&Attributes::default());
    };
    let lut = srgb_to_linear_table();
    let (mut r, mut g, mut b) = (0f32, 0f32, 0f32);
    let mut nsum = [0f32; 3];
    let mut mats = [0u8; 8];
    for (i, rec) in children.iter().enumerate() {
        let (y, co, cg, ou, ov, m) = unpack_compact(*rec);
        let [cr, cgr, cb] = ycocg_decode(y, co, cg);
        r += lut[cr as usize];
        g += lut[cgr as usize];
        b += lut[cb as usize];
        if let Some(n) = normalize(oct_unfold([oct_dq(ou as u32), oct_dq(ov as u32)])) {
            nsum[0] += n[0];
            nsum[1] += n[1];
            nsum[2] += n[2];
        }
        mats[i.min(7)] = m;
    }
    let k = children.len() as f32;
    let rgb = [linear_to_srgb_byte(r / k), linear_to_srgb_byte(g / k), linear_to_srgb_byte(b / k)];
    let (ou, ov) = match normalize(nsum) {
        Some(n) if nsum.iter().map(|c| c * c).sum::<f32>() > 1e-8 => oct_encode(n),
        _ => {
            let (_, _, _, ou, ov, _) = unpack_compact(*first);
            (ou, ov)
        }
    };
    let (y, co, cg) = ycocg_encode(rgb);
    pack_compact(y, co, cg, ou, ov, most_common(&mats[..children.len().min(8)]))
}

/// The most common value; ties go to the one that occurs first.
fn most_common(values: &[u8]) -> u8 {
    let mut best = (0usize, values.first().copied().unwrap_or(0));
    for (i, &v) in values.iter().enumerate() {
        if values[..i].contains(&v) {
            continue;
        }
        let count = values.iter().filter(|&&w| w == v).count();
        if count > best.0 {
            best = (count, v);
        }
    }
    best.1
}

/// The palette value `(colour, raw normal)` of source attributes.
pub fn palette_value(a: &Attributes) -> (u32, u32) {
    (pack_abgr(a.rgba), encode_raw_normal(a.normal))
}

/// Attributes back from a palette value (normal unit length; material 0, which the
/// palette does not store).
pub fn palette_attributes(colour: u32, normal: u32) -> Attributes {
    Attributes { rgba: unpack_abgr(colour), normal: decode_raw_normal_unit(normal), material: 0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colour_vector_and_rounding() {
        assert_eq!(pack_abgr([255, 128, 0, 255]), 0xFF00_80FF);
        assert_eq!(unpack_abgr(0xFF00_80FF), [255, 128, 0, 255]);
        assert_eq!(encode_abgr_f32([1.0, 128.0 / 255.0, 0.0, 1.0]), 0xFF00_80FF);
        // Ties go up: 0.5/255 → 1; clamping; NaN → 0.
        assert_eq!(unpack_abgr(encode_abgr_f32([0.5 / 255.0, 2.0, -1.0, f32::NAN])), [1, 255, 0, 0]);
        assert_eq!(unpack_abgr(encode_abgr_f32([0.49 / 255.0, 0.0, 0.0, 0.0]))[0], 0);
    }

    #[test]
    fn raw_normal_vectors() {
        let cases: [([f32; 3], u32, [f32; 3]); 3] = [
            ([0.0, 0.0, 1.0], 0x4000_0000, [0.0, 0.0, 2147483648.0]),
            ([0.6, 0.8, 0.0], 0x2000_17FF, [1610350592.0, 2147483648.0, 49144.0]),
            ([0.0, -1.0, 0.0], 0xA000_0000, [0.0, -2147483648.0, 0.0]),
        ];
        for (n, w, d) in cases {
            assert_eq!(encode_raw_normal(n), w, "{n:?}");
            assert_eq!(decode_raw_normal(w), d, "{w:#x}");
        }
    }

    /// Angle between two vectors in degrees, in f64 (f32 acos is too coarse near 0).
    fn angle_deg(a: [f32; 3], b: [f32; 3]) -> f32 {
        let (a, b) = (a.map(|v| v as f64), b.map(|v| v as f64));
        let cross = [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
        let sin = cross.iter().map(|v| v * v).sum::<f64>().sqrt();
        let cos: f64 = (0..3).map(|k| a[k] * b[k]).sum();
        sin.atan2(cos).to_degrees() as f32
    }

    #[test]
    fn raw_normal_round_trip_error() {
        let mut worst = 0f32;
        for i in 0..2000 {
            let a = i as f32 * 0.731;
            let b = (i as f32 * 0.377).sin() * 1.5;
            let n = [a.cos() * b.cos(), a.sin() * b.cos(), b.sin()];
            let d = decode_raw_normal_unit(encode_raw_normal(n));
            worst = worst.max(angle_deg(d, n));
        }
        // 15/14-bit fields, truncated: the error stays below a hundredth of a degree.
        assert!(worst < 0.01, "worst {worst}");
        assert_eq!(encode_raw_normal([0.0; 3]), 0);
        assert_eq!(encode_raw_normal([f32::NAN, 0.0, 1.0]), 0);
        assert_eq!(decode_raw_normal_unit(0), [1.0, 0.0, 0.0]);
    }

    #[test]
    fn palette_node_fields() {
        let w = encode_palette_node(2100, 0x3C);
        assert_eq!(w, (2100 << 8) | 0x3C);
        assert_eq!(decode_palette_node(w), (2100, 0x3C));
    }

    #[test]
    fn compact_colour_error_bound() {
        let mut worst = 0u8;
        for r in 0..=255u8 {
            for g in 0..=255u8 {
                for b in 0..=255u8 {
                    let (y, co, cg) = ycocg_encode([r, g, b]);
                    let d = ycocg_decode(y, co, cg);
                    worst = worst.max(d[0].abs_diff(r)).max(d[1].abs_diff(g)).max(d[2].abs_diff(b));
                }
            }
        }
        eprintln!("YCoCg 8:6:6 worst channel error: {worst}");
        assert!(worst <= COMPACT_COLOUR_MAX_ERR, "worst {worst}");
        // Greys are exact.
        for v in 0..=255u8 {
            let (y, co, cg) = ycocg_encode([v, v, v]);
            let d = ycocg_decode(y, co, cg);
            assert!(d.iter().all(|&c| c.abs_diff(v) <= 1), "{v} {d:?}");
        }
    }

    #[test]
    fn octahedral_error_bound() {
        let mut worst = 0f32;
        for i in 0..20_000 {
            // Fibonacci sphere.
            let z = 1.0 - 2.0 * (i as f32 + 0.5) / 20_000.0;
            let r = (1.0 - z * z).sqrt();
            let phi = i as f32 * 2.399_963;
            let n = [r * phi.cos(), r * phi.sin(), z];
            let (u, v) = oct_encode(n);
            assert!(u < 64 && v < 64);
            let d = oct_decode(u, v);
            worst = worst.max(angle_deg(d, n));
        }
        assert!(worst <= COMPACT_NORMAL_MAX_ERR_DEG, "worst {worst}");
        eprintln!("octahedral 6+6 worst error: {worst} degrees");
        // A zero normal is stored as +z.
        let (u, v) = oct_encode([0.0; 3]);
        assert_eq!((u, v), oct_encode([0.0, 0.0, 1.0]));
        assert!(oct_decode(u, v)[2] > 0.999);
    }

    #[test]
    fn compact6_error_bounds() {
        let mut worst = 0u8;
        for r in 0..=255u8 {
            for g in 0..=255u8 {
                for b in 0..=255u8 {
                    let (y, co, cg) = ycocg8_encode([r, g, b]);
                    let d = ycocg8_decode(y, co, cg);
                    worst = worst.max(d[0].abs_diff(r)).max(d[1].abs_diff(g)).max(d[2].abs_diff(b));
                }
            }
        }
        eprintln!("YCoCg 8:8:8 worst channel error: {worst}");
        assert!(worst <= COMPACT6_COLOUR_MAX_ERR, "worst {worst}");
        let mut worst = 0f32;
        for i in 0..20_000 {
            let z = 1.0 - 2.0 * (i as f32 + 0.5) / 20_000.0;
            let r = (1.0 - z * z).sqrt();
            let phi = i as f32 * 2.399_963;
            let n = [r * phi.cos(), r * phi.sin(), z];
            let (u, v) = oct8_encode(n);
            worst = worst.max(angle_deg(oct8_decode(u, v), n));
        }
        eprintln!("octahedral 8+8 worst error: {worst} degrees");
        assert!(worst <= COMPACT6_NORMAL_MAX_ERR_DEG, "worst {worst}");
        let a = Attributes { rgba: [200, 40, 90, 17], normal: [0.0, 0.0, -1.0], material: 9 };
        let d = decode_compact6(encode_compact6(&a));
        assert_eq!((d.material, d.rgba[3]), (9, 255));
        assert!(d.rgba.iter().zip(&a.rgba).take(3).all(|(x, y)| x.abs_diff(*y) <= COMPACT6_COLOUR_MAX_ERR));
        assert!(d.normal[2] < -0.9999);
        assert_eq!(encode_compact6(&Attributes { normal: [0.0; 3], ..a })[3..5], {
            let (u, v) = oct8_encode([0.0, 0.0, 1.0]);
            [u, v]
        });
    }

    #[test]
    fn compact_pack_round_trip() {
        for &(y, co, cg, ou, ov, m) in
            &[(0, 0, 0, 0, 0, 0), (255, 63, 63, 63, 63, 255), (17, 5, 40, 33, 2, 200)]
        {
            assert_eq!(unpack_compact(pack_compact(y, co, cg, ou, ov, m)), (y, co, cg, ou, ov, m));
        }
        let a = Attributes { rgba: [200, 40, 90, 17], normal: [0.0, 0.0, -1.0], material: 9 };
        let d = decode_compact(encode_compact(&a));
        assert_eq!(d.material, 9);
        assert_eq!(d.rgba[3], 255);
        assert!(d
            .rgba
            .iter()
            .zip(a.rgba.iter())
            .take(3)
            .all(|(x, y)| x.abs_diff(*y) <= COMPACT_COLOUR_MAX_ERR));
        assert!(d.normal[2] < -0.999);
    }

    #[test]
    fn srgb_byte_table_equals_search() {
        let t = srgb_thresholds();
        for i in 0..=200_000 {
            let l = i as f32 / 200_000.0 * 1.01;
            assert_eq!(linear_to_srgb_byte(l) as usize, t.partition_point(|&x| x <= l), "{l}");
        }
        for &x in t.iter() {
            for l in [x, f32::from_bits(x.to_bits() - 1), f32::from_bits(x.to_bits() + 1)] {
                assert_eq!(linear_to_srgb_byte(l) as usize, t.partition_point(|&y| y <= l), "{l}");
            }
        }
    }

    #[test]
    fn srgb_byte_rounding_matches_the_curve() {
        for k in 0..=255u8 {
            let l = srgb_to_linear_table()[k as usize];
            assert_eq!(linear_to_srgb_byte(l), k);
        }
        for i in 0..=10_000 {
            let l = i as f64 / 10_000.0;
            let direct = (srgb_encode(l) * 255.0 + 0.5).floor() as i32;
            let via = linear_to_srgb_byte(l as f32) as i32;
            assert!((direct - via).abs() <= 1 && (direct == via || (srgb_encode(l) * 255.0).fract() > 0.499));
        }
        assert_eq!(linear_to_srgb_byte(-1.0), 0);
        assert_eq!(linear_to_srgb_byte(2.0), 255);
        assert_eq!(linear_to_srgb_byte(f32::NAN), 0);
    }

    #[test]
    fn filter_palette_matches_filter_attributes() {
        let mut seed = 0x1234_5678_9abc_def0u64;
        for _ in 0..2000 {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            let count = 1 + (seed >> 61) as usize;
            let vals: Vec<(u32, u32)> = (0..count)
                .map(|i| {
                    let h = seed.rotate_left(9 * i as u32 + 3);
                    let n = [
                        (h >> 8) as u8 as f32 - 127.5,
                        (h >> 16) as u8 as f32 - 127.5,
                        (h >> 24) as u8 as f32 - 127.5,
                    ];
                    (h as u32 ^ (h >> 32) as u32, encode_raw_normal(n))
                })
                .collect();
            let attrs: Vec<Attributes> = vals.iter().map(|&(c, n)| palette_attributes(c, n)).collect();
            let (fast, slow) = (filter_palette(&vals), palette_value(&filter_attributes(&attrs)));
            assert_eq!(fast.0, slow.0);
            let (a, b) = (decode_raw_normal_unit(fast.1), decode_raw_normal_unit(slow.1));
            assert!(angle_deg(a, b) < 0.01, "{a:?} {b:?}");
        }
    }

    #[test]
    fn filter_compact_matches_filter_attributes() {
        let mut seed = 0x0fed_cba9_8765_4321u64;
        for _ in 0..3000 {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            let count = 1 + (seed >> 61) as usize;
            let recs: Vec<[u8; 5]> = (0..count)
                .map(|i| {
                    let h = seed.rotate_left(11 * i as u32 + 5).to_le_bytes();
                    // Few materials, so that ties and majorities both occur.
                    pack_compact(h[0], h[1] & 63, h[2] & 63, h[3] & 63, h[4] & 63, h[5] & 3)
                })
                .collect();
            let attrs: Vec<Attributes> = recs.iter().map(|&r| decode_compact(r)).collect();
            let (fast, slow) = (filter_compact(&recs), encode_compact(&filter_attributes(&attrs)));
            let (f, s) = (unpack_compact(fast), unpack_compact(slow));
            assert_eq!((f.0, f.1, f.2, f.5), (s.0, s.1, s.2, s.5));
            let (a, b) = (oct_decode(f.3, f.4), oct_decode(s.3, s.4));
            assert!(angle_deg(a, b) <= 2.0 * COMPACT_NORMAL_MAX_ERR_DEG, "{a:?} {b:?}");
        }
    }

    #[test]
    fn filter_by_hand() {
        let white = Attributes { rgba: [255, 255, 255, 255], normal: [1.0, 0.0, 0.0], material: 3 };
        let black = Attributes { rgba: [0, 0, 0, 0], normal: [0.0, 1.0, 0.0], material: 5 };
        let f = filter_attributes(&[white, black]);
        // Linear mean 0.5 → sRGB 0.7354 → 187.5 → 188; alpha (255 + 0)/2 = 127.5 → 128.
        assert_eq!(f.rgba, [188, 188, 188, 128]);
        let s = std::f32::consts::FRAC_1_SQRT_2;
        assert!((f.normal[0] - s).abs() < 1e-6 && (f.normal[1] - s).abs() < 1e-6 && f.normal[2] == 0.0);
        // Tie between 3 and 5: the first child's material wins.
        assert_eq!(f.material, 3);
        let f = filter_attributes(&[white, black, black]);
        assert_eq!(f.material, 5);
        // Opposite normals cancel: the first child's normal is kept.
        let a = Attributes { normal: [0.0, 0.0, 1.0], ..white };
        let b = Attributes { normal: [0.0, 0.0, -1.0], ..white };
        assert_eq!(filter_attributes(&[a, b]).normal, [0.0, 0.0, 1.0]);
        assert_eq!(filter_attributes(&[a]).rgba, white.rgba);
    }
}
