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
pub mod cpu;
pub mod dag;
pub mod error;
pub mod gpu_scene;
pub mod image_io;
pub mod params;
pub mod renderer;
pub mod secondary;
pub mod shade;
pub mod structures;
pub mod trace;

pub use camera::{pixel_of_ray, tiled_ray_count, Camera, RayGen};
pub use dag::{DagTracer, SceneTracer};
pub use error::{RenderError, RenderResult};
pub use gpu_scene::GpuScene;
pub use params::FrameParams;
pub use renderer::{render_to_rgba8, FrameSettings, FrameTimings, RenderOutput, RenderTarget, Renderer};
pub use shade::{Lighting, ShadingMode};
pub use trace::{GpuRay, TraceHit, Tracer};
