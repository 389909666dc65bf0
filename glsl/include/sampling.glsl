// Sample sequences of the secondary rays; CPU twins in render::shade (hash_u32,
// tangent_basis, cosine_hemisphere), written in the same operation order.
#ifndef ESVO_SAMPLING_GLSL
#define ESVO_SAMPLING_GLSL

// Small integer hash (lowbias32).
uint hash_u32(uint x) {
    x ^= x >> 16; x *= 0x7feb352du;
    x ^= x >> 15; x *= 0x846ca68bu;
    x ^= x >> 16;
    return x;
}

// Two unit vectors completing unit normal n to an orthonormal basis.
void tangent_basis(vec3 n, out vec3 b1, out vec3 b2) {
    vec3 t0 = abs(n.x) > 0.5 ? vec3(0.0, 1.0, 0.0) : vec3(1.0, 0.0, 0.0);
    b1 = normalize(cross(n, t0));
    b2 = cross(n, b1);
}

// Cosine-weighted direction around n (basis b1, b2) from the 32 bits of hash s.
vec3 cosine_hemisphere(vec3 n, vec3 b1, vec3 b2, uint s) {
    float u1 = float(s & 0xFFFFu) / 65536.0;
    float u2 = float(s >> 16) / 65536.0;
    float rad = sqrt(u1);
    float phi = 6.2831853 * u2;
    return b1 * (rad * cos(phi)) + b2 * (rad * sin(phi)) + n * sqrt(max(0.0, 1.0 - u1));
}
#endif
