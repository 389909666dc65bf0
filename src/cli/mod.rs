//! Command-line definitions and dispatch. Each command lives in its own module.
//!
//! Commands print through [`outln!`] and [`out!`], never `println!`: a write error on
//! standard output (a closed pipe, a full disk) becomes a [`StdoutError`] that ends the
//! command instead of a panic (`main` turns a broken pipe into a quiet exit 141).

/// `println!` that returns a [`StdoutError`] from the enclosing function instead of
/// panicking when standard output cannot be written.
macro_rules! outln {
    ($($arg:tt)*) => {
        $crate::cli::write_stdout(format_args!("{}\n", format_args!($($arg)*)))?
    };
}

/// `print!` with [`outln!`]'s error handling.
#[allow(unused_macros)]
macro_rules! out {
    ($($arg:tt)*) => {
        $crate::cli::write_stdout(format_args!($($arg)*))?
    };
}

/// `eprintln!` that ignores a standard error that cannot be written (nothing better to do).
macro_rules! errln {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($arg)*);
    }};
}

mod bench;
mod build;
mod cast;
mod compare;
mod dag;
mod doctor;
mod edit;
mod export;
mod info;
mod profile;
mod query;
mod render;
mod source;
mod stream;
mod validate;

use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;

#[derive(Parser, Debug)]
#[command(
    name = "esvo",
    version,
    about = "Sparse voxel octrees in the exact ESVO format, ray cast on Vulkan"
)]
pub struct Cli {
    #[command(flatten)]
    pub global: Global,
    #[command(subcommand)]
    pub command: Command,
}

/// Options every GPU command shares.
#[derive(Args, Debug, Clone, Default)]
pub struct Global {
    /// Vulkan device: a name substring or an index (see `esvo doctor`).
    #[arg(long, global = true, env = "ESVO_DEVICE")]
    pub device: Option<String>,
    /// Whether `device` came from `ESVO_DEVICE` rather than `--device` (`cast` runs on the
    /// CPU unless `--device` is given on its command line).
    #[arg(skip)]
    pub device_from_env: bool,
    /// Compile the GLSL kernels from this folder at start-up instead of the embedded SPIR-V.
    #[arg(long, global = true, env = "ESVO_SHADER_DIR")]
    pub shader_dir: Option<PathBuf>,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Build an .esvo file from a built-in scene, a mesh, a point cloud or a voxel model.
    Build(build::BuildArgs),
    /// Describe an .esvo file.
    Info(info::InfoArgs),
    /// Write the leaves of an .esvo file or a model as .vox or .binvox.
    Export(export::ExportArgs),
    /// Check that an .esvo file is a well-formed tree (what every GPU command checks).
    Validate(validate::ValidateArgs),
    /// Cast one ray through an .esvo file.
    Cast(cast::CastArgs),
    /// Show the Vulkan loader and device and run a first-light dispatch.
    Doctor(doctor::DoctorArgs),
    /// Render one frame on the GPU (PNG, EXR AOVs).
    Render(render::RenderArgs),
    /// Measure GPU ray throughput and frame time against the CPU reference cast.
    Bench(bench::BenchArgs),
    /// Measure SIMD divergence of the ray cast per ray type and binning mode.
    Profile(profile::ProfileArgs),
    /// Answer collision and proximity queries (JSON lines) on an .esvo file.
    Query(query::QueryArgs),
    /// Apply brushes (sphere, box, voxel, stamp; carve, fill, paint) and write the result.
    Edit(edit::EditArgs),
    /// Copy an .esvo file with its block index, for `esvo render --gpu-budget`.
    StreamIndex(stream::StreamIndexArgs),
    /// Compare voxel structures (ESVO, Revelles, grid, brickmap, VDB, SVDAG) on the same rays.
    Compare(compare::CompareArgs),
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    match &cli.command {
        Command::Build(a) => build::run(a),
        Command::Info(a) => info::run(a),
        Command::Export(a) => export::run(a),
        Command::Validate(a) => validate::run(a),
        Command::Cast(a) => cast::run(a, &cli.global),
        Command::Doctor(a) => doctor::run(a, &cli.global),
        Command::Render(a) => render::run(a, &cli.global),
        Command::Bench(a) => bench::run(a, &cli.global),
        Command::Profile(a) => profile::run(a, &cli.global),
        Command::Query(a) => query::run(a, &cli.global),
        Command::Edit(a) => edit::run(a),
        Command::StreamIndex(a) => stream::index(a),
        Command::Compare(a) => compare::run(a, &cli.global),
    }
}

/// Standard output could not be written.
#[derive(Debug, thiserror::Error)]
#[error("stdout: {0}")]
pub struct StdoutError(pub std::io::Error);

impl StdoutError {
    /// The reader went away (`esvo info FILE | head -1`): not an error worth a message.
    pub fn is_broken_pipe(&self) -> bool {
        self.0.kind() == std::io::ErrorKind::BrokenPipe
    }
}

/// Writes to standard output (line-buffered by the standard library).
pub fn write_stdout(args: std::fmt::Arguments<'_>) -> Result<(), StdoutError> {
    use std::io::Write;
    std::io::stdout().lock().write_fmt(args).map_err(StdoutError)
}

/// Flushes standard output at the end of a command.
pub fn flush_stdout() -> Result<(), StdoutError> {
    use std::io::Write;
    std::io::stdout().lock().flush().map_err(StdoutError)
}

/// Fails when the validation layer reported anything during the command (validation on:
/// `ESVO_VALIDATION=1`); the first message names the problem.
pub fn validation_clean(ctx: &esvo::gpu::GpuContext) -> anyhow::Result<()> {
    let messages = ctx.take_validation_messages();
    match messages.first() {
        None => Ok(()),
        Some(first) if messages.len() == 1 => anyhow::bail!("validation: {first}"),
        Some(first) => anyhow::bail!("validation: {first} (and {} more messages)", messages.len() - 1),
    }
}

/// An error and its causes on one line.
pub fn one_line(err: &anyhow::Error) -> String {
    let mut parts: Vec<String> = Vec::new();
    for cause in err.chain() {
        let s = cause.to_string().replace('\n', " ");
        if !parts.iter().any(|p| p.contains(&s)) {
            parts.push(s);
        }
    }
    parts.join(": ")
}

/// A terminal progress bar as the library's [`esvo::Progress`].
pub struct Bar(pub indicatif::ProgressBar);

impl Bar {
    /// The bar, shared, for an options struct's `progress` field.
    pub fn shared(bar: &indicatif::ProgressBar) -> esvo::progress::ProgressRef {
        std::sync::Arc::new(Bar(bar.clone()))
    }
}

impl esvo::Progress for Bar {
    fn start(&self, stage: &str, total: u64) {
        self.0.set_length(total);
        self.0.set_position(0);
        self.0.set_message(stage.to_string());
    }
    fn advance(&self, steps: u64) {
        self.0.inc(steps);
    }
}

/// A voxel source that advances a progress bar as the builder pulls voxels from it.
pub struct WithProgress<'a> {
    pub inner: &'a dyn esvo::format::VoxelSource,
    pub bar: &'a indicatif::ProgressBar,
}

impl esvo::format::VoxelSource for WithProgress<'_> {
    fn depth(&self) -> u32 {
        self.inner.depth()
    }
    fn visit(
        &self,
        sink: &mut dyn FnMut(esvo::format::LeafVoxel) -> Result<(), esvo::format::BuildError>,
    ) -> Result<(), esvo::format::BuildError> {
        self.counted(|tick| self.inner.visit(&mut |v| tick().and_then(|()| sink(v))))
    }
    fn visit_nodes(
        &self,
        sink: &mut dyn FnMut(esvo::format::SourceNode) -> Result<(), esvo::format::BuildError>,
    ) -> Result<(), esvo::format::BuildError> {
        self.counted(|tick| self.inner.visit_nodes(&mut |v| tick().and_then(|()| sink(v))))
    }
}

impl WithProgress<'_> {
    /// Run a visit with a `tick` to call per item; the bar shows the count.
    fn counted(
        &self,
        visit: impl FnOnce(
            &mut dyn FnMut() -> Result<(), esvo::format::BuildError>,
        ) -> Result<(), esvo::format::BuildError>,
    ) -> Result<(), esvo::format::BuildError> {
        let mut n = 0u64;
        let res = visit(&mut || {
            n += 1;
            // Updating the bar per item would cost more than the build step itself.
            if n.is_multiple_of(65536) {
                self.bar.set_position(n);
            }
            Ok(())
        });
        self.bar.set_position(n);
        res
    }
}
