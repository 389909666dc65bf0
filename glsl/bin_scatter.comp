#version 460
// Binning stage 4: stable scatter of (key, index) pairs to their sorted place for one radix
// digit: destination = offsets[digit * blocks + block] + the number of earlier rays of the
// block with the same digit. CPU twin: esvo::render::binning::scatter.
layout(local_size_x = BIN_WORKGROUP) in;

layout(push_constant) uniform Push { uint ray_count; uint shift; uint blocks; } pc;

layout(std430, binding = 0) readonly buffer KeysIn { uint keys_in[]; };
layout(std430, binding = 1) readonly buffer IndicesIn { uint indices_in[]; };
layout(std430, binding = 2) readonly buffer Offsets { uint offsets[]; };
layout(std430, binding = 3) writeonly buffer KeysOut { uint keys_out[]; };
layout(std430, binding = 4) writeonly buffer IndicesOut { uint indices_out[]; };

shared uint digits[BIN_WORKGROUP];

void main() {
    uint t = gl_LocalInvocationID.x;
    uint block = gl_WorkGroupID.x;
    uint i = block * BIN_WORKGROUP + t;
    bool live = i < pc.ray_count;
    uint key = live ? keys_in[i] : 0u;
    uint digit = (key >> pc.shift) & (RADIX_BINS - 1u);
    digits[t] = live ? digit : 0xFFFFFFFFu;
    barrier();
    if (!live) return;
    uint rank = 0u;
    for (uint j = 0u; j < t; j++) rank += digits[j] == digit ? 1u : 0u;
    uint dst = offsets[digit * pc.blocks + block] + rank;
    keys_out[dst] = key;
    indices_out[dst] = indices_in[i];
}
