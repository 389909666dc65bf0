#version 460
// variants: contours=ESVO_CONTOURS
// variants: unbin=ESVO_UNBIN; contours_unbin=ESVO_CONTOURS,ESVO_UNBIN
// variants: profile=ESVO_PROFILE; profile_contours=ESVO_PROFILE,ESVO_CONTOURS; profile_clock=ESVO_PROFILE,ESVO_CLOCK; profile_contours_clock=ESVO_PROFILE,ESVO_CONTOURS,ESVO_CLOCK
// Trace a buffer of rays through the octree (SPEC.md §7). Every ray type goes
// through this kernel; the ray order (binning) is the caller's. The `contours` variant is
// selected for octrees that carry contours.
#extension GL_EXT_buffer_reference : require
#extension GL_EXT_buffer_reference_uvec2 : require
#extension GL_GOOGLE_include_directive : require

layout(local_size_x = WORKGROUP_SIZE) in;

layout(buffer_reference, std430, buffer_reference_align = 4) readonly buffer Words { uint w[]; };

layout(push_constant) uniform Push {
    uvec2 words_addr;   // device address of the node buffer (8 KiB aligned, §4.8)
    uint root;          // dword index of the root descriptor
    uint ray_count;
    uint word_count;    // dwords in the node buffer: every fetch is checked against it
    uint pad0;          // std430 rounds the block up to 24 bytes (uvec2 alignment)
} pc;

#include "ray.glsl"
#include "hit.glsl"

layout(std430, binding = 0) readonly buffer Rays { Ray rays[]; };
layout(std430, binding = 1) writeonly buffer Hits { uvec4 hits[]; };

// Set by a fetch outside the node words (which then reads 0): the ray ends as a miss.
bool esvo_fault = false;
uint esvo_word(uint i) {
    if (i >= pc.word_count) { esvo_fault = true; return 0u; }
    return Words(pc.words_addr).w[i];
}

#ifdef ESVO_UNBIN
// `unbin` variants: the rays come in a binned order and hit i is written to its original
// ray perm[i] (the scatter back fused into the result write).
layout(std430, binding = 2) readonly buffer Perm { uint perm[]; };
#endif

#ifdef ESVO_PROFILE
// Profiling variants only (src/profile): divergence counters in binding 2.
#include "counters.glsl"
#endif

#include "raycast.glsl"

void main() {
    // 2-D grid of workgroups: large ray buffers exceed the x limit of one dispatch.
    uint i = (gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x) * WORKGROUP_SIZE + gl_LocalInvocationID.x;
    if (i >= pc.ray_count) return;
    Ray ray = rays[i];
    uint dst = i;
#ifdef ESVO_UNBIN
    // A bad permutation entry overwrites a record but never leaves the buffer.
    dst = perm[i] < pc.ray_count ? perm[i] : i;
#endif
    // A zero direction marks an empty slot (a pixel without a hit, a thread past the image).
    if (ray.dir_sz.xyz == vec3(0.0)) {
        hits[dst] = pack_hit(2.0, 0u, 0u, 31u, FACE_NONE, 0u);
        return;
    }
#ifdef ESVO_PROFILE
    ESVO_CLOCK_BEGIN();
#endif
    CastResult r = esvo_cast(ray.origin_sz.xyz, ray.dir_sz.xyz, ray.origin_sz.w, ray.dir_sz.w, pc.root);
#ifdef ESVO_PROFILE
    ESVO_CLOCK_END();
#endif
    // The minimal G-buffer record: t, leaf reference (node, child), scale, face, iterations.
    hits[dst] = pack_hit(r.t, r.node, r.child, uint(min(r.scale, 31)), r.face, r.iter);
}
