//! GLSL → SPIR-V compilation, shared by `build.rs` (embedded kernels) and the run-time
//! shader folder (`ESVO_SHADER_DIR`): one implementation of includes, defines and variants.
//!
//! `build.rs` pulls this file in with `#[path = "src/shaders/compile.rs"] mod compile;`,
//! so it must stay free of `crate::` paths and of dependencies the build script lacks.
//!
//! Conventions:
//! - every `*.comp` file of a folder is a kernel; its base variant is named after the file
//!   stem (`first_light.comp` → `first_light`);
//! - a header line `// variants: NAME=DEF1,DEF2=VALUE; OTHER=DEF3` adds variants, each
//!   compiled with the base defines plus its own, named `STEM.NAME`;
//! - `#include "x.glsl"` resolves next to the including file, then in `include/`;
//!   `#include <x.glsl>` resolves in `include/` only;
//! - every kernel sees the shared constants as `#define NAME VALUEu`, their count as
//!   `ESVO_SHARED_CONSTANT_COUNT`, and the X-macro `ESVO_SHARED_CONSTANTS(X)` that expands
//!   to `X(NAME)` for each constant in table order.

use std::fmt;
use std::path::{Path, PathBuf};

/// The header that lists extra variants of a kernel.
pub const VARIANT_HEADER: &str = "// variants:";

/// Deepest `#include` nesting accepted (guards against include cycles).
const MAX_INCLUDE_DEPTH: usize = 32;

/// A compile failure, located at a file and (when the compiler says) a line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CompileError {
    /// The file (or stage, such as `shaderc`) the error is in.
    pub file: String,
    /// The line, when the compiler names one.
    pub line: Option<u32>,
    /// What went wrong.
    pub message: String,
}

impl fmt::Display for CompileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(line) => write!(f, "{}:{}: {}", self.file, line, self.message),
            None => write!(f, "{}: {}", self.file, self.message),
        }
    }
}

impl std::error::Error for CompileError {}

impl CompileError {
    fn at(file: &str, line: Option<u32>, message: impl Into<String>) -> Self {
        CompileError { file: file.to_string(), line, message: message.into() }
    }
}

/// One `#define`: a name and an optional value.
pub type Define = (String, Option<String>);

/// A named set of extra defines for one kernel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Variant {
    /// Full name: the stem for the base variant, `STEM.NAME` otherwise.
    pub name: String,
    /// Defines added to the shared ones for this variant.
    pub defines: Vec<Define>,
}

/// A kernel source file found in a shader folder.
#[derive(Debug, Clone)]
pub struct KernelSource {
    /// File stem, the name of the base variant.
    pub stem: String,
    /// Path to the file; its display form is the label used in error messages.
    pub path: PathBuf,
}

impl KernelSource {
    /// The path as error messages show it.
    pub fn label(&self) -> String {
        self.path.display().to_string()
    }
}

/// One compiled variant.
#[derive(Debug, Clone)]
pub struct CompiledKernel {
    /// Kernel or variant name (`first_light`, `constants_probe.marked`).
    pub name: String,
    /// Label of the source file (`glsl/first_light.comp`).
    pub file: String,
    /// The SPIR-V words.
    pub words: Vec<u32>,
}

/// Every `*.comp` file directly inside `dir`, sorted by name.
pub fn list_kernels(dir: &Path) -> Result<Vec<KernelSource>, CompileError> {
    let label = dir.display().to_string();
    let entries = std::fs::read_dir(dir).map_err(|e| CompileError::at(&label, None, e.to_string()))?;
    let mut kernels = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|e| CompileError::at(&label, None, e.to_string()))?;
        let path = entry.path();
        if path.extension().and_then(|e| e.to_str()) != Some("comp") || !path.is_file() {
            continue;
        }
        let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or_default().to_string();
        if !valid_name(&stem) {
            return Err(CompileError::at(
                &path.display().to_string(),
                None,
                "kernel file names must be [A-Za-z0-9_]+.comp",
            ));
        }
        kernels.push(KernelSource { stem, path });
    }
    kernels.sort_by(|a, b| a.stem.cmp(&b.stem));
    Ok(kernels)
}

fn valid_name(s: &str) -> bool {
    !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// The base variant plus those listed in `// variants:` header lines.
pub fn parse_variants(stem: &str, label: &str, source: &str) -> Result<Vec<Variant>, CompileError> {
    let mut variants = vec![Variant { name: stem.to_string(), defines: Vec::new() }];
    for (index, line) in source.lines().enumerate() {
        let Some(rest) = line.trim_start().strip_prefix(VARIANT_HEADER) else { continue };
        let line_no = Some(index as u32 + 1);
        for entry in rest.split(';').map(str::trim).filter(|e| !e.is_empty()) {
            let (name, defs) = entry.split_once('=').ok_or_else(|| {
                CompileError::at(label, line_no, format!("variant `{entry}` must be NAME=DEF[,DEF=VALUE...]"))
            })?;
            let name = name.trim();
            if !valid_name(name) {
                return Err(CompileError::at(label, line_no, format!("bad variant name `{name}`")));
            }
            let mut defines = Vec::new();
            for def in defs.split(',').map(str::trim).filter(|d| !d.is_empty()) {
                let (key, value) = match def.split_once('=') {
                    Some((k, v)) => (k.trim(), Some(v.trim().to_string())),
                    None => (def, None),
                };
                if !valid_name(key) {
                    return Err(CompileError::at(
                        label,
                        line_no,
                        format!("bad define `{key}` in variant `{name}`"),
                    ));
                }
                defines.push((key.to_string(), value));
            }
            let full = format!("{stem}.{name}");
            if variants.iter().any(|v| v.name == full) {
                return Err(CompileError::at(label, line_no, format!("variant `{name}` listed twice")));
            }
            variants.push(Variant { name: full, defines });
        }
    }
    Ok(variants)
}

/// The defines every kernel sees for the shared constants table (`constants.rs`).
pub fn shared_constant_defines(values: &[(String, String)], names: &[&str]) -> Vec<Define> {
    let mut defines: Vec<Define> = values.iter().map(|(n, v)| (n.clone(), Some(v.clone()))).collect();
    defines.push(("ESVO_SHARED_CONSTANT_COUNT".into(), Some(format!("{}u", names.len()))));
    let list: Vec<String> = names.iter().map(|n| format!("X({n})")).collect();
    defines.push(("ESVO_SHARED_CONSTANTS(X)".into(), Some(list.join(" "))));
    defines
}

#[cfg(not(esvo_embedded_only))]
/// A shaderc compiler with the defines every kernel gets.
pub struct GlslCompiler {
    compiler: shaderc::Compiler,
    base_defines: Vec<Define>,
    keep_names: bool,
}

#[cfg(not(esvo_embedded_only))]
impl GlslCompiler {
    /// A compiler giving every kernel `base_defines`.
    pub fn new(base_defines: Vec<Define>) -> Result<Self, CompileError> {
        let compiler =
            shaderc::Compiler::new().map_err(|e| CompileError::at("shaderc", None, e.to_string()))?;
        Ok(GlslCompiler { compiler, base_defines, keep_names: false })
    }

    /// Compiles unoptimized, so the SPIR-V keeps the names of blocks and members that the
    /// seam check (`src/abi/check.rs`) reads; layouts are fixed before optimization, so they
    /// are those of the optimized kernels.
    pub fn keeping_names(mut self) -> Self {
        self.keep_names = true;
        self
    }

    /// Compiles every variant of one kernel; includes resolve in `include_dir`.
    pub fn compile_kernel(
        &self,
        kernel: &KernelSource,
        include_dir: &Path,
    ) -> Result<Vec<CompiledKernel>, CompileError> {
        let label = kernel.label();
        let source = read_source(&kernel.path, &label)?;
        let variants = parse_variants(&kernel.stem, &label, &source)?;
        let mut out = Vec::with_capacity(variants.len());
        for variant in variants {
            let words = self.compile_source(&source, &label, include_dir, &variant.defines)?;
            out.push(CompiledKernel { name: variant.name, file: label.clone(), words });
        }
        Ok(out)
    }

    /// Compiles one GLSL compute source with the base defines plus `extra`.
    pub fn compile_source(
        &self,
        source: &str,
        label: &str,
        include_dir: &Path,
        extra: &[Define],
    ) -> Result<Vec<u32>, CompileError> {
        let mut options =
            shaderc::CompileOptions::new().map_err(|e| CompileError::at(label, None, e.to_string()))?;
        options.set_target_env(shaderc::TargetEnv::Vulkan, shaderc::EnvVersion::Vulkan1_2 as u32);
        options.set_source_language(shaderc::SourceLanguage::GLSL);
        options.set_optimization_level(if self.keep_names {
            shaderc::OptimizationLevel::Zero
        } else {
            shaderc::OptimizationLevel::Performance
        });
        for (name, value) in self.base_defines.iter().chain(extra) {
            options.add_macro_definition(name, value.as_deref());
        }
        let include_dir = include_dir.to_path_buf();
        options.set_include_callback(move |requested, kind, requesting, depth| {
            resolve_include(&include_dir, requested, kind, requesting, depth)
        });
        let artifact = self
            .compiler
            .compile_into_spirv(source, shaderc::ShaderKind::Compute, label, "main", Some(&options))
            .map_err(|e| from_shaderc(label, e))?;
        Ok(artifact.as_binary().to_vec())
    }
}

/// Stands in for the compiler in builds without the `runtime-shaders` feature: kernels come
/// embedded only, and asking for a shader folder is an error.
#[cfg(esvo_embedded_only)]
pub struct GlslCompiler {
    never: std::convert::Infallible,
}

#[cfg(esvo_embedded_only)]
impl GlslCompiler {
    /// Always an error: this build has no compiler.
    pub fn new(_base_defines: Vec<Define>) -> Result<Self, CompileError> {
        let why = "this build compiles no kernels at run time (cargo feature `runtime-shaders` is off)";
        Err(CompileError::at("shader folder", None, why))
    }

    /// Never runs: no value of this type exists.
    pub fn compile_kernel(&self, _: &KernelSource, _: &Path) -> Result<Vec<CompiledKernel>, CompileError> {
        match self.never {}
    }
}

#[cfg(not(esvo_embedded_only))]
fn read_source(path: &Path, label: &str) -> Result<String, CompileError> {
    let text = std::fs::read_to_string(path).map_err(|e| CompileError::at(label, None, e.to_string()))?;
    // shaderc panics on interior NUL bytes: refuse them here.
    if let Some(pos) = text.find('\0') {
        let line = text[..pos].lines().count().max(1) as u32;
        return Err(CompileError::at(label, Some(line), "NUL byte in source"));
    }
    Ok(text)
}

#[cfg(not(esvo_embedded_only))]
fn resolve_include(
    include_dir: &Path,
    requested: &str,
    kind: shaderc::IncludeType,
    requesting: &str,
    depth: usize,
) -> shaderc::IncludeCallbackResult {
    if depth > MAX_INCLUDE_DEPTH {
        return Err(format!("#include nested deeper than {MAX_INCLUDE_DEPTH} (cycle?)"));
    }
    let mut candidates = Vec::new();
    if kind == shaderc::IncludeType::Relative {
        if let Some(parent) = Path::new(requesting).parent() {
            candidates.push(parent.join(requested));
        }
    }
    candidates.push(include_dir.join(requested));
    for path in &candidates {
        if path.is_file() {
            let label = path.display().to_string();
            let content = read_source(path, &label).map_err(|e| e.to_string())?;
            return Ok(shaderc::ResolvedInclude { resolved_name: label, content });
        }
    }
    Err(format!("cannot find include `{requested}` (looked in {})", include_dir.display()))
}

#[cfg(not(esvo_embedded_only))]
/// shaderc reports `FILE:LINE: error: MESSAGE` lines; keep the first error, located.
fn from_shaderc(label: &str, err: shaderc::Error) -> CompileError {
    let (count, text) = match err {
        shaderc::Error::CompilationError(count, text) => (count, text),
        other => return CompileError::at(label, None, other.to_string()),
    };
    let first = text.lines().find(|l| l.contains(": error: ")).or_else(|| text.lines().next());
    let Some(first) = first else { return CompileError::at(label, None, "compilation failed") };
    let more = if count > 1 { format!(" (and {} more errors)", count - 1) } else { String::new() };
    if let Some((location, message)) = first.split_once(": error: ") {
        if let Some((file, line)) = location.rsplit_once(':') {
            if let Ok(line) = line.trim().parse::<u32>() {
                return CompileError::at(file, Some(line), format!("error: {}{more}", message.trim()));
            }
        }
        return CompileError::at(location, None, format!("error: {}{more}", message.trim()));
    }
    CompileError::at(label, None, format!("{}{more}", first.trim()))
}
