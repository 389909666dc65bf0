// Bit fields of child descriptors (SPEC.md §2), page headers, BlockInfo and AttachInfo
// records (§4) and palette nodes (§5). Rust twin: abi::descriptor; the shifts and masks
// are shared constants.
#ifndef ESVO_DESCRIPTOR_GLSL
#define ESVO_DESCRIPTOR_GLSL
// Word x: child pointer (qwords, or to the far slot), far bit, valid mask, non-leaf mask.
#define DESC_CHILD_PTR(x) ((x) >> DESC_CHILD_PTR_SHIFT)
#define DESC_IS_FAR(x) (((x) & DESC_FAR_BIT) != 0u)
#define DESC_VALID_MASK(x) (((x) >> DESC_VALID_SHIFT) & DESC_MASK)
#define DESC_NON_LEAF_MASK(x) ((x) & DESC_MASK)
// Word y: dwords to the first contour word, contour mask.
#define DESC_CONTOUR_PTR(y) ((y) >> DESC_CONTOUR_PTR_SHIFT)
#define DESC_CONTOUR_MASK(y) ((y) & DESC_MASK)
// The page header of the page holding dword n, and AttachInfo `slot` of BlockInfo `bi`.
#define PAGE_HEADER(n) ((n) & ~(PAGE_DWORDS - 1u))
#define ATTACH_INFO(bi, slot) ((bi) + BLOCK_INFO_DWORDS + ATTACH_INFO_DWORDS * (slot))
// PaletteNode: dwords from the data start to the node's values, value mask.
#define PALETTE_PTR(pn) ((pn) >> PALETTE_NODE_PTR_SHIFT)
#define PALETTE_MASK(pn) ((pn) & DESC_MASK)
#endif
