//! The shared constants reach the shaders with the values of `esvo::constants`, and a
//! `// variants:` define takes effect.

// GPU tests: the Vulkan renderer is behind the `vulkan` feature.
#![cfg(feature = "vulkan")]

use crate::common::gpu as gpu_common;

use esvo::constants::SHARED_CONSTANTS;
use esvo::shaders::ShaderLibrary;
use gpu_common::{assert_clean, context, context_with, run_probe};

fn check_probe(words: &[u32], marker: u32) {
    assert_eq!(words.len(), SHARED_CONSTANTS.len() + 2);
    assert_eq!(words[0] as usize, SHARED_CONSTANTS.len(), "ESVO_SHARED_CONSTANT_COUNT");
    assert_eq!(words[1], marker, "variant marker");
    for (i, (name, value)) in SHARED_CONSTANTS.iter().enumerate() {
        assert_eq!(words[i + 2], *value, "constant {name} (table entry {i}) differs between GLSL and Rust");
    }
}

#[test]
fn embedded_probe_matches_rust_constants() {
    let ctx = context();
    check_probe(&run_probe(&ctx, "constants_probe"), 0);
    assert_clean(&ctx);
}

#[test]
fn variant_define_takes_effect() {
    let ctx = context();
    let library = ctx.shaders();
    assert!(library.names().any(|n| n == "constants_probe.marked"));
    assert_ne!(library.get("constants_probe").ok(), library.get("constants_probe.marked").ok());
    check_probe(&run_probe(&ctx, "constants_probe.marked"), 0x00C0_FFEE);
    check_probe(&run_probe(&ctx, "constants_probe"), 0);
    assert_clean(&ctx);
}

#[test]
#[cfg(feature = "runtime-shaders")]
fn folder_compiled_probe_matches_too() {
    let shaders = ShaderLibrary::from_dir("glsl").expect("compile glsl/");
    let ctx = context_with(esvo::gpu::ContextOptions { shaders: Some(shaders), ..Default::default() });
    check_probe(&run_probe(&ctx, "constants_probe"), 0);
    check_probe(&run_probe(&ctx, "constants_probe.marked"), 0x00C0_FFEE);
    assert_clean(&ctx);
}
