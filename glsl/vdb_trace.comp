#version 460
// First hit of each ray in a VDB-style 5-4-3 tree (structures::vdb): a DDA over the root
// table, and inside each present node a DDA over its children (32^3 upper, 16^3 lower,
// 8^3 leaf bits), descending into the present ones. The CPU twin is Vdb::cast (f64); this
// walk is f32 with the same start cells, boundaries and tie rule. Every table index is
// checked: a fault reads as an absent child.
#extension GL_GOOGLE_include_directive : require

layout(local_size_x = WORKGROUP_SIZE) in;

layout(push_constant) uniform Push {
    uint ray_count;
    uint depth;           // levels of the voxel grid (1..16)
    uint root_count;      // entries of the root table
    uint upper_count;     // entries of the upper tables (32768 per node)
    uint lower_count;     // entries of the lower tables (4096 per node)
    uint leaf_count;      // leaves (16 words each)
    uint max_iterations;  // cap of the steps of every level together
} pc;

#include "ray.glsl"

layout(std430, binding = 0) readonly buffer Rays { Ray rays[]; };
layout(std430, binding = 1) writeonly buffer Hits { uvec4 hits[]; };
layout(std430, binding = 2) readonly buffer Root { uint root_table[]; };
layout(std430, binding = 3) readonly buffer Upper { uint upper_table[]; };
layout(std430, binding = 4) readonly buffer Lower { uint lower_table[]; };
layout(std430, binding = 5) readonly buffer Leaves { uint leaves[]; };

#include "structures_common.glsl"

const uint HARD_CAP = 3u << 16;
const uint EMPTY = 0xFFFFFFFFu;

uint fetch_upper(uint k) { return k < pc.upper_count ? upper_table[k] : EMPTY; }
uint fetch_lower(uint k) { return k < pc.lower_count ? lower_table[k] : EMPTY; }

// Table index of a child cell inside a node with 2^bits children per axis.
uint child_index(ivec3 c, int bits) {
    return uint(c.x | c.y << bits | c.z << (2 * bits));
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
    int root_n = max(n >> 12, 1);
    float h = 1.0 / float(n);
    // Children per axis inside the grid at each level (small grids use the low corner).
    int dims_u = min(max(n >> 7, 1), 32);
    int dims_l = min(max(n >> 3, 1), 16);
    int dims_f = min(n, 8);
    vec3 inv = 1.0 / d;
    uint cap = min(pc.max_iterations, HARD_CAP);
    uint iterations = 0u;
    bool capped = false;
    Dda rw = dda_start(o, d, t0, vec3(1.0), h * 4096.0, root_n);
    while (!capped && rw.t <= t1) {
        if (++iterations > cap) { capped = true; break; }
        uint ri = uint(rw.cell.x + root_n * (rw.cell.y + root_n * rw.cell.z));
        uint u = ri < pc.root_count ? root_table[ri] : EMPTY;
        if (u != EMPTY) {
            vec3 lo_u = vec3(1.0) + vec3(rw.cell) * (h * 4096.0);
            Dda uw = dda_start(o, d, rw.t, lo_u, h * 128.0, dims_u);
            while (uw.t <= t1) {
                if (++iterations > cap) { capped = true; break; }
                uint l = fetch_upper(u * 32768u + child_index(uw.cell, 5));
                if (l != EMPTY) {
                    vec3 lo_l = lo_u + vec3(uw.cell) * (h * 128.0);
                    Dda lw = dda_start(o, d, uw.t, lo_l, h * 8.0, dims_l);
                    while (lw.t <= t1) {
                        if (++iterations > cap) { capped = true; break; }
                        uint f = fetch_lower(l * 4096u + child_index(lw.cell, 4));
                        if (f != EMPTY && f < pc.leaf_count) {
                            vec3 lo_f = lo_l + vec3(lw.cell) * (h * 8.0);
                            Dda vw = dda_start(o, d, lw.t, lo_f, h, dims_f);
                            while (vw.t <= t1) {
                                if (++iterations > cap) { capped = true; break; }
                                uint bit = child_index(vw.cell, 3);
                                if ((leaves[f * 16u + (bit >> 5)] >> (bit & 31u) & 1u) != 0u) {
                                    ivec3 v = rw.cell << 12 | uw.cell << 7 | lw.cell << 3 | vw.cell;
                                    structures_store(i, true, vw.t, uvec3(v), pc.depth, iterations);
                                    return;
                                }
                                if (!dda_advance(vw, o, inv)) break;
                            }
                            if (capped) break;
                        }
                        if (!dda_advance(lw, o, inv)) break;
                    }
                    if (capped) break;
                }
                if (!dda_advance(uw, o, inv)) break;
            }
            if (capped) break;
        }
        if (!dda_advance(rw, o, inv)) break;
    }
    structures_store(i, false, 2.0, uvec3(0u), 0u, iterations);
}
