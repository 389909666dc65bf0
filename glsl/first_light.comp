#version 460
// First light: every pixel gets a colour derived from its position, so the CPU twin
// (`esvo::gpu::first_light_pixel`) can check each one.
#include <common.glsl>

layout(local_size_x = 8, local_size_y = 8, local_size_z = 1) in;

layout(set = 0, binding = 0, rgba8) uniform writeonly image2D target;

layout(push_constant) uniform Params {
    uint width;
    uint height;
} params;

uvec4 first_light_pixel(uint x, uint y) {
    return uvec4((x * 7u + y * 3u) & 255u, (x ^ y) & 255u, ((x * y) >> 2) & 255u, 255u);
}

void main() {
    uvec2 p = gl_GlobalInvocationID.xy;
    if (p.x >= params.width || p.y >= params.height) {
        return;
    }
    vec4 colour = vec4(first_light_pixel(p.x, p.y)) / 255.0;
    imageStore(target, ivec2(p), colour);
}
