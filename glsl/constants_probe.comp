#version 460
// variants: marked=ESVO_PROBE_MARKER=0xC0FFEEu
// Writes the shared constants this kernel was compiled with, so a test can compare them
// with `esvo::constants::SHARED_CONSTANTS`. Layout of `values`:
//   [0] ESVO_SHARED_CONSTANT_COUNT, [1] variant marker (0 in the base variant),
//   [2..] every shared constant in table order.
#include <common.glsl>

#ifndef ESVO_PROBE_MARKER
#define ESVO_PROBE_MARKER 0u
#endif

layout(local_size_x = 1, local_size_y = 1, local_size_z = 1) in;

layout(set = 0, binding = 0, std430) writeonly buffer Probe {
    uint values[];
};

void main() {
    uint i = 0u;
    values[i++] = ESVO_SHARED_CONSTANT_COUNT;
    values[i++] = ESVO_PROBE_MARKER;
#define X(name) values[i++] = name;
    ESVO_SHARED_CONSTANTS(X)
#undef X
}
