#version 460
// A kernel with one of each thing the seam check compares: a push-constant block, a std140
// uniform block, storage buffers and a storage image. tests/abi_check.rs declares its
// interface once as it is and then with one mistake at a time.

layout(local_size_x = 64) in;

layout(push_constant) uniform ProbePush {
    uvec2 words_addr;  // offset 0, 8 bytes
    uint ray_count;    // offset 8
    vec3 sun_dir;      // offset 16, 12 bytes (aligned to 16)
    float ao_length;   // offset 28: fills the vec3's last 4 bytes
    float weights[2];  // offset 32, stride 4: ends at 40, block size 48 (vec3 alignment)
} pc;

layout(std140, binding = 0) uniform Frame {
    vec4 eye;          // offset 0
    uint width;        // offset 16
    uint height;       // offset 20
    float falloff[3];  // offset 32, stride 16 in std140: 48 bytes, block size 80
} frame;

struct Ray { vec4 origin; vec4 dir; };
layout(std430, binding = 1) readonly buffer Rays { Ray rays[]; };
layout(std430, binding = 2) writeonly buffer Hits { uvec4 hits[]; };
layout(binding = 3, rgba8) uniform writeonly image2D target;

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= pc.ray_count) return;
    Ray ray = rays[i];
    float shade = dot(ray.dir.xyz, pc.sun_dir) * pc.ao_length + pc.weights[i & 1u] + frame.falloff[i % 3u];
    hits[i] = uvec4(pc.words_addr, floatBitsToUint(shade), frame.width);
    imageStore(target, ivec2(i % frame.width, i / frame.width), frame.eye * shade);
}
