#version 460
// variants: contours=ESVO_CONTOURS
// variants: resume=ESVO_OVERLAY_RESUME; contours_resume=ESVO_CONTOURS,ESVO_OVERLAY_RESUME
// The ray cast of octree ∘ overlay (docs/EDITING.md): trace.comp's ESVO cast combined
// with a DDA over the overlay's bricks (include/overlay.glsl), the nearer hit winning.
// An octree hit on a voxel the overlay removed resumes the cast past the run of removed
// voxels (at most OVERLAY_MAX_RESUMES times); a voxel the overlay added is a hit with the
// overlay's attributes (scale GBUF_SCALE_OVERLAY, node = attribute slot); a painted
// octree voxel keeps its octree record and names the paint's slot in `Voxels`.
// In a frame (frame_mode OVERLAY_FRAME_PRIMARY) an added voxel's record has the scale of a
// full-depth voxel instead, and shade.comp / secondary.comp (overlay variants) read the
// slot from `Voxels`; shadow and AO rays (OVERLAY_FRAME_SECONDARY) write no `Voxels`.
// Two passes: this kernel casts every ray once and parks the rays that must resume past
// removed voxels in the resume list; the `resume` variant, dispatched indirectly over that
// list, resumes them. llvmpipe runs every loop of a kernel at least once per subgroup,
// so a resume loop in the first pass would cost every ray an extra cast's worth of steps.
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
// A parked ray's record holds its resume state until the resume pass writes the record.
layout(std430, binding = 1) buffer Hits { uvec4 hits[]; };
// Per ray: the hit's full-depth voxel and its overlay attribute slot (OVERLAY_NONE: the
// octree's attributes); all OVERLAY_NONE on a miss.
layout(std430, binding = 2) writeonly buffer Voxels { uvec4 voxels[]; };
layout(std430, binding = 3) readonly buffer OverlayTable { uvec4 overlay_table[]; };
layout(std430, binding = 4) readonly buffer OverlayWords { uint overlay_words[]; };
// Two bits per grid cell over the bricks' box: a brick, a brick with added voxels.
layout(std430, binding = 5) readonly buffer OverlayGrid { uint overlay_grid[]; };
// The resume list: the resume pass's indirect dispatch (x groups, 1, 1), the parked rays'
// count, and per parked ray its index and the t where its cast resumes.
layout(std430, binding = 6) buffer ResumeHeader { uvec3 resume_groups; uint resume_count; };
layout(std430, binding = 7) buffer ResumeList { uvec2 resume_list[]; };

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

// Workgroups of a 1-D dispatch every Vulkan device accepts (maxComputeWorkGroupCount[0]).
const uint RESUME_MAX_GROUPS = 65535u;

// A ray in the overlay's grid space: full-depth voxels are unit cells, g(t) = g0 + t·gd
// with the cast's t.
struct OverlayRay {
    vec3 o;
    vec3 d;
    float orig_sz;
    float dir_sz;
    vec3 g0;
    vec3 gd;
    vec3 inv;
    ivec3 stp;
    float voxel_t;  // t across one voxel along the ray's fastest axis
    int n;          // voxels per axis
    float fn;
};

// Ray i, or false for an empty slot (or a depth the overlay cannot hold).
bool overlay_ray(uint i, out OverlayRay r) {
    Ray ray = rays[i];
    r.o = ray.origin_sz.xyz;
    r.d = ray.dir_sz.xyz;
    r.orig_sz = ray.origin_sz.w;
    r.dir_sz = ray.dir_sz.w;
    if (r.d == vec3(0.0) || pc.depth < 3u || pc.depth > S_MAX - 2u) return false;
    r.n = 1 << pc.depth;
    r.fn = float(r.n);
    r.g0 = (r.o - 1.0) * r.fn;
    r.gd = r.d * r.fn;
    r.stp = ivec3(r.gd.x > 0.0 ? 1 : -1, r.gd.y > 0.0 ? 1 : -1, r.gd.z > 0.0 ? 1 : -1);
    // Tiny components become ±1e-20 with their sign (as the cast's S1 does).
    vec3 safe = vec3(r.stp) * max(abs(r.gd), vec3(1e-20));
    r.inv = 1.0 / safe;
    r.voxel_t = min(min(abs(r.inv.x), abs(r.inv.y)), abs(r.inv.z));
    return true;
}

// The record scale of an added voxel: the marker, or a full-depth voxel's in a frame.
uint added_scale() {
    return pc.frame_mode == OVERLAY_FRAME_NONE ? GBUF_SCALE_OVERLAY : S_MAX - pc.depth;
}

#ifndef ESVO_OVERLAY_RESUME
// Parks ray i for the resume pass: its cast resumes at t past the removed voxels, in voxel
// `next`, after `iter` steps. A full list (never, with one entry a ray) ends it as a miss.
void park(uint i, float t, ivec3 next, uint iter) {
    uint k = atomicAdd(resume_count, 1u);
    if (k >= uint(resume_list.length())) {
        write_miss(i, iter);
        return;
    }
    resume_list[k] = uvec2(i, floatBitsToUint(t));
    hits[i] = uvec4(uvec3(next), iter);
    if (k % WORKGROUP_SIZE == 0u && k / WORKGROUP_SIZE < RESUME_MAX_GROUPS) atomicAdd(resume_groups.x, 1u);
}

void main() {
    uint i = (gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x) * WORKGROUP_SIZE + gl_LocalInvocationID.x;
    if (i >= pc.ray_count) return;
    OverlayRay w;
    if (!overlay_ray(i, w)) {
        write_miss(i, 0u);
        return;
    }
    CastResult r = esvo_cast(w.o, w.d, w.orig_sz, w.dir_sz, pc.root);
    uint iter = r.iter;
    bool octree_hit = r.t <= 1.0 && r.scale < int(S_MAX);
    float t_o = octree_hit ? r.t : 1.0;
    OverlayHit a = overlay_first_added(w.g0, w.gd, w.inv, w.stp, 0.0, t_o);
    if (a.t <= 1.0 && (!octree_hit || a.t <= t_o)) {
        hits[i] = pack_hit(a.t, a.slot, 0u, added_scale(), a.face, iter);
        write_voxel(i, uvec4(uvec3(a.voxel), a.slot));
        return;
    }
    if (!octree_hit) {
        write_miss(i, iter);
        return;
    }
    ivec3 v = clamp(ivec3(floor((r.pos - 1.0) * w.fn)), ivec3(0), ivec3(w.n - 1));
    uint slot = overlay_find(v >> 3);
    uint li = overlay_local(v);
    if (slot != OVERLAY_NONE && overlay_bit(slot, 0u, li)) {
        hits[i] = pack_hit(r.t, slot * 512u + li, 0u, added_scale(), r.face, iter);
        write_voxel(i, uvec4(uvec3(v), slot * 512u + li));
        return;
    }
    if (slot == OVERLAY_NONE || !overlay_bit(slot, 1u, li)) {
        bool painted = slot != OVERLAY_NONE && overlay_bit(slot, 2u, li);
        hits[i] = pack_hit(r.t, r.node, r.child, uint(min(r.scale, 31)), r.face, iter);
        write_voxel(i, uvec4(uvec3(v), painted ? slot * 512u + li : OVERLAY_NONE));
        return;
    }
    // A voxel the overlay removed: past the run of removed voxels, the resume pass.
    ivec3 next;
    float t = overlay_skip_removed(w.g0, w.inv, w.stp, v, w.n, next);
    if (t > 1.0) {
        write_miss(i, iter);
        return;
    }
    park(i, t, next, iter);
}

#else
// The resume pass: each parked ray's cast resumes past the removed voxels it met, at most
// OVERLAY_MAX_RESUMES times, and its record is written.
void resume(uint i, OverlayRay w, float t, ivec3 resumed_voxel, uint iter) {
    for (uint k = 1u; k <= OVERLAY_MAX_RESUMES; k++) {
        // Resumed casts start a little inside the next voxel, so the cast cannot land on
        // the removed one again through rounding.
        esvo_overlay_t_min = t + 1e-3 * w.voxel_t;
        CastResult r = esvo_cast(w.o, w.d, w.orig_sz, w.dir_sz, pc.root);
        iter += r.iter;
        bool octree_hit = r.t <= 1.0 && r.scale < int(S_MAX);
        float t_o = octree_hit ? r.t : 1.0;
        OverlayHit a = overlay_first_added(w.g0, w.gd, w.inv, w.stp, t, t_o);
        if (a.t <= 1.0 && (!octree_hit || a.t <= t_o)) {
            hits[i] = pack_hit(a.t, a.slot, 0u, added_scale(), a.face, iter);
            write_voxel(i, uvec4(uvec3(a.voxel), a.slot));
            return;
        }
        if (!octree_hit) break;
        ivec3 v = clamp(ivec3(floor((r.pos - 1.0) * w.fn)), ivec3(0), ivec3(w.n - 1));
        uint face = r.face;
        float t_hit = r.t;
        if (v == resumed_voxel) {
            // Entered by the resume: its entry is the DDA's, not the cast's start.
            t_hit = overlay_entry(v, w.g0, w.inv, w.stp, face);
        }
        uint slot = overlay_find(v >> 3);
        uint li = overlay_local(v);
        if (slot != OVERLAY_NONE && overlay_bit(slot, 0u, li)) {
            hits[i] = pack_hit(t_hit, slot * 512u + li, 0u, added_scale(), face, iter);
            write_voxel(i, uvec4(uvec3(v), slot * 512u + li));
            return;
        }
        if (slot != OVERLAY_NONE && overlay_bit(slot, 1u, li)) {
            t = overlay_skip_removed(w.g0, w.inv, w.stp, v, w.n, resumed_voxel);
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

void main() {
    // One-dimensional indirect dispatch over the list, striding when it holds more rays
    // than RESUME_MAX_GROUPS workgroups.
    uint stride = gl_NumWorkGroups.x * WORKGROUP_SIZE;
    uint end = min(resume_count, uint(resume_list.length()));
    for (uint e = gl_GlobalInvocationID.x; e < end; e += stride) {
        uvec2 entry = resume_list[e];
        uint i = entry.x;
        OverlayRay w;
        if (i >= pc.ray_count || !overlay_ray(i, w)) continue;
        uvec4 parked = hits[i];
        resume(i, w, uintBitsToFloat(entry.y), ivec3(parked.xyz), parked.w);
    }
}
#endif
