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
    vec4 sun_dir;    // xyz: unit vector toward the sun
    uint ray_count;
    uint ray_type;   // 1 shadow, 2 ao, 3 diffuse
    uint seed;
    float ao_length; // AO ray length in octree units
} pc;

struct Ray { vec4 origin_sz; vec4 dir_sz; };
layout(std430, binding = 0) readonly buffer Primary { Ray primary_rays[]; };
layout(std430, binding = 1) readonly buffer PrimaryHits { uvec4 primary_hits[]; };
layout(std430, binding = 2) writeonly buffer Out { Ray out_rays[]; };

uint ray_hash(uint x) {
    x ^= x >> 16; x *= 0x7feb352du;
    x ^= x >> 15; x *= 0x846ca68bu;
    x ^= x >> 16;
    return x;
}

void main() {
    uint i = gl_GlobalInvocationID.y * (gl_NumWorkGroups.x * WORKGROUP_SIZE) + gl_GlobalInvocationID.x;
    if (i >= pc.ray_count) return;
    uvec4 h = primary_hits[i];
    float t = uintBitsToFloat(h.x);
    uint face = (h.z >> GBUF_FACE_SHIFT) & 7u;
    uint scale = (h.z >> GBUF_SCALE_SHIFT) & 31u;
    Ray r = primary_rays[i];
    if (t > 1.0 || r.dir_sz.xyz == vec3(0.0)) {
        out_rays[i] = Ray(vec4(0.0), vec4(0.0));
        return;
    }
    // Face normal; a hit without a known face uses the reversed primary direction.
    vec3 n = -normalize(r.dir_sz.xyz);
    if (face < FACE_NONE) {
        n = vec3(0.0);
        n[face >> 1] = (face & 1u) != 0u ? -1.0 : 1.0;
    }
    float edge = uintBitsToFloat((scale + 127u - S_MAX) << 23);
    vec3 p = r.origin_sz.xyz + t * r.dir_sz.xyz + n * (edge * 0.05 + 1e-6);
    if (pc.ray_type == 1u) {
        out_rays[i] = Ray(vec4(p, 0.0), vec4(pc.sun_dir.xyz * 3.0, 0.0));
        return;
    }
    vec3 t0 = abs(n.x) > 0.5 ? vec3(0.0, 1.0, 0.0) : vec3(1.0, 0.0, 0.0);
    vec3 b1 = normalize(cross(n, t0));
    vec3 b2 = cross(n, b1);
    uint s = ray_hash(i * 0x9E3779B9u + pc.seed * 0x85EBCA6Bu + pc.ray_type);
    float u1 = float(s & 0xFFFFu) / 65536.0;
    float u2 = float(s >> 16) / 65536.0;
    float rad = sqrt(u1);
    float phi = 6.2831853 * u2;
    vec3 dir = b1 * (rad * cos(phi)) + b2 * (rad * sin(phi)) + n * sqrt(max(0.0, 1.0 - u1));
    float len = pc.ray_type == 2u ? pc.ao_length : 3.0;
    out_rays[i] = Ray(vec4(p, 0.0), vec4(dir * len, 0.0));
}
