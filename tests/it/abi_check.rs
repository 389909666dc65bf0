//! The seam check fires: a probe kernel (`tests/data/abi_probe.comp`) against its interface
//! declared correctly, then with one mistake at a time, each reported naming the kernel and
//! the binding or field; and every real kernel agrees with `src/abi/kernels.rs`.

// Compiles probe kernels at run time.
#![cfg(feature = "runtime-shaders")]

use esvo::abi::check::{check_kernel, check_library};
use esvo::abi::interface::{BindingAbi, BlockAbi, DescriptorKind, FieldAbi, KernelAbi};
use esvo::abi::kernels::KERNELS;
use esvo::shaders::compile::{list_kernels, GlslCompiler, KernelSource};
use esvo::shaders::{shared_defines, ShaderLibrary};
use std::path::Path;

const fn field(name: &'static str, offset: u32, size: u32) -> FieldAbi {
    FieldAbi { name, offset, size }
}

const fn binding(binding: u32, kind: DescriptorKind, name: &'static str) -> BindingAbi {
    BindingAbi { set: 0, binding, kind, name }
}

const PUSH_FIELDS: &[FieldAbi] = &[
    field("words_addr", 0, 8),
    field("ray_count", 8, 4),
    field("sun_dir", 16, 12),
    field("ao_length", 28, 4),
    field("weights", 32, 8),
];

const FRAME_FIELDS: &[FieldAbi] =
    &[field("eye", 0, 16), field("width", 16, 4), field("height", 20, 4), field("falloff", 32, 48)];

const BINDINGS: &[BindingAbi] = &[
    binding(0, DescriptorKind::UniformBuffer, "Frame"),
    binding(1, DescriptorKind::StorageBuffer, "Rays"),
    binding(2, DescriptorKind::StorageBuffer, "Hits"),
    binding(3, DescriptorKind::StorageImage, "target"),
];

/// The probe's interface as it really is.
const PROBE: KernelAbi = KernelAbi {
    kernel: "abi_probe",
    bindings: BINDINGS,
    push: Some(BlockAbi { rust_type: "ProbePush", size: 48, fields: PUSH_FIELDS }),
    uniforms: &[(0, BlockAbi { rust_type: "FrameParams", size: 80, fields: FRAME_FIELDS })],
};

fn probe_source() -> KernelSource {
    KernelSource { stem: "abi_probe".into(), path: "tests/data/abi_probe.comp".into() }
}

/// The probe compiled with its names kept, as `build.rs` compiles kernels for the check.
fn probe_spirv() -> Vec<u32> {
    let compiler = GlslCompiler::new(shared_defines()).expect("shaderc").keeping_names();
    let mut compiled =
        compiler.compile_kernel(&probe_source(), Path::new("glsl/include")).expect("compile probe");
    assert_eq!(compiled.len(), 1, "the probe has no variants");
    compiled.remove(0).words
}

fn leak<T>(items: Vec<T>) -> &'static [T] {
    Vec::leak(items)
}

/// The push fields with the one named `name` replaced (or dropped, for `None`).
fn push_with(name: &str, replacement: Option<FieldAbi>) -> &'static [FieldAbi] {
    leak(PUSH_FIELDS.iter().filter_map(|f| if f.name == name { replacement } else { Some(*f) }).collect())
}

fn problems(abi: &KernelAbi) -> Vec<String> {
    let mut found = check_kernel(&probe_spirv(), abi).expect_err("the mismatch must be reported");
    found.sort();
    found
}

fn assert_one(abi: KernelAbi, expected: &str) {
    assert_eq!(problems(&abi), vec![expected.to_string()]);
}

#[test]
fn matching_interface_passes() {
    assert_eq!(check_kernel(&probe_spirv(), &PROBE), Ok(()));
}

#[test]
fn wrong_push_offset_is_named() {
    let push =
        BlockAbi { fields: push_with("ray_count", Some(field("ray_count", 12, 4))), ..PROBE.push.unwrap() };
    assert_one(
        KernelAbi { push: Some(push), ..PROBE },
        "kernel `abi_probe`: push constant `ray_count` at offset 8 in SPIR-V, 12 in ProbePush",
    );
}

#[test]
fn wrong_member_size_is_named() {
    // A vec3 mirrored as four floats.
    let push =
        BlockAbi { fields: push_with("sun_dir", Some(field("sun_dir", 16, 16))), ..PROBE.push.unwrap() };
    assert_one(
        KernelAbi { push: Some(push), ..PROBE },
        "kernel `abi_probe`: push constant `sun_dir` is 12 bytes in SPIR-V, 16 in ProbePush",
    );
}

#[test]
fn block_size_is_the_std430_struct_size() {
    // The last member ends at 40, but the vec3 aligns the block to 16.
    let push = BlockAbi { size: 40, ..PROBE.push.unwrap() };
    assert_one(
        KernelAbi { push: Some(push), ..PROBE },
        "kernel `abi_probe`: block `ProbePush` is 48 bytes in SPIR-V (std430), 40 in ProbePush",
    );
}

#[test]
fn unknown_and_missing_members_are_named() {
    let mut fields = push_with("ao_length", None).to_vec();
    fields.push(field("seed", 40, 4));
    let push = BlockAbi { fields: leak(fields), ..PROBE.push.unwrap() };
    assert_eq!(
        problems(&KernelAbi { push: Some(push), ..PROBE }),
        vec![
            "kernel `abi_probe`: ProbePush field `seed` is not a member of block `ProbePush` in SPIR-V",
            "kernel `abi_probe`: push constant `ao_length` (offset 28, 4 bytes) in SPIR-V has no field in ProbePush",
        ]
    );
}

#[test]
fn missing_push_block_is_named() {
    assert_one(
        KernelAbi { push: None, ..PROBE },
        "kernel `abi_probe`: push-constant block `ProbePush` (48 bytes) in SPIR-V, none in src/abi/kernels.rs",
    );
}

#[test]
fn missing_binding_is_named() {
    assert_one(
        KernelAbi { bindings: &BINDINGS[..3], ..PROBE },
        "kernel `abi_probe`: binding 3 `target` (storage image) in SPIR-V has no entry in src/abi/kernels.rs",
    );
}

#[test]
fn binding_the_kernel_lacks_is_named() {
    let mut bindings = BINDINGS.to_vec();
    bindings.push(BindingAbi { set: 1, ..binding(0, DescriptorKind::StorageBuffer, "Counters") });
    assert_one(
        KernelAbi { bindings: leak(bindings), ..PROBE },
        "kernel `abi_probe`: set 1 binding 0 `Counters` in src/abi/kernels.rs is not declared in SPIR-V",
    );
}

#[test]
fn wrong_descriptor_kind_is_named() {
    let mut bindings = BINDINGS.to_vec();
    bindings[2].kind = DescriptorKind::UniformBuffer;
    assert_one(
        KernelAbi { bindings: leak(bindings), ..PROBE },
        "kernel `abi_probe`: binding 2 `Hits` is a storage buffer in SPIR-V, a uniform buffer in src/abi/kernels.rs",
    );
}

#[test]
fn swapped_bindings_of_one_kind_are_named() {
    let mut bindings = BINDINGS.to_vec();
    bindings[1].name = "Hits";
    bindings[2].name = "Rays";
    assert_eq!(
        problems(&KernelAbi { bindings: leak(bindings), ..PROBE }),
        vec![
            "kernel `abi_probe`: binding 1 is `Rays` in SPIR-V, `Hits` in src/abi/kernels.rs",
            "kernel `abi_probe`: binding 2 is `Hits` in SPIR-V, `Rays` in src/abi/kernels.rs",
        ]
    );
}

#[test]
fn uniform_block_members_are_checked_with_std140_strides() {
    // In std140 a float[3] has a 16-byte stride: 48 bytes, not 12.
    let fields = leak(vec![
        field("eye", 0, 16),
        field("width", 16, 4),
        field("height", 24, 4),
        field("falloff", 32, 12),
    ]);
    let frame = BlockAbi { rust_type: "FrameParams", size: 80, fields };
    assert_eq!(
        problems(&KernelAbi { uniforms: leak(vec![(0, frame)]), ..PROBE }),
        vec![
            "kernel `abi_probe`: uniform `Frame` member `falloff` is 48 bytes in SPIR-V, 12 in FrameParams",
            "kernel `abi_probe`: uniform `Frame` member `height` at offset 20 in SPIR-V, 24 in FrameParams",
        ]
    );
    let frame = BlockAbi { rust_type: "FrameParams", size: 80, fields: FRAME_FIELDS };
    assert_one(
        KernelAbi { uniforms: leak(vec![(1, frame)]), ..PROBE },
        "kernel `abi_probe`: uniform block FrameParams at binding 1 in src/abi/kernels.rs, \
         no uniform buffer at that binding in SPIR-V",
    );
}

#[test]
fn spirv_without_names_is_refused_not_guessed() {
    // The optimized kernels carry no member names: the check says so instead of passing.
    let compiler = GlslCompiler::new(shared_defines()).expect("shaderc");
    let words =
        compiler.compile_kernel(&probe_source(), Path::new("glsl/include")).expect("compile").remove(0).words;
    let found = check_kernel(&words, &PROBE).expect_err("names are required");
    assert_eq!(found.len(), 1, "{found:?}");
    assert!(found[0].starts_with("kernel `abi_probe`: member 0 of block"), "{found:?}");
}

#[test]
fn garbage_is_an_error_not_a_panic() {
    for words in [&[][..], &[0x0723_0203, 0x0001_0000][..], &[0xdead_beef; 16][..]] {
        let found = check_kernel(words, &PROBE).expect_err("not SPIR-V");
        assert_eq!(found.len(), 1, "{found:?}");
        assert!(found[0].starts_with("kernel `abi_probe`: SPIR-V does not parse"), "{found:?}");
    }
}

#[test]
fn library_needs_one_entry_per_kernel() {
    let words = probe_spirv();
    let kernels = || [("abi_probe", words.as_slice()), ("other", words.as_slice())];
    assert_eq!(
        check_library(kernels(), &[PROBE]),
        Err(vec!["kernel `other` has no entry in src/abi/kernels.rs".to_string()])
    );
    let stale = KernelAbi { kernel: "gone", ..PROBE };
    assert_eq!(
        check_library([("abi_probe", words.as_slice())], &[PROBE, stale, PROBE]),
        Err(vec![
            "kernel `abi_probe` has two entries in src/abi/kernels.rs".to_string(),
            "kernel `gone` has an entry in src/abi/kernels.rs but no compiled kernel of that name"
                .to_string(),
        ])
    );
    let wrong = KernelAbi { push: None, ..PROBE };
    assert_eq!(check_library([("abi_probe", words.as_slice())], &[wrong]).map_err(|p| p.len()), Err(1));
    // An empty table leaves every kernel without an entry.
    let n = kernels().len();
    assert_eq!(check_library(kernels(), &[]).map_err(|p| p.len()), Err(n));
}

#[test]
fn every_kernel_matches_the_table() {
    // Compiled as build.rs compiles them for the check; the same kernels as embedded.
    let compiler = GlslCompiler::new(shared_defines()).expect("shaderc").keeping_names();
    let mut compiled = Vec::new();
    for kernel in list_kernels(Path::new("glsl")).expect("list glsl/") {
        compiled.extend(compiler.compile_kernel(&kernel, Path::new("glsl/include")).expect("compile"));
    }
    let embedded = ShaderLibrary::embedded().expect("embedded");
    let mut names: Vec<&str> = compiled.iter().map(|k| k.name.as_str()).collect();
    names.sort_unstable();
    assert_eq!(names, embedded.names().collect::<Vec<_>>());
    let kernels = compiled.iter().map(|k| (k.name.as_str(), k.words.as_slice()));
    if let Err(problems) = check_library(kernels, KERNELS) {
        panic!("{}", problems.join("\n"));
    }
}
