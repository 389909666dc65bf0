#version 460
// variants: dag=ESVO_DAG; hdr=ESVO_HDR; dag_hdr=ESVO_DAG,ESVO_HDR; overlay=ESVO_OVERLAY_FRAME; overlay_hdr=ESVO_OVERLAY_FRAME,ESVO_HDR
// Deferred shading: reads the minimal G-buffer of the primary rays and the hits of their
// shadow and AO rays, fetches attributes only for hits, and writes the output image
// (tone mapped, sRGB encoded) plus the depth and normal AOVs. CPU twin: render::cpu with
// the functions of render::shade. The `dag` variant shades SVDAG scenes: the record's
// node is the leaf index (include/dag_attrib.glsl). The `overlay` variants shade octree ∘
// edit overlay (include/overlay_attrib.glsl, docs/EDITING.md).
#extension GL_GOOGLE_include_directive : require

layout(local_size_x = WORKGROUP_SIZE) in;

#include "frame.glsl"
#include "attrib.glsl"
#ifdef ESVO_DAG
#include "dag_attrib.glsl"
#endif

layout(std430, binding = 1) readonly buffer Primary { Ray primary_rays[]; };
layout(std430, binding = 2) readonly buffer PrimaryHits { uvec4 primary_hits[]; };
layout(std430, binding = 3) readonly buffer ShadowHits { uvec4 shadow_hits[]; };
layout(std430, binding = 4) readonly buffer AoHits { uvec4 ao_hits[]; };
layout(std430, binding = 5) writeonly buffer Aov { vec4 aov[]; }; // per pixel: normal xyz, depth
#ifdef ESVO_HDR
layout(rgba16f, binding = 6) uniform writeonly image2D out_image; // linear colour (hdr variants)
#else
layout(rgba8, binding = 6) uniform writeonly image2D out_image;
#endif
// Depth compositing (push.depth_test != DEPTH_TEST_NONE): the host's depth per pixel
// (row-major), replaced where a voxel wins the test; other pixels keep the host's colour.
layout(std430, binding = 7) buffer HostDepth { float host_depth[]; };
layout(push_constant) uniform Push {
    mat4 clip_from_octree; // octree space to the host's clip space
    uint depth_test;       // DEPTH_TEST_*
    uint pad0;
    uint pad1;
    uint pad2;
} push;
// Cone-traced (sun visibility, AO) per ray, or -1 where the ray-traced factor stands.
layout(std430, binding = 8) readonly buffer Cone { vec2 cone_factors[]; };
#ifdef ESVO_OVERLAY_FRAME
layout(std430, binding = 9) readonly buffer OverlayWords { uint overlay_words[]; };
layout(std430, binding = 10) readonly buffer OverlayVoxels { uvec4 overlay_voxels[]; };
#include "overlay_attrib.glsl"
#endif

#include "pixel_order.glsl"
#include "shading.glsl"

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= frame.ray_count) return;
    uvec2 px;
    if (!pixel_of_ray(i, frame.width, frame.height, px)) return;

    Ray r = primary_rays[i];
    GHit h = unpack_hit(primary_hits[i]);
    uint pixel = px.y * frame.width + px.x;
    vec3 dir = r.dir_sz.xyz;

    if (h.t > 1.0) {
        aov[pixel] = vec4(0.0, 0.0, 0.0, uintBitsToFloat(0x7F800000u)); // depth +inf on a miss
        if (push.depth_test != DEPTH_TEST_NONE) return; // the host's background stays
        vec3 c = frame.shading_mode == SHADING_ITERATIONS ? heatmap(h.iter) : sky(normalize(dir));
        if (frame.shading_mode == SHADING_ALBEDO || frame.shading_mode == SHADING_NORMAL || frame.shading_mode == SHADING_DEPTH) c = vec3(0.0);
        imageStore(out_image, ivec2(px), vec4(target_encode(c, frame.shading_mode), 1.0));
        return;
    }

    vec3 n_face = face_normal(h.face);
    vec3 albedo, n;
#ifdef ESVO_DAG
    dag_fetch_attributes(h.node, n_face, albedo, n);
#elif defined(ESVO_OVERLAY_FRAME)
    bool added;
    overlay_fetch_attributes(i, h.node, h.child, n_face, albedo, n, added);
#else
    fetch_attributes(h.node, h.child, n_face, albedo, n);
#endif
    // World distance from the eye; a beam-pass ray starts on the pixel ray past the eye.
    float depth = (length(r.origin_sz.xyz - frame.origin) + h.t * length(dir)) * frame.cube_size;
    aov[pixel] = vec4(n, depth);
    if (push.depth_test != DEPTH_TEST_NONE) {
        // The hit in the host's clip space; clipped as raster would clip it.
        vec4 clip = push.clip_from_octree * vec4(r.origin_sz.xyz + h.t * dir, 1.0);
        float z = clip.z / clip.w;
        bool inside = clip.w > 0.0 && z >= 0.0 && z <= 1.0;
        float host = host_depth[pixel];
        if (!inside || !(push.depth_test == DEPTH_TEST_LESS ? z < host : z > host)) return;
        host_depth[pixel] = z;
    }

    vec3 c;
    if (frame.shading_mode == SHADING_ALBEDO) c = albedo;
    else if (frame.shading_mode == SHADING_NORMAL) c = n * 0.5 + 0.5;
    else if (frame.shading_mode == SHADING_DEPTH) c = vec3(1.0 / (1.0 + depth));
    else if (frame.shading_mode == SHADING_ITERATIONS) c = heatmap(h.iter);
    else {
        float visible = uintBitsToFloat(shadow_hits[i].x) > 1.0 ? 1.0 : 0.0;
        uint open = 0u;
        for (uint k = 0u; k < frame.ao_rays; k++) {
            if (uintBitsToFloat(ao_hits[i * frame.ao_rays + k].x) > 1.0) open++;
        }
        float ao = frame.ao_rays == 0u ? 1.0 : float(open) / float(frame.ao_rays);
        vec2 cone = cone_factors[i];
        if (cone.x >= 0.0) visible = cone.x;
        if (cone.y >= 0.0) ao = cone.y;
        c = lighting(albedo, n, visible, ao);
    }
    imageStore(out_image, ivec2(px), vec4(target_encode(c, frame.shading_mode), 1.0));
}
