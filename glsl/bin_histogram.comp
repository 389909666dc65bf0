#version 460
// Binning stage 2: per block of BIN_BLOCK rays, the count of each radix digit
// ((key >> shift) & (RADIX_BINS - 1), below `bins`: the key bits left in this pass),
// stored digit-major: hist[digit * blocks + block].
// CPU twin: esvo::render::binning::histogram.
layout(local_size_x = BIN_BLOCK) in;

layout(push_constant) uniform Push { uint ray_count; uint shift; uint blocks; uint bins; } pc;

layout(std430, binding = 0) readonly buffer Keys { uint keys[]; };
layout(std430, binding = 1) writeonly buffer Hist { uint hist[]; };

shared uint counts[RADIX_BINS];

void main() {
    uint t = gl_LocalInvocationID.x;
    uint block = gl_WorkGroupID.x;
    for (uint d = t; d < RADIX_BINS; d += BIN_BLOCK) counts[d] = 0u;
    barrier();
    uint i = block * BIN_BLOCK + t;
    if (i < pc.ray_count) atomicAdd(counts[(keys[i] >> pc.shift) & (RADIX_BINS - 1u)], 1u);
    barrier();
    for (uint d = t; d < min(pc.bins, RADIX_BINS); d += BIN_BLOCK) hist[d * pc.blocks + block] = counts[d];
}
