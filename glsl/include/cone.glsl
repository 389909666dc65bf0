// Cone tracing over the octree as a mip pyramid (docs/CONE.md). CPU twin: esvo::cone,
// written in the same operation order. The including shader provides esvo_word and
// esvo_fault (frame.glsl); a fetch outside the words ends the cone.
//
// Opacity of a voxel from the child masks: a leaf 1, an internal voxel popc(validMask)/8
// of its own descriptor, an empty slot 0. A cone of diameter D samples the voxel with the
// largest edge not above D (and not above the height over the surface's plane), adds its
// opacity front to back (the part of the step within the cone's length), and steps one
// edge on, or across a whole empty cell.
#ifndef ESVO_CONE_GLSL
#define ESVO_CONE_GLSL

#include "descriptor.glsl"

const float CONE_OPAQUE = 0.99;
const float CONE_EXIT_EPS = 1.0 / 1048576.0;

// Axes of the AO cones in the frame (b1, b2, n), and their weights: the cosine-weighted
// solid angle each stands for (the cap within 30 degrees of n, a fifth of the ring).
const vec3 CONE_AO_AXES[CONE_AO_CONES] = vec3[](
    vec3(0.0, 0.0, 1.0),
    vec3(0.8660254, 0.0, 0.5),
    vec3(0.26761657, 0.8236391, 0.5),
    vec3(-0.7006293, 0.50903696, 0.5),
    vec3(-0.7006293, -0.50903696, 0.5),
    vec3(0.26761657, -0.8236391, 0.5));
const float CONE_AO_WEIGHTS[CONE_AO_CONES] = float[](0.25, 0.15, 0.15, 0.15, 0.15, 0.15);

float cone_edge(uint level) {
    return uintBitsToFloat((127u - min(level, S_MAX)) << 23);
}

// Level of the largest voxel edge not above `footprint` (1..S_MAX; S_MAX for <= 0).
uint cone_footprint_level(float footprint) {
    if (!(footprint > 0.0)) return S_MAX;
    int e = int(floatBitsToUint(footprint) >> 23) - 127;
    return uint(clamp(-e, 1, int(S_MAX)));
}

// Opacity of the voxel at `level` on the path of octree point p; empty_level: the level
// of the empty slot reached (0 when the voxel exists).
float cone_sample(vec3 p, uint level, out uint empty_level) {
    empty_level = 0u;
    uvec3 m = floatBitsToUint(p) - 0x3F800000u;
    uint node = frame.root;
    uint last = clamp(level, 1u, S_MAX);
    for (uint l = 1u; l <= last; l++) {
        uint s = S_MAX - l;
        uint c = ((m.x >> s) & 1u) | (((m.y >> s) & 1u) << 1) | (((m.z >> s) & 1u) << 2);
        uint x = esvo_word(node);
        if (((DESC_VALID_MASK(x) >> c) & 1u) == 0u) { empty_level = l; return 0.0; }
        if (((DESC_NON_LEAF_MASK(x) >> c) & 1u) == 0u) return 1.0;
        uint ofs = DESC_CHILD_PTR(x);
        if (DESC_IS_FAR(x)) ofs = esvo_word(node + ofs * 2u);
        uint rank = uint(bitCount(DESC_NON_LEAF_MASK(x) & ((1u << c) - 1u)));
        node = node + (ofs + rank) * 2u;
        if (l == last) return float(bitCount(DESC_VALID_MASK(esvo_word(node)))) / 8.0;
    }
    return 0.0;
}

// Distance along unit d from p to the exit of the cell at `level` holding p.
float cone_cell_exit(vec3 p, vec3 d, uint level) {
    uint sh = S_MAX - clamp(level, 1u, S_MAX);
    float e = cone_edge(level);
    float t = uintBitsToFloat(0x7F800000u);
    for (int k = 0; k < 3; k++) {
        float lo = uintBitsToFloat((floatBitsToUint(p[k]) >> sh) << sh);
        precise float tk = uintBitsToFloat(0x7F800000u);
        if (d[k] > 0.0) tk = (lo + e - p[k]) / d[k];
        else if (d[k] < 0.0) tk = (lo - p[k]) / d[k];
        t = min(t, tk);
    }
    return max(t, 0.0);
}

// Occlusion (0..1) along one cone (apex o, unit axis d, half-angle tangent tan_half,
// `length` long, apex diameter d0); heights are measured over the plane (s, n).
float cone_occlusion(vec3 o, vec3 d, float tan_half, float length, float d0, vec3 s, vec3 n) {
    precise float occ = 0.0;
    precise float t = 0.0;
    for (uint k = 0u; k < CONE_MAX_STEPS; k++) {
        if (t >= length || occ >= CONE_OPAQUE) break;
        precise vec3 p = o + d * t;
        if (any(lessThan(p, vec3(1.0))) || any(greaterThanEqual(p, vec3(2.0)))) break;
        precise float height = (p.x - s.x) * n.x + (p.y - s.y) * n.y + (p.z - s.z) * n.z;
        precise float diameter = d0 + t * (2.0 * tan_half);
        uint level = cone_footprint_level(min(diameter, height));
        uint empty_level;
        float a = cone_sample(p, level, empty_level);
        if (esvo_fault) break;
        // Only the part of the step within the length counts (as for an AO ray).
        float e = cone_edge(level);
        precise float inside = clamp((length - t) / e, 0.0, 1.0);
        occ = occ + (1.0 - occ) * (a * inside);
        t = t + (empty_level > 0u ? cone_cell_exit(p, d, empty_level) + CONE_EXIT_EPS : e);
    }
    return occ;
}

// Axis of AO cone k around unit n (basis b1, b2), mirrored above the face plane f.
vec3 cone_ao_dir(uint k, vec3 n, vec3 b1, vec3 b2, vec3 f) {
    vec3 a = CONE_AO_AXES[k];
    precise vec3 dir = b1 * a.x + b2 * a.y + n * a.z;
    precise float below = dir.x * f.x + dir.y * f.y + dir.z * f.z;
    if (below < 0.0) dir = dir - 2.0 * below * f;
    return dir;
}
#endif
