//! Rendering: cameras and ray generation, the shading model, and (on the GPU) the passes
//! that order a frame.

pub mod camera;
pub mod params;
pub mod shade;

pub use camera::{pixel_of_ray, tiled_ray_count, Camera, RayGen};
pub use params::FrameParams;
pub use shade::{Lighting, ShadingMode};
