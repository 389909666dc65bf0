//! Rendering: cameras and ray generation, the shading model, and (on the GPU) the passes
//! that order a frame.
//!
//! - [`GpuScene`]: an octree uploaded for the kernels;
//! - [`dag`]: SVDAG scenes (upload, the `dag_trace` kernel);
//! - [`Tracer`]: the trace pass (`glsl/trace.comp`), for every ray type;
//! - [`Renderer`]: records a whole frame (raygen, primary trace, shadow + AO rays,
//!   deferred shade) into any command buffer and writes any storage image;
//! - [`render_to_rgba8`]: the standalone path (own submission, pixels back);
//! - [`cpu`]: the CPU twin of a frame, the oracle of the image tests.

pub mod binning;
pub mod camera;
pub mod cone;
pub mod cpu;
pub mod dag;
pub mod error;
pub mod gpu_scene;
pub mod image_io;
pub mod overlay;
pub mod params;
pub mod renderer;
pub mod secondary;
pub mod shade;
pub mod structures;
pub mod trace;

/// Camera sets and paths (GPU-free: they live with the camera in [`crate::scene`]).
pub use crate::scene::camera_path;
pub use camera::{pixel_of_ray, tiled_ray_count, Camera, RayGen};
pub use camera::{DepthConvention, MatrixCamera};
pub use cone::Tracing;
pub use dag::{DagLayout, DagTracer, SceneTracer};
pub use error::{RenderError, RenderResult};
pub use gpu_scene::{GpuScene, SceneUpload};
pub use params::FrameParams;
pub use renderer::{
    render_to_rgba8, FrameRequest, FrameSettings, FrameTimings, HostDepth, RenderOutput, RenderTarget,
    Renderer, RendererOptions, TargetFormat, MAX_FRAMES_IN_FLIGHT,
};
pub use shade::{Lighting, ShadingMode};
pub use trace::{GpuRay, TraceHit, Tracer};
