// Per-frame parameters shared by the raygen, secondary and shade kernels (std140).
// Rust twin: render::params::FrameParams (#[repr(C)], same field order).
#ifndef ESVO_FRAME_GLSL
#define ESVO_FRAME_GLSL
#extension GL_EXT_buffer_reference : require
#extension GL_EXT_buffer_reference_uvec2 : require

layout(std140, binding = 0) uniform Frame {
    vec4 origin;        // xyz: eye in octree space
    vec4 forward;       // xyz: centre ray direction (t = 1 is `reach` world units); w: dir_sz
    vec4 right;         // xyz: per unit of normalised x; w: reach (world units per unit t)
    vec4 up;            // xyz: per unit of normalised y; w: cube size (world units per octree unit)
    vec4 sun_dir;       // xyz: unit vector toward the sun; w: sun intensity
    vec4 sun_colour;    // xyz: linear colour
    vec4 sky_colour;    // xyz: zenith colour; w: ambient intensity
    vec4 ground_colour; // xyz: horizon/ground colour; w: AO ray length (octree units)
    uvec4 size;         // x: width, y: height, z: primary ray count, w: AO rays per pixel
    uvec4 mode;         // x: shading mode, y: attribute mode, z: frame seed, w: root dword
    uvec4 words_addr;   // xy: node buffer address; zw: compact base array address
    uvec4 records_addr; // xy: compact record array address; z: beam pass on (1) / off (0); w: contours on (1)
    uvec4 bounds;       // x: node words; y: compact base entries; z: compact records (every fetch is checked against them)
} frame;

#define SHADING_FULL 0u
#define SHADING_ALBEDO 1u
#define SHADING_NORMAL 2u
#define SHADING_DEPTH 3u
#define SHADING_ITERATIONS 4u

layout(buffer_reference, std430, buffer_reference_align = 4) readonly buffer Words { uint w[]; };
// Set by a fetch outside the node words (which then reads 0): the ray ends as a miss.
bool esvo_fault = false;
uint esvo_word(uint i) {
    if (i >= frame.bounds.x) { esvo_fault = true; return 0u; }
    return Words(frame.words_addr.xy).w[i];
}

struct Ray { vec4 origin_sz; vec4 dir_sz; };

// Decoded G-buffer record written by trace.comp.
struct GHit { float t; uint node; uint child; uint scale; uint face; uint iter; };
GHit unpack_hit(uvec4 h) {
    return GHit(uintBitsToFloat(h.x), h.y, h.z & 7u, (h.z >> GBUF_SCALE_SHIFT) & 31u, (h.z >> GBUF_FACE_SHIFT) & 7u, h.w);
}

vec3 face_normal(uint face) {
    vec3 n = vec3(0.0);
    if (face < 6u) n[face >> 1] = (face & 1u) != 0u ? -1.0 : 1.0;
    return n;
}

// Small integer hash (lowbias32) for per-pixel sample sequences; CPU twin: render::shade::hash_u32.
uint hash_u32(uint x) {
    x ^= x >> 16; x *= 0x7feb352du;
    x ^= x >> 15; x *= 0x846ca68bu;
    x ^= x >> 16;
    return x;
}
#endif
