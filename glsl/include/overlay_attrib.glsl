// The attributes of a frame's hits that the edit overlay decides (docs/EDITING.md), for
// the overlay variants of shade.comp and secondary.comp. The primary trace's voxel record
// of ray i names the attribute slot `brick · 512 + voxel` of an added or painted voxel
// (OVERLAY_NONE: the octree's attributes stand). The including shader declares
// `overlay_words` (the bricks, OVERLAY_BRICK_WORDS dwords each; Rust twin: edit::gpu) and
// `overlay_voxels` (one uvec4 per primary ray), and includes frame.glsl and attrib.glsl.
// A record or slot out of range reads as "no overlay attribute".

#ifndef ESVO_OVERLAY_ATTRIB_GLSL
#define ESVO_OVERLAY_ATTRIB_GLSL

// Dword offsets inside a brick: three 16-dword masks (added first), then the colours and
// the normals (edit::gpu's COLOUR_AT and NORMAL_AT).
#define OVERLAY_COLOUR_AT 48u
#define OVERLAY_NORMAL_AT 560u

// The overlay attribute slot of primary ray i's hit, or OVERLAY_NONE.
uint overlay_slot_of(uint i) {
    if (i >= uint(overlay_voxels.length())) return OVERLAY_NONE;
    uint s = overlay_voxels[i].w;
    uint bricks = uint(overlay_words.length()) / OVERLAY_BRICK_WORDS;
    return s != OVERLAY_NONE && (s >> 9) < bricks ? s : OVERLAY_NONE;
}

uint overlay_slot_word(uint slot, uint at) {
    return overlay_words[(slot >> 9) * OVERLAY_BRICK_WORDS + at];
}

// Whether the overlay added the voxel of `slot` (else it painted an octree voxel).
bool overlay_slot_added(uint slot) {
    uint li = slot & 511u;
    return ((overlay_slot_word(slot, li >> 5) >> (li & 31u)) & 1u) != 0u;
}

vec3 overlay_slot_albedo(uint slot) {
    return srgb_to_linear(esvo_decode_colour(overlay_slot_word(slot, OVERLAY_COLOUR_AT + (slot & 511u))).rgb);
}

// The brick stores the palette's raw normal (spec §5.3), so an added voxel shades as the
// flushed octree's palette value does.
vec3 overlay_slot_normal(uint slot) {
    return esvo_decode_raw_normal(overlay_slot_word(slot, OVERLAY_NORMAL_AT + (slot & 511u)));
}

// fetch_attributes for primary ray i's hit (node, c): an added voxel's albedo and normal
// from its brick, a painted voxel's albedo from its brick and its normal from the octree.
// `added` says which voxel the overlay added (no descriptor stands behind its record).
bool overlay_fetch_attributes(uint i, uint node, uint c, vec3 fallback_normal, out vec3 albedo, out vec3 normal, out bool added) {
    uint s = overlay_slot_of(i);
    added = s != OVERLAY_NONE && overlay_slot_added(s);
    if (added) {
        albedo = overlay_slot_albedo(s);
        normal = overlay_slot_normal(s);
        return false;
    }
    bool on_contour = fetch_attributes(node, c, fallback_normal, albedo, normal);
    if (s != OVERLAY_NONE) albedo = overlay_slot_albedo(s);
    return on_contour;
}

#endif
