//! Helpers shared by the integration tests.

#[cfg(feature = "cli")]
pub mod cli;
pub mod dag;
#[cfg(feature = "vulkan")]
pub mod edits;
#[cfg(feature = "vulkan")]
#[path = "../../examples/embed.rs"]
pub mod embed;
pub mod file;
#[cfg(feature = "vulkan")]
pub mod gpu;
pub mod raycast;
pub mod render;
pub mod voxelize;
