#version 460
// First hit of each ray in a two-level brickmap (structures::brickmap): a DDA over the top
// grid of brick indices and, inside each present brick, a DDA over its 8^3 bitmask cells.
// The CPU twin is Brickmap::cast (f64); this walk is f32 with the same start cells,
// boundaries and tie rule. Every index is checked: a fault reads as an empty cell.
#extension GL_GOOGLE_include_directive : require

layout(local_size_x = WORKGROUP_SIZE) in;

layout(push_constant) uniform Push {
    uint ray_count;
    uint depth;           // levels of the voxel grid (1..16)
    uint top_count;       // entries of the top grid
    uint brick_count;     // bricks (16 words each)
    uint max_iterations;  // cap of top and brick steps together
} pc;

#include "ray.glsl"

layout(std430, binding = 0) readonly buffer Rays { Ray rays[]; };
layout(std430, binding = 1) writeonly buffer Hits { uvec4 hits[]; };
layout(std430, binding = 2) readonly buffer Top { uint top[]; };
layout(std430, binding = 3) readonly buffer Bricks { uint bricks[]; };

#include "structures_common.glsl"

const uint HARD_CAP = 3u << 16;
const uint EMPTY = 0xFFFFFFFFu;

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
    int top_n = max(1, n / 8);
    float h = 1.0 / float(n);
    float brick_h = h * 8.0;
    vec3 inv = 1.0 / d;
    Dda outer = dda_start(o, d, t0, vec3(1.0), brick_h, top_n);
    uint cap = min(pc.max_iterations, HARD_CAP);
    uint iterations = 0u;
    while (outer.t <= t1) {
        iterations++;
        if (iterations > cap) break;
        uvec3 b = uvec3(outer.cell);
        uint ti = b.x + uint(top_n) * (b.y + uint(top_n) * b.z);
        uint bi = ti < pc.top_count ? top[ti] : EMPTY;
        if (bi != EMPTY && bi < pc.brick_count) {
            Dda inner = dda_start(o, d, outer.t, vec3(1.0) + vec3(b) * brick_h, h, min(n, 8));
            while (inner.t <= t1) {
                iterations++;
                if (iterations > cap) break;
                uvec3 l = uvec3(inner.cell);
                uint bit = l.x + 8u * (l.y + 8u * l.z);
                if ((bricks[bi * 16u + (bit >> 5)] >> (bit & 31u) & 1u) != 0u) {
                    structures_store(i, true, inner.t, b * 8u + l, pc.depth, iterations);
                    return;
                }
                if (!dda_advance(inner, o, inv)) break;
            }
            if (iterations > cap) break;
        }
        if (!dda_advance(outer, o, inv)) break;
    }
    structures_store(i, false, 2.0, uvec3(0u), 0u, iterations);
}
