// The 6-byte compact record [Y, Co, Cg, oct u, oct v, material] (docs/FORMAT.md §3.4.1).
// CPU twin: format::attrib::decode_compact6.

#ifndef ESVO_COMPACT6_GLSL
#define ESVO_COMPACT6_GLSL

// Colour (sRGB 0..1) and unit normal of a record whose bytes 0..3 are `lo` and bytes 4..5
// the low half of `hi` (little-endian).
void esvo_decode_compact6(uint lo, uint hi, out vec3 srgb, out vec3 normal) {
    // YCoCg 8:8:8 in exact integer arithmetic: channels are
    // (254*Y ± 255*(Co-128) ± 255*(Cg-128)) / 254, rounded half away from zero.
    int y = 254 * int(lo & 0xFFu);
    int co = 255 * (int((lo >> 8) & 0xFFu) - 128);
    int cg = 255 * (int((lo >> 16) & 0xFFu) - 128);
    ivec3 v = ivec3(y + co - cg, y + cg, y - co - cg);
    ivec3 q = ivec3(greaterThanEqual(v, ivec3(0))) * 2 - 1; // sign, 0 counts as positive
    srgb = vec3(clamp(q * ((2 * abs(v) + 254) / 508), 0, 255)) / 255.0;
    // Octahedral 8+8.
    vec2 p = vec2(float(lo >> 24), float(hi & 0xFFu)) * (2.0 / 255.0) - 1.0;
    float z = 1.0 - abs(p.x) - abs(p.y);
    if (z < 0.0) p = vec2((1.0 - abs(p.y)) * (p.x >= 0.0 ? 1.0 : -1.0), (1.0 - abs(p.x)) * (p.y >= 0.0 ? 1.0 : -1.0));
    vec3 n = vec3(p, z);
    float d = dot(n, n);
    normal = d > 1e-30 ? n * (1.0 / sqrt(d)) : vec3(0.0, 0.0, 1.0);
}

#endif
