#version 460
// variants: dag=ESVO_DAG; overlay=ESVO_OVERLAY_FRAME
// Shadow and ambient-occlusion rays from the primary G-buffer (SPEC.md §8.3), traced
// afterwards by trace.comp like any other rays. Pixels without a hit get empty rays.
// The rule is sampling.glsl's secondary_frame; CPU twin: render::secondary. The `dag`
// variant serves SVDAG scenes (attributes by leaf index), the `overlay` variant octree ∘
// edit overlay (include/overlay_attrib.glsl).
#extension GL_GOOGLE_include_directive : require

layout(local_size_x = WORKGROUP_SIZE) in;

#include "frame.glsl"
#include "attrib.glsl"
#ifdef ESVO_DAG
#include "dag_attrib.glsl"
#endif
#include "sampling.glsl"

layout(std430, binding = 1) readonly buffer Primary { Ray primary_rays[]; };
layout(std430, binding = 2) readonly buffer PrimaryHits { uvec4 primary_hits[]; };
layout(std430, binding = 3) writeonly buffer ShadowRays { Ray shadow_rays[]; };
layout(std430, binding = 4) writeonly buffer AoRays { Ray ao_rays[]; };
#ifdef ESVO_OVERLAY_FRAME
layout(std430, binding = 5) readonly buffer OverlayWords { uint overlay_words[]; };
layout(std430, binding = 6) readonly buffer OverlayVoxels { uvec4 overlay_voxels[]; };
#include "overlay_attrib.glsl"
#endif

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= frame.ray_count) return;
    uint ao_count = frame.ao_rays;
    GHit h = unpack_hit(primary_hits[i]);
    Ray r = primary_rays[i];
    if (h.t > 1.0 || r.dir_sz.xyz == vec3(0.0)) {
        shadow_rays[i] = RAY_EMPTY;
        for (uint k = 0u; k < ao_count; k++) ao_rays[i * ao_count + k] = RAY_EMPTY;
        return;
    }
    vec3 n_face = face_normal(h.face);
#ifdef ESVO_DAG
    bool on_contour = false;
    vec3 albedo, n;
    dag_fetch_attributes(h.node, n_face, albedo, n);
    bool internal = h.scale > S_MAX - frame.dag_depth;
#elif defined(ESVO_OVERLAY_FRAME)
    vec3 albedo, n;
    bool added;
    bool on_contour = overlay_fetch_attributes(i, h.node, h.child, n_face, albedo, n, added);
    // A voxel the overlay added is a full-depth leaf (its record names no descriptor).
    bool internal = !added && ((DESC_NON_LEAF_MASK(esvo_word(h.node)) >> h.child) & 1u) != 0u;
#else
    bool on_contour;
    vec3 n = shading_normal(h.node, h.child, n_face, on_contour);
    bool internal = ((DESC_NON_LEAF_MASK(esvo_word(h.node)) >> h.child) & 1u) != 0u;
#endif
    SecondaryFrame f = secondary_frame(r.origin_sz.xyz, r.dir_sz.xyz, h.t, h.scale, h.face, internal, n, on_contour);
    vec3 p = f.origin;

    // Shadow ray toward the sun; length 3 leaves the unit cube from anywhere inside.
    shadow_rays[i] = Ray(vec4(p, 0.0), vec4(frame.sun_dir * SECONDARY_FULL_LENGTH, 0.0));

    // Cosine-weighted hemisphere around the shading normal, kept above the face plane.
    for (uint k = 0u; k < ao_count; k++) {
        vec3 dir = secondary_hemisphere(f, sample_bits(i, k, frame.seed));
        ao_rays[i * ao_count + k] = Ray(vec4(p, 0.0), vec4(dir * frame.ao_length, 0.0));
    }
}
