// The edit overlay on the GPU (docs/EDITING.md, Rust twin: edit::gpu): a hash table of
// 8³ bricks and their masks and attributes, and the walks the overlay trace needs.
//
// The including shader declares `overlay_table` (uvec4 [bx, by, bz, brick slot] per table
// slot, bx = OVERLAY_NONE: empty; a power-of-two count) and `overlay_words`
// (OVERLAY_BRICK_WORDS dwords per brick slot), `overlay_grid` (2 bits per cell, edit::gpu's
// grid), and the push fields `depth`, `table_mask`, `box_min`, `box_max` (the bricks' box
// in full-depth voxels, [min, max); max.x <= min.x: no brick), `added_min`, `added_max`
// (the same for the bricks with added voxels) and `grid` (cells per axis, cell size as a
// power of two in w; x = 0: no grid). Every loop is capped and every index checked: a
// malformed table reads as "no brick".

#ifndef ESVO_OVERLAY_GLSL
#define ESVO_OVERLAY_GLSL

// Where the ESVO cast starts along the ray (raycast.glsl's ESVO_OVERLAY hook).
float esvo_overlay_t_min = 0.0;

struct OverlayHit {
    float t;     // entry of the voxel (2.0: none)
    ivec3 voxel; // full-depth voxel
    uint slot;   // attribute slot: brick slot * 512 + Morton index in the brick
    uint face;   // entered face (FACE_NONE when the ray starts inside)
};

uint overlay_hash(uvec3 b) {
    return ((b.x * 0x8DA6B343u) ^ (b.y * 0xD8163841u) ^ (b.z * 0xCB1AB31Fu)) & pc.table_mask;
}

// Grid bits of brick `b`'s cell: bit 0 a brick lies in it, bit 1 one with added voxels
// does (both when there is no grid: every brick may exist). CPU twin: OverlayMirror::cell.
uint overlay_cell(ivec3 b) {
    if (pc.grid.x == 0u) return 3u;
    ivec3 r = b - ivec3(pc.box_min.xyz >> 3u);
    if (any(lessThan(r, ivec3(0)))) return 0u;
    uvec3 c = uvec3(r) >> pc.grid.w;
    if (any(greaterThanEqual(c, pc.grid.xyz))) return 0u;
    uint i = c.x + pc.grid.x * (c.y + pc.grid.y * c.z);
    if ((i >> 4) >= uint(overlay_grid.length())) return 0u;
    return (overlay_grid[i >> 4] >> ((i & 15u) * 2u)) & 3u;
}

// Brick slot of brick coordinates `b`, or OVERLAY_NONE. The grid answers for most bricks
// without a table probe.
uint overlay_find(ivec3 b) {
    if (any(lessThan(b, ivec3(0))) || (overlay_cell(b) & 1u) == 0u) return OVERLAY_NONE;
    uint h = overlay_hash(uvec3(b));
    uint table_len = uint(overlay_table.length());
    uint bricks = uint(overlay_words.length()) / OVERLAY_BRICK_WORDS;
    for (uint p = 0u; p < OVERLAY_MAX_PROBES; p++) {
        uint i = (h + p) & pc.table_mask;
        if (i >= table_len) return OVERLAY_NONE;
        uvec4 e = overlay_table[i];
        if (e.x == OVERLAY_NONE) return OVERLAY_NONE;
        if (e.xyz == uvec3(b)) return e.w < bricks ? e.w : OVERLAY_NONE;
    }
    return OVERLAY_NONE;
}

// Morton index of a voxel inside its brick (x in bit 0, y in 1, z in 2, as format::morton).
uint overlay_local(ivec3 v) {
    uvec3 l = uvec3(v & 7);
    uint m = 0u;
    for (uint k = 0u; k < 3u; k++) {
        m |= ((l.x >> k) & 1u) << (3u * k) | ((l.y >> k) & 1u) << (3u * k + 1u) | ((l.z >> k) & 1u) << (3u * k + 2u);
    }
    return m;
}

// Bit `i` of mask `m` (0 added, 1 removed, 2 painted) of a brick slot.
bool overlay_bit(uint slot, uint m, uint i) {
    return ((overlay_words[slot * OVERLAY_BRICK_WORDS + m * 16u + (i >> 5)] >> (i & 31u)) & 1u) != 0u;
}

// Entry t of voxel `v` on the ray g0 + t·gd (grid space) and the face it enters through.
float overlay_entry(ivec3 v, vec3 g0, vec3 inv, ivec3 stp, out uint face) {
    vec3 t_in = (vec3(v + max(-stp, ivec3(0))) - g0) * inv;
    float t = max(max(t_in.x, t_in.y), t_in.z);
    uint a = t_in.x == t ? 0u : (t_in.y == t ? 1u : 2u);
    face = t >= 0.0 ? a * 2u + (stp[a] > 0 ? 1u : 0u) : FACE_NONE;
    return max(t, 0.0);
}

// The next voxel boundary of `v` along the ray: its t, and the axis crossed.
float overlay_exit(ivec3 v, vec3 g0, vec3 inv, ivec3 stp, out int axis) {
    vec3 tn = (vec3(v + max(stp, ivec3(0))) - g0) * inv;
    float t = min(min(tn.x, tn.y), tn.z);
    axis = tn.x == t ? 0 : (tn.y == t ? 1 : 2);
    return t;
}

// First added voxel of brick `b` (slot `slot`) entered in [ts, te].
OverlayHit overlay_brick_added(vec3 g0, vec3 gd, vec3 inv, ivec3 stp, uint slot, ivec3 b, float ts, float te) {
    OverlayHit none = OverlayHit(2.0, ivec3(0), OVERLAY_NONE, FACE_NONE);
    ivec3 lo = b * 8;
    ivec3 v = clamp(ivec3(floor(g0 + ts * gd)), lo, lo + 7);
    for (uint k = 0u; k < 24u; k++) {
        uint i = overlay_local(v);
        if (overlay_bit(slot, 0u, i)) {
            uint face;
            float t = overlay_entry(v, g0, inv, stp, face);
            return OverlayHit(t, v, slot * 512u + i, face);
        }
        int a;
        float tx = overlay_exit(v, g0, inv, stp, a);
        if (tx >= te) break;
        v[a] += stp[a];
        if (v[a] < lo[a] || v[a] > lo[a] + 7) break;
    }
    return none;
}

// First voxel the overlay added on the ray, entered in [ta, tb]: a DDA over the bricks
// inside the box of the bricks with added voxels, and a voxel DDA inside each brick whose
// grid cell says it holds added voxels and that exists.
OverlayHit overlay_first_added(vec3 g0, vec3 gd, vec3 inv, ivec3 stp, float ta, float tb) {
    OverlayHit none = OverlayHit(2.0, ivec3(0), OVERLAY_NONE, FACE_NONE);
    if (pc.added_max.x <= pc.added_min.x) return none;
    vec3 t0 = (vec3(pc.added_min.xyz) - g0) * inv;
    vec3 t1 = (vec3(pc.added_max.xyz) - g0) * inv;
    vec3 tn = min(t0, t1);
    vec3 tf = max(t0, t1);
    float ts = max(ta, max(max(tn.x, tn.y), tn.z));
    float te = min(tb, min(min(tf.x, tf.y), tf.z));
    if (ts > te) return none;
    ivec3 bmin = ivec3(pc.added_min.xyz >> 3u);
    ivec3 bmax = ivec3((pc.added_max.xyz >> 3u) - 1u);
    ivec3 b = clamp(ivec3(floor((g0 + ts * gd) / 8.0)), bmin, bmax);
    float t = ts;
    for (uint k = 0u; k < OVERLAY_MAX_STEPS; k++) {
        vec3 tb3 = (vec3((b + max(stp, ivec3(0))) * 8) - g0) * inv;
        float tx = min(min(tb3.x, tb3.y), tb3.z);
        uint slot = (overlay_cell(b) & 2u) != 0u ? overlay_find(b) : OVERLAY_NONE;
        if (slot != OVERLAY_NONE) {
            OverlayHit h = overlay_brick_added(g0, gd, inv, stp, slot, b, t, min(tx, te));
            if (h.t <= 1.0) return h;
        }
        if (tx >= te) break;
        t = tx;
        int a = tb3.x == tx ? 0 : (tb3.y == tx ? 1 : 2);
        b[a] += stp[a];
        if (b[a] < bmin[a] || b[a] > bmax[a]) break;
    }
    return none;
}

// From voxel `v`, which the overlay removed, the first voxel along the ray that it does
// not remove: its entry t (> 1: the ray left the grid) and the voxel.
float overlay_skip_removed(vec3 g0, vec3 inv, ivec3 stp, ivec3 v, int n, out ivec3 next) {
    ivec3 cached = ivec3(-1);
    uint slot = OVERLAY_NONE;
    float t = 2.0;
    for (uint k = 0u; k < OVERLAY_MAX_STEPS; k++) {
        int a;
        t = overlay_exit(v, g0, inv, stp, a);
        v[a] += stp[a];
        next = v;
        if (v[a] < 0 || v[a] >= n) return 2.0;
        ivec3 b = v >> 3;
        if (b != cached) {
            cached = b;
            slot = overlay_find(b);
        }
        if (slot == OVERLAY_NONE || !overlay_bit(slot, 1u, overlay_local(v))) return t;
    }
    return t;
}

#endif
