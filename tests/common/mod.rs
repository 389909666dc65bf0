//! Helpers shared by the integration tests.

#[allow(dead_code)]
pub mod file;
#[cfg(feature = "vulkan")]
#[allow(dead_code)]
pub mod gpu;
#[allow(dead_code)]
pub mod raycast;
#[allow(dead_code)]
pub mod render;
#[allow(dead_code)]
pub mod voxelize;
