//! The per-frame uniform block shared by the raygen, secondary and shade kernels: the Rust
//! twin of `Frame` in `glsl/include/frame.glsl` (std140; every member is a 16-byte vector,
//! so `#[repr(C)]` matches it field for field).

use super::{Lighting, RayGen, ShadingMode};
use crate::format::{AttributeMode, Cube};

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct FrameParams {
    pub origin: [f32; 4],
    /// w: `dir_sz`, the ray footprint per unit t.
    pub forward: [f32; 4],
    /// w: `reach`, world units per unit t along a unit-length world ray.
    pub right: [f32; 4],
    /// w: world cube size.
    pub up: [f32; 4],
    /// w: sun intensity.
    pub sun_dir: [f32; 4],
    pub sun_colour: [f32; 4],
    /// w: ambient intensity.
    pub sky_colour: [f32; 4],
    /// w: AO ray length in octree units.
    pub ground_colour: [f32; 4],
    /// width, height, primary ray count, AO rays per pixel.
    pub size: [u32; 4],
    /// shading mode, attribute mode, frame seed, root dword.
    pub mode: [u32; 4],
    /// xy: node buffer device address; zw: compact base array address.
    pub words_addr: [u32; 4],
    /// xy: compact record array address; z: beam pass on (1) / off (0); w: the octree
    /// has contours (1): shading uses their normals.
    pub records_addr: [u32; 4],
    /// Counts every fetch is checked against: node words, compact base entries, compact
    /// records (`GpuScene::bounds`).
    pub bounds: [u32; 4],
}

impl FrameParams {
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
        let v = |a: [f32; 3], w: f32| [a[0], a[1], a[2], w];
        FrameParams {
            origin: v(gen.origin, 0.0),
            forward: v(gen.forward, gen.dir_sz),
            right: v(gen.right, gen.reach),
            up: v(gen.up, cube.size),
            sun_dir: v(light.sun_dir.to_array(), light.sun_intensity),
            sun_colour: v(light.sun_colour.to_array(), 0.0),
            sky_colour: v(light.sky_colour.to_array(), light.ambient_intensity),
            // The AO radius is given as a fraction of the cube edge: octree units already.
            ground_colour: v(light.ground_colour.to_array(), light.ao_radius),
            size: [gen.width, gen.height, ray_count, light.ao_rays],
            mode: [mode.code(), attributes_code(attributes), seed, root],
            words_addr: [0; 4],
            records_addr: [0; 4],
            bounds: [0; 4],
        }
    }
}

/// The attribute-mode code the shaders switch on (`frame.mode.y`).
pub fn attributes_code(a: AttributeMode) -> u32 {
    match a {
        AttributeMode::Palette => 0,
        AttributeMode::Compact => 1,
    }
}

/// Split a 64-bit device address into the `uvec2` the shaders read.
pub fn address_words(addr: u64) -> [u32; 2] {
    [addr as u32, (addr >> 32) as u32]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_is_thirteen_vec4s() {
        // glsl/include/frame.glsl declares thirteen 16-byte members in this order.
        assert_eq!(std::mem::size_of::<FrameParams>(), 13 * 16);
        assert_eq!(std::mem::offset_of!(FrameParams, size), 8 * 16);
        assert_eq!(std::mem::offset_of!(FrameParams, records_addr), 11 * 16);
        assert_eq!(address_words(0x1234_5678_9abc_def0), [0x9abc_def0, 0x1234_5678]);
    }
}
