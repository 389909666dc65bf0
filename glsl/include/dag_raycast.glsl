// The ESVO castRay loop (SPEC.md §7) on an SVDAG (§11); CPU twin: dag::trace.
//
// The including shader defines `uint esvo_word(uint i)` (word i of the DAG, 0 and
// `esvo_fault = true` outside it) and `bool esvo_fault`, as for raycast.glsl. The float
// steps are raycast.glsl's (no contours); only the node fetch differs: interior nodes give
// their child mask, the leaf brick at level D-2 gives the bytes of its 64-bit mask, and a
// level-D-1 voxel takes byte c1 of the brick when the ray descends into it. A fetch outside
// the words, a bad depth or a path without the hit child ends the ray as a miss with scale
// S_MAX + 1; the loop is capped at MAX_RAYCAST_ITERATIONS and the leaf walk at the depth.
//
// With ESVO_DAG_PACKED defined the words are the GPU layout of SPEC.md §11.6: every child
// pointer word of an interior node holds `child << 8 | child_mask` (a brick child's mask is
// dag_brick_children of it). The child's mask then comes with the pointer at PUSH (only
// the root's is read from its node), the stack keeps the packed word so that POP reads
// nothing, and a PUSH into a level-D-1 voxel reads the one brick word holding its byte.
// The float steps and the hits are those of the pointer layout on the same DAG.

#ifndef ESVO_DAG_RAYCAST_GLSL
#define ESVO_DAG_RAYCAST_GLSL

struct DagCastResult {
    float t;      // 2.0 on a miss
    vec3 pos;     // hit position in octree space, strictly inside the hit voxel
    uint leaf;    // leaf index of the hit voxel (its first leaf above the leaves)
    uint child;   // real child index c of the hit voxel
    int scale;    // hit voxel scale; >= S_MAX on a miss; S_MAX + 1: malformed words
    uint iter;    // loop iterations used
    uint face;    // entered face as in raycast.glsl; 6: none
};

// Byte c of a brick mask (the 2x2x2 mask of level-D-1 voxel c).
uint dag_brick_byte(uvec2 b, uint c) {
    return ((c < 4u ? b.x : b.y) >> (8u * (c & 3u))) & 0xFFu;
}

// The 2x2x2 mask of the brick's level-D-1 voxels: bit c set when byte c is non-zero
// (each byte folded onto its low bit, then the four low bits of a word gathered).
uint dag_brick_children(uvec2 b) {
    uvec2 x = b | (b >> 4u);
    x |= x >> 2u;
    x |= x >> 1u;
    x &= uvec2(0x01010101u);
    x |= (x >> 7u) | (x >> 14u) | (x >> 21u);
    return (x.x & 0xFu) | ((x.y & 0xFu) << 4);
}

// Set bits of a brick mask below bit `bit` (0..63).
uint dag_brick_rank(uvec2 b, uint bit) {
    if (bit < 32u) return uint(bitCount(b.x & ((1u << bit) - 1u)));
    return uint(bitCount(b.x)) + uint(bitCount(b.y & ((1u << (bit - 32u)) - 1u)));
}

// Leaf index of the voxel at integer coordinates `coords` on `level` (1..depth): the
// prefix leaf counts of the children taken on the path (one add per level, spec §11.1),
// plus the brick's rank of the voxel's bit (CPU twin: dag::trace::leaf_index, the same
// words read in the same order).
uint dag_leaf_index(uint root, int depth, uvec3 coords, int level) {
    uint node = root;
    uint base = 0u;
#ifdef ESVO_DAG_PACKED
    uint mask = depth > 2 ? esvo_word(root) & 0xFFu : 0u;
#endif
    for (int l = 0; l < level && l < depth; l++) {
        uint s = uint(level - 1 - l);
        uint c = ((coords.x >> s) & 1u) | (((coords.y >> s) & 1u) << 1) | (((coords.z >> s) & 1u) << 2);
        if (l + 2 < depth) {
#ifndef ESVO_DAG_PACKED
            uint mask = esvo_word(node) & 0xFFu;
#endif
            if (((mask >> c) & 1u) == 0u) { esvo_fault = true; return 0u; }
            uint rank = uint(bitCount(mask & ((1u << c) - 1u)));
            uint child = esvo_word(node + DAG_INTERIOR_HEADER_WORDS + rank);
            // Words n+1.. hold the prefix counts of ranks 1..n-1.
            if (rank > 0u) base += esvo_word(node + uint(bitCount(mask)) + rank);
#ifdef ESVO_DAG_PACKED
            mask = child & 0xFFu;
            child >>= 8;
#endif
            node = child;
            if (esvo_fault) return 0u;
        } else {
            uvec2 b = uvec2(esvo_word(node), esvo_word(node + 1u));
            uint bit = c << 3;
            if (l + 1 < level) {
                bit |= ((coords.x >> (s - 1u)) & 1u) | (((coords.y >> (s - 1u)) & 1u) << 1) | (((coords.z >> (s - 1u)) & 1u) << 2);
                if ((((bit < 32u ? b.x : b.y) >> (bit & 31u)) & 1u) == 0u) { esvo_fault = true; return 0u; }
            }
            return base + dag_brick_rank(b, bit);
        }
    }
    return base;
}

DagCastResult dag_cast(vec3 o, vec3 d, float orig_sz, float dir_sz, uint root, int depth) {
    const float eps = uintBitsToFloat(0x34000000u); // 2^-23
    const int s_max = int(S_MAX);

    esvo_fault = depth < int(DAG_MIN_DEPTH) || depth > s_max;
    // Scale of the voxels whose parent is the leaf brick (level D-2).
    int brick_scale = s_max + 1 - depth;
    uint stack_node[CAST_STACK_SIZE];
    float stack_tmax[CAST_STACK_SIZE];
    stack_node[s_max] = 0u;
    stack_tmax[s_max] = 2.0;

    // S1
    if (abs(d.x) < eps) d.x = (floatBitsToUint(d.x) >> 31) != 0u ? -eps : eps;
    if (abs(d.y) < eps) d.y = (floatBitsToUint(d.y) >> 31) != 0u ? -eps : eps;
    if (abs(d.z) < eps) d.z = (floatBitsToUint(d.z) >> 31) != 0u ? -eps : eps;

    // S2
    precise float tx_coef = 1.0 / -abs(d.x);
    precise float ty_coef = 1.0 / -abs(d.y);
    precise float tz_coef = 1.0 / -abs(d.z);
    precise float tx_bias = tx_coef * o.x;
    precise float ty_bias = ty_coef * o.y;
    precise float tz_bias = tz_coef * o.z;

    // S3
    int octant_mask = 7;
    if (d.x > 0.0) { octant_mask ^= 1; tx_bias = 3.0 * tx_coef - tx_bias; }
    if (d.y > 0.0) { octant_mask ^= 2; ty_bias = 3.0 * ty_coef - ty_bias; }
    if (d.z > 0.0) { octant_mask ^= 4; tz_bias = 3.0 * tz_coef - tz_bias; }

    // S4, S5
    precise float t_min = max(max(2.0 * tx_coef - tx_bias, 2.0 * ty_coef - ty_bias), 2.0 * tz_coef - tz_bias);
    precise float t_max = min(min(tx_coef - tx_bias, ty_coef - ty_bias), tz_coef - tz_bias);
    precise float h = t_max;
    t_min = max(t_min, 0.0);
    t_max = min(t_max, 1.0);

    // S6, S7. `cached` holds the parent's masks in the ESVO bit positions (valid << 8 |
    // non-leaf) so that the shifted tests are raycast.glsl's.
    uint parent = root;
    uint cached = 0u;
    int idx = 0;
    precise vec3 pos = vec3(1.0);
    int scale = s_max - 1;
#ifdef ESVO_DAG_PACKED
    // The root's mask: every other parent's comes with the word that leads to it.
    if (!esvo_fault) {
        uint m = scale > brick_scale ? esvo_word(root) & 0xFFu
                                     : dag_brick_children(uvec2(esvo_word(root), esvo_word(root + 1u)));
        cached = (m << 8) | m;
    }
#else
    bool fetched = false;
    uvec2 brick = uvec2(0u);
#endif
    precise float scale_exp2 = 0.5;
    if (1.5 * tx_coef - tx_bias > t_min) { idx ^= 1; pos.x = 1.5; }
    if (1.5 * ty_coef - ty_bias > t_min) { idx ^= 2; pos.y = 1.5; }
    if (1.5 * tz_coef - tz_bias > t_min) { idx ^= 4; pos.z = 1.5; }

    uint iter = 0u;
    while (scale < s_max && !esvo_fault) {
        // L1
        iter += 1u;
        if (iter > MAX_RAYCAST_ITERATIONS) break;

#ifndef ESVO_DAG_PACKED
        // L2: interior node or brick (a level-D-1 parent is set at its PUSH).
        if (!fetched) {
            if (scale > brick_scale) {
                uint m = esvo_word(parent) & 0xFFu;
                cached = (m << 8) | m;
            } else {
                brick = uvec2(esvo_word(parent), esvo_word(parent + 1u));
                uint m = dag_brick_children(brick);
                cached = (m << 8) | m;
            }
            fetched = true;
        }
        if (esvo_fault) break;
#endif

        // L3
        precise float tx_corner = pos.x * tx_coef - tx_bias;
        precise float ty_corner = pos.y * ty_coef - ty_bias;
        precise float tz_corner = pos.z * tz_coef - tz_bias;
        precise float tc_max = min(min(tx_corner, ty_corner), tz_corner);

        // L4
        int child_shift = idx ^ octant_mask;
        uint child_masks = cached << uint(child_shift);
        if ((child_masks & 0x8000u) != 0u && t_min <= t_max) {
            // L4a
            if (tc_max * dir_sz + orig_sz >= scale_exp2) break;

            // L4b
            precise float tv_max = min(t_max, tc_max);
            precise float half_size = scale_exp2 * 0.5;
            precise float tx_center = half_size * tx_coef + tx_corner;
            precise float ty_center = half_size * ty_coef + ty_corner;
            precise float tz_center = half_size * tz_coef + tz_corner;

            // L4d
            if (t_min <= tv_max) {
                if ((child_masks & 0x80u) == 0u) break; // leaf hit

                if (tc_max < h) {
#ifdef ESVO_DAG_PACKED
                    stack_node[scale] = (parent << 8) | (cached & 0xFFu);
#else
                    stack_node[scale] = parent;
#endif
                    stack_tmax[scale] = t_max;
                }
                h = tc_max;

                uint c = uint(child_shift ^ 7);
#ifdef ESVO_DAG_PACKED
                if (scale > brick_scale) {
                    uint w = esvo_word(parent + DAG_INTERIOR_HEADER_WORDS + uint(bitCount(cached & ((1u << c) - 1u))));
                    parent = w >> 8;
                    cached = ((w & 0xFFu) << 8) | (w & 0xFFu);
                } else {
                    cached = ((esvo_word(parent + (c >> 2)) >> (8u * (c & 3u))) & 0xFFu) << 8;
                }
#else
                if (scale > brick_scale) {
                    parent = esvo_word(parent + DAG_INTERIOR_HEADER_WORDS + uint(bitCount(cached & ((1u << c) - 1u))));
                    fetched = false;
                } else {
                    cached = dag_brick_byte(brick, c) << 8;
                }
#endif

                idx = 0;
                scale -= 1;
                scale_exp2 = half_size;
                if (tx_center > t_min) { idx ^= 1; pos.x += scale_exp2; }
                if (ty_center > t_min) { idx ^= 2; pos.y += scale_exp2; }
                if (tz_center > t_min) { idx ^= 4; pos.z += scale_exp2; }

                t_max = tv_max;
                continue;
            }
        }

        // L5: ADVANCE
        int step_mask = 0;
        if (tx_corner <= tc_max) { step_mask ^= 1; pos.x -= scale_exp2; }
        if (ty_corner <= tc_max) { step_mask ^= 2; pos.y -= scale_exp2; }
        if (tz_corner <= tc_max) { step_mask ^= 4; pos.z -= scale_exp2; }
        t_min = tc_max;
        idx ^= step_mask;

        // L6: POP
        if ((idx & step_mask) != 0) {
            uint differing_bits = 0u;
            if ((step_mask & 1) != 0) differing_bits |= floatBitsToUint(pos.x) ^ floatBitsToUint(pos.x + scale_exp2);
            if ((step_mask & 2) != 0) differing_bits |= floatBitsToUint(pos.y) ^ floatBitsToUint(pos.y + scale_exp2);
            if ((step_mask & 4) != 0) differing_bits |= floatBitsToUint(pos.z) ^ floatBitsToUint(pos.z + scale_exp2);
            scale = clamp(findMSB(differing_bits), 0, s_max);
            scale_exp2 = uintBitsToFloat(uint(scale - s_max + 127) << 23);

#ifdef ESVO_DAG_PACKED
            uint w = stack_node[scale];
            parent = w >> 8;
            cached = ((w & 0xFFu) << 8) | (w & 0xFFu);
#else
            parent = stack_node[scale];
#endif
            t_max = stack_tmax[scale];

            int shx = floatBitsToInt(pos.x) >> scale;
            int shy = floatBitsToInt(pos.y) >> scale;
            int shz = floatBitsToInt(pos.z) >> scale;
            pos.x = intBitsToFloat(shx << scale);
            pos.y = intBitsToFloat(shy << scale);
            pos.z = intBitsToFloat(shz << scale);
            idx = (shx & 1) | ((shy & 1) << 1) | ((shz & 1) << 2);

            h = 0.0;
#ifndef ESVO_DAG_PACKED
            fetched = false;
#endif
        }
    }

    // E1
    bool hit = scale < s_max && iter <= MAX_RAYCAST_ITERATIONS && !esvo_fault;
    if (!hit) t_min = 2.0;

    // The entered face, as in raycast.glsl.
    precise float tx_in = (pos.x + scale_exp2) * tx_coef - tx_bias;
    precise float ty_in = (pos.y + scale_exp2) * ty_coef - ty_bias;
    precise float tz_in = (pos.z + scale_exp2) * tz_coef - tz_bias;
    float t_in = max(max(tx_in, ty_in), tz_in);
    uint face = 6u;
    if (t_in >= t_min) {
        if (tx_in == t_in) face = d.x > 0.0 ? 1u : 0u;
        else if (ty_in == t_in) face = d.y > 0.0 ? 3u : 2u;
        else face = d.z > 0.0 ? 5u : 4u;
    }

    // E2: unmirror.
    if ((octant_mask & 1) == 0) pos.x = 3.0 - scale_exp2 - pos.x;
    if ((octant_mask & 2) == 0) pos.y = 3.0 - scale_exp2 - pos.y;
    if ((octant_mask & 4) == 0) pos.z = 3.0 - scale_exp2 - pos.z;

    // The leaf index: one walk down the hit voxel's path (its integer coordinates are the
    // mantissa bits above its scale).
    uint leaf = 0u;
    if (hit) {
        uvec3 coords = ((floatBitsToUint(pos) - 0x3F800000u) & 0x7FFFFFu) >> uint(scale);
        leaf = dag_leaf_index(root, depth, coords, s_max - scale);
        if (esvo_fault) t_min = 2.0;
    }

    // E3
    DagCastResult r;
    r.t = t_min;
    precise vec3 p = o + t_min * d;
    r.pos = min(max(p, pos + eps), pos + scale_exp2 - eps);
    r.leaf = leaf;
    r.child = uint(idx ^ octant_mask ^ 7);
    r.scale = esvo_fault ? s_max + 1 : scale;
    r.iter = iter;
    r.face = face;
    return r;
}

#endif
