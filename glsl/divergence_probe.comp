#version 460
// Planted divergence for the counter test (docs/PROFILING.md): invocation i of each
// subgroup runs the loop i + 1 times, counting EVENT_ITERATION each time, so the loop's
// SIMD efficiency is mean(i + 1) / max(i + 1) = (W + 1) / (2W) at subgroup size W. Every
// invocation also counts EVENT_HIT once outside the loop (efficiency 1).
#extension GL_GOOGLE_include_directive : require
#extension GL_KHR_shader_subgroup_basic : require

layout(local_size_x = WORKGROUP_SIZE) in;

layout(push_constant) uniform Push { uint invocations; } pc;

#define ESVO_COUNTER_BINDING 0
#include "counters.glsl"

void main() {
    if (gl_GlobalInvocationID.x >= pc.invocations) return;
    ESVO_EVENT(EVENT_HIT, 1u);
    uint trips = gl_SubgroupInvocationID + 1u;
    // Capped like every shader loop: at most the subgroup size (<= 128) trips.
    for (uint k = 0u; k < trips && k < 128u; k++) {
        ESVO_EVENT(EVENT_ITERATION, 1u);
    }
}
