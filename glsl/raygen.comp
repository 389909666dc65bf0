#version 460
// Primary rays of a pinhole camera (architecture.md §5), in octree space; CPU twin:
// render::camera::RayGen::ray. Ray i belongs to pixel_of_ray(i); threads past the image
// write empty rays (zero direction), which trace.comp skips.
#extension GL_GOOGLE_include_directive : require

layout(local_size_x = WORKGROUP_SIZE) in;

#include "frame.glsl"
#include "pixel_order.glsl"

layout(std430, binding = 1) writeonly buffer Rays { Ray rays[]; };

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= frame.size.z) return;
    uvec2 p;
    if (!pixel_of_ray(i, frame.size.x, frame.size.y, p)) {
        rays[i] = Ray(vec4(0.0), vec4(0.0));
        return;
    }
    precise float x = ((float(p.x) + 0.5) / float(frame.size.x)) * 2.0 - 1.0;
    precise float y = 1.0 - ((float(p.y) + 0.5) / float(frame.size.y)) * 2.0;
    precise vec3 d = frame.forward.xyz + x * frame.right.xyz + y * frame.up.xyz;
    rays[i] = Ray(vec4(frame.origin.xyz, 0.0), vec4(d, frame.forward.w));
}
