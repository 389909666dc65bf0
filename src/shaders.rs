//! GLSL kernels as SPIR-V (in progress).
