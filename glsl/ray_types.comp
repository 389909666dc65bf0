#version 460
// variants: binned=BIN_AT_GENERATION
// Secondary rays of the profiler from the primary G-buffer (SPEC.md §8.3), one per
// primary ray, all traced afterwards by trace.comp, by the renderer's one rule
// (sampling.glsl's secondary_frame; CPU twin: profile::rays::secondary_rays_cpu):
//   RAY_SHADOW:  toward the sun, full length;
//   RAY_AO:      cosine hemisphere around the shading normal (sample 0), `ao_length` long;
//   RAY_DIFFUSE: the same direction, full length (a diffuse bounce).
// Pixels without a hit get empty rays (zero direction). The frame block supplies the
// octree (words, attributes, contours) for the shading normal; its other members are unused.
// The `binned` variant writes the rays in `fused` binning order (docs/PROFILING.md): each
// workgroup sorts its rays stably by direction key in shared memory and writes ray i to
// its sorted slot, with perm[slot] = i (CPU twin: render::binning::tile_permutation).
#extension GL_GOOGLE_include_directive : require

layout(local_size_x = WORKGROUP_SIZE) in;

layout(push_constant) uniform Push {
    vec3 sun_dir;    // unit vector toward the sun
    uint ray_count;
    uint ray_type;   // RAY_SHADOW, RAY_AO or RAY_DIFFUSE
    uint seed;
    float ao_length; // AO ray length in octree units
    uint dir_res;    // `binned`: direction bins per side (power of two); also rounds the block to 32 bytes
} pc;

#include "frame.glsl"
#include "attrib.glsl"
#include "sampling.glsl"

layout(std430, binding = 1) readonly buffer Primary { Ray primary_rays[]; };
layout(std430, binding = 2) readonly buffer PrimaryHits { uvec4 primary_hits[]; };
layout(std430, binding = 3) writeonly buffer Out { Ray out_rays[]; };

Ray secondary_ray(uint i) {
    GHit h = unpack_hit(primary_hits[i]);
    Ray r = primary_rays[i];
    if (h.t > 1.0 || r.dir_sz.xyz == vec3(0.0)) return RAY_EMPTY;
    vec3 n_face = face_normal(h.face);
    bool on_contour;
    vec3 n = shading_normal(h.node, h.child, n_face, on_contour);
    bool internal = ((DESC_NON_LEAF_MASK(esvo_word(h.node)) >> h.child) & 1u) != 0u;
    SecondaryFrame f = secondary_frame(r.origin_sz.xyz, r.dir_sz.xyz, h.t, h.scale, h.face, internal, n, on_contour);
    if (pc.ray_type == RAY_SHADOW) return Ray(vec4(f.origin, 0.0), vec4(pc.sun_dir * SECONDARY_FULL_LENGTH, 0.0));
    vec3 dir = secondary_hemisphere(f, sample_bits(i, 0u, pc.seed));
    float len = pc.ray_type == RAY_AO ? pc.ao_length : SECONDARY_FULL_LENGTH;
    return Ray(vec4(f.origin, 0.0), vec4(dir * len, 0.0));
}

#ifdef BIN_AT_GENERATION
#include "binning.glsl"
layout(std430, binding = 4) writeonly buffer Perm { uint perm[]; };
shared uint wg_keys[WORKGROUP_SIZE];

// 1-D dispatch: workgroup w holds rays [w * WORKGROUP_SIZE, (w + 1) * WORKGROUP_SIZE).
void main() {
    uint t = gl_LocalInvocationID.x;
    uint i = gl_GlobalInvocationID.x;
    bool live = i < pc.ray_count;
    Ray ray = live ? secondary_ray(i) : RAY_EMPTY;
    uint res = max(pc.dir_res, 1u);
    uint key_bits = 1u + 2u * uint(findLSB(res));
    // Slots past the buffer sort after everything (the twin's last tile is short).
    wg_keys[t] = live ? bin_ray_key(ray.origin_sz.xyz, ray.dir_sz.xyz, BIN_MODE_TILE, res, key_bits) : 0xFFFFFFFFu;
    barrier();
    if (!live) return;
    uint key = wg_keys[t];
    uint rank = 0u;
    for (uint j = 0u; j < WORKGROUP_SIZE; j++) {
        uint k = wg_keys[j];
        rank += (k < key || (k == key && j < t)) ? 1u : 0u;
    }
    uint slot = min(i - t + rank, pc.ray_count - 1u);
    out_rays[slot] = ray;
    perm[slot] = i;
}
#else
void main() {
    uint i = gl_GlobalInvocationID.y * (gl_NumWorkGroups.x * WORKGROUP_SIZE) + gl_GlobalInvocationID.x;
    if (i >= pc.ray_count) return;
    out_rays[i] = secondary_ray(i);
}
#endif
