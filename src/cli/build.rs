//! `esvo build`: a built-in scene, a mesh or a voxel model to an `.esvo` file, with
//! contours built from the triangles on request.

use anyhow::{bail, Context};
use esvo::format::{self, AttributeMode, BuildOptions};
use esvo::scene::{self, Scene};
use esvo::voxelize::limits::{build_bytes_per_leaf, human_bytes, Limits, GIB};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(clap::Args, Debug)]
pub struct BuildArgs {
    /// A built-in scene (default, one-voxel, full-cube, checkerboard, wall, sphere,
    /// far-pointers), a .gltf/.glb/.obj/.ply/.stl mesh or .ply point cloud (default depth
    /// 10), a .vox or .binvox model, or a raw volume (--raw).
    pub input: String,
    /// Output file; written atomically (nothing is left behind on failure).
    #[arg(short = 'o', long = "output", value_name = "OUT.esvo")]
    pub output: PathBuf,
    /// Levels below the root (default: the scene's own default, 10 for a mesh or point cloud).
    #[arg(long)]
    pub depth: Option<u32>,
    /// Pick the depth of a mesh or point cloud: the smallest whose leaf side is at most
    /// WORLD_UNITS (instead of --depth).
    #[arg(long, value_name = "WORLD_UNITS")]
    pub voxel_size: Option<f64>,
    #[command(flatten)]
    pub model: crate::cli::source::ModelArgs,
    /// Attribute storage.
    #[arg(long, value_enum, default_value_t = AttributeMode::Palette)]
    pub attributes: AttributeMode,
    /// Build contours from the triangles (spec §6.7): a mesh, or a built-in scene's mesh
    /// (`Scene::mesh`). Leaves stop refining where the contoured voxel lies within the
    /// tolerance of `--contour-error`.
    #[arg(long)]
    pub contours: bool,
    /// Contour tolerance as a level L: the diagonal of a level-L voxel of the cube,
    /// √3·2^−L (ESVO's `--contour-error`, default 15).
    #[arg(long, value_name = "L", default_value_t = 15.0, requires = "contours")]
    pub contour_error: f32,
    /// Write a DAG instead of an octree: `svdag`, a sparse voxel DAG with identical
    /// subtrees stored once (spec §11); `esvo`, the ESVO layout with identical subtrees
    /// shared through far pointers, a normal `.esvo` octree file (spec §11.5).
    #[arg(long, value_enum, value_name = "KIND")]
    pub dag: Option<DagKind>,
    /// Target node-area size of a block in dwords (the builder's default otherwise).
    #[arg(long, value_name = "N")]
    pub block_dwords: Option<u32>,
    /// Refuse a model with more glTF nodes or .vox scene-graph nodes.
    #[arg(long, value_name = "N", default_value_t = Limits::default().max_nodes)]
    pub max_nodes: usize,
    /// Refuse a model whose scene graph reaches more mesh/model instances or nodes.
    #[arg(long, value_name = "N", default_value_t = Limits::default().max_instances)]
    pub max_instances: usize,
    /// Refuse a mesh with more triangles (all instances together).
    #[arg(long, value_name = "N", default_value_t = Limits::default().max_triangles)]
    pub max_triangles: usize,
    /// Refuse a .vox model that places more voxels (all instances together).
    #[arg(long, value_name = "N", default_value_t = Limits::default().max_voxels)]
    pub max_voxels: usize,
    /// Largest model file, or file it refers to, in GiB.
    #[arg(long, value_name = "GIB", default_value_t = 4.0)]
    pub max_file_size: f64,
    /// Refuse a build whose estimated peak memory is larger, in GiB (default: the
    /// machine's physical memory).
    #[arg(long, value_name = "GIB")]
    pub max_memory: Option<f64>,
    /// Let a model's external files (glTF buffers and images, OBJ mtllib) lie outside its
    /// folder; they must still be regular files within --max-file-size.
    #[arg(long)]
    pub allow_outside: bool,
}

/// The DAG encodings `--dag` names.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum DagKind {
    /// Sparse voxel DAG (Kämpe et al. 2013) with flat attribute arrays.
    Svdag,
    /// The ESVO layout with identical subtrees shared through far pointers.
    Esvo,
}

/// Limits for untrusted input from the command line.
fn limits(args: &BuildArgs) -> anyhow::Result<Limits> {
    let gib = |flag: &str, v: f64| -> anyhow::Result<u64> {
        if !(v.is_finite() && v > 0.0 && v < 1e9) {
            bail!("{flag} {v} is out of range (a positive number of GiB)");
        }
        Ok((v * GIB as f64) as u64)
    };
    let defaults = Limits::default();
    Ok(Limits {
        max_nodes: args.max_nodes,
        max_instances: args.max_instances,
        max_triangles: args.max_triangles,
        max_voxels: args.max_voxels,
        max_file_bytes: gib("--max-file-size", args.max_file_size)?,
        max_memory_bytes: match args.max_memory {
            Some(v) => gib("--max-memory", v)?,
            None => defaults.max_memory_bytes,
        },
        allow_outside: args.allow_outside,
    })
}

/// Estimated leaves above which a build announces its size on stderr before it starts
/// (a progress bar is only drawn on a terminal).
const ANNOUNCE_LEAVES: f64 = 1e7;

/// Refuse a build whose estimated memory is over the limit; announce a large one.
pub(super) fn check_size(what: &str, leaves: f64, per_leaf: u64, limits: &Limits) -> anyhow::Result<()> {
    let needed = leaves * per_leaf as f64;
    if needed > limits.max_memory_bytes as f64 {
        let what = format!("{what} (about {leaves:.2e} voxels)");
        bail!("{}", esvo::voxelize::limits::over_memory(&what, needed as u64, limits.max_memory_bytes));
    }
    if leaves > ANNOUNCE_LEAVES {
        eprintln!("{what}: about {leaves:.2e} voxels, ~{} of memory", human_bytes(needed as u64));
    }
    Ok(())
}

fn is_model_path(args: &BuildArgs) -> bool {
    let path = Path::new(&args.input);
    crate::cli::source::is_model(path, &args.model) || path.is_file()
}

pub fn run(args: &BuildArgs) -> anyhow::Result<()> {
    if args.contours && !(args.contour_error.is_finite() && (1.0..=30.0).contains(&args.contour_error)) {
        bail!("--contour-error {} is out of range (a level in 1..=30)", args.contour_error);
    }
    match args.dag {
        Some(DagKind::Esvo) if args.block_dwords.is_some() => {
            bail!("--block-dwords applies to octrees, not to --dag esvo (it keeps its own blocks)")
        }
        Some(DagKind::Svdag) if args.attributes == AttributeMode::Compact6 => {
            bail!("--attributes compact6 cannot be combined with --dag svdag (an SVDAG stores palette or compact records)")
        }
        Some(DagKind::Svdag) if args.contours => {
            bail!("--contours cannot be combined with --dag svdag (an SVDAG stores no contours)")
        }
        Some(DagKind::Svdag) if args.block_dwords.is_some() => {
            bail!("--block-dwords applies to octrees, not to --dag svdag")
        }
        _ => {}
    }
    if args.depth.is_some() && args.voxel_size.is_some() {
        bail!("give --depth or --voxel-size, not both");
    }
    // A scene name wins over a file of the same name in the current folder.
    let entry = match scene::entry(&args.input) {
        Ok(e) => e,
        Err(_) if is_model_path(args) => return model::run(args),
        Err(e) => return Err(e.into()),
    };
    let mut depth = args.depth.unwrap_or(entry.default_depth);
    if let Some(v) = args.voxel_size {
        let cube = scene::by_name(&args.input, depth)?.cube();
        depth = crate::cli::source::depth_for_voxel_size(cube.size as f64, v)?;
    }
    let scene = scene::by_name(&args.input, depth)?;
    check_output(&args.output)?;
    let leaves = entry.estimated_leaves(depth);
    if !args.contours {
        let what = format!("scene '{}' at depth {depth}", args.input);
        check_size(&what, leaves, build_bytes_per_leaf(args.attributes), &limits(args)?)?;
    }

    if args.dag == Some(DagKind::Svdag) {
        return svdag::scene(args, scene.as_ref(), depth, leaves);
    }
    let options = build_options(args, scene.as_ref())?;
    if args.contours {
        let Some(model) = scene.mesh() else {
            bail!("scene '{}' has no triangle model; --contours needs triangles", args.input);
        };
        let t0 = Instant::now();
        let request = crate::cli::source::ModelBuild {
            attributes: args.attributes,
            block_dwords: args.block_dwords,
            limits: limits(args)?,
            ..Default::default()
        };
        let name = Path::new(&args.input);
        let octree =
            crate::cli::source::contours(&model, scene.cube(), depth, name, args.contour_error, &request)?;
        let what = format!("scene '{}' with contours ({} triangles)", args.input, model.tris.len());
        return write_and_report(args, &octree, &what, t0, t0.elapsed());
    }
    // The estimate is the bar's length: each of the builder's two passes fills it once.
    let bar = indicatif::ProgressBar::new(leaves.max(1.0) as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{msg} [{bar:30}] {human_pos}/~{human_len} voxels ({per_sec}, {elapsed}, eta {eta})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_message(format!("building '{}' at depth {depth}", args.input));
    bar.enable_steady_tick(std::time::Duration::from_millis(120));

    let t0 = Instant::now();
    let built = format::build(&super::WithProgress { inner: scene.as_ref(), bar: &bar }, &options);
    let t_build = t0.elapsed();
    let octree = match built {
        Ok(o) => o,
        Err(e) => {
            bar.finish_and_clear();
            return Err(e).with_context(|| format!("{}: build failed", args.input));
        }
    };
    bar.finish_and_clear();
    write_and_report(args, &octree, &format!("scene '{}'", args.input), t0, t_build)
}

/// Writes the octree (no half-written file on failure) and prints one summary line.
fn write_and_report(
    args: &BuildArgs,
    octree: &format::Octree,
    source: &str,
    t0: Instant,
    t_build: std::time::Duration,
) -> anyhow::Result<()> {
    // `--dag esvo`: the octree with its identical subtrees shared (spec §11.5).
    let shared;
    let octree = if args.dag == Some(DagKind::Esvo) {
        let t = Instant::now();
        shared = esvo::dag::esvo::share_subtrees(octree)
            .with_context(|| format!("{source}: sharing subtrees failed"))?;
        let (a, b) = (&octree.stats, &shared.stats);
        errln!(
            "shared identical subtrees: {} nodes stored for {} ({:.1}%), topology {} -> {} bytes, \
             attributes {} -> {} bytes, contours {} -> {} bytes, in {:.2} s",
            b.nodes,
            b.tree_nodes,
            100.0 * b.nodes as f64 / b.tree_nodes.max(1) as f64,
            a.topology_bytes,
            b.topology_bytes,
            a.attribute_bytes,
            b.attribute_bytes,
            a.contour_bytes,
            b.contour_bytes,
            t.elapsed().as_secs_f64()
        );
        &shared
    } else {
        octree
    };
    let spinner = indicatif::ProgressBar::new_spinner();
    spinner.set_message(format!("writing {}", args.output.display()));
    spinner.enable_steady_tick(std::time::Duration::from_millis(120));
    let t1 = Instant::now();
    let written = format::file::write(octree, &args.output);
    spinner.finish_and_clear();
    written?;
    let t_write = t1.elapsed();
    let bytes = std::fs::metadata(&args.output).map(|m| m.len()).unwrap_or(0);
    let s = &octree.stats;
    let attributes = match octree.attributes.mode() {
        AttributeMode::Palette => "palette",
        AttributeMode::Compact => "compact",
        AttributeMode::Compact6 => "compact6",
    };
    outln!(
        "wrote {}: {source}, depth {}, {} leaves, {} nodes, {} contours, {} far pointers, {} pages, {} blocks, \
         {bytes} bytes ({attributes} attributes) in {:.2} s (build {:.2} s, write {:.2} s)",
        args.output.display(),
        octree.depth,
        s.leaves,
        s.nodes,
        s.contours,
        s.far_pointers,
        s.pages,
        octree.blocks.len(),
        t0.elapsed().as_secs_f64(),
        t_build.as_secs_f64(),
        t_write.as_secs_f64(),
    );
    Ok(())
}

/// `--dag svdag`: the voxels merged into a sparse voxel DAG (spec §11).
mod svdag {
    use super::{check_size, limits, BuildArgs};
    use anyhow::Context;
    use esvo::dag;
    use esvo::format::{AttributeMode, VoxelSource};
    use esvo::scene::Scene;
    use std::time::Instant;

    /// Bytes per leaf of an SVDAG build: the attribute arrays plus a margin for the nodes.
    pub fn bytes_per_leaf(mode: AttributeMode) -> u64 {
        match mode {
            AttributeMode::Palette => 8 + 4,
            AttributeMode::Compact | AttributeMode::Compact6 => 5 + 4,
        }
    }

    fn bar(len: u64, what: &str) -> indicatif::ProgressBar {
        let bar = indicatif::ProgressBar::new(len);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{msg} [{bar:30}] {human_pos}/~{human_len} voxels ({per_sec}, {elapsed}, eta {eta})",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        bar.set_message(what.to_string());
        bar.enable_steady_tick(std::time::Duration::from_millis(120));
        bar
    }

    pub fn scene(args: &BuildArgs, scene: &dyn Scene, depth: u32, leaves: f64) -> anyhow::Result<()> {
        let what = format!("scene '{}' at depth {depth}", args.input);
        check_size(&what, leaves, bytes_per_leaf(args.attributes), &limits(args)?)?;
        let bar = bar(leaves.max(1.0) as u64, &format!("merging '{}' at depth {depth}", args.input));
        let t0 = Instant::now();
        let source = crate::cli::WithProgress { inner: scene, bar: &bar };
        let built = dag::file::build_to_file(
            &source,
            scene.cube(),
            args.attributes,
            scene.name(),
            &args.output,
            None,
        );
        bar.finish_and_clear();
        report(args, built, &format!("scene '{}'", args.input), t0)
    }

    /// A mesh voxelised chunk by chunk straight into the reduction (one pass).
    pub fn mesh(
        args: &BuildArgs,
        mesh: &esvo::voxelize::Mesh,
        cube: esvo::format::Cube,
        depth: u32,
        limits: esvo::voxelize::Limits,
    ) -> anyhow::Result<()> {
        use esvo::voxelize::{chunks::MeshVoxels, VoxelizeOptions};
        let t0 = Instant::now();
        let leaves = esvo::voxelize::estimate_surface_leaves(mesh, cube, depth);
        let what = format!("{} at depth {depth}", args.input);
        check_size(&what, leaves, bytes_per_leaf(args.attributes), &limits)?;
        let bar = indicatif::ProgressBar::new(0);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{msg} [{bar:30}] {pos}/{len} chunks ({elapsed}, eta {eta})",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        let opts = VoxelizeOptions {
            depth,
            progress: Some(crate::cli::Bar::shared(&bar)),
            limits,
            ..Default::default()
        };
        let source = MeshVoxels::new(mesh, cube, &opts);
        let built = dag::file::build_to_file(&source, cube, args.attributes, &args.input, &args.output, None);
        bar.finish_and_clear();
        report(args, built, &format!("'{}' ({} triangles)", args.input, mesh.tris.len()), t0)
    }

    /// Voxels already in memory (a .vox model).
    pub fn voxels(
        args: &BuildArgs,
        set: &esvo::format::VoxelSet,
        cube: esvo::format::Cube,
    ) -> anyhow::Result<()> {
        let t0 = Instant::now();
        let built = dag::file::build_to_file(set, cube, args.attributes, &args.input, &args.output, None);
        report(args, built, &format!("'{}' ({} voxels at depth {})", args.input, set.len(), set.depth()), t0)
    }

    /// One summary line, or the build's error naming the input.
    fn report(
        args: &BuildArgs,
        built: Result<dag::DagStats, dag::file::BuildFileError>,
        what: &str,
        t0: Instant,
    ) -> anyhow::Result<()> {
        let stats = match built {
            Ok(s) => s,
            Err(dag::file::BuildFileError::File(e)) => return Err(e.into()),
            Err(e) => return Err(e).with_context(|| format!("{}: build failed", args.input)),
        };
        let bytes = std::fs::metadata(&args.output).map(|m| m.len()).unwrap_or(0);
        let unique: u64 = stats.unique_per_level.iter().sum();
        let tree: u64 = stats.tree_per_level[..stats.unique_per_level.len()].iter().sum();
        outln!(
            "wrote {}: {what}, SVDAG depth {}, {} leaves, {unique} nodes ({tree} before merging), \
             {} node bytes ({:.3} bits per leaf, ESVO descriptors {} bytes), {bytes} bytes in {:.2} s",
            args.output.display(),
            stats.depth,
            stats.leaf_count,
            stats.dag_bytes,
            stats.bits_per_leaf(),
            stats.esvo_descriptor_bytes,
            t0.elapsed().as_secs_f64(),
        );
        Ok(())
    }
}

/// Model input (meshes, point clouds, voxel models, raw volumes) through `super::source`.
mod model {
    use super::{check_output, limits, BuildArgs};
    use crate::cli::source::{self, ModelBuild};
    use std::path::Path;
    use std::time::Instant;

    pub fn run(args: &BuildArgs) -> anyhow::Result<()> {
        let path = Path::new(&args.input);
        check_output(&args.output)?;
        if args.dag == Some(super::DagKind::Svdag) {
            return dag(args, path);
        }
        let request = ModelBuild {
            depth: args.depth,
            voxel_size: args.voxel_size,
            attributes: args.attributes,
            block_dwords: args.block_dwords,
            contour_error: args.contours.then_some(args.contour_error),
            limits: limits(args)?,
            model: args.model.clone(),
        };
        let t0 = Instant::now();
        let built = source::build_model(path, &request)?;
        let t_build = t0.elapsed();
        if let Some((thin, leaf)) = &built.thin {
            report_thin(&args.input, thin, *leaf, built.octree.depth);
        }
        super::write_and_report(
            args,
            &built.octree,
            &format!("'{}' ({})", args.input, built.what),
            t0,
            t_build,
        )
    }

    /// `--dag svdag` from a model: meshes are voxelised chunk by chunk straight into the
    /// reduction, voxel models (and raw volumes) go in as they are.
    fn dag(args: &BuildArgs, path: &Path) -> anyhow::Result<()> {
        use esvo::voxelize::{self, Input};
        let request = ModelBuild {
            depth: args.depth,
            voxel_size: args.voxel_size,
            attributes: args.attributes,
            limits: limits(args)?,
            model: args.model.clone(),
            ..Default::default()
        };
        let limits = request.limits.clone();
        match source::load_input(path, &request)? {
            Input::Mesh(mesh) => {
                let cube = voxelize::mesh_cube(&mesh, path)?;
                let depth = source::pick_depth(&request, cube)?;
                super::svdag::mesh(args, &mesh, cube, depth, limits)
            }
            Input::Voxels { set, cube } => {
                let depth = esvo::format::VoxelSource::depth(&set);
                if let Some(d) = args.depth.filter(|&d| d != depth) {
                    anyhow::bail!(
                        "{}: a voxel model builds at its own depth {depth} (--depth {d} given)",
                        args.input
                    );
                }
                super::svdag::voxels(args, &set, cube)
            }
            Input::Points(_) => {
                anyhow::bail!(
                    "{}: --dag takes meshes and voxel models; build a point cloud without --dag",
                    args.input
                )
            }
        }
    }

    /// One line on stderr when triangles are thinner than a leaf: what the depth loses.
    fn report_thin(input: &str, thin: &esvo::voxelize::thin::ThinReport, leaf: f64, depth: u32) {
        let Some((lo, hi)) = thin.bounds else { return };
        let first: Vec<String> = thin.first.iter().map(|i| i.to_string()).collect();
        let more = if thin.count > thin.first.len() { ", …" } else { "" };
        errln!(
            "{input}: {} triangles are thinner than a leaf ({leaf:.3e} at depth {depth}): triangles {}{more}, \
             within {lo:?} to {hi:?} (a smaller --voxel-size or a larger --depth resolves them)",
            thin.count,
            first.join(", ")
        );
    }
}

fn build_options(args: &BuildArgs, scene: &dyn Scene) -> anyhow::Result<BuildOptions> {
    let mut options = BuildOptions {
        attributes: args.attributes,
        cube: scene.cube(),
        source_name: scene.name().to_string(),
        ..Default::default()
    };
    if let Some(n) = args.block_dwords {
        let range = format::builder::MIN_BLOCK_DWORDS..=format::builder::MAX_BLOCK_DWORDS;
        if !range.contains(&n) {
            bail!("--block-dwords {n} is out of range ({}..={})", range.start(), range.end());
        }
        options.block_dwords = n;
    }
    Ok(options)
}

/// Fail before building when the output cannot be written at all.
fn check_output(out: &Path) -> anyhow::Result<()> {
    if out.is_dir() {
        bail!("{}: is a folder, not a file name", out.display());
    }
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        if !dir.is_dir() {
            bail!("{}: folder '{}' does not exist", out.display(), dir.display());
        }
    }
    Ok(())
}
