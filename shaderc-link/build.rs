//! Finds the static glslang and SPIRV-Tools archives and emits their link directives.
//!
//! Search order: `SHADERC_LIB_DIR`, pkg-config's `libdir` of `glslang`, the Debian multiarch
//! folder of the target, `/usr/lib64`, `/usr/lib`, `/usr/local/lib`. A folder is taken when
//! it holds every archive; otherwise the build fails naming what is missing.

use std::env;
use std::path::{Path, PathBuf};
use std::process::Command;

/// In link order: glslang's front end, its SPIR-V back end, then SPIRV-Tools.
const ARCHIVES: &[&str] = &[
    "glslang",
    "MachineIndependent",
    "GenericCodeGen",
    "OSDependent",
    "OGLCompiler",
    "SPIRV",
    "SPIRV-Tools-opt",
    "SPIRV-Tools",
    "glslang-default-resource-limits",
];

/// Archives that only some glslang releases ship (later ones fold them into `glslang`).
const OPTIONAL: &[&str] = &["OGLCompiler", "OSDependent", "MachineIndependent", "GenericCodeGen"];

fn main() {
    println!("cargo:rerun-if-env-changed=SHADERC_LIB_DIR");
    println!("cargo:rerun-if-env-changed=PKG_CONFIG_PATH");
    // docs.rs links nothing.
    if env::var_os("DOCS_RS").is_some() {
        return;
    }
    let candidates = candidate_dirs();
    let required: Vec<&str> = ARCHIVES.iter().copied().filter(|a| !OPTIONAL.contains(a)).collect();
    let Some(dir) = candidates.iter().find(|d| required.iter().all(|a| archive(d, a).is_file())) else {
        let searched: Vec<String> = candidates.iter().map(|d| d.display().to_string()).collect();
        let names: Vec<String> = required.iter().map(|a| format!("lib{a}.a")).collect();
        panic!(
            "esvo-shaderc-link: no folder holds the static libraries {} (searched: {}). \
             Install them (Debian/Ubuntu: `apt-get install libshaderc-dev glslang-dev spirv-tools`) \
             or set SHADERC_LIB_DIR to the folder that has them.",
            names.join(", "),
            searched.join(", ")
        );
    };
    println!("cargo:rustc-link-search=native={}", dir.display());
    for a in ARCHIVES {
        if archive(dir, a).is_file() {
            println!("cargo:rustc-link-lib=static={a}");
        }
    }
    println!("cargo:lib_dir={}", dir.display());
}

fn archive(dir: &Path, name: &str) -> PathBuf {
    dir.join(format!("lib{name}.a"))
}

fn candidate_dirs() -> Vec<PathBuf> {
    let mut dirs = Vec::new();
    if let Some(dir) = env::var_os("SHADERC_LIB_DIR") {
        dirs.push(PathBuf::from(dir));
    }
    if let Some(dir) = pkg_config_libdir("glslang") {
        dirs.push(dir);
    }
    let arch = env::var("CARGO_CFG_TARGET_ARCH").unwrap_or_default();
    let multiarch = match arch.as_str() {
        "x86" => Some("i386-linux-gnu".to_string()),
        "arm" => Some("arm-linux-gnueabihf".to_string()),
        "" => None,
        a => Some(format!("{a}-linux-gnu")),
    };
    if let Some(m) = multiarch {
        dirs.push(Path::new("/usr/lib").join(m));
    }
    for d in ["/usr/lib64", "/usr/lib", "/usr/local/lib"] {
        dirs.push(PathBuf::from(d));
    }
    dirs
}

/// `pkg-config --variable=libdir NAME`, when pkg-config is there and knows the package.
fn pkg_config_libdir(name: &str) -> Option<PathBuf> {
    let out = Command::new("pkg-config").args(["--variable=libdir", name]).output().ok()?;
    let dir = String::from_utf8(out.stdout).ok()?;
    let dir = dir.trim();
    (out.status.success() && !dir.is_empty()).then(|| PathBuf::from(dir))
}
