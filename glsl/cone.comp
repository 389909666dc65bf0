#version 460
// Cone-traced ambient occlusion and sun visibility of the primary hits (docs/CONE.md):
// per ray, vec2(sun visibility, AO open fraction), each -1 where its flag is off (the
// shade pass then keeps the ray-traced factor). The cones start where the secondary rays
// start (sampling.glsl's secondary_frame). CPU twin: render::cone::cpu_factors over
// esvo::cone.
#extension GL_GOOGLE_include_directive : require

layout(local_size_x = WORKGROUP_SIZE) in;

#include "frame.glsl"
#include "attrib.glsl"
#include "sampling.glsl"
#include "cone.glsl"

layout(std430, binding = 1) readonly buffer Primary { Ray primary_rays[]; };
layout(std430, binding = 2) readonly buffer PrimaryHits { uvec4 primary_hits[]; };
layout(std430, binding = 3) writeonly buffer Cone { vec2 cone_factors[]; };

layout(push_constant) uniform ConePush {
    uint flags;       // CONE_AO | CONE_SHADOWS
    uint pad0;
    float ao_tan;     // half-angle tangent of the AO cones
    float shadow_tan; // half-angle tangent of the sun cone
} pc;

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= frame.ray_count) return;
    bool want_ao = (pc.flags & CONE_AO) != 0u;
    bool want_shadow = (pc.flags & CONE_SHADOWS) != 0u;
    vec2 out_f = vec2(want_shadow ? 1.0 : -1.0, want_ao ? 1.0 : -1.0);
    GHit h = unpack_hit(primary_hits[i]);
    Ray r = primary_rays[i];
    if (h.t > 1.0 || r.dir_sz.xyz == vec3(0.0) || pc.flags == 0u) {
        cone_factors[i] = out_f;
        return;
    }
    vec3 n_face = face_normal(h.face);
    bool on_contour;
    vec3 n = shading_normal(h.node, h.child, n_face, on_contour);
    bool internal = ((DESC_NON_LEAF_MASK(esvo_word(h.node)) >> h.child) & 1u) != 0u;
    SecondaryFrame f = secondary_frame(r.origin_sz.xyz, r.dir_sz.xyz, h.t, h.scale, h.face, internal, n, on_contour);
    precise vec3 s = r.origin_sz.xyz + h.t * r.dir_sz.xyz;
    vec3 pn = f.face_normal == vec3(0.0) ? f.normal : f.face_normal;
    float d0 = cone_edge(S_MAX - min(h.scale, S_MAX));
    if (want_shadow) {
        out_f.x = 1.0 - cone_occlusion(f.origin, frame.sun_dir, pc.shadow_tan, SECONDARY_FULL_LENGTH, d0, s, pn);
    }
    if (want_ao) {
        precise float occluded = 0.0;
        precise float weight = 0.0;
        for (uint k = 0u; k < CONE_AO_CONES; k++) {
            vec3 dir = cone_ao_dir(k, f.normal, f.b1, f.b2, f.face_normal);
            occluded = occluded + CONE_AO_WEIGHTS[k] * cone_occlusion(f.origin, dir, pc.ao_tan, frame.ao_length, d0, s, pn);
            weight = weight + CONE_AO_WEIGHTS[k];
        }
        out_f.y = 1.0 - occluded / weight;
    }
    cone_factors[i] = out_f;
}
