// Divergence counters of the profiling kernels (SPEC.md §8.1, docs/PROFILING.md).
//
// At every event site each active invocation contributes `n` to the event's lane total
// (summed over the subgroup with subgroupAdd) and the subgroup contributes `n` once to the
// event's subgroup total (the elected invocation adds both). SIMD efficiency of an event is
// lanes / (subgroup executions * subgroup size).
//
// Buffer layout (COUNTER_WORDS words): [2e] lanes of event e, [2e+1] subgroup executions of
// event e, [COUNTER_CLOCK_WORD..+1] the subgroup clock total of the traversal (low, high).
// The including kernel declares nothing else at binding ESVO_COUNTER_BINDING (default 2).

#ifndef ESVO_COUNTERS_GLSL
#define ESVO_COUNTERS_GLSL

#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#ifdef ESVO_CLOCK
#extension GL_ARB_shader_clock : require
#endif

#ifndef ESVO_COUNTER_BINDING
#define ESVO_COUNTER_BINDING 2
#endif

layout(std430, binding = ESVO_COUNTER_BINDING) coherent buffer Counters { uint counters[]; };

void esvo_count_event(uint e, uint n) {
    uint lanes = subgroupAdd(n);
    if (subgroupElect()) {
        atomicAdd(counters[e * 2u], lanes);
        atomicAdd(counters[e * 2u + 1u], n);
    }
}

#define ESVO_EVENT(e, n) esvo_count_event(e, n)

// Clock of one subgroup around the traversal (VK_KHR_shader_clock, subgroup scope). The
// elected invocation adds the longest lane's span to a 64-bit total kept as two words.
#ifdef ESVO_CLOCK
uvec2 esvo_clock_start;
#define ESVO_CLOCK_BEGIN() esvo_clock_start = clock2x32ARB()
void esvo_clock_end() {
    uvec2 now = clock2x32ARB();
    uint lo = now.x - esvo_clock_start.x;
    uint span = subgroupMax(lo);
    if (subgroupElect()) {
        uint old = atomicAdd(counters[COUNTER_CLOCK_WORD], span);
        if (old + span < old) atomicAdd(counters[COUNTER_CLOCK_WORD + 1u], 1u);
    }
}
#define ESVO_CLOCK_END() esvo_clock_end()
#else
#define ESVO_CLOCK_BEGIN()
#define ESVO_CLOCK_END()
#endif

#endif
