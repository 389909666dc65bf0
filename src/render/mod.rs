//! Rendering: cameras and ray generation, and (on the GPU) the passes that order a frame.

pub mod camera;

pub use camera::{pixel_of_ray, tiled_ray_count, Camera, RayGen};
