//! Embedded versus folder-compiled kernels, variants, includes and located errors.

// Compiles kernels from a folder: the `runtime-shaders` feature (which implies `vulkan`).
#![cfg(feature = "runtime-shaders")]

use crate::common::gpu as gpu_common;

use esvo::gpu::{first_light, ContextOptions};
use esvo::shaders::{ShaderError, ShaderLibrary, ShaderOrigin};
use gpu_common::{assert_clean, context, context_with};
use std::path::Path;

fn write(dir: &Path, name: &str, text: &str) {
    let path = dir.join(name);
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).expect("mkdir");
    }
    std::fs::write(path, text).expect("write");
}

#[test]
fn folder_compiles_the_same_spirv_as_the_build() {
    let embedded = ShaderLibrary::embedded().expect("embedded");
    let folder = ShaderLibrary::from_dir("glsl").expect("compile glsl/");
    assert_eq!(embedded.origin(), &ShaderOrigin::Embedded);
    assert_eq!(folder.origin(), &ShaderOrigin::Folder("glsl".into()));
    let names: Vec<&str> = embedded.names().collect();
    assert_eq!(names, folder.names().collect::<Vec<_>>());
    for required in ["first_light", "constants_probe", "constants_probe.marked"] {
        assert!(names.contains(&required), "{names:?}");
    }
    for name in names {
        assert_eq!(embedded.get(name).ok(), folder.get(name).ok(), "{name}: one compiler, one result");
        assert_eq!(embedded.source_file(name), folder.source_file(name));
    }
}

#[test]
fn folder_first_light_matches_embedded() {
    let embedded_ctx = context();
    let a = first_light(&embedded_ctx, 40, 24).expect("embedded first light");
    let folder = ShaderLibrary::from_dir("glsl").expect("compile glsl/");
    let folder_ctx = context_with(ContextOptions { shaders: Some(folder), ..Default::default() });
    let b = first_light(&folder_ctx, 40, 24).expect("folder first light");
    assert_eq!(a.mismatches, 0);
    assert_eq!(a.pixels, b.pixels);
    assert_clean(&embedded_ctx);
    assert_clean(&folder_ctx);
}

#[test]
fn unknown_name_lists_the_available_ones() {
    let library = ShaderLibrary::embedded().expect("embedded");
    let err = library.get("no_such_kernel").expect_err("must fail").to_string();
    assert!(err.contains("no_such_kernel") && err.contains("first_light"), "{err}");
}

#[test]
fn broken_kernel_names_file_and_line() {
    let dir = tempfile::tempdir().expect("tempdir");
    write(dir.path(), "good.comp", "#version 460\nlayout(local_size_x = 1) in;\nvoid main() {}\n");
    write(
        dir.path(),
        "bad.comp",
        "#version 460\nlayout(local_size_x = 1) in;\n\nvoid main() {\n    int x = ;\n}\n",
    );
    let err = ShaderLibrary::from_dir(dir.path()).expect_err("must fail");
    let ShaderError::Compile(located) = &err else { panic!("not a compile error: {err}") };
    assert!(located.file.ends_with("bad.comp"), "{located:?}");
    assert_eq!(located.line, Some(5), "{located:?}");
    assert!(err.to_string().contains("bad.comp:5: error"), "{err}");
}

#[test]
fn error_inside_an_include_names_the_include() {
    let dir = tempfile::tempdir().expect("tempdir");
    write(dir.path(), "include/helpers.glsl", "// helpers\nfloat broken( {\n");
    write(
        dir.path(),
        "k.comp",
        "#version 460\n#include <helpers.glsl>\nlayout(local_size_x = 1) in;\nvoid main() {}\n",
    );
    let err = ShaderLibrary::from_dir(dir.path()).expect_err("must fail").to_string();
    assert!(err.contains("helpers.glsl:2: error"), "{err}");
}

#[test]
fn missing_include_is_reported() {
    let dir = tempfile::tempdir().expect("tempdir");
    write(
        dir.path(),
        "k.comp",
        "#version 460\n#include \"nowhere.glsl\"\nlayout(local_size_x = 1) in;\nvoid main() {}\n",
    );
    let err = ShaderLibrary::from_dir(dir.path()).expect_err("must fail").to_string();
    assert!(err.contains("k.comp:2") && err.contains("nowhere.glsl"), "{err}");
}

#[test]
fn variants_and_includes_from_a_folder() {
    let dir = tempfile::tempdir().expect("tempdir");
    write(dir.path(), "include/value.glsl", "uint value() { return VALUE; }\n");
    write(dir.path(), "local.glsl", "#define LOCAL_OK 1\n");
    write(
        dir.path(),
        "v.comp",
        "#version 460\n// variants: one=VALUE=1u; two=VALUE=2u,EXTRA\n#ifndef VALUE\n#define VALUE 0u\n#endif\n\
         #include \"local.glsl\"\n#include <value.glsl>\nlayout(local_size_x = 1) in;\n\
         layout(set = 0, binding = 0) buffer B { uint v[]; };\nvoid main() { v[0] = value() + LOCAL_OK; }\n",
    );
    let library = ShaderLibrary::from_dir(dir.path()).expect("compile");
    assert_eq!(library.names().collect::<Vec<_>>(), ["v", "v.one", "v.two"]);
    let base = library.get("v").expect("v");
    assert_ne!(base, library.get("v.one").expect("v.one"));
    assert_ne!(library.get("v.one").expect("v.one"), library.get("v.two").expect("v.two"));
}

#[test]
fn malformed_variant_header_names_its_line() {
    let dir = tempfile::tempdir().expect("tempdir");
    write(
        dir.path(),
        "v.comp",
        "#version 460\n\n// variants: no_equals_sign\nlayout(local_size_x = 1) in;\nvoid main() {}\n",
    );
    let err = ShaderLibrary::from_dir(dir.path()).expect_err("must fail").to_string();
    assert!(err.contains("v.comp:3:") && err.contains("no_equals_sign"), "{err}");
}

#[test]
fn missing_folder_is_an_error() {
    let err = ShaderLibrary::from_dir("/nonexistent/shaders").expect_err("must fail").to_string();
    assert!(err.contains("/nonexistent/shaders"), "{err}");
}

#[test]
fn debug_output_lists_names_not_words() {
    let library = ShaderLibrary::embedded().expect("embedded");
    let text = format!("{library:?}");
    assert!(text.contains("first_light") && text.len() < 1000, "{text}");
}
