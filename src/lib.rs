//! esvo: a Vulkan-native sparse voxel octree renderer in the exact ESVO format of
//! Laine & Karras (2010).
//!
//! - [`format`](mod@format): the format on the CPU (builder, `.esvo` file, reference ray cast);
//! - [`scene`]: built-in procedural scenes;
//! - [`gpu`]: a thin ownership layer over `ash` (owned or borrowed devices);
//! - [`render`]: the GPU ray cast and deferred shading (`Renderer`, `GpuScene`), their CPU
//!   twins, image and AOV output (embedding: `docs/EMBEDDING.md`);
//! - [`shaders`]: the GLSL kernels, compiled at build time or from disk.
//! - [`voxelize`]: glTF meshes and MagicaVoxel models to voxel streams.
//! - [`output`]: all-or-nothing output files (the one atomic writer).
//! - [`abi`]: every byte layout the host and the kernels share.
//! - [`query`]: collision and proximity queries (occupancy, nearest voxel, segment, box
//!   overlap, sphere sweep) in world coordinates.
//! - [`edit`]: a writable brick overlay over an octree (brushes, CSG, paint) and its flush.
//!
//! Cargo features (all on by default): `vulkan` (`gpu`, `render`, `profile`, `shaders`),
//! `voxelize` (the glTF and MagicaVoxel loaders), `plots` (profile charts), `runtime-shaders`
//! (kernels compiled from a folder at run time), `cli` (the `esvo` program). With
//! `default-features = false` the crate is the format alone: builder, `.esvo` files, the CPU
//! ray cast and queries, the procedural scenes, the voxelizer; no Vulkan, no C++.

// No `unwrap` on anything a user controls: library code returns typed errors (tests may
// unwrap: clippy.toml).
#![deny(clippy::unwrap_used)]

// Named before any other crate so that its archives link after shaderc's (see its docs).
#[cfg(feature = "runtime-shaders")]
extern crate esvo_shaderc_link;

pub mod abi;
pub mod cone;
pub mod constants;
pub mod dag;
pub mod edit;
pub mod format;
// The one home of `unsafe`: Vulkan calls, each with a `// SAFETY:` line.
#[cfg(feature = "vulkan")]
#[allow(unsafe_code)]
pub mod gpu;
pub mod output;
#[cfg(feature = "vulkan")]
pub mod profile;
pub mod progress;
pub mod provenance;
pub mod query;
#[cfg(feature = "vulkan")]
pub mod render;
pub mod scene;
#[cfg(feature = "vulkan")]
pub mod shaders;
pub mod stats;
pub mod stream;
pub mod structures;
pub mod voxelize;

pub use progress::Progress;
