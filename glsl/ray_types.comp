#version 460
// Secondary rays of the profiler from the primary G-buffer (SPEC.md §8.3), one per
// primary ray, all traced afterwards by trace.comp:
//   RAY_SHADOW:  toward the sun, length 3 (leaves the unit cube from anywhere inside);
//   RAY_AO:      cosine hemisphere around the face normal, short (`length` octree units);
//   RAY_DIFFUSE: cosine hemisphere around the face normal, full length (3).
// Pixels without a hit get empty rays (zero direction).
#extension GL_GOOGLE_include_directive : require

layout(local_size_x = WORKGROUP_SIZE) in;

layout(push_constant) uniform Push {
    vec3 sun_dir;    // unit vector toward the sun
    uint ray_count;
    uint ray_type;   // RAY_SHADOW, RAY_AO or RAY_DIFFUSE
    uint seed;
    float ao_length; // AO ray length in octree units
    uint pad0;       // std430 rounds the block up to 32 bytes (vec3 alignment)
} pc;

#include "ray.glsl"
#include "hit.glsl"
#include "sampling.glsl"

layout(std430, binding = 0) readonly buffer Primary { Ray primary_rays[]; };
layout(std430, binding = 1) readonly buffer PrimaryHits { uvec4 primary_hits[]; };
layout(std430, binding = 2) writeonly buffer Out { Ray out_rays[]; };

void main() {
    uint i = gl_GlobalInvocationID.y * (gl_NumWorkGroups.x * WORKGROUP_SIZE) + gl_GlobalInvocationID.x;
    if (i >= pc.ray_count) return;
    GHit h = unpack_hit(primary_hits[i]);
    Ray r = primary_rays[i];
    if (h.t > 1.0 || r.dir_sz.xyz == vec3(0.0)) {
        out_rays[i] = RAY_EMPTY;
        return;
    }
    // Face normal; a hit without a known face uses the reversed primary direction.
    vec3 n = h.face < FACE_NONE ? face_normal(h.face) : -normalize(r.dir_sz.xyz);
    float edge = uintBitsToFloat((h.scale + 127u - S_MAX) << 23);
    vec3 p = r.origin_sz.xyz + h.t * r.dir_sz.xyz + n * (edge * 0.05 + 1e-6);
    if (pc.ray_type == RAY_SHADOW) {
        out_rays[i] = Ray(vec4(p, 0.0), vec4(pc.sun_dir * 3.0, 0.0));
        return;
    }
    vec3 b1, b2;
    tangent_basis(n, b1, b2);
    vec3 dir = cosine_hemisphere(n, b1, b2, hash_u32(i * 0x9E3779B9u + pc.seed * 0x85EBCA6Bu + pc.ray_type));
    float len = pc.ray_type == RAY_AO ? pc.ao_length : 3.0;
    out_rays[i] = Ray(vec4(p, 0.0), vec4(dir * len, 0.0));
}
