#version 460
// Primary rays of a pinhole camera (docs/CLI.md), in octree space; CPU twin:
// render::camera::RayGen::ray. Ray i belongs to pixel_of_ray(i); threads past the image
// write empty rays (zero direction), which trace.comp skips. With the beam pass on
// (frame.beam), each ray starts at the conservative t0 of its 4x4 block (§8.4).
#extension GL_GOOGLE_include_directive : require

layout(local_size_x = WORKGROUP_SIZE) in;

#include "frame.glsl"
#include "pixel_order.glsl"

layout(std430, binding = 1) writeonly buffer Rays { Ray rays[]; };
layout(std430, binding = 2) readonly buffer Coarse { float coarse[]; };

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= frame.ray_count) return;
    uvec2 p;
    if (!pixel_of_ray(i, frame.width, frame.height, p)) {
        rays[i] = RAY_EMPTY;
        return;
    }
    precise float x = ((float(p.x) + 0.5) / float(frame.width)) * 2.0 - 1.0;
    precise float y = 1.0 - ((float(p.y) + 0.5) / float(frame.height)) * 2.0;
    precise vec3 d = frame.forward + x * frame.right + y * frame.up;
    // The LOD footprint: lod_scale pixels (0 turns the cut-off off). The beam pass keeps
    // its own, pixel-based footprint: its start t is conservative at any LOD.
    precise float lod_sz = frame.dir_sz * frame.lod_scale;
    if (frame.beam != 0u) {
        uint cw = (frame.width + BEAM_BLOCK - 1u) / BEAM_BLOCK + 1u;
        uint bx = p.x / BEAM_BLOCK, by = p.y / BEAM_BLOCK;
        uint c = by * cw + bx;
        float t0 = min(min(coarse[c], coarse[c + 1u]), min(coarse[c + cw], coarse[c + cw + 1u]));
        t0 = min(t0, 0.9999);
        // Re-parameterise so that t' in [0,1] spans [t0, 1]; the footprint follows.
        precise vec3 o = frame.origin + t0 * d;
        rays[i] = Ray(vec4(o, t0 * lod_sz), vec4(d * (1.0 - t0), lod_sz * (1.0 - t0)));
        return;
    }
    rays[i] = Ray(vec4(frame.origin, 0.0), vec4(d, lod_sz));
}
