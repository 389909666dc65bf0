#version 460
// variants: packed=ESVO_DAG_PACKED
// Trace a buffer of rays through an SVDAG (SPEC.md §11): the ESVO loop of trace.comp with
// DAG node fetches (include/dag_raycast.glsl). Writes the same G-buffer record as
// trace.comp, with `node` = the leaf index of the hit voxel (its first leaf for a voxel
// above the leaves), so that shading reads the flat attribute arrays directly. The
// `packed` variant reads the GPU layout of SPEC.md §11.6 (child masks in the pointers).
#extension GL_EXT_buffer_reference : require
#extension GL_EXT_buffer_reference_uvec2 : require
#extension GL_GOOGLE_include_directive : require

layout(local_size_x = WORKGROUP_SIZE) in;

layout(buffer_reference, std430, buffer_reference_align = 4) readonly buffer Words { uint w[]; };

layout(push_constant) uniform Push {
    uvec2 words_addr;   // device address of the DAG words
    uint root;          // word index of the root node
    uint ray_count;
    uint word_count;    // words of the DAG: every fetch is checked against it
    uint depth;         // levels below the root (DAG_MIN_DEPTH..S_MAX)
} pc;

#include "ray.glsl"
#include "hit.glsl"

layout(std430, binding = 0) readonly buffer Rays { Ray rays[]; };
layout(std430, binding = 1) writeonly buffer Hits { uvec4 hits[]; };

// Set by a fetch outside the words (which then reads 0): the ray ends as a miss.
bool esvo_fault = false;
uint esvo_word(uint i) {
    if (i >= pc.word_count) { esvo_fault = true; return 0u; }
    return Words(pc.words_addr).w[i];
}

#include "dag_raycast.glsl"

void main() {
    uint i = (gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x) * WORKGROUP_SIZE + gl_LocalInvocationID.x;
    if (i >= pc.ray_count) return;
    Ray ray = rays[i];
    // A zero direction marks an empty slot.
    if (ray.dir_sz.xyz == vec3(0.0)) {
        hits[i] = pack_hit(2.0, 0u, 0u, 31u, FACE_NONE, 0u);
        return;
    }
    DagCastResult r = dag_cast(ray.origin_sz.xyz, ray.dir_sz.xyz, ray.origin_sz.w, ray.dir_sz.w, pc.root, int(min(pc.depth, 31u)));
    hits[i] = pack_hit(r.t, r.leaf, r.child, uint(min(r.scale, 31)), r.face, r.iter);
}
