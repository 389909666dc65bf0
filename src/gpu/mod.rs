//! Thin ownership layer over `ash`: one module per concept.
//!
//! - [`GpuContext`]: instance + device + compute queue + allocator, owned
//!   ([`GpuContext::new`]) or borrowed from a host ([`GpuContext::borrowed`]);
//! - [`Buffer`] / [`StorageImage`]: memory through gpu-allocator, with readback;
//! - [`DescriptorSetLayout`], [`DescriptorPool`], [`ComputePipeline`], [`ComputeKernel`];
//! - [`Recorder`]: records into any command buffer; [`GpuContext::one_shot`] submits with a
//!   fence and a timeout;
//! - [`QueryPool`]: timestamps and compute-invocation statistics;
//! - validation messages end up in [`GpuContext::take_validation_messages`].
//!
//! Every `unsafe` block of the crate lives in this module tree.

mod buffer;
mod context;
mod debug;
mod descriptor;
mod device_select;
mod error;
mod features;
mod first_light;
mod image;
mod loader;
mod pipeline;
mod pipeline_cache;
mod query;
mod requirements;
mod staging;
mod submit;

pub use buffer::{Buffer, MemoryKind};
pub use context::{
    validation_default, BorrowedDevice, ContextOptions, DescriptorPoolPolicy, GpuContext, HostResources,
    DEFAULT_SUBMIT_TIMEOUT, VALIDATION_ENV,
};
pub use debug::ValidationLog;
pub use descriptor::{BindingKind, DescriptorPool, DescriptorSet, DescriptorSetLayout, Resource};
pub use device_select::{describe_adapters, AdapterSummary, DeviceType, DEVICE_ENV, MIN_API_VERSION};
pub use error::{GpuError, GpuResult};
pub use features::{DeviceInfo, OptionalFeatures};
pub use first_light::{first_light, first_light_pixel, FirstLight, FirstLightPass, FIRST_LIGHT_SHADER};
pub use image::{ImageFormat, StorageImage};
pub use loader::{version_string, LoaderInfo, LIBRARY_ENV};
pub use pipeline::{ComputeKernel, ComputePipeline};
pub use pipeline_cache::{PipelineCacheSource, MAX_CACHE_FILE_BYTES};
pub use query::{QueryKind, QueryPool};
pub use requirements::{requirements, Requirement, RequirementKind, Requirements};
pub use staging::StagingRing;
pub use submit::Recorder;

/// Re-exported so hosts and passes name the same `ash` version.
pub use ash;
