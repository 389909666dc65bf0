#version 460
// Batch queries (esvo::query, docs/QUERY.md) in octree space: point occupancy (the descent
// of format::query::locate), segment casts (the ray cast of SPEC.md §7 without footprint
// or contours), box overlap (query::boxes), the nearest leaf (query::nearest) and sphere
// sweeps (query::sweep, in f32). CPU twin:
// query::gpu::cpu_answer. Every fetch is checked against the word count, the descent is
// bounded by S_MAX levels, the overlap, nearest and sweep stacks by QUERY_STACK entries and their
// descriptor reads by pc.max_steps: malformed words give the QUERY_FAULT status, a search
// that reaches the cap QUERY_CAPPED, never an out-of-range read or a partial answer.
#extension GL_EXT_buffer_reference : require
#extension GL_EXT_buffer_reference_uvec2 : require
#extension GL_GOOGLE_include_directive : require

layout(local_size_x = WORKGROUP_SIZE) in;

layout(buffer_reference, std430, buffer_reference_align = 4) readonly buffer Words { uint w[]; };

layout(push_constant) uniform Push {
    uvec2 words_addr;   // device address of the node buffer
    uint root;          // dword index of the root descriptor
    uint count;         // queries in the batch
    uint word_count;    // dwords in the node buffer: every fetch is checked against it
    uint max_steps;     // descriptor reads an overlap, nearest or sweep query may make
} pc;

#include "hit.glsl"

// Rust twin: abi::query::QueryItem.
struct QueryItem { vec3 a; uint op; vec3 b; uint level; };

layout(std430, binding = 0) readonly buffer Queries { QueryItem items[]; };
layout(std430, binding = 1) writeonly buffer Answers { uvec4 answers[]; };

bool esvo_fault = false;
uint esvo_word(uint i) {
    if (i >= pc.word_count) { esvo_fault = true; return 0u; }
    return Words(pc.words_addr).w[i];
}

#include "raycast.glsl"

// Descend towards p, at most to max_level; see abi::query::QueryAnswer for the record.
uvec4 locate(vec3 p, uint max_level) {
    if (any(isnan(p)) || any(lessThan(p, vec3(1.0))) || any(greaterThanEqual(p, vec3(2.0)))) return uvec4(0u);
    uvec3 m = floatBitsToUint(p) - 0x3F800000u;
    uint node = pc.root;
    uint last = min(max_level, S_MAX);
    for (uint level = 1u; level <= last; ++level) {
        uint s = S_MAX - level;
        uvec3 b = (m >> s) & 1u;
        uint c = b.x | (b.y << 1) | (b.z << 2);
        uint x = esvo_word(node);
        if (esvo_fault) return uvec4(QUERY_FAULT, 0u, 0u, 0u);
        if (((DESC_VALID_MASK(x) >> c) & 1u) == 0u) return uvec4(0u);
        bool leaf = ((DESC_NON_LEAF_MASK(x) >> c) & 1u) == 0u;
        if (leaf || level == last) return uvec4(1u, node, c | (level << 3) | (leaf ? 1u << 8 : 0u), 0u);
        uint ofs = DESC_CHILD_PTR(x);
        if (DESC_IS_FAR(x)) ofs = esvo_word(node + ofs * 2u);
        if (esvo_fault) return uvec4(QUERY_FAULT, 0u, 0u, 0u);
        uint rank = uint(bitCount(DESC_NON_LEAF_MASK(x) & ((1u << c) - 1u)));
        node += (ofs + rank) * 2u; // wraps for negative far values
    }
    return uvec4(0u);
}

// Depth-first stacks of overlap and nearest (query::walk::STACK): each pop pushes at most 8
// children one level down, and internal nodes stop above S_MAX.
const uint QUERY_STACK = 7u * S_MAX + 8u;
// A node: descriptor, x | level << 23, y, z (the cube's integer coordinates at its level).
uvec4 stack_node[QUERY_STACK];
float stack_key[QUERY_STACK];

// Children of the node at `desc` (level `level`) from its descriptor `x`: the dword of the
// first child descriptor (query::walk::Children::decode); sets esvo_fault for a non-leaf
// child at the finest level or an unreadable far pointer.
uint child_base(uint desc, uint level, uint x) {
    if (DESC_NON_LEAF_MASK(x) == 0u) return 0u;
    if (level + 1u >= S_MAX) { esvo_fault = true; return 0u; }
    uint ofs = DESC_CHILD_PTR(x);
    if (DESC_IS_FAR(x)) ofs = esvo_word(desc + ofs * 2u);
    return desc + ofs * 2u;
}
uint child_desc(uint base, uint non_leaf, uint c) {
    return base + uint(bitCount(non_leaf & ((1u << c) - 1u))) * 2u;
}
uvec3 child_coords(uvec3 p, uint c) { return p * 2u + (uvec3(c, c >> 1, c >> 2) & 1u); }

// How the cube at `level`, `coords` lies against the closed cell box: 0 outside, 1 partly
// inside, 2 inside (query::boxes::relation).
uint box_relation(ivec3 bmin, ivec3 bmax, uint level, uvec3 coords) {
    uint shift = S_MAX - level;
    ivec3 lo = ivec3(coords << shift);
    ivec3 hi = lo + int((1u << shift) - 1u);
    if (any(greaterThan(lo, bmax)) || any(lessThan(hi, bmin))) return 0u;
    return all(greaterThanEqual(lo, bmin)) && all(lessThanEqual(hi, bmax)) ? 2u : 1u;
}

// Leaves meeting the box (query::boxes::overlap); with `any_only`, stops at the first.
// Answer: [any, count low, count high, reads], [0, 0, 0, status].
uvec4[2] overlap(ivec3 bmin, ivec3 bmax, bool any_only) {
    uvec4[2] none = uvec4[2](uvec4(0u), uvec4(0u, 0u, 0u, 1u));
    if (box_relation(bmin, bmax, 0u, uvec3(0u)) == 0u) return none;
    stack_node[0] = uvec4(pc.root, 0u, 0u, 0u);
    stack_key[0] = 0.0;
    uint len = 1u, steps = 0u;
    uvec2 count = uvec2(0u);
    while (len > 0u) {
        if (steps >= pc.max_steps) return uvec4[2](uvec4(0u, count, steps), uvec4(0u, 0u, 0u, QUERY_CAPPED));
        steps++;
        len--;
        uvec4 nd = stack_node[len];
        bool inside = stack_key[len] != 0.0;
        uint level = nd.y >> 23;
        uvec3 coords = uvec3(nd.y & 0x7FFFFFu, nd.z, nd.w);
        uint x = esvo_word(nd.x);
        uint base = esvo_fault ? 0u : child_base(nd.x, level, x);
        if (esvo_fault) return uvec4[2](uvec4(0u, count, steps), uvec4(0u, 0u, 0u, QUERY_FAULT));
        uint non_leaf = DESC_NON_LEAF_MASK(x);
        uint valid = DESC_VALID_MASK(x);
        for (uint k = 0u; k < 8u && valid != 0u; ++k) {
            uint c = uint(findLSB(valid));
            valid &= valid - 1u;
            uvec3 cc = child_coords(coords, c);
            uint rel = inside ? 2u : box_relation(bmin, bmax, level + 1u, cc);
            if (rel == 0u) continue;
            if (((non_leaf >> c) & 1u) == 0u || (any_only && rel == 2u)) {
                if (any_only) return uvec4[2](uvec4(1u, 1u, 0u, steps), uvec4(0u, 0u, 0u, 1u));
                count.x += 1u;
                if (count.x == 0u) count.y += 1u;
                continue;
            }
            if (len >= QUERY_STACK) return uvec4[2](uvec4(0u, count, steps), uvec4(0u, 0u, 0u, QUERY_FAULT));
            stack_node[len] = uvec4(child_desc(base, non_leaf, c), cc.x | ((level + 1u) << 23), cc.y, cc.z);
            stack_key[len] = rel == 2u ? 1.0 : 0.0;
            len++;
        }
    }
    return uvec4[2](uvec4(count.x != 0u || count.y != 0u ? 1u : 0u, count, steps), uvec4(0u, 0u, 0u, 1u));
}

// Edge of a cube at `level`, local units (query::walk::edge).
float cell_edge(uint level) { return uintBitsToFloat((127u - min(level, S_MAX)) << 23); }

// The nearest leaf to the local point q within r (query::nearest::Search, without a top
// table): squared distances in f32, summed in the CPU's order and `precise` (no fused
// multiply-add), so that they equal the CPU's bit for bit; ties go to the smallest corner.
// Answer: [x, y, z, node], [child | level << 3 | found << 8, distance bits, reads, status].
uvec4[2] nearest(vec3 q, float r) {
    precise float best2 = r * r;
    bool found = false, inside = false;
    uvec4 best = uvec4(0u);   // x, y, z, node
    uint best_lc = 0u;        // child | level << 3
    uvec3 corner = uvec3(0u);
    uint steps = 0u;
    if (any(isnan(q)) || any(isinf(q)) || isnan(r) || r < 0.0) return uvec4[2](best, uvec4(0u, 0u, 0u, QUERY_FAULT));
    precise float key = 0.0;
    for (uint k = 0u; k < 3u; ++k) {
        precise float d = max(max(0.0 - q[k], q[k] - 1.0), 0.0);
        key += d * d;
    }
    uint len = 0u;
    if (key <= best2) { // no NaN: q finite, r not NaN (checked above)
        stack_node[0] = uvec4(pc.root, 0u, 0u, 0u);
        stack_key[0] = key;
        len = 1u;
    }
    while (!inside && len > 0u) {
        len--;
        if (stack_key[len] > best2) continue;
        if (steps >= pc.max_steps) return uvec4[2](best, uvec4(0u, 0u, steps, QUERY_CAPPED));
        steps++;
        uvec4 nd = stack_node[len];
        uint level = nd.y >> 23;
        uvec3 coords = uvec3(nd.y & 0x7FFFFFu, nd.z, nd.w);
        uint x = esvo_word(nd.x);
        uint base = esvo_fault ? 0u : child_base(nd.x, level, x);
        if (esvo_fault) return uvec4[2](best, uvec4(0u, 0u, steps, QUERY_FAULT));
        uint non_leaf = DESC_NON_LEAF_MASK(x);
        uint valid = DESC_VALID_MASK(x);
        float e = cell_edge(level + 1u);
        precise float axis[6];
        for (uint k = 0u; k < 3u; ++k) {
            for (uint b = 0u; b < 2u; ++b) {
                precise float lo = float(coords[k] * 2u + b) * e;
                precise float d = max(max(lo - q[k], q[k] - (lo + e)), 0.0);
                axis[2u * k + b] = d * d;
            }
        }
        float near_d2[8];
        uint near_c[8];
        uint n = 0u;
        for (uint k = 0u; k < 8u && valid != 0u; ++k) {
            uint c = uint(findLSB(valid));
            valid &= valid - 1u;
            precise float d2 = axis[c & 1u] + axis[2u + ((c >> 1) & 1u)] + axis[4u + (c >> 2)];
            if (d2 > best2) continue;
            if (((non_leaf >> c) & 1u) == 0u) {
                uvec3 cc = child_coords(coords, c);
                uvec3 cn = cc << (S_MAX - (level + 1u));
                bool smaller = cn.x != corner.x ? cn.x < corner.x : cn.y != corner.y ? cn.y < corner.y : cn.z < corner.z;
                if (!found || d2 < best2 || smaller) {
                    best2 = d2;
                    found = true;
                    best = uvec4(cc, nd.x);
                    best_lc = c | ((level + 1u) << 3);
                    corner = cn;
                    vec3 lo = vec3(cc) * e;
                    inside = d2 == 0.0 && all(lessThan(lo, q)) && all(lessThan(q, lo + e));
                }
                continue;
            }
            uint i = n;
            while (i > 0u && near_d2[i - 1u] < d2) {
                near_d2[i] = near_d2[i - 1u];
                near_c[i] = near_c[i - 1u];
                i--;
            }
            near_d2[i] = d2;
            near_c[i] = c;
            n++;
        }
        for (uint j = 0u; j < n; ++j) {
            if (near_d2[j] > best2) continue;
            if (len >= QUERY_STACK) return uvec4[2](best, uvec4(0u, 0u, steps, QUERY_FAULT));
            uint c = near_c[j];
            uvec3 cc = child_coords(coords, c);
            stack_node[len] = uvec4(child_desc(base, non_leaf, c), cc.x | ((level + 1u) << 23), cc.y, cc.z);
            stack_key[len] = near_d2[j];
            len++;
        }
    }
    uint dist = found ? floatBitsToUint(sqrt(best2)) : 0u;
    return uvec4[2](best, uvec4(best_lc | (found ? 1u << 8 : 0u), dist, steps, 1u));
}

// Kernel sweep constants (query::gpu::SWEEP_*): 64, 2^-60, 2^-20, 2^-22, exact in f32.
const float SWEEP_LIMIT = 64.0;
const float SWEEP_TINY = 0.000000000000000000867361737988403547205962240695953369140625;
const float SWEEP_SLACK = 0.00000095367431640625;
const float SWEEP_GROW = 0.0000002384185791015625;

// First contact of the sphere of radius r centred at c + t d with the cube [lo, hi], after
// the slab test against the cube grown by `grown`; -1 for none (query::gpu::sweep_contact,
// step for step, `precise`).
float sweep_contact(vec3 c, vec3 d, vec3 lo, vec3 hi, float r, float grown) {
    precise float t0 = 0.0, t1 = 1.0;
    for (uint k = 0u; k < 3u; ++k) {
        if (d[k] == 0.0) {
            precise float l = lo[k] - grown;
            precise float h = hi[k] + grown;
            if (c[k] < l || c[k] > h) return -1.0;
            continue;
        }
        precise float u = (lo[k] - grown - c[k]) / d[k];
        precise float v = (hi[k] + grown - c[k]) / d[k];
        t0 = max(t0, min(u, v));
        t1 = min(t1, max(u, v));
    }
    if (t0 > t1) return -1.0;
    precise float r2 = r * r;
    float ts[8];
    ts[0] = 0.0;
    uint n = 1u;
    for (uint k = 0u; k < 3u; ++k) {
        if (d[k] == 0.0) continue;
        for (uint p = 0u; p < 2u; ++p) {
            float plane = p == 0u ? lo[k] : hi[k];
            precise float t = (plane - c[k]) / d[k];
            if (t > 0.0 && t < 1.0) {
                uint i = n;
                while (i > 1u && ts[i - 1u] > t) {
                    ts[i] = ts[i - 1u];
                    i--;
                }
                ts[i] = t;
                n++;
            }
        }
    }
    ts[n] = 1.0;
    n++;
    for (uint j = 0u; j + 1u < n; ++j) {
        float p0 = ts[j], p1 = ts[j + 1u];
        precise float tm = 0.5 * (p0 + p1);
        precise float a = 0.0, b = 0.0, cc = -r2;
        for (uint k = 0u; k < 3u; ++k) {
            precise float x = c[k] + tm * d[k];
            precise float m;
            if (x < lo[k]) m = lo[k] - c[k];
            else if (x > hi[k]) m = hi[k] - c[k];
            else continue;
            a += d[k] * d[k];
            b -= 2.0 * m * d[k];
            cc += m * m;
        }
        precise float f0 = (a * p0 + b) * p0 + cc;
        if (f0 <= 0.0) return p0;
        precise float disc = b * b - 4.0 * a * cc;
        if (a == 0.0 || disc < 0.0) continue;
        precise float s = sqrt(disc);
        precise float q = -0.5 * (b + (b < 0.0 ? -s : s));
        precise float u = q / a;
        precise float v = cc / q;
        float root = q == 0.0 ? 0.0 : v < u ? v : u;
        precise float lo_t = p0 - SWEEP_SLACK;
        precise float hi_t = p1 + SWEEP_SLACK;
        if (root >= lo_t && root <= hi_t) return root < p0 ? p0 : root > p1 ? p1 : root;
    }
    return -1.0;
}

float sweep_tiny(float v) { return abs(v) < SWEEP_TINY ? 0.0 : v; }

// First contact of the sphere of local radius r moving from a to b (query::gpu::sweep).
// Answer: [x, y, z, node], [child | level << 3 | found << 8, t bits, reads, status].
uvec4[2] sweep(vec3 a, vec3 b, float r) {
    uvec4 best = uvec4(0u);
    bool bad = any(isnan(a)) || any(isinf(a)) || any(greaterThan(abs(a), vec3(SWEEP_LIMIT)))
        || any(isnan(b)) || any(isinf(b)) || any(greaterThan(abs(b), vec3(SWEEP_LIMIT)))
        || isnan(r) || isinf(r) || abs(r) > SWEEP_LIMIT || r < 0.0;
    if (bad) return uvec4[2](best, uvec4(0u, 0u, 0u, QUERY_FAULT));
    vec3 c = vec3(sweep_tiny(a.x), sweep_tiny(a.y), sweep_tiny(a.z));
    precise vec3 dd = b - c;
    vec3 d = vec3(sweep_tiny(dd.x), sweep_tiny(dd.y), sweep_tiny(dd.z));
    r = sweep_tiny(r);
    precise float grown = r + r * SWEEP_SLACK + SWEEP_GROW;
    float best_t = uintBitsToFloat(0x7F800000u);
    uint best_lc = 0u, steps = 0u;
    bool found = false;
    float t_root = sweep_contact(c, d, vec3(0.0), vec3(1.0), r, grown);
    if (t_root < 0.0) return uvec4[2](best, uvec4(0u, 0u, 0u, 1u));
    stack_node[0] = uvec4(pc.root, 0u, 0u, 0u);
    stack_key[0] = t_root;
    uint len = 1u;
    while (len > 0u) {
        len--;
        if (stack_key[len] >= best_t) continue;
        if (steps >= pc.max_steps) return uvec4[2](best, uvec4(0u, 0u, steps, QUERY_CAPPED));
        steps++;
        uvec4 nd = stack_node[len];
        uint level = nd.y >> 23;
        uvec3 coords = uvec3(nd.y & 0x7FFFFFu, nd.z, nd.w);
        uint x = esvo_word(nd.x);
        uint base = esvo_fault ? 0u : child_base(nd.x, level, x);
        if (esvo_fault) return uvec4[2](best, uvec4(0u, 0u, steps, QUERY_FAULT));
        uint non_leaf = DESC_NON_LEAF_MASK(x);
        uint valid = DESC_VALID_MASK(x);
        float e = cell_edge(level + 1u);
        float order_t[8];
        uint order_c[8];
        uint n = 0u;
        for (uint k = 0u; k < 8u && valid != 0u; ++k) {
            uint ci = uint(findLSB(valid));
            valid &= valid - 1u;
            uvec3 cc = child_coords(coords, ci);
            precise vec3 lo = vec3(cc) * e;
            precise vec3 hi = lo + e;
            float t = sweep_contact(c, d, lo, hi, r, grown);
            if (t < 0.0 || t >= best_t) continue;
            if (((non_leaf >> ci) & 1u) == 0u) {
                best_t = t;
                found = true;
                best = uvec4(cc, nd.x);
                best_lc = ci | ((level + 1u) << 3);
                continue;
            }
            uint i = n;
            while (i > 0u && order_t[i - 1u] < t) {
                order_t[i] = order_t[i - 1u];
                order_c[i] = order_c[i - 1u];
                i--;
            }
            order_t[i] = t;
            order_c[i] = ci;
            n++;
        }
        for (uint j = 0u; j < n; ++j) {
            if (order_t[j] >= best_t) continue;
            if (len >= QUERY_STACK) return uvec4[2](best, uvec4(0u, 0u, steps, QUERY_FAULT));
            uint ci = order_c[j];
            uvec3 cc = child_coords(coords, ci);
            stack_node[len] = uvec4(child_desc(base, non_leaf, ci), cc.x | ((level + 1u) << 23), cc.y, cc.z);
            stack_key[len] = order_t[j];
            len++;
        }
    }
    return uvec4[2](best, uvec4(best_lc | (found ? 1u << 8 : 0u), found ? floatBitsToUint(best_t) : 0u, steps, 1u));
}

void main() {
    // 2-D grid of workgroups, as the trace kernel: large batches exceed the x limit.
    uint i = (gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x) * WORKGROUP_SIZE + gl_LocalInvocationID.x;
    if (i >= pc.count) return;
    QueryItem q = items[i];
    esvo_fault = false;
    if (q.op == QUERY_OCCUPIED) {
        answers[2u * i] = locate(q.a, q.level);
        answers[2u * i + 1u] = uvec4(0u);
    } else if (q.op == QUERY_SEGMENT) {
        CastResult r = esvo_cast(q.a, q.b, 0.0, 0.0, pc.root);
        // A miss has no entered face (the CPU twin's FACE_NONE).
        uint face = r.t <= 1.0 ? r.face : FACE_NONE;
        answers[2u * i] = pack_hit(r.t, r.node, r.child, uint(min(r.scale, 31)), face, r.iter);
        uint status = r.scale > int(S_MAX) ? QUERY_FAULT : 1u;
        answers[2u * i + 1u] = uvec4(floatBitsToUint(r.pos), status);
    } else if (q.op == QUERY_OVERLAP) {
        uvec4[2] r = overlap(floatBitsToInt(q.a), floatBitsToInt(q.b), q.level != 0u);
        answers[2u * i] = r[0];
        answers[2u * i + 1u] = r[1];
    } else if (q.op == QUERY_NEAREST) {
        uvec4[2] r = nearest(q.a, q.b.x);
        answers[2u * i] = r[0];
        answers[2u * i + 1u] = r[1];
    } else if (q.op == QUERY_SWEEP) {
        uvec4[2] r = sweep(q.a, q.b, uintBitsToFloat(q.level));
        answers[2u * i] = r[0];
        answers[2u * i + 1u] = r[1];
    } else {
        answers[2u * i] = uvec4(QUERY_FAULT, 0u, 0u, 0u);
        answers[2u * i + 1u] = uvec4(0u, 0u, 0u, QUERY_FAULT);
    }
}
