//! `esvo build`: a built-in scene, a mesh or a voxel model to an `.esvo` file, with
//! contours built from the triangles on request.

use anyhow::{bail, Context};
use esvo::format::{self, AttributeMode, BuildOptions};
use esvo::scene::{self, Scene};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(clap::Args, Debug)]
pub struct BuildArgs {
    /// A built-in scene (default, one-voxel, full-cube, checkerboard, wall, sphere,
    /// far-pointers) or a .gltf/.glb/.obj mesh (default depth 10) or a .vox model.
    pub input: String,
    /// Output file; written atomically (nothing is left behind on failure).
    #[arg(short = 'o', long = "output", value_name = "OUT.esvo")]
    pub output: PathBuf,
    /// Levels below the root (default: the scene's own default).
    #[arg(long)]
    pub depth: Option<u32>,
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
    /// Deduplicate identical subtrees into a DAG (not available yet).
    #[arg(long)]
    pub dag: bool,
    /// Target node-area size of a block in dwords (the builder's default otherwise).
    #[arg(long, value_name = "N")]
    pub block_dwords: Option<u32>,
}

fn is_mesh_path(input: &str) -> bool {
    let ext = Path::new(input).extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    matches!(ext.as_deref(), Some("gltf" | "glb" | "obj" | "vox")) || Path::new(input).is_file()
}

pub fn run(args: &BuildArgs) -> anyhow::Result<()> {
    if args.contours && !(args.contour_error.is_finite() && (1.0..=30.0).contains(&args.contour_error)) {
        bail!("--contour-error {} is out of range (a level in 1..=30)", args.contour_error);
    }
    if args.dag {
        bail!("--dag is not available yet (DAG deduplication is a later part)");
    }
    // A scene name wins over a file of the same name in the current folder.
    let entry = match scene::entry(&args.input) {
        Ok(e) => e,
        Err(_) if is_mesh_path(&args.input) => return mesh::run(args),
        Err(e) => return Err(e.into()),
    };
    let depth = args.depth.unwrap_or(entry.default_depth);
    let scene = scene::by_name(&args.input, depth)?;
    check_output(&args.output)?;

    let options = build_options(args, scene.as_ref())?;
    if args.contours {
        let Some(model) = scene.mesh() else {
            bail!("scene '{}' has no triangle model; --contours needs triangles", args.input);
        };
        let t0 = Instant::now();
        let octree = mesh::contours(args, &model, scene.cube(), depth, Path::new(&args.input))?;
        let what = format!("scene '{}' with contours ({} triangles)", args.input, model.tris.len());
        return write_and_report(args, &octree, &what, t0, t0.elapsed());
    }
    let bar = indicatif::ProgressBar::new_spinner();
    bar.set_style(
        indicatif::ProgressStyle::with_template("{spinner} {msg} {human_pos} voxels ({per_sec}, {elapsed})")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_spinner()),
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
    let attributes = match octree.attributes {
        AttributeMode::Palette => "palette",
        AttributeMode::Compact => "compact",
    };
    println!(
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

/// Mesh and voxel-model input through `esvo::voxelize`.
mod mesh {
    use super::{check_output, BuildArgs};
    use anyhow::{bail, Context};
    use esvo::format::{self, BuildOptions};
    use esvo::format::{Cube, Octree};
    use esvo::voxelize::{self, contours::ContourOptions, Input, Mesh, VoxelizeOptions};
    use std::path::Path;
    use std::time::Instant;

    /// Contour construction and build, with a progress bar over the subtrees.
    pub fn contours(
        args: &BuildArgs,
        mesh: &Mesh,
        cube: Cube,
        depth: u32,
        name: &Path,
    ) -> anyhow::Result<Octree> {
        let bar = indicatif::ProgressBar::new(0);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "contours [{bar:30}] {pos}/{len} subtrees ({elapsed}, eta {eta})",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        let opts = ContourOptions {
            depth,
            error_level: args.contour_error,
            progress: Some(crate::cli::Bar::shared(&bar)),
            ..Default::default()
        };
        let built = voxelize::build_contours(mesh, name, cube, &opts, args.attributes, args.block_dwords);
        bar.finish_and_clear();
        Ok(built?)
    }

    /// Default depth of a mesh build (1024³).
    const MESH_DEPTH: u32 = 10;

    pub fn run(args: &BuildArgs) -> anyhow::Result<()> {
        let path = Path::new(&args.input);
        if !voxelize::is_supported(path) {
            bail!(
                "{}: unsupported input type (expected .gltf, .glb, .obj or .vox, or a built-in scene)",
                args.input
            );
        }
        check_output(&args.output)?;
        if let Some(n) = args.block_dwords {
            let range = format::builder::MIN_BLOCK_DWORDS..=format::builder::MAX_BLOCK_DWORDS;
            if !range.contains(&n) {
                bail!("--block-dwords {n} is out of range ({}..={})", range.start(), range.end());
            }
        }
        let t0 = Instant::now();
        let spinner = indicatif::ProgressBar::new_spinner();
        spinner.set_message(format!("loading {}", args.input));
        spinner.enable_steady_tick(std::time::Duration::from_millis(120));
        let loaded = voxelize::load(path);
        spinner.finish_and_clear();
        let (octree, what) = match loaded? {
            Input::Mesh(mesh) => {
                let depth = args.depth.unwrap_or(MESH_DEPTH);
                if !(1..=format::MAX_DEPTH).contains(&depth) {
                    bail!("--depth {depth} is out of range (1..={})", format::MAX_DEPTH);
                }
                if args.contours {
                    let cube = mesh
                        .world_cube()
                        .ok_or_else(|| anyhow::anyhow!("{}: no triangles to build from", args.input))?;
                    let octree = contours(args, &mesh, cube, depth, path)?;
                    let what = format!("{} triangles, with contours", mesh.tris.len());
                    return super::write_and_report(
                        args,
                        &octree,
                        &format!("'{}' ({what})", args.input),
                        t0,
                        t0.elapsed(),
                    );
                }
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
                    ..Default::default()
                };
                let built = voxelize::build_mesh(&mesh, path, &opts, args.attributes, args.block_dwords);
                bar.finish_and_clear();
                (built?, format!("{} triangles", mesh.tris.len()))
            }
            Input::Voxels { set, cube } => {
                if args.contours {
                    bail!("{}: a voxel model has no triangles; --contours needs a mesh", args.input);
                }
                let depth = format::VoxelSource::depth(&set);
                if let Some(d) = args.depth.filter(|&d| d != depth) {
                    bail!("{}: a .vox model builds at its own depth {depth} (--depth {d} given)", args.input);
                }
                let mut options = BuildOptions {
                    attributes: args.attributes,
                    cube,
                    source_name: args.input.clone(),
                    ..Default::default()
                };
                if let Some(n) = args.block_dwords {
                    options.block_dwords = n;
                }
                let octree =
                    format::build(&set, &options).with_context(|| format!("{}: build failed", args.input))?;
                (octree, format!("{} voxels", set.len()))
            }
        };
        let t_build = t0.elapsed();
        super::write_and_report(args, &octree, &format!("'{}' ({what})", args.input), t0, t_build)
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
