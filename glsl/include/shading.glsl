// Lighting, sky, heatmap and output encoding of the shade pass; CPU twin: render::shade.
#ifndef ESVO_SHADING_GLSL
#define ESVO_SHADING_GLSL

vec3 sky(vec3 d) {
    float k = clamp(d.y * 0.5 + 0.5, 0.0, 1.0);
    return mix(frame.ground_colour, frame.sky_colour, k);
}

vec3 lighting(vec3 albedo, vec3 n, float visible, float ao) {
    float ndl = max(dot(n, frame.sun_dir), 0.0);
    vec3 direct = frame.sun_colour * (frame.sun_intensity * ndl * visible);
    vec3 ambient = mix(frame.ground_colour, frame.sky_colour, 0.5 + 0.5 * n.y) * (frame.ambient_intensity * ao);
    return albedo * (direct + ambient);
}

// Iterations per ray on a blue-green-yellow-red ramp; 128 iterations and more are red.
vec3 heatmap(uint iter) {
    float x = clamp(float(iter) / 128.0, 0.0, 1.0);
    vec3 a = vec3(0.05, 0.1, 0.6), b = vec3(0.1, 0.8, 0.3), c = vec3(1.0, 0.9, 0.1), d = vec3(0.9, 0.1, 0.05);
    if (x < 1.0 / 3.0) return mix(a, b, x * 3.0);
    if (x < 2.0 / 3.0) return mix(b, c, x * 3.0 - 1.0);
    return mix(c, d, x * 3.0 - 2.0);
}

// Full shading is tone mapped (ACES fit by Narkowicz); every mode is sRGB encoded for the
// 8-bit output except the heatmap, which is already a display colour.
vec3 output_encode(vec3 c, uint mode) {
    if (mode == SHADING_ITERATIONS || mode == SHADING_NORMAL || mode == SHADING_DEPTH) return clamp(c, 0.0, 1.0);
    if (mode == SHADING_FULL) c = clamp((c * (2.51 * c + 0.03)) / (c * (2.43 * c + 0.59) + 0.14), 0.0, 1.0);
    c = clamp(c, 0.0, 1.0);
    return mix(c * 12.92, 1.055 * pow(c, vec3(1.0 / 2.4)) - 0.055, greaterThan(c, vec3(0.0031308)));
}

// What the target stores: 8-bit targets the encoded colour above; HDR targets (hdr
// variants) linear colour, tone mapping and encoding left to the host.
vec3 target_encode(vec3 c, uint mode) {
#ifdef ESVO_HDR
    return mode == SHADING_FULL || mode == SHADING_ALBEDO ? max(c, vec3(0.0)) : clamp(c, 0.0, 1.0);
#else
    return output_encode(c, mode);
#endif
}
#endif
