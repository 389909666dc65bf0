// Attribute fetch for a hit (esvo-format.md §4.6, §5): the palette chain
// page header -> BlockInfo -> AttachInfo -> PaletteNode -> value, on the exact words.
// The including shader defines `uint esvo_word(uint i)`.

#ifndef ESVO_ATTRIB_GLSL
#define ESVO_ATTRIB_GLSL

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
    uint ph = node & ~(PAGE_DWORDS - 1u);
    uint bi = ph + esvo_word(ph);
    if (slot >= esvo_word(bi + 3u)) return 0xFFFFFFFFu;
    uint info = bi + BLOCK_INFO_DWORDS + ATTACH_INFO_DWORDS * slot;
    if (esvo_word(info) != type_wanted) return 0xFFFFFFFFu;
    return bi + esvo_word(info + 1u);
}

// Palette value {colour, raw normal} of child c of descriptor `node`; false when the
// node has no value for that child (the caller falls back to a default).
bool esvo_palette_lookup(uint node, uint c, out uint colour, out uint normal) {
    uint ad = esvo_attach_data(node, ATTACH_SLOT_ATTRIB, ATTACH_TYPE_PALETTE);
    if (ad == 0xFFFFFFFFu) return false;
    uint ph = node & ~(PAGE_DWORDS - 1u);
    uint bi = ph + esvo_word(ph);
    uint bs = bi + esvo_word(bi + 2u);
    uint q = (node - bs) >> 1;
    uint pn = esvo_word(ad + q);
    if (((pn >> c) & 1u) == 0u) return false;
    uint v = ad + (pn >> 8) + 2u * uint(bitCount(pn & 0xFFu & ((1u << c) - 1u)));
    colour = esvo_word(v);
    normal = esvo_word(v + 1u);
    return true;
}

#endif

#ifdef ESVO_FRAME_GLSL
// Albedo (linear) and stored normal of a hit; `fallback_normal` when none is stored.
void fetch_attributes(uint node, uint c, vec3 fallback_normal, out vec3 albedo, out vec3 normal) {
    albedo = vec3(0.8);
    normal = fallback_normal;
    uint colour, raw;
    if (frame.mode.y == 0u && esvo_palette_lookup(node, c, colour, raw)) {
        vec4 srgb = esvo_decode_colour(colour);
        albedo = srgb_to_linear(srgb.rgb);
        normal = esvo_decode_raw_normal(raw);
    }
}
vec3 shading_normal(uint node, uint c, vec3 fallback_normal) {
    vec3 albedo, normal;
    fetch_attributes(node, c, fallback_normal, albedo, normal);
    return normal;
}
#endif
