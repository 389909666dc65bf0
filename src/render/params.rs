//! The per-frame uniform block ([`FrameParams`], laid out in `crate::abi::frame`) filled
//! from a camera, a cube, the lights and a scene.

use super::{GpuScene, Lighting, RayGen, ShadingMode};
use crate::constants::{ATTRIB_COMPACT, ATTRIB_COMPACT6, ATTRIB_PALETTE};
use crate::format::{AttributeMode, Cube};

pub use crate::abi::frame::{address_words, FrameParams};

impl FrameParams {
    /// The block of one frame; the device addresses, the beam flag and the contour flag
    /// are the renderer's to fill.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        gen: &RayGen,
        cube: &Cube,
        light: &Lighting,
        ray_count: u32,
        mode: ShadingMode,
        attributes: AttributeMode,
        seed: u32,
        root: u32,
    ) -> Self {
        FrameParams {
            origin: gen.origin,
            dir_sz: gen.dir_sz,
            forward: gen.forward,
            reach: gen.reach,
            right: gen.right,
            cube_size: cube.size,
            up: gen.up,
            // The AO radius is given as a fraction of the cube edge: octree units already.
            ao_length: light.ao_radius,
            sun_dir: light.sun_dir.to_array(),
            sun_intensity: light.sun_intensity,
            sun_colour: light.sun_colour.to_array(),
            ambient_intensity: light.ambient_intensity,
            sky_colour: light.sky_colour.to_array(),
            ground_colour: light.ground_colour.to_array(),
            width: gen.width,
            height: gen.height,
            ray_count,
            ao_rays: light.ao_rays,
            shading_mode: mode.code(),
            attribute_mode: attributes_code(attributes),
            seed,
            root,
            lod_scale: 1.0,
            ..FrameParams::default()
        }
    }
}

impl FrameParams {
    /// Fill the members that describe `scene` (root, attribute mode, device addresses,
    /// bounds, contour flag): all a kernel needs to fetch the scene's words and attributes.
    pub fn set_scene(&mut self, scene: &GpuScene) {
        self.root = scene.root();
        self.attribute_mode = attributes_code(scene.attributes());
        let (base, records) = scene.compact_addresses();
        self.words_addr = address_words(scene.words_address());
        self.compact_base_addr = address_words(base);
        self.compact_records_addr = address_words(records);
        self.contours = u32::from(scene.has_contours());
        let [words, base_entries, records, _] = scene.bounds();
        self.word_count = words;
        self.compact_base_count = base_entries;
        self.compact_record_count = records;
        self.dag_depth = scene.dag_depth().unwrap_or(0);
    }
}

/// The attribute-mode code the shaders switch on (`frame.attribute_mode`).
pub fn attributes_code(a: AttributeMode) -> u32 {
    match a {
        AttributeMode::Palette => ATTRIB_PALETTE,
        AttributeMode::Compact => ATTRIB_COMPACT,
        AttributeMode::Compact6 => ATTRIB_COMPACT6,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn std140_layout_of_the_frame_block() {
        // std140: a vec3 is 16-aligned and the float after it fills its slot; uvec2 is
        // 8-aligned. The struct must have the offsets glslang gives `Frame`.
        use std::mem::{offset_of, size_of};
        assert_eq!(size_of::<FrameParams>(), 14 * 16);
        assert_eq!(offset_of!(FrameParams, dir_sz), 12);
        assert_eq!(offset_of!(FrameParams, ground_colour), 7 * 16);
        assert_eq!(offset_of!(FrameParams, width), 8 * 16);
        assert_eq!(offset_of!(FrameParams, words_addr), 10 * 16);
        assert_eq!(offset_of!(FrameParams, compact_records_addr), 11 * 16);
        assert_eq!(offset_of!(FrameParams, contours), 11 * 16 + 12);
        assert_eq!(offset_of!(FrameParams, word_count), 12 * 16);
        assert_eq!(address_words(0x1234_5678_9abc_def0), [0x9abc_def0, 0x1234_5678]);
    }
}
