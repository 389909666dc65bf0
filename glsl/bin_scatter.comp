#version 460
// Binning stage 4: stable scatter of (key, index) pairs to their sorted place for one radix
// digit: destination = offsets[digit * blocks + block] + the number of earlier rays of the
// block with the same digit. That rank is the rank inside the subgroup (lanes with equal
// digits found by one ballot per digit bit) plus the counts of that digit in the block's
// earlier subgroups (shared memory). CPU twin: esvo::render::binning::scatter.
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_ballot : require
layout(local_size_x = BIN_BLOCK) in;

layout(push_constant) uniform Push { uint ray_count; uint shift; uint blocks; uint bins; } pc;

layout(std430, binding = 0) readonly buffer KeysIn { uint keys_in[]; };
layout(std430, binding = 1) readonly buffer IndicesIn { uint indices_in[]; };
layout(std430, binding = 2) readonly buffer Offsets { uint offsets[]; };
layout(std430, binding = 3) writeonly buffer KeysOut { uint keys_out[]; };
layout(std430, binding = 4) writeonly buffer IndicesOut { uint indices_out[]; };

// Per subgroup of the block (subgroups of at least 4 invocations), per digit: its count.
const uint MAX_SUBGROUPS = BIN_BLOCK / 4u;
shared uint sg_counts[MAX_SUBGROUPS * RADIX_BINS];

void main() {
    uint t = gl_LocalInvocationID.x;
    uint block = gl_WorkGroupID.x;
    uint i = block * BIN_BLOCK + t;
    bool live = i < pc.ray_count;
    uint key = live ? keys_in[i] : 0u;
    uint digit = (key >> pc.shift) & (RADIX_BINS - 1u);
    uint sg = gl_SubgroupID;
    uint nsg = min(gl_NumSubgroups, MAX_SUBGROUPS);
    uint bins = min(pc.bins, RADIX_BINS);
    for (uint k = t; k < nsg * bins; k += BIN_BLOCK) sg_counts[(k / bins) * RADIX_BINS + k % bins] = 0u;
    barrier();

    uvec4 peers = subgroupBallot(live);
    for (uint b = 0u; b < RADIX_BITS && (1u << b) < bins; b++) {
        bool bit = ((digit >> b) & 1u) != 0u;
        uvec4 vote = subgroupBallot(bit);
        peers &= bit ? vote : ~vote;
    }
    uint in_rank = subgroupBallotBitCount(peers & gl_SubgroupLtMask);
    if (live && in_rank == 0u && sg < MAX_SUBGROUPS) sg_counts[sg * RADIX_BINS + digit] = subgroupBallotBitCount(peers);
    barrier();
    if (!live) return;
    uint rank = in_rank;
    for (uint s = 0u; s < sg && s < MAX_SUBGROUPS; s++) rank += sg_counts[s * RADIX_BINS + digit];
    uint dst = offsets[digit * pc.blocks + block] + rank;
    keys_out[dst] = key;
    indices_out[dst] = indices_in[i];
}
