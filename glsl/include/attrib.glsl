// Attribute fetch for a hit (SPEC.md §4.6, §5): the palette chain
// page header -> BlockInfo -> AttachInfo -> PaletteNode -> value, on the exact words.
// The including shader defines `uint esvo_word(uint i)`, which reads 0 outside the node
// words, so malformed pointers give wrong attributes, never an out-of-range read.

#ifndef ESVO_ATTRIB_GLSL
#define ESVO_ATTRIB_GLSL

#include "descriptor.glsl"

// Colour word: R in bits 7..0, G 15..8, B 23..16, A 31..24 (§5.2), as 0..1 floats.
vec4 esvo_decode_colour(uint w) {
    return vec4(float(w & 0xFFu), float((w >> 8) & 0xFFu), float((w >> 16) & 0xFFu), float(w >> 24)) / 255.0;
}

vec3 srgb_to_linear(vec3 c) {
    return mix(c / 12.92, pow((c + 0.055) / 1.055, vec3(2.4)), greaterThan(c, vec3(0.04045)));
}

// Raw 32-bit normal (§5.3), decoded exactly and then normalised.
vec3 esvo_decode_raw_normal(uint w) {
    float t = float((int(w) >> 31) ^ 0x7FFFFFFF);
    float u = float(int(w << 3));
    float v = float(int(w << 18));
    vec3 n = vec3(t, u, v);
    if ((w & 0x20000000u) != 0u) n = vec3(v, t, u);
    else if ((w & 0x40000000u) != 0u) n = vec3(u, v, t);
    return normalize(n);
}

// Data start of attachment slot `slot` of the block that holds descriptor `node`, or
// 0xFFFFFFFF when the slot is void or absent. Offsets are signed; uint addition wraps.
uint esvo_attach_data(uint node, uint slot, uint type_wanted) {
    uint ph = PAGE_HEADER(node);
    uint bi = ph + esvo_word(ph + PAGE_HEADER_INFO_PTR);
    if (slot >= esvo_word(bi + BLOCK_INFO_NUM_ATTACH)) return 0xFFFFFFFFu;
    uint info = ATTACH_INFO(bi, slot);
    if (esvo_word(info + ATTACH_INFO_TYPE) != type_wanted) return 0xFFFFFFFFu;
    return bi + esvo_word(info + ATTACH_INFO_PTR);
}

// Palette value {colour, raw normal} of child c of descriptor `node`; false when the
// node has no value for that child (the caller falls back to a default).
bool esvo_palette_lookup(uint node, uint c, out uint colour, out uint normal) {
    uint ad = esvo_attach_data(node, ATTACH_SLOT_ATTRIB, ATTACH_TYPE_PALETTE);
    if (ad == 0xFFFFFFFFu) return false;
    uint ph = PAGE_HEADER(node);
    uint bi = ph + esvo_word(ph + PAGE_HEADER_INFO_PTR);
    uint bs = bi + esvo_word(bi + BLOCK_INFO_BLOCK_PTR);
    uint q = (node - bs) >> 1;
    uint pn = esvo_word(ad + q);
    if (((pn >> c) & 1u) == 0u) return false;
    uint v = ad + PALETTE_PTR(pn) + PALETTE_VALUE_DWORDS * uint(bitCount(PALETTE_MASK(pn) & ((1u << c) - 1u)));
    colour = esvo_word(v);
    normal = esvo_word(v + 1u);
    return true;
}

#endif

#ifdef ESVO_FRAME_GLSL
#include "compact6.glsl"

// The compact attribute modes: two parallel arrays reached by address (frame block): the
// base index of each qword slot's descriptor and the packed 5-byte (or, in
// ATTRIB_COMPACT6, 6-byte) records, read as words.
layout(buffer_reference, std430, buffer_reference_align = 4) readonly buffer CompactWords { uint w[]; };

bool esvo_compact_record(uint idx, out vec3 srgb, out vec3 normal);

// Record of child c of descriptor `node`: records[base[node/2] + popc(valid & ((1<<c)-1))]
// (CPU twin: format::octree::CompactAttributes). Colour as sRGB 0..1, unit normal.
bool esvo_compact_lookup(uint node, uint c, out vec3 srgb, out vec3 normal) {
    uint valid = DESC_VALID_MASK(esvo_word(node));
    if (((valid >> c) & 1u) == 0u || (node >> 1) >= frame.compact_base_count) return false;
    uint base = CompactWords(frame.compact_base_addr).w[node >> 1];
    if (base == 0xFFFFFFFFu) return false;
    return esvo_compact_record(base + uint(bitCount(valid & ((1u << c) - 1u))), srgb, normal);
}

// Colour (sRGB 0..1) and unit normal of record `idx` of the record array (also the leaf
// attributes of an SVDAG scene); false past its end.
bool esvo_compact_record(uint idx, out vec3 srgb, out vec3 normal) {
    // The record array carries a word of slack, so both words of a record in range exist.
    if (idx >= frame.compact_record_count) return false;
    bool six = frame.attribute_mode == ATTRIB_COMPACT6;
    uint byte0 = idx * (six ? 6u : COMPACT_RECORD_BYTES);
    uint w0 = CompactWords(frame.compact_records_addr).w[byte0 >> 2];
    uint w1 = CompactWords(frame.compact_records_addr).w[(byte0 >> 2) + 1u];
    uint sh = (byte0 & 3u) * 8u;
    if (six) {
        // A 6-byte record starts at byte 0 or 2 of a word: bytes 0..3, then bytes 4..5.
        esvo_decode_compact6(sh == 0u ? w0 : ((w0 >> sh) | (w1 << (32u - sh))), w1 >> sh, srgb, normal);
        return true;
    }
    // Bits 0..31 of the record (Y 8, Co 6, Cg 6, oct u 6, oct v 6); the material byte is unused here.
    uint r = sh == 0u ? w0 : ((w0 >> sh) | (w1 << (32u - sh)));
    // YCoCg 8:6:6 in exact integer arithmetic (format::attrib::ycocg_decode): channels are
    // (62*Y ± 255*(Co-32) ± 255*(Cg-32)) / 62, rounded half away from zero.
    int y = 62 * int(r & 0xFFu);
    int co = 255 * (int((r >> 8) & 63u) - 32);
    int cg = 255 * (int((r >> 14) & 63u) - 32);
    ivec3 v = ivec3(y + co - cg, y + cg, y - co - cg);
    ivec3 q = ivec3(greaterThanEqual(v, ivec3(0))) * 2 - 1; // sign, 0 counts as positive
    vec3 rgb = vec3(clamp(q * ((2 * abs(v) + 62) / 124), 0, 255));
    srgb = rgb / 255.0;
    // Octahedral 6+6 (format::attrib::oct_decode).
    vec2 p = vec2(float((r >> 20) & 63u), float((r >> 26) & 63u)) * (2.0 / 63.0) - 1.0;
    float z = 1.0 - abs(p.x) - abs(p.y);
    if (z < 0.0) p = vec2((1.0 - abs(p.y)) * (p.x >= 0.0 ? 1.0 : -1.0), (1.0 - abs(p.x)) * (p.y >= 0.0 ? 1.0 : -1.0));
    vec3 n = vec3(p, z);
    float d = dot(n, n);
    normal = d > 1e-30 ? n * (1.0 / sqrt(d)) : vec3(0.0, 0.0, 1.0);
    return true;
}

// Unnormalised normal of child c's contour (§6.2: shift the whole word), or vec3(0) when
// the child has none. Only called when the octree has contours (y is 0 otherwise, but
// readers must not rely on that, §2.2).
vec3 esvo_contour_normal(uint node, uint c) {
    uint y = esvo_word(node + 1u);
    uint m = y << (7u - c);
    if ((m & 0x80u) == 0u) return vec3(0.0);
    uint w = esvo_word(node + DESC_CONTOUR_PTR(y) + uint(bitCount(m & 0x7Fu)));
    return vec3(float(int(w << 14u)), float(int(w << 20u)), float(int(w << 26u)));
}

// Albedo (linear) and normal of a hit: the contour's normal where the voxel has a contour
// (the plane the hit lies on; a slab has two sides, so its normal is turned to agree with
// the stored one), else the stored one; `fallback_normal` and grey when nothing is stored.
// Returns whether the normal is a contour's.
bool fetch_attributes(uint node, uint c, vec3 fallback_normal, out vec3 albedo, out vec3 normal) {
    albedo = vec3(0.8);
    normal = fallback_normal;
    if (frame.attribute_mode == ATTRIB_PALETTE) {
        uint colour, raw;
        if (esvo_palette_lookup(node, c, colour, raw)) {
            albedo = srgb_to_linear(esvo_decode_colour(colour).rgb);
            normal = esvo_decode_raw_normal(raw);
        }
    } else {
        vec3 srgb, n;
        if (esvo_compact_lookup(node, c, srgb, n)) {
            albedo = srgb_to_linear(srgb);
            normal = n;
        }
    }
    if (frame.contours != 0u) {
        vec3 cn = esvo_contour_normal(node, c);
        if (cn != vec3(0.0)) {
            normal = normalize(dot(cn, normal) < 0.0 ? -cn : cn);
            return true;
        }
    }
    return false;
}
vec3 shading_normal(uint node, uint c, vec3 fallback_normal, out bool on_contour) {
    vec3 albedo, normal;
    on_contour = fetch_attributes(node, c, fallback_normal, albedo, normal);
    return normal;
}
#endif
