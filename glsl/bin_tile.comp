#version 460
// `tile` binning: inside each screen tile of BIN_TILE_RAYS consecutive rays (in the tiled
// pixel order), a stable sort by direction key in shared memory. Writes the permutation:
// perm[tile_base + rank] = tile_base + i. CPU twin: esvo::render::binning::tile_permutation.
layout(local_size_x = BIN_TILE_RAYS) in;

layout(push_constant) uniform Push { uint ray_count; } pc;

layout(std430, binding = 0) readonly buffer Keys { uint keys[]; };
layout(std430, binding = 1) writeonly buffer Perm { uint perm[]; };

shared uint tile_keys[BIN_TILE_RAYS];

void main() {
    uint t = gl_LocalInvocationID.x;
    uint base = gl_WorkGroupID.x * BIN_TILE_RAYS;
    uint i = base + t;
    bool live = i < pc.ray_count;
    uint key = live ? keys[i] : 0xFFFFFFFFu;
    tile_keys[t] = key;
    barrier();
    if (!live) return;
    uint rank = 0u;
    for (uint j = 0u; j < BIN_TILE_RAYS; j++) {
        uint k = tile_keys[j];
        rank += (k < key || (k == key && j < t)) ? 1u : 0u;
    }
    perm[base + rank] = i;
}
