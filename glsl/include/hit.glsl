// The minimal G-buffer record the trace kernel writes per ray (uvec4: t bits, node,
// child | scale << GBUF_SCALE_SHIFT | face << GBUF_FACE_SHIFT, iterations).
// Rust twin: abi::Hit (pack / unpack).
#ifndef ESVO_HIT_GLSL
#define ESVO_HIT_GLSL
struct GHit { float t; uint node; uint child; uint scale; uint face; uint iter; };

uvec4 pack_hit(float t, uint node, uint child, uint scale, uint face, uint iter) {
    return uvec4(floatBitsToUint(t), node, child | (scale << GBUF_SCALE_SHIFT) | (face << GBUF_FACE_SHIFT), iter);
}

GHit unpack_hit(uvec4 h) {
    return GHit(uintBitsToFloat(h.x), h.y, h.z & 7u, (h.z >> GBUF_SCALE_SHIFT) & 31u, (h.z >> GBUF_FACE_SHIFT) & 7u, h.w);
}

// Outward unit normal of a face code (zero for FACE_NONE); Rust twin: abi::face_normal.
vec3 face_normal(uint face) {
    vec3 n = vec3(0.0);
    if (face < FACE_NONE) n[face >> 1] = (face & 1u) != 0u ? -1.0 : 1.0;
    return n;
}
#endif
