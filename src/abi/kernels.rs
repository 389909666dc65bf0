//! The interface of every kernel, checked against its SPIR-V at build time.

use super::interface::KernelAbi;

/// One entry per compiled kernel (file stem or `STEM.VARIANT`).
pub const KERNELS: &[KernelAbi] = &[];
