//! Pass 3 of the builder (assembly): the output allocated once, each block copied in with
//! its page headers, BlockInfo, AttachInfos, contour words and PaletteNodes.

use super::layout::*;
use super::*;

/// The octree being filled, with the per-node descriptor indices of the layout.
pub(super) struct Building {
    pub(super) tree: Octree,
    pub(super) pos: Vec<Vec<u32>>,
}

impl Building {
    pub(super) fn pos_free(&mut self) {
        self.pos = Vec::new();
    }
}

pub(super) fn assemble(laid: Layout, options: &BuildOptions) -> Result<Building, BuildError> {
    let total = usize::try_from(laid.total).map_err(|_| limit("the octree"))?;
    let mut words = vec![0u32; total];
    let mut blocks = Vec::with_capacity(laid.areas.len());
    let mut base = if laid.palette { Vec::new() } else { vec![u32::MAX; total.div_ceil(2)] };
    let mut records = 0u64;
    for area in laid.areas {
        let s = area.start as usize;
        let bio = area.node.len();
        words[s..s + bio].copy_from_slice(&area.node);
        let bi = s + bio;
        words[bi..bi + 4].copy_from_slice(&block_info_words(bio as u32));
        let q = bio as u64 / 2;
        // Slot 0: contour words (§4.5), then slot 1: attributes; slot 2 (AO) is void.
        let cdata = ATTACH_DATA_OFS;
        let clen = round_up_u64(area.contours, 2) as u32;
        let data = cdata + clen;
        let attr_len = if laid.palette { round_up_u64(q + area.values, 2) as u32 } else { 0 };
        let attr_kind = if laid.palette { ATTACH_TYPE_PALETTE } else { ATTACH_TYPE_VOID };
        let contour_kind = if laid.contours { ATTACH_TYPE_CONTOUR } else { ATTACH_TYPE_VOID };
        let infos = [contour_kind, cdata, attr_kind, data, ATTACH_TYPE_VOID, data + attr_len];
        words[bi + 4..bi + 10].copy_from_slice(&infos);
        let ad = bi + data as usize;
        // Values follow the PaletteNodes, and contour words follow each other, in address
        // order of their descriptors.
        let mut voff = q;
        let mut coff = bio as u64 + cdata as u64;
        for slot in 0..q as u32 {
            if !area.is_desc(slot) {
                continue;
            }
            let valid = (area.node[2 * slot as usize] >> 8) as u8;
            let cmask = area.node[2 * slot as usize + 1] as u8;
            if cmask != 0 {
                let rel = coff - 2 * slot as u64;
                if rel > 0xFF_FFFF {
                    return Err(BuildError::Limit(format!(
                        "contour pointer {rel} exceeds 24 bits; use a smaller block_dwords"
                    )));
                }
                words[s + 2 * slot as usize + 1] = (rel as u32) << DESC_CONTOUR_PTR_SHIFT | cmask as u32;
                coff += cmask.count_ones() as u64;
            }
            if laid.palette {
                if voff > MAX_PALETTE_PTR as u64 {
                    return Err(BuildError::Limit(format!(
                        "palette pointer {voff} exceeds 24 bits; use a smaller block_dwords"
                    )));
                }
                words[ad + slot as usize] = encode_palette_node(voff as u32, valid);
                voff += 2 * valid.count_ones() as u64;
            } else {
                base[s / 2 + slot as usize] =
                    u32::try_from(records).map_err(|_| limit("the record index"))?;
                records += valid.count_ones() as u64;
            }
        }
        let len = (bio + data as usize + attr_len as usize) as u32;
        debug_assert_eq!(coff, bio as u64 + cdata as u64 + area.contours);
        blocks.push(BlockRange { start: area.start, len });
    }
    let mut stats = laid.stats;
    let attributes = if laid.palette {
        AttributeStore::Palette
    } else if options.attributes == AttributeMode::Compact6 {
        stats.attribute_bytes = 4 * base.len() as u64 + 6 * records;
        AttributeStore::Compact6(CompactAttributes { base, records: vec![[0u8; 6]; records as usize] })
    } else {
        stats.attribute_bytes = 4 * base.len() as u64 + 5 * records;
        AttributeStore::Compact(CompactAttributes { base, records: vec![[0u8; 5]; records as usize] })
    };
    let root = blocks[0].start + NODE_ALIGN;
    let tree = Octree {
        words,
        blocks,
        root,
        depth: laid.depth,
        cube: options.cube,
        attributes,
        has_contours: laid.contours,
        stats,
        source: options.source_name.clone(),
        build_options: String::new(),
    };
    Ok(Building { tree, pos: laid.pos })
}
