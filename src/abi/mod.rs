//! The GPU/host seam: every byte layout that both Rust and the GLSL kernels read, once.

pub mod check;
pub mod interface;
pub mod kernels;
