#version 460
// variants: contours=ESVO_CONTOURS
// The paged ray cast (docs/STREAMING.md): trace.comp over a pool of resident blocks. A
// far pointer resolves through the page table (include/paging.glsl); a ray that needs an
// absent block ends on the deepest resident voxel of its path (a hit, shaded with that
// voxel's filtered attributes) and requests the block in the feedback buffer: each block
// once per frame (an atomic bitset), at most `feedback_capacity` ids, the rest counted.
#extension GL_EXT_buffer_reference : require
#extension GL_EXT_buffer_reference_uvec2 : require
#extension GL_GOOGLE_include_directive : require

layout(local_size_x = WORKGROUP_SIZE) in;

layout(buffer_reference, std430, buffer_reference_align = 4) readonly buffer Words { uint w[]; };

layout(push_constant) uniform Push {
    uvec2 words_addr;       // device address of the pool (8 KiB aligned, §4.8)
    uint root;              // virtual dword of the root descriptor
    uint ray_count;
    uint word_count;        // dwords in the pool: every fetch is checked against it
    uint page_count;        // entries of the page table (virtual pages)
    uint pool_pages;        // entries of the reverse table (physical pages)
    uint block_count;       // blocks of the file: bounds of the bitset and the counts
    uint feedback_capacity; // block ids the feedback list holds
    uint pad0;
} pc;

#include "ray.glsl"
#include "hit.glsl"

layout(std430, binding = 0) readonly buffer Rays { Ray rays[]; };
layout(std430, binding = 1) writeonly buffer Hits { uvec4 hits[]; };
layout(std430, binding = 2) readonly buffer Table { uint table[]; };
layout(std430, binding = 3) readonly buffer Reverse { uint reverse_table[]; };
// [0] requested blocks, [1] requests past the capacity, then `feedback_capacity` ids,
// the request bitset (one bit per block), one request count per block (rays that asked),
// and the used bitset (one bit per physical page reached this frame, for the LRU).
layout(std430, binding = 4) coherent buffer Feedback { uint feedback[]; };

bool esvo_fault = false;
uint esvo_word(uint i) {
    if (i >= pc.word_count) { esvo_fault = true; return 0u; }
    return Words(pc.words_addr).w[i];
}

uint esvo_bitset_words(uint n) { return (n + 31u) / 32u; }

// A physical page was reached: its block counts as used by this frame.
void esvo_page_used(uint page) {
    uint at = FEEDBACK_HEADER_WORDS + pc.feedback_capacity + esvo_bitset_words(pc.block_count) + pc.block_count
        + page / 32u;
    uint bit = 1u << (page % 32u);
    if ((feedback[at] & bit) == 0u) atomicOr(feedback[at], bit);
}

#define ESVO_PAGED
#include "paging.glsl"
#include "raycast.glsl"

void esvo_request(uint block) {
    if (block >= pc.block_count) return;
    uint bits = FEEDBACK_HEADER_WORDS + pc.feedback_capacity;
    atomicAdd(feedback[bits + esvo_bitset_words(pc.block_count) + block], 1u);
    uint bit = 1u << (block % 32u);
    if ((atomicOr(feedback[bits + block / 32u], bit) & bit) != 0u) return;
    uint slot = atomicAdd(feedback[0], 1u);
    if (slot < pc.feedback_capacity) {
        feedback[FEEDBACK_HEADER_WORDS + slot] = block;
    } else {
        atomicAdd(feedback[1], 1u);
    }
}

void main() {
    uint i = (gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x) * WORKGROUP_SIZE + gl_LocalInvocationID.x;
    if (i >= pc.ray_count) return;
    Ray ray = rays[i];
    if (ray.dir_sz.xyz == vec3(0.0)) {
        hits[i] = pack_hit(2.0, 0u, 0u, 31u, FACE_NONE, 0u);
        return;
    }
    esvo_page_absent = false;
    esvo_fault = false;
    uint root = esvo_page_translate(pc.root);
    if (esvo_page_absent || esvo_fault) {
        if (esvo_page_absent) esvo_request(esvo_page_block);
        hits[i] = pack_hit(2.0, 0u, 0u, 31u, FACE_NONE, 0u);
        return;
    }
    CastResult r = esvo_cast(ray.origin_sz.xyz, ray.dir_sz.xyz, ray.origin_sz.w, ray.dir_sz.w, root);
    if (esvo_page_absent) esvo_request(esvo_page_block);
    hits[i] = pack_hit(r.t, r.node, r.child, uint(min(r.scale, 31)), r.face, r.iter);
}
