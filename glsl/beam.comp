#version 460
// variants: dag=ESVO_DAG; dag_packed=ESVO_DAG,ESVO_DAG_PACKED
// Beam optimisation, coarse pass (SPEC.md §8.4): one ray per corner of each 4x4
// pixel block, cast with a 4*2.83-pixel footprint and contours off; stores a conservative
// start t for the full-resolution rays of the blocks around it.
// The `dag` variant casts through an SVDAG (include/dag_raycast.glsl). No CPU twin: tests compare beam-on frames with beam-off frames (render_image.rs).
#extension GL_GOOGLE_include_directive : require

layout(local_size_x = WORKGROUP_SIZE) in;

#include "frame.glsl"
#ifdef ESVO_DAG
#include "dag_raycast.glsl"
#else
#include "raycast.glsl"
#endif

layout(std430, binding = 1) writeonly buffer Coarse { float coarse[]; };

void main() {
    uint cw = (frame.width + BEAM_BLOCK - 1u) / BEAM_BLOCK + 1u;
    uint ch = (frame.height + BEAM_BLOCK - 1u) / BEAM_BLOCK + 1u;
    uint k = gl_GlobalInvocationID.x;
    if (k >= cw * ch) return;
    uint i = k % cw, j = k / cw;
    // Through the pixel corner (4i, 4j): no +0.5.
    precise float x = (float(i * BEAM_BLOCK) / float(frame.width)) * 2.0 - 1.0;
    precise float y = 1.0 - (float(j * BEAM_BLOCK) / float(frame.height)) * 2.0;
    precise vec3 d = frame.forward + x * frame.right + y * frame.up;
#ifdef ESVO_DAG
    DagCastResult r = dag_cast(frame.origin, d, 0.0, frame.dir_sz * (float(BEAM_BLOCK) * 2.83), frame.root, int(frame.dag_depth));
#else
    CastResult r = esvo_cast(frame.origin, d, 0.0, frame.dir_sz * (float(BEAM_BLOCK) * 2.83), frame.root);
#endif
    float t = r.t;
    if (t < 1.0) {
        float edge = uintBitsToFloat(uint(r.scale - int(S_MAX) + 127) << 23);
        t = max(t - edge / length(d) * 0.5, 0.0);
    }
    coarse[k] = t;
}
