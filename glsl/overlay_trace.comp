#version 460
// variants: contours=ESVO_CONTOURS
// The ray cast of octree ∘ overlay (docs/EDITING.md): trace.comp's ESVO cast combined
// with a DDA over the overlay's bricks (include/overlay.glsl), the nearer hit winning.
// An octree hit on a voxel the overlay removed resumes the cast past the run of removed
// voxels (at most OVERLAY_MAX_RESUMES times); a voxel the overlay added is a hit with the
// overlay's attributes (scale GBUF_SCALE_OVERLAY, node = attribute slot); a painted
// octree voxel keeps its octree record and names the paint's slot in `Voxels`.
// In a frame (frame_mode OVERLAY_FRAME_PRIMARY) an added voxel's record has the scale of a
// full-depth voxel instead, and shade.comp / secondary.comp (overlay variants) read the
// slot from `Voxels`; shadow and AO rays (OVERLAY_FRAME_SECONDARY) write no `Voxels`.
// CPU twin: EditedOctree::cast_world.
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
    uint depth;         // levels of the octree (the overlay's voxels are at full depth)
    uint table_mask;    // slots of the overlay's hash table - 1
    uint frame_mode;    // OVERLAY_FRAME_*: what the records are for
    uvec4 box_min;      // the bricks' box in voxels, [min, max) (xyz)
    uvec4 box_max;
    uvec4 added_min;    // the box of the bricks with added voxels, [min, max) (xyz)
    uvec4 added_max;
    uvec4 grid;         // occupancy grid: cells per axis (xyz), cell size 2^w bricks; x = 0: none
} pc;

#include "ray.glsl"
#include "hit.glsl"

layout(std430, binding = 0) readonly buffer Rays { Ray rays[]; };
layout(std430, binding = 1) writeonly buffer Hits { uvec4 hits[]; };
// Per ray: the hit's full-depth voxel and its overlay attribute slot (OVERLAY_NONE: the
// octree's attributes); all OVERLAY_NONE on a miss.
layout(std430, binding = 2) writeonly buffer Voxels { uvec4 voxels[]; };
layout(std430, binding = 3) readonly buffer OverlayTable { uvec4 overlay_table[]; };
layout(std430, binding = 4) readonly buffer OverlayWords { uint overlay_words[]; };
// Two bits per grid cell over the bricks' box: a brick, a brick with added voxels.
layout(std430, binding = 5) readonly buffer OverlayGrid { uint overlay_grid[]; };

bool esvo_fault = false;
uint esvo_word(uint i) {
    if (i >= pc.word_count) { esvo_fault = true; return 0u; }
    return Words(pc.words_addr).w[i];
}

#define ESVO_OVERLAY
#include "overlay.glsl"
#include "raycast.glsl"

void write_voxel(uint i, uvec4 v) {
    if (pc.frame_mode != OVERLAY_FRAME_SECONDARY) voxels[i] = v;
}

void write_miss(uint i, uint iter) {
    hits[i] = pack_hit(2.0, 0u, 0u, 31u, FACE_NONE, iter);
    write_voxel(i, uvec4(OVERLAY_NONE));
}

void main() {
    uint i = (gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x) * WORKGROUP_SIZE + gl_LocalInvocationID.x;
    if (i >= pc.ray_count) return;
    Ray ray = rays[i];
    if (ray.dir_sz.xyz == vec3(0.0) || pc.depth < 3u || pc.depth > S_MAX - 2u) {
        write_miss(i, 0u);
        return;
    }
    vec3 o = ray.origin_sz.xyz;
    vec3 d = ray.dir_sz.xyz;
    // Grid space: full-depth voxels are unit cells, g(t) = g0 + t·gd with the cast's t.
    int n = 1 << pc.depth;
    float fn = float(n);
    vec3 g0 = (o - 1.0) * fn;
    vec3 gd = d * fn;
    ivec3 stp = ivec3(gd.x > 0.0 ? 1 : -1, gd.y > 0.0 ? 1 : -1, gd.z > 0.0 ? 1 : -1);
    // Tiny components become ±1e-20 with their sign (as the cast's S1 does).
    vec3 safe = vec3(stp) * max(abs(gd), vec3(1e-20));
    vec3 inv = 1.0 / safe;
    float voxel_t = min(min(abs(inv.x), abs(inv.y)), abs(inv.z));

    // The record scale of an added voxel: the marker, or a full-depth voxel's in a frame.
    uint added_scale = pc.frame_mode == OVERLAY_FRAME_NONE ? GBUF_SCALE_OVERLAY : S_MAX - pc.depth;
    float t = 0.0;
    bool resumed = false;
    ivec3 resumed_voxel = ivec3(-1);
    uint iter = 0u;
    {
        // The first cast, straight-line for the common case (no brick at the hit); only a
        // voxel the overlay removed enters the resume loop below.
        esvo_overlay_t_min = 0.0;
        CastResult r = esvo_cast(o, d, ray.origin_sz.w, ray.dir_sz.w, pc.root);
        iter = r.iter;
        bool octree_hit = r.t <= 1.0 && r.scale < int(S_MAX);
        float t_o = octree_hit ? r.t : 1.0;
        OverlayHit a = overlay_first_added(g0, gd, inv, stp, 0.0, t_o);
        if (a.t <= 1.0 && (!octree_hit || a.t <= t_o)) {
            hits[i] = pack_hit(a.t, a.slot, 0u, added_scale, a.face, iter);
            write_voxel(i, uvec4(uvec3(a.voxel), a.slot));
            return;
        }
        if (!octree_hit) {
            write_miss(i, iter);
            return;
        }
        ivec3 v = clamp(ivec3(floor((r.pos - 1.0) * fn)), ivec3(0), ivec3(n - 1));
        uint slot = overlay_find(v >> 3);
        uint li = overlay_local(v);
        if (slot != OVERLAY_NONE && overlay_bit(slot, 0u, li)) {
            hits[i] = pack_hit(r.t, slot * 512u + li, 0u, added_scale, r.face, iter);
            write_voxel(i, uvec4(uvec3(v), slot * 512u + li));
            return;
        }
        if (slot == OVERLAY_NONE || !overlay_bit(slot, 1u, li)) {
            bool painted = slot != OVERLAY_NONE && overlay_bit(slot, 2u, li);
            hits[i] = pack_hit(r.t, r.node, r.child, uint(min(r.scale, 31)), r.face, iter);
            write_voxel(i, uvec4(uvec3(v), painted ? slot * 512u + li : OVERLAY_NONE));
            return;
        }
        t = overlay_skip_removed(g0, inv, stp, v, n, resumed_voxel);
        resumed = true;
        if (t > 1.0) {
            write_miss(i, iter);
            return;
        }
    }
    for (uint k = 1u; k <= OVERLAY_MAX_RESUMES; k++) {
        // Resumed casts start a little inside the next voxel, so the cast cannot land on
        // the removed one again through rounding.
        esvo_overlay_t_min = resumed ? t + 1e-3 * voxel_t : 0.0;
        CastResult r = esvo_cast(o, d, ray.origin_sz.w, ray.dir_sz.w, pc.root);
        iter += r.iter;
        bool octree_hit = r.t <= 1.0 && r.scale < int(S_MAX);
        float t_o = octree_hit ? r.t : 1.0;
        OverlayHit a = overlay_first_added(g0, gd, inv, stp, t, t_o);
        if (a.t <= 1.0 && (!octree_hit || a.t <= t_o)) {
            hits[i] = pack_hit(a.t, a.slot, 0u, added_scale, a.face, iter);
            write_voxel(i, uvec4(uvec3(a.voxel), a.slot));
            return;
        }
        if (!octree_hit) break;
        ivec3 v = clamp(ivec3(floor((r.pos - 1.0) * fn)), ivec3(0), ivec3(n - 1));
        uint face = r.face;
        float t_hit = r.t;
        if (resumed && v == resumed_voxel) {
            // Entered by the resume: its entry is the DDA's, not the cast's start.
            t_hit = overlay_entry(v, g0, inv, stp, face);
        }
        uint slot = overlay_find(v >> 3);
        uint li = overlay_local(v);
        if (slot != OVERLAY_NONE && overlay_bit(slot, 0u, li)) {
            hits[i] = pack_hit(t_hit, slot * 512u + li, 0u, added_scale, face, iter);
            write_voxel(i, uvec4(uvec3(v), slot * 512u + li));
            return;
        }
        if (slot != OVERLAY_NONE && overlay_bit(slot, 1u, li)) {
            t = overlay_skip_removed(g0, inv, stp, v, n, resumed_voxel);
            resumed = true;
            if (t > 1.0) break;
            continue;
        }
        bool painted = slot != OVERLAY_NONE && overlay_bit(slot, 2u, li);
        hits[i] = pack_hit(t_hit, r.node, r.child, uint(min(r.scale, 31)), face, iter);
        write_voxel(i, uvec4(uvec3(v), painted ? slot * 512u + li : OVERLAY_NONE));
        return;
    }
    write_miss(i, iter);
}
