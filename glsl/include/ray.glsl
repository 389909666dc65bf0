// The ray record of every ray buffer; Rust twin: abi::Ray.
// xyz of origin_sz: origin in octree space, w: footprint at the origin (orig_sz);
// xyz of dir_sz: direction (zero marks an empty slot), w: footprint growth per unit t.
#ifndef ESVO_RAY_GLSL
#define ESVO_RAY_GLSL
struct Ray { vec4 origin_sz; vec4 dir_sz; };
#define RAY_EMPTY Ray(vec4(0.0), vec4(0.0))
#endif
