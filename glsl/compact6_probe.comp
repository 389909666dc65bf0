#version 460
// Decodes every 6-byte compact record of `records` (packed back to back, read as words)
// with esvo_decode_compact6, for the test against its CPU twin. Output per record, 4 words:
// sRGB bytes (R | G<<8 | B<<16), then the normal's x, y, z as float bits.
#include <common.glsl>
#include <compact6.glsl>

layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

layout(set = 0, binding = 0, std430) readonly buffer Records {
    uint words[];
};

layout(set = 0, binding = 1, std430) writeonly buffer Decoded {
    uint decoded[];
};

void main() {
    uint i = gl_GlobalInvocationID.x;
    // Whole records only, and only as many as the output holds.
    uint byte0 = i * 6u;
    if (byte0 + 6u > uint(words.length()) * 4u || 4u * i + 3u >= uint(decoded.length())) return;
    uint w = byte0 >> 2;
    uint sh = (byte0 & 3u) * 8u; // 0 or 16
    uint lo = sh == 0u ? words[w] : ((words[w] >> 16) | (words[w + 1u] << 16));
    uint hi = sh == 0u ? words[w + 1u] : (words[w + 1u] >> 16);
    vec3 srgb, n;
    esvo_decode_compact6(lo, hi, srgb, n);
    uvec3 b = uvec3(round(srgb * 255.0));
    decoded[4u * i] = b.r | (b.g << 8) | (b.b << 16);
    decoded[4u * i + 1u] = floatBitsToUint(n.x);
    decoded[4u * i + 2u] = floatBitsToUint(n.y);
    decoded[4u * i + 3u] = floatBitsToUint(n.z);
}
