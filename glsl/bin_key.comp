#version 460
// Binning stage 1 (docs/PROFILING.md): one sort key per ray, and the identity index.
// CPU twin: esvo::render::binning::ray_key. Keys:
//   octant:    3-bit direction sign key;
//   direction: octahedral direction bin (res x res);
//   sort:      direction bin above an origin Morton code (BIN_MORTON_BITS per axis);
// an empty ray (zero direction) gets the all-ones key of `key_bits`, so it sorts last.
#extension GL_GOOGLE_include_directive : require

layout(local_size_x = BIN_WORKGROUP) in;

layout(push_constant) uniform Push {
    uint ray_count;
    uint mode;       // BIN_MODE_* (tile: the direction key)
    uint dir_res;    // direction bins per side (power of two, <= BIN_MAX_DIR_RES)
    uint key_bits;   // width of the key including the empty-ray bit
} pc;

#include "ray.glsl"
layout(std430, binding = 0) readonly buffer Rays { Ray rays[]; };
layout(std430, binding = 1) writeonly buffer Keys { uint keys[]; };
layout(std430, binding = 2) writeonly buffer Indices { uint indices[]; };

#include "binning.glsl"

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= pc.ray_count) return;
    Ray r = rays[i];
    keys[i] = bin_ray_key(r.origin_sz.xyz, r.dir_sz.xyz, pc.mode, pc.dir_res, pc.key_bits);
    indices[i] = i;
}
