#version 460
// variants: scatter=BIN_SCATTER_BACK
// Applies a binning permutation. Base variant (gather the rays into sorted order):
// out[i] = in[perm[i]]. `scatter` variant (hits back to the original ray order):
// out[perm[i]] = in[i]. Elements are 32 bytes (uvec4 x 2) for rays, 16 for hits.
layout(local_size_x = BIN_WORKGROUP) in;

layout(push_constant) uniform Push { uint count; uint vec4s_per_item; } pc;

layout(std430, binding = 0) readonly buffer Input { uvec4 src[]; };
layout(std430, binding = 1) readonly buffer Perm { uint perm[]; };
layout(std430, binding = 2) writeonly buffer Output { uvec4 dst[]; };

void main() {
    uint i = gl_GlobalInvocationID.y * (gl_NumWorkGroups.x * BIN_WORKGROUP) + gl_GlobalInvocationID.x;
    if (i >= pc.count) return;
    uint p = perm[i];
    for (uint k = 0u; k < pc.vec4s_per_item && k < 2u; k++) {
#ifdef BIN_SCATTER_BACK
        dst[p * pc.vec4s_per_item + k] = src[i * pc.vec4s_per_item + k];
#else
        dst[i * pc.vec4s_per_item + k] = src[p * pc.vec4s_per_item + k];
#endif
    }
}
