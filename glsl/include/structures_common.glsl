// Shared by the structure kernels (grid_trace.comp, ...): the ray's clip to the octree cube
// [1,2)^3 with t in [0,1] (the nudge of spec §7.2 S1, as the CPU twins do it) and the
// structures' hit record. Rust twins: structures::clip_ray and render::structures.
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

// The hit record: t bits, x | y << 16, z | hit << 31, iterations.
uvec4 structures_hit(bool hit, float t, uvec3 c, uint iterations) {
    if (!hit) return uvec4(floatBitsToUint(2.0), 0u, 0u, iterations);
    return uvec4(floatBitsToUint(t), (c.x & 0xFFFFu) | (c.y << 16), (c.z & 0xFFFFu) | 0x80000000u, iterations);
}

// Axis of the smallest exit t, the lowest on ties (the CPU twins' rule).
int structures_min_axis(vec3 te) {
    if (te.x <= te.y && te.x <= te.z) return 0;
    return te.y <= te.z ? 1 : 2;
}
#endif
