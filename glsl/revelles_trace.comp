#version 460
// Revelles, Urena and Lastra (2000), the parametric octree traversal, on the ESVO child
// descriptors (spec §2, §3) in the node buffer the ESVO kernel reads (same device address,
// same bounds). The CPU twin is structures::revelles::cast_words, f32 like this kernel,
// step for step: negative axes mirrored about 1.5 (mask `mirror`, real child = c ^ mirror),
// per-node entry/mid/exit t per axis, first child from the entry plane, next child from the
// axis of the smallest exit t (the rule the paper's corrected next-node table encodes), an
// explicit stack of S_MAX frames. A fetch outside the words ends the ray as a miss.
#extension GL_EXT_buffer_reference : require
#extension GL_EXT_buffer_reference_uvec2 : require
#extension GL_GOOGLE_include_directive : require

layout(local_size_x = WORKGROUP_SIZE) in;

layout(buffer_reference, std430, buffer_reference_align = 4) readonly buffer Words { uint w[]; };

layout(push_constant) uniform Push {
    uvec2 words_addr;     // device address of the node buffer (the ESVO kernel's)
    uint root;            // dword index of the root descriptor
    uint ray_count;
    uint word_count;      // dwords in the node buffer: every fetch is checked against it
    uint max_iterations;  // the walk's cap
} pc;

#include "ray.glsl"
#include "descriptor.glsl"

layout(std430, binding = 0) readonly buffer Rays { Ray rays[]; };
layout(std430, binding = 1) writeonly buffer Hits { uvec4 hits[]; };

#include "structures_common.glsl"

const uint EXIT = 8u;

bool rv_fault = false;
uint rv_word(uint i) {
    if (i >= pc.word_count) { rv_fault = true; return 0u; }
    return Words(pc.words_addr).w[i];
}

struct Frame {
    vec3 t0;
    vec3 tm;
    vec3 t1;
    uint node;    // dword of the node's descriptor
    uint x;       // its word x
    uint next;    // mirrored index of the next child to visit, or EXIT
    uvec3 coords; // real integer coordinates of the node at its level
};

float max3(vec3 v) { return max(max(v.x, v.y), v.z); }
float min3(vec3 v) { return min(min(v.x, v.y), v.z); }

// The first-node rule: the entry plane is the axis of the largest t0; a child bit of
// another axis is set when the ray crosses that axis' mid plane before entering.
uint first_node(vec3 t0, vec3 tm) {
    int entry;
    if (t0.x > t0.y) entry = t0.x > t0.z ? 0 : 2;
    else entry = t0.y > t0.z ? 1 : 2;
    uint c = 0u;
    for (int b = 0; b < 3; ++b) {
        if (b != entry && tm[b] < t0[entry]) c |= 1u << b;
    }
    return c;
}

Frame make_frame(vec3 t0, vec3 t1, uint node, uint x, uvec3 coords) {
    vec3 tm = 0.5 * (t0 + t1);
    return Frame(t0, tm, t1, node, x, first_node(t0, tm), coords);
}

void main() {
    uint i = (gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x) * WORKGROUP_SIZE + gl_LocalInvocationID.x;
    if (i >= pc.ray_count) return;
    Ray ray = rays[i];
    vec3 o = ray.origin_sz.xyz;
    vec3 d = structures_epsilon_fix(ray.dir_sz.xyz);
    if (ray.dir_sz.xyz == vec3(0.0)) {
        structures_store(i, false, 2.0, uvec3(0u), 0u, 0u);
        return;
    }
    // Mirror negative axes about the centre 1.5: o' = 3 - o, d' = -d.
    uint mirror = 0u;
    for (int a = 0; a < 3; ++a) {
        if (d[a] < 0.0) {
            o[a] = 3.0 - o[a];
            d[a] = -d[a];
            mirror |= 1u << a;
        }
    }
    vec3 t0 = (vec3(1.0) - o) / d;
    vec3 t1 = (vec3(2.0) - o) / d;
    if (!(max3(t0) <= min3(t1) && min3(t1) >= 0.0 && max3(t0) <= 1.0)) {
        structures_store(i, false, 2.0, uvec3(0u), 0u, 0u);
        return;
    }
    Frame stack[S_MAX];
    stack[0] = make_frame(t0, t1, pc.root, rv_word(pc.root), uvec3(0u));
    uint depth = 1u;
    uint iterations = 0u;
    uint cap = min(pc.max_iterations, MAX_RAYCAST_ITERATIONS);
    while (depth > 0u && !rv_fault) {
        iterations++;
        if (iterations > cap) break;
        uint top = depth - 1u;
        uint ci = stack[top].next;
        if (ci == EXIT) {
            depth--;
            continue;
        }
        bvec3 upper_half = notEqual(uvec3(ci, ci >> 1, ci >> 2) & 1u, uvec3(0u));
        vec3 ct0 = mix(stack[top].t0, stack[top].tm, upper_half);
        vec3 ct1 = mix(stack[top].tm, stack[top].t1, upper_half);
        int a = structures_min_axis(ct1);
        stack[top].next = ((ci >> a) & 1u) == 0u ? (ci | (1u << a)) : EXIT;
        float entry = max3(ct0);
        float exit = min3(ct1);
        // Children come in t order: nothing later lies inside the ray's [0, 1].
        if (entry > 1.0) break;
        uint c = ci ^ mirror;
        uint x = stack[top].x;
        if (exit < 0.0 || entry > exit || ((DESC_VALID_MASK(x) >> c) & 1u) == 0u) continue;
        uvec3 coords = (stack[top].coords << 1) | (uvec3(c, c >> 1, c >> 2) & 1u);
        if (((DESC_NON_LEAF_MASK(x) >> c) & 1u) == 0u) {
            structures_store(i, true, max(entry, 0.0), coords, depth, iterations);
            return;
        }
        // A non-leaf child below the finest scale: the CPU twin's TooDeep, a miss here.
        if (depth >= S_MAX) break;
        // Child addressing of spec §3: qwords from the descriptor (or its far slot).
        uint parent = stack[top].node;
        uint ofs = DESC_CHILD_PTR(x);
        if (DESC_IS_FAR(x)) ofs = rv_word(parent + ofs * 2u);
        uint child = parent + (ofs + uint(bitCount(DESC_NON_LEAF_MASK(x) & ((1u << c) - 1u)))) * 2u;
        stack[depth] = make_frame(ct0, ct1, child, rv_word(child), coords);
        depth++;
    }
    structures_store(i, false, 2.0, uvec3(0u), 0u, iterations);
}
