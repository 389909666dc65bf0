//! Link-only crate: its build script finds the glslang and SPIRV-Tools static libraries that
//! `shaderc-sys` needs besides `libshaderc_combined.a` on distributions (Debian, Ubuntu) whose
//! `libshaderc_combined.a` leaves them out, and links them into everything that uses shaderc,
//! build scripts included.
//!
//! A crate that depends on it must name it (`use esvo_shaderc_link as _;` or
//! `extern crate esvo_shaderc_link;`), or rustc drops it from the link. Name it before any
//! other crate: crates named first are linked last, and GNU ld needs these archives after
//! `shaderc_combined` (lld, rustc's default linker on x86_64 Linux, does not care).
#![no_std]
