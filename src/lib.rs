//! esvo: a Vulkan-native sparse voxel octree renderer in the exact ESVO format of
//! Laine & Karras (2010).
//!
//! - [`format`]: the format on the CPU (builder, `.esvo` file, reference ray cast);
//! - [`scene`]: built-in procedural scenes;
//! - [`gpu`]: a thin ownership layer over `ash` (owned or borrowed devices);
//! - [`render`]: the GPU ray cast and deferred shading (`Renderer`, `GpuScene`), their CPU
//!   twins, image and AOV output (embedding: `docs/EMBEDDING.md`);
//! - [`shaders`]: the GLSL kernels, compiled at build time or from disk.
//! - [`voxelize`]: glTF meshes and MagicaVoxel models to voxel streams.
//! - [`output`]: all-or-nothing output files (the one atomic writer).

pub mod abi;
pub mod constants;
pub mod format;
pub mod gpu;
pub mod output;
pub mod profile;
pub mod render;
pub mod scene;
pub mod shaders;
pub mod voxelize;
