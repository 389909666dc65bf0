//! Errors of the profiler.

use crate::gpu::GpuError;
use crate::render::RenderError;

#[derive(Debug, thiserror::Error)]
pub enum ProfileError {
    #[error(transparent)]
    Render(#[from] RenderError),
    #[error(transparent)]
    Gpu(#[from] GpuError),
    /// A bad option (ray type, camera set, size, ...).
    #[error("{0}")]
    InvalidArgument(String),
    /// Writing a report, a heatmap or a plot failed.
    #[error("{path}: {reason}")]
    Output { path: String, reason: String },
}

pub type ProfileResult<T> = Result<T, ProfileError>;

/// Render-layer errors inside GPU recording closures.
pub(crate) fn to_gpu(e: RenderError) -> GpuError {
    match e {
        RenderError::Gpu(g) => g,
        other => GpuError::InvalidArgument(other.to_string()),
    }
}
