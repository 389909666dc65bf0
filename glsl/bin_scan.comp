#version 460
// Binning stage 3: exclusive prefix sum of `count` words (one workgroup). Each invocation
// sums a contiguous chunk, the chunk totals are scanned in shared memory, then each
// invocation writes its chunk's prefixes. CPU twin: esvo::render::binning::exclusive_scan.
layout(local_size_x = BIN_WORKGROUP) in;

layout(push_constant) uniform Push { uint count; } pc;

layout(std430, binding = 0) readonly buffer Input { uint values[]; };
layout(std430, binding = 1) writeonly buffer Output { uint prefix[]; };

shared uint totals[BIN_WORKGROUP];

void main() {
    uint t = gl_LocalInvocationID.x;
    uint chunk = (pc.count + BIN_WORKGROUP - 1u) / BIN_WORKGROUP;
    uint begin = min(t * chunk, pc.count);
    uint end = min(begin + chunk, pc.count);
    uint sum = 0u;
    for (uint i = begin; i < end; i++) sum += values[i];
    totals[t] = sum;
    barrier();
    // Hillis-Steele inclusive scan of the chunk totals (log2 steps).
    for (uint step = 1u; step < BIN_WORKGROUP; step <<= 1) {
        uint add = t >= step ? totals[t - step] : 0u;
        barrier();
        totals[t] += add;
        barrier();
    }
    uint run = totals[t] - sum;
    for (uint i = begin; i < end; i++) {
        uint v = values[i];
        prefix[i] = run;
        run += v;
    }
}
