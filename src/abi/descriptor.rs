//! Bit fields of the words every decoder reads (Rust and `glsl/include/descriptor.glsl`):
//! child descriptors (spec §2), page headers, BlockInfo and AttachInfo records (spec §4),
//! and palette nodes (spec §5). The shifts and masks are shared constants.

pub use crate::constants::{
    ATTACH_INFO_DWORDS, ATTACH_INFO_PTR, ATTACH_INFO_TYPE, BLOCK_INFO_BLOCK_PTR, BLOCK_INFO_DWORDS,
    BLOCK_INFO_NUM_ATTACH, DESC_CHILD_PTR_SHIFT, DESC_CONTOUR_PTR_SHIFT, DESC_FAR_BIT, DESC_MASK,
    DESC_VALID_SHIFT, PAGE_DWORDS, PAGE_HEADER_INFO_PTR, PALETTE_NODE_PTR_SHIFT, PALETTE_VALUE_DWORDS,
};

/// `x[31:17]`: qwords to the first child descriptor, or to the far slot when [`is_far`].
pub const fn child_ptr(x: u32) -> u32 {
    x >> DESC_CHILD_PTR_SHIFT
}

/// `x[16]`: the child pointer points at a far slot.
pub const fn is_far(x: u32) -> bool {
    x & DESC_FAR_BIT != 0
}

/// `x[15:8]`: bit c set when child c exists.
pub const fn valid_mask(x: u32) -> u32 {
    (x >> DESC_VALID_SHIFT) & DESC_MASK
}

/// `x[7:0]`: bit c set when child c has its own descriptor.
pub const fn non_leaf_mask(x: u32) -> u32 {
    x & DESC_MASK
}

/// `y[31:8]`: dwords from the descriptor to its first contour word.
pub const fn contour_ptr(y: u32) -> u32 {
    y >> DESC_CONTOUR_PTR_SHIFT
}

/// `y[7:0]`: bit c set when child c has a contour word.
pub const fn contour_mask(y: u32) -> u32 {
    y & DESC_MASK
}

/// Dword of the page header of the page that holds dword `node`.
pub const fn page_header(node: u32) -> u32 {
    node & !(PAGE_DWORDS - 1)
}

/// Dword of AttachInfo `slot` of the BlockInfo at dword `block_info`.
pub const fn attach_info(block_info: u32, slot: u32) -> u32 {
    block_info.wrapping_add(BLOCK_INFO_DWORDS + ATTACH_INFO_DWORDS * slot)
}

/// PaletteNode bits 31..8: dwords from the attachment data start to the node's values.
pub const fn palette_ptr(node: u32) -> u32 {
    node >> PALETTE_NODE_PTR_SHIFT
}

/// PaletteNode bits 7..0: bit c set when child c has a value.
pub const fn palette_mask(node: u32) -> u32 {
    node & DESC_MASK
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fields_decode_what_the_descriptor_encoder_wrote() {
        let d = crate::format::descriptor::Descriptor {
            child_ptr: 0x5A5A,
            far: true,
            valid_mask: 0xB7,
            non_leaf_mask: 0x25,
            contour_ptr: 0xABCDE,
            contour_mask: 0x91,
        };
        let [x, y] = d.encode();
        assert_eq!((child_ptr(x), is_far(x), valid_mask(x), non_leaf_mask(x)), (0x5A5A, true, 0xB7, 0x25));
        assert_eq!((contour_ptr(y), contour_mask(y)), (0xABCDE, 0x91));
        assert!(!is_far(x & !DESC_FAR_BIT));
        assert_eq!(page_header(3 * PAGE_DWORDS + 17), 3 * PAGE_DWORDS);
        assert_eq!(attach_info(100, 2), 100 + BLOCK_INFO_DWORDS + 2 * ATTACH_INFO_DWORDS);
        assert_eq!((palette_ptr(0x1234_56C3), palette_mask(0x1234_56C3)), (0x12_3456, 0xC3));
    }
}
