// ESVO castRay (SPEC.md §7) on the exact word layout of the builder.
//
// The including shader defines `uint esvo_word(uint i)` (dword i of the node buffer, 0
// and `esvo_fault = true` outside it) and `bool esvo_fault` before including this file,
// and ESVO_CONTOURS to enable the contour slabs (§6.6). Malformed words cannot make the
// cast read outside the buffer or its stack: such a ray ends as a miss with scale
// S_MAX + 1 (a fetch outside the words, or non-leaf children below scale 0).
// Float steps are marked `precise` and written in the operation order of the spec so that
// results stay within the tolerances of §10 against the CPU reference.

#ifndef ESVO_RAYCAST_GLSL
#define ESVO_RAYCAST_GLSL

#include "descriptor.glsl"

// Divergence counter hooks (SPEC.md §8.1): the profiling kernels define ESVO_EVENT
// (glsl/include/counters.glsl); everywhere else the event sites compile to nothing.
#ifndef ESVO_EVENT
#define ESVO_EVENT(e, n)
#endif

struct CastResult {
    float t;      // 2.0 on a miss
    vec3 pos;     // hit position in octree space, strictly inside the hit voxel
    uint node;    // dword index of the hit voxel's parent descriptor
    uint child;   // real child index c of the hit voxel
    int scale;    // hit voxel scale (edge 2^(scale-23)); >= S_MAX on a miss; S_MAX + 1: malformed words
    uint iter;    // loop iterations used
    uint face;    // entered face: axis*2 + (1 if the normal points to -axis); 6: none (origin inside or contour)
};

CastResult esvo_cast(vec3 o, vec3 d, float orig_sz, float dir_sz, uint root) {
    const float eps = uintBitsToFloat(0x34000000u); // 2^-23
    const int s_max = int(S_MAX);

    esvo_fault = false;
    uint stack_node[CAST_STACK_SIZE];
    float stack_tmax[CAST_STACK_SIZE];
    // Entry 23 is read by the final POP out of the root; its value is never used.
    stack_node[s_max] = 0u;
    stack_tmax[s_max] = 2.0;

    // S1: tiny components become +-eps, keeping the sign (-0.0 stays negative).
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

    // S3: mirror the axes with positive direction.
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
#ifdef ESVO_OVERLAY
    // Overlay trace (overlay.glsl): resume past voxels the overlay removed.
    t_min = max(t_min, esvo_overlay_t_min);
#endif

    // S6, S7
    uint parent = root;
    uvec2 cached = uvec2(0u);
    int idx = 0;
    precise vec3 pos = vec3(1.0);
    int scale = s_max - 1;
    precise float scale_exp2 = 0.5;
    if (1.5 * tx_coef - tx_bias > t_min) { idx ^= 1; pos.x = 1.5; }
    if (1.5 * ty_coef - ty_bias > t_min) { idx ^= 2; pos.y = 1.5; }
    if (1.5 * tz_coef - tz_bias > t_min) { idx ^= 4; pos.z = 1.5; }

    uint iter = 0u;
    while (scale < s_max) {
        // L1: the cap turns a runaway ray into a miss instead of a hung dispatch.
        iter += 1u;
        ESVO_EVENT(EVENT_ITERATION, 1u);
        if (iter > MAX_RAYCAST_ITERATIONS) break;

        // L2
        if (cached.x == 0u) {
            ESVO_EVENT(EVENT_NODE_FETCH, 1u);
            cached = uvec2(esvo_word(parent), esvo_word(parent + 1u));
        }
        if (esvo_fault) break;

        // L3
        precise float tx_corner = pos.x * tx_coef - tx_bias;
        precise float ty_corner = pos.y * ty_coef - ty_bias;
        precise float tz_corner = pos.z * tz_coef - tz_bias;
        precise float tc_max = min(min(tx_corner, ty_corner), tz_corner);

        // L4
        int child_shift = idx ^ octant_mask;
        uint child_masks = cached.x << uint(child_shift);
        if ((child_masks & 0x8000u) != 0u && t_min <= t_max) {
            // L4a: the voxel is smaller than the ray footprint.
            if (tc_max * dir_sz + orig_sz >= scale_exp2) break;

            // L4b
            precise float tv_max = min(t_max, tc_max);
            precise float half_size = scale_exp2 * 0.5;
            precise float tx_center = half_size * tx_coef + tx_corner;
            precise float ty_center = half_size * ty_coef + ty_corner;
            precise float tz_center = half_size * tz_coef + tz_corner;

#ifdef ESVO_CONTOURS
            // L4c: shrink the span to the child's contour slab (§6.6).
            uint contour_masks = cached.y << uint(child_shift);
            if ((contour_masks & 0x80u) != 0u) {
                ESVO_EVENT(EVENT_CONTOUR, 1u);
                uint w = esvo_word(parent + DESC_CONTOUR_PTR(cached.y) + uint(bitCount(contour_masks & 0x7Fu)));
                precise float cthick = float(w) * scale_exp2 * 0.75;
                precise float cpos = float(int(w << 7)) * scale_exp2 * 1.5;
                precise float cdx = float(int(w << 14)) * d.x;
                precise float cdy = float(int(w << 20)) * d.y;
                precise float cdz = float(int(w << 26)) * d.z;
                precise float tcoef = 1.0 / (cdx + cdy + cdz);
                precise float tavg = tx_center * cdx + ty_center * cdy + tz_center * cdz + cpos;
                precise float tdiff = cthick * tcoef;
                t_min = max(t_min, tcoef * tavg - abs(tdiff));
                tv_max = min(tv_max, tcoef * tavg + abs(tdiff));
            }
#endif

            // L4d
            if (t_min <= tv_max) {
                if ((child_masks & 0x80u) == 0u) break; // leaf hit

                // A non-leaf child at scale 0 would take the stack below its first entry.
                if (scale == 0) { esvo_fault = true; break; }

                // PUSH with the h optimisation.
                ESVO_EVENT(EVENT_PUSH, 1u);
                if (tc_max < h) {
                    stack_node[scale] = parent;
                    stack_tmax[scale] = t_max;
                }
                h = tc_max;

                uint ofs = DESC_CHILD_PTR(cached.x);
                if (DESC_IS_FAR(cached.x)) ofs = esvo_word(parent + ofs * 2u);
                ofs += uint(bitCount(child_masks & 0x7Fu));
#ifdef ESVO_PAGED
                // Paging (paging.glsl): a far pointer may lead into an absent block; the
                // ray then ends on this voxel, shaded with its filtered attributes.
                if (DESC_IS_FAR(cached.x)) {
                    uint next = esvo_page_follow(parent, ofs);
                    if (esvo_page_absent || esvo_fault) break;
                    parent = next;
                } else
#endif
                parent += ofs * 2u; // wraps for negative far values

                idx = 0;
                scale -= 1;
                scale_exp2 = half_size;
                if (tx_center > t_min) { idx ^= 1; pos.x += scale_exp2; }
                if (ty_center > t_min) { idx ^= 2; pos.y += scale_exp2; }
                if (tz_center > t_min) { idx ^= 4; pos.z += scale_exp2; }

                t_max = tv_max;
                cached.x = 0u;
                continue;
            }
        }

        // L5: ADVANCE
        ESVO_EVENT(EVENT_ADVANCE, 1u);
        int step_mask = 0;
        if (tx_corner <= tc_max) { step_mask ^= 1; pos.x -= scale_exp2; }
        if (ty_corner <= tc_max) { step_mask ^= 2; pos.y -= scale_exp2; }
        if (tz_corner <= tc_max) { step_mask ^= 4; pos.z -= scale_exp2; }
        t_min = tc_max;
        idx ^= step_mask;

        // L6: POP to the level of the highest differing coordinate bit.
        if ((idx & step_mask) != 0) {
            ESVO_EVENT(EVENT_POP, 1u);
            uint differing_bits = 0u;
            if ((step_mask & 1) != 0) differing_bits |= floatBitsToUint(pos.x) ^ floatBitsToUint(pos.x + scale_exp2);
            if ((step_mask & 2) != 0) differing_bits |= floatBitsToUint(pos.y) ^ floatBitsToUint(pos.y + scale_exp2);
            if ((step_mask & 4) != 0) differing_bits |= floatBitsToUint(pos.z) ^ floatBitsToUint(pos.z + scale_exp2);
            // Clamped as the CPU twin does: only malformed words reach past the root's
            // entry (or find no differing bit), and the stack has CAST_STACK_SIZE entries.
            scale = clamp(findMSB(differing_bits), 0, s_max);
            scale_exp2 = uintBitsToFloat(uint(scale - s_max + 127) << 23);

            parent = stack_node[scale];
            t_max = stack_tmax[scale];

            int shx = floatBitsToInt(pos.x) >> scale;
            int shy = floatBitsToInt(pos.y) >> scale;
            int shz = floatBitsToInt(pos.z) >> scale;
            pos.x = intBitsToFloat(shx << scale);
            pos.y = intBitsToFloat(shy << scale);
            pos.z = intBitsToFloat(shz << scale);
            idx = (shx & 1) | ((shy & 1) << 1) | ((shz & 1) << 2);

            h = 0.0;
            cached.x = 0u;
        }
    }

    // E1
    if (scale >= s_max || iter > MAX_RAYCAST_ITERATIONS || esvo_fault) t_min = 2.0;
#ifdef ESVO_PROFILE
    if (t_min > 1.0) { ESVO_EVENT(EVENT_MISS, 1u); } else { ESVO_EVENT(EVENT_HIT, 1u); }
#endif

    // The entered face: the axis whose entry plane (the voxel's upper face in mirrored
    // space) is crossed last; none when t_min lies past every plane (start inside, contour).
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

    // E3
    CastResult r;
    r.t = t_min;
    precise vec3 p = o + t_min * d;
    r.pos = min(max(p, pos + eps), pos + scale_exp2 - eps);
    r.node = parent;
    r.child = uint(idx ^ octant_mask ^ 7);
    r.scale = esvo_fault ? s_max + 1 : scale;
    r.iter = iter;
    r.face = face;
    return r;
}

#endif
