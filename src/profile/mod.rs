//! Divergence profiling of the ray cast (SPEC.md §8.1–8.3, docs/PROFILING.md).
//!
//! - [`counters`]: the per-event counter buffer of the profiling kernels and SIMD efficiency;
//! - [`probe`]: the synthetic kernel with planted divergence that checks the counters;
//! - [`tracer`]: the profiling variants of `glsl/trace.comp` (counters, subgroup clock);
//! - [`rays`]: ray types (primary, shadow, AO, diffuse); camera sets are
//!   [`crate::scene::camera_path`]'s ([`camera_set`] is re-exported here);
//! - [`runner`]: the study: every camera × ray type × binning mode, timed and counted;
//! - [`report`]: `report.json` / `report.csv` (schema: `docs/report.schema.json`);
//! - [`simulate`]: wide-warp predictions from the CPU twin's per-ray events;
//! - [`plots`]: heatmaps and charts (PNG).

pub mod counters;
pub mod error;
#[cfg(feature = "plots")]
pub mod plots;
pub mod probe;
pub mod rays;
pub mod report;
pub mod runner;
pub mod simulate;
pub mod tracer;

pub use crate::scene::camera_path::camera_set;
pub use counters::{EventCounts, EVENT_NAMES};
pub use error::{ProfileError, ProfileResult};
pub use probe::run_divergence_probe;
pub use rays::RayType;
pub use report::Report;
pub use runner::{ProfileOptions, Profiler};
pub use tracer::ProfiledTracer;
