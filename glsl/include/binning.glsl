// Ray sort keys of the binning kernels. Only correctly rounded operations (add, multiply,
// compare) decide a bin, so the CPU twin (src/render/binning/cpu.rs) agrees bit for bit.

#ifndef ESVO_BINNING_GLSL
#define ESVO_BINNING_GLSL

// floor(a / b) for a >= 0, b > 0, decided by correctly rounded products only, clamped to
// [0, limit - 1].
uint bin_floor_div(float a, float b, uint limit) {
    uint k = uint(clamp(a / b, 0.0, float(limit - 1u)));
    // Fix the estimate of the (approximate) division: at most a step either way.
    for (uint s = 0u; s < 2u; s++) {
        precise float lo = float(k) * b;
        if (k > 0u && lo > a) k -= 1u;
    }
    for (uint s = 0u; s < 2u; s++) {
        precise float hi = float(k + 1u) * b;
        if (k + 1u < limit && hi <= a) k += 1u;
    }
    return k;
}

// Octahedral bin of direction d (res x res bins): (v * res + u).
uint bin_direction(vec3 d, uint res) {
    precise float s = abs(d.x) + abs(d.y) + abs(d.z);
    // Scaled by s: the octahedral coordinates are (x, y) / s.
    precise float x = d.x;
    precise float y = d.y;
    if (d.z < 0.0) {
        float sx = d.x < 0.0 ? -1.0 : 1.0;
        float sy = d.y < 0.0 ? -1.0 : 1.0;
        precise float fx = (s - abs(d.y)) * sx;
        precise float fy = (s - abs(d.x)) * sy;
        x = fx;
        y = fy;
    }
    // u = (x / s + 1) / 2 in [0, 1]: bin = floor((x + s) * res / (2 s)).
    precise float ax = (x + s) * float(res);
    precise float ay = (y + s) * float(res);
    precise float b = s * 2.0;
    return bin_floor_div(ay, b, res) * res + bin_floor_div(ax, b, res);
}

uint bin_spread3(uint v) {
    uint r = 0u;
    for (uint b = 0u; b < BIN_MORTON_BITS; b++) r |= ((v >> b) & 1u) << (3u * b);
    return r;
}

// Morton code of the origin in the octree cube [1, 2)^3, BIN_MORTON_BITS per axis.
uint bin_morton(vec3 o) {
    const float cells = float(1u << BIN_MORTON_BITS);
    precise vec3 f = (o - vec3(1.0)) * cells;
    uvec3 q = uvec3(clamp(f, vec3(0.0), vec3(cells - 1.0)));
    return bin_spread3(q.x) | (bin_spread3(q.y) << 1) | (bin_spread3(q.z) << 2);
}

uint bin_ray_key(vec3 o, vec3 d, uint mode, uint res, uint key_bits) {
    uint empty = (1u << key_bits) - 1u;
    if (d == vec3(0.0)) return empty;
    if (mode == BIN_MODE_OCTANT) return (d.x > 0.0 ? 1u : 0u) | (d.y > 0.0 ? 2u : 0u) | (d.z > 0.0 ? 4u : 0u);
    uint dir = bin_direction(d, res);
    if (mode == BIN_MODE_SORT) return (dir << (3u * BIN_MORTON_BITS)) | bin_morton(o);
    return dir;
}

#endif
