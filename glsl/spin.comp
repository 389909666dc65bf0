#version 460
// Busy work for tests and timing: invocation i applies a non-linear mixing step
// `iterations` times to data[i] and stores the result (CPU twin in tests/gpu_buffers.rs).
// lavapipe (Mesa 22.3) leaves any single loop after 65 534 iterations: keep `iterations`
// below that and spread longer work over more invocations.

layout(local_size_x = 64, local_size_y = 1, local_size_z = 1) in;

layout(set = 0, binding = 0, std430) buffer Data {
    uint data[];
};

layout(push_constant) uniform Params {
    uint iterations;
    uint count;
} params;

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= params.count) {
        return;
    }
    uint v = data[i];
    for (uint k = 0u; k < params.iterations; ++k) {
        v = (v ^ (v >> 13)) * 1664525u + 1013904223u;
    }
    data[i] = v;
}
