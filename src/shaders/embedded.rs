//! The SPIR-V `build.rs` compiled from `glsl/`, embedded in the binary.

/// SPIR-V bytes aligned to 4 so they can be viewed as words without copying.
#[repr(C, align(4))]
pub(crate) struct Aligned<B: ?Sized>(pub(crate) B);

pub(crate) struct EmbeddedShader {
    pub(crate) name: &'static str,
    pub(crate) file: &'static str,
    pub(crate) spirv: &'static Aligned<[u8]>,
}

pub(crate) static EMBEDDED: &[EmbeddedShader] = include!(concat!(env!("OUT_DIR"), "/embedded_shaders.rs"));
