// Shared by the structure kernels (grid_trace, brickmap_trace, vdb_trace, revelles_trace):
// the ray's clip to the octree cube [1,2)^3 with t in [0,1] (the nudge of spec §7.2 S1, as
// the CPU twins do it), the DDA over the cells of a box, and the structures' hit record.
// Rust twins: structures::clip_ray, structures::grid::Dda and render::structures. A kernel
// declares `hits` (uvec4, two per ray) before including this file.
#ifndef ESVO_STRUCTURES_COMMON_GLSL
#define ESVO_STRUCTURES_COMMON_GLSL

// Spec §7.2 S1: a component below 2^-23 in magnitude becomes +-2^-23, sign kept.
vec3 structures_epsilon_fix(vec3 d) {
    const float eps = 1.0 / 8388608.0;
    vec3 r = d;
    for (int a = 0; a < 3; ++a) {
        bool negative = (floatBitsToUint(d[a]) & 0x80000000u) != 0u;
        if (abs(d[a]) < eps) r[a] = negative ? -eps : eps;
    }
    return r;
}

// The t interval of the ray inside [1,2]^3, clamped to [0,1]; false when it misses.
bool structures_clip(vec3 o, vec3 d, out float t0, out float t1) {
    vec3 inv = 1.0 / d;
    vec3 ta = (vec3(1.0) - o) * inv;
    vec3 tb = (vec3(2.0) - o) * inv;
    vec3 lo = min(ta, tb);
    vec3 hi = max(ta, tb);
    t0 = max(max(max(lo.x, lo.y), lo.z), 0.0);
    t1 = min(min(min(hi.x, hi.y), hi.z), 1.0);
    return t0 <= t1;
}

// The hit record of ray i, two uvec4: (t bits, x, y, z), (level | hit << 31, iterations, 0, 0).
void structures_store(uint i, bool hit, float t, uvec3 c, uint level, uint iterations) {
    if (!hit) {
        hits[2u * i] = uvec4(floatBitsToUint(2.0), 0u, 0u, 0u);
        hits[2u * i + 1u] = uvec4(0u, iterations, 0u, 0u);
        return;
    }
    hits[2u * i] = uvec4(floatBitsToUint(t), c);
    hits[2u * i + 1u] = uvec4((level & 0x1Fu) | 0x80000000u, iterations, 0u, 0u);
}

// Axis of the smallest exit t, the lowest on ties (the CPU twins' rule).
int structures_min_axis(vec3 te) {
    if (te.x <= te.y && te.x <= te.z) return 0;
    return te.y <= te.z ? 1 : 2;
}

// Amanatides-Woo stepping over the `dims`^3 cells of edge h of a box with its low corner
// at lo (structures::grid::Dda): the next boundary t is recomputed from the cell each step.
struct Dda {
    vec3 lo;
    float h;
    int dims;
    ivec3 cell;
    float t;  // t at which the walk entered `cell`
};

// Start at t in the cell holding o + t d, clamped into the box (absorbs a start on a face).
Dda dda_start(vec3 o, vec3 d, float t, vec3 lo, float h, int dims) {
    Dda s;
    s.lo = lo;
    s.h = h;
    s.dims = dims;
    s.t = t;
    s.cell = clamp(ivec3(floor((o + t * d - lo) / h)), ivec3(0), ivec3(dims - 1));
    return s;
}

// Step into the next cell along one axis; false once outside the box.
bool dda_advance(inout Dda s, vec3 o, vec3 inv) {
    ivec3 ahead = ivec3(greaterThan(inv, vec3(0.0)));
    vec3 te = (s.lo + vec3(s.cell + ahead) * s.h - o) * inv;
    int a = structures_min_axis(te);
    s.t = te[a];
    s.cell[a] += ahead[a] * 2 - 1;
    return s.cell[a] >= 0 && s.cell[a] < s.dims;
}

// The ray of slot i, nudged, clipped: false (and the slot written as a miss) when it is an
// empty slot or misses the cube.
bool structures_begin(uint i, vec3 o, vec3 raw_d, out vec3 d, out float t0, out float t1) {
    d = structures_epsilon_fix(raw_d);
    t0 = 2.0;
    t1 = 0.0;
    if (raw_d == vec3(0.0) || !structures_clip(o, d, t0, t1)) {
        structures_store(i, false, 2.0, uvec3(0u), 0u, 0u);
        return false;
    }
    return true;
}
#endif
