#version 460
// First hit of each ray in a dense bit grid (structures::grid): the Amanatides-Woo DDA over
// the 2^depth^3 cells of [1,2)^3, one bit per leaf, x fastest. The CPU twin is
// DenseGrid::cast (f64); this walk is f32, with the same start cell, the same boundary
// recomputed from the cell each step and the same tie rule (the lowest axis steps).
#extension GL_GOOGLE_include_directive : require

layout(local_size_x = WORKGROUP_SIZE) in;

layout(push_constant) uniform Push {
    uint ray_count;
    uint depth;           // levels: 2^depth cells per axis (1..16)
    uint word_count;      // 32-bit words of the bit grid: every fetch is checked against it
    uint max_iterations;  // the walk's cap (a ray crosses at most 3 * 2^depth cells)
} pc;

#include "ray.glsl"

layout(std430, binding = 0) readonly buffer Rays { Ray rays[]; };
layout(std430, binding = 1) writeonly buffer Hits { uvec4 hits[]; };
layout(std430, binding = 2) readonly buffer Grid { uint bits[]; };

#include "structures_common.glsl"

// The cap of the largest grid (depth 16), whatever the push constant says.
const uint HARD_CAP = 3u << 16;

bool occupied(ivec3 c, int n) {
    uint i = uint(c.x) + uint(n) * (uint(c.y) + uint(n) * uint(c.z));
    uint w = i >> 5;
    if (w >= pc.word_count) return false;
    return (bits[w] >> (i & 31u) & 1u) != 0u;
}

void main() {
    uint i = (gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x) * WORKGROUP_SIZE + gl_LocalInvocationID.x;
    if (i >= pc.ray_count) return;
    Ray ray = rays[i];
    vec3 o = ray.origin_sz.xyz;
    vec3 d;
    float t0, t1;
    if (pc.depth < 1u || pc.depth > 16u) {
        structures_store(i, false, 2.0, uvec3(0u), 0u, 0u);
        return;
    }
    if (!structures_begin(i, o, ray.dir_sz.xyz, d, t0, t1)) return;
    int n = 1 << pc.depth;
    vec3 inv = 1.0 / d;
    Dda walk = dda_start(o, d, t0, vec3(1.0), 1.0 / float(n), n);
    uint cap = min(pc.max_iterations, HARD_CAP);
    uint iterations = 0u;
    while (walk.t <= t1) {
        iterations++;
        if (iterations > cap) break;
        if (occupied(walk.cell, n)) {
            structures_store(i, true, walk.t, uvec3(walk.cell), pc.depth, iterations);
            return;
        }
        if (!dda_advance(walk, o, inv)) break;
    }
    structures_store(i, false, 2.0, uvec3(0u), 0u, iterations);
}
