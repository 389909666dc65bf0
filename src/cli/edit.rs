//! `esvo edit FILE -o OUT [--sphere X,Y,Z,R]... [--box ...]... --op carve|fill|paint`:
//! apply brushes to an octree and write the flushed result atomically (docs/EDITING.md).

use anyhow::{bail, Context};
use esvo::edit::{Edit, EditReport, EditedOctree, Op, Shape, Stamp};
use esvo::format::{file, Attributes};
use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

#[derive(clap::Args, Debug)]
#[command(after_help = "Brushes are in world coordinates (the octree's cube); each \
command-line brush gets --op and --color. A script holds one JSON object per line (blank lines \
skipped), applied after the command-line brushes, e.g.\n  \
{\"op\":\"carve\",\"sphere\":[x,y,z,r]}   {\"op\":\"fill\",\"box\":[x0,y0,z0,x1,y1,z1],\"color\":[r,g,b]}\n  \
{\"op\":\"paint\",\"voxel\":[x,y,z],\"color\":[r,g,b]}   {\"op\":\"fill\",\"stamp\":\"m.vox\",\"at\":[x,y,z]}\n\
Voxels of a brush outside the cube are clipped; the summary says how many. The output is \
written only when everything succeeded (a temporary file renamed over OUT).")]
pub struct EditArgs {
    /// The .esvo file to edit.
    pub file: PathBuf,
    /// Where the edited octree goes (may be FILE itself).
    #[arg(short, long)]
    pub output: PathBuf,
    /// A sphere: centre and radius, `X,Y,Z,R`.
    #[arg(long, value_name = "X,Y,Z,R", allow_hyphen_values = true)]
    pub sphere: Vec<String>,
    /// An axis-aligned box: minimum and maximum corners, `X0,Y0,Z0,X1,Y1,Z1`.
    #[arg(long = "box", value_name = "X0,Y0,Z0,X1,Y1,Z1", allow_hyphen_values = true)]
    pub boxes: Vec<String>,
    /// One voxel: the one containing the point `X,Y,Z`.
    #[arg(long, value_name = "X,Y,Z", allow_hyphen_values = true)]
    pub voxel: Vec<String>,
    /// A stamp: a .esvo or .vox model placed voxel for voxel with its origin at `X,Y,Z`.
    #[arg(long, value_name = "MODEL@X,Y,Z", allow_hyphen_values = true)]
    pub stamp: Vec<String>,
    /// What the command-line brushes do.
    #[arg(long, value_enum, default_value = "fill")]
    pub op: CliOp,
    /// Colour of filled and painted voxels, `R,G,B` (0..=255).
    #[arg(long, value_name = "R,G,B", default_value = "255,255,255")]
    pub color: String,
    /// Edits as JSON lines (see below).
    #[arg(long)]
    pub script: Option<PathBuf>,
    /// Rebuild only the subtrees around the edits, into free space between blocks
    /// (instead of the whole octree).
    #[arg(long)]
    pub incremental: bool,
    /// Compact the octree after the edits (free space and dead words go); with no
    /// edits, only compact.
    #[arg(long)]
    pub repack: bool,
}

/// The operations by the names users know.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CliOp {
    /// Remove voxels (subtract).
    Carve,
    /// Add voxels (union).
    Fill,
    /// Recolour occupied voxels.
    Paint,
}

impl From<CliOp> for Op {
    fn from(o: CliOp) -> Op {
        match o {
            CliOp::Carve => Op::Subtract,
            CliOp::Fill => Op::Union,
            CliOp::Paint => Op::Paint,
        }
    }
}

/// One script line.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct ScriptEdit {
    op: CliOp,
    sphere: Option<[f32; 4]>,
    #[serde(rename = "box")]
    box_: Option<[f32; 6]>,
    voxel: Option<[f32; 3]>,
    stamp: Option<PathBuf>,
    at: Option<[f32; 3]>,
    color: Option<[u8; 3]>,
}

fn numbers<const N: usize>(what: &str, s: &str) -> anyhow::Result<[f32; N]> {
    let v: Vec<f32> = s
        .split(',')
        .map(|t| t.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .map_err(|_| anyhow::anyhow!("--{what} {s}: expected {N} comma-separated numbers"))?;
    v.try_into().map_err(|_| anyhow::anyhow!("--{what} {s}: expected {N} comma-separated numbers"))
}

fn colour(s: &str) -> anyhow::Result<[u8; 4]> {
    let v: Vec<u8> = s
        .split(',')
        .map(|t| t.trim().parse::<u8>())
        .collect::<Result<_, _>>()
        .map_err(|_| anyhow::anyhow!("--color {s}: expected R,G,B with each 0..=255"))?;
    match v[..] {
        [r, g, b] => Ok([r, g, b, 255]),
        _ => bail!("--color {s}: expected R,G,B with each 0..=255"),
    }
}

/// A stamp model: `.esvo` (validated) or `.vox`.
fn load_stamp(path: &Path) -> anyhow::Result<Arc<Stamp>> {
    let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    let stamp = match ext.as_deref() {
        Some("esvo") => {
            let tree = file::load(path)?;
            Stamp::from_octree(&tree).with_context(|| format!("stamp {}", path.display()))?
        }
        Some("vox") => {
            let (set, _) = esvo::voxelize::vox::load(path)?;
            Stamp::from_voxel_set(&set).with_context(|| format!("stamp {}", path.display()))?
        }
        _ => bail!("stamp {}: not a .esvo or .vox model", path.display()),
    };
    Ok(Arc::new(stamp))
}

fn edit_of(op: Op, shape: Shape, rgba: [u8; 4]) -> Edit {
    Edit { shape, op, attr: Attributes { rgba, ..Attributes::default() } }
}

fn command_line_edits(args: &EditArgs) -> anyhow::Result<Vec<Edit>> {
    let op = Op::from(args.op);
    let rgba = colour(&args.color)?;
    let mut edits = Vec::new();
    for s in &args.sphere {
        let [x, y, z, r] = numbers::<4>("sphere", s)?;
        edits.push(edit_of(op, Shape::Sphere { center: [x, y, z], radius: r }, rgba));
    }
    for s in &args.boxes {
        let [a, b, c, d, e, f] = numbers::<6>("box", s)?;
        edits.push(edit_of(op, Shape::Box { min: [a, b, c], max: [d, e, f] }, rgba));
    }
    for s in &args.voxel {
        edits.push(edit_of(op, Shape::Voxel(numbers::<3>("voxel", s)?), rgba));
    }
    for s in &args.stamp {
        let Some((model, at)) = s.rsplit_once('@') else {
            bail!("--stamp {s}: expected MODEL@X,Y,Z");
        };
        let at = numbers::<3>("stamp", at)?;
        edits.push(edit_of(op, Shape::Stamp { stamp: load_stamp(Path::new(model))?, at }, rgba));
    }
    Ok(edits)
}

fn script_edits(path: &Path) -> anyhow::Result<Vec<Edit>> {
    let f = std::fs::File::open(path).with_context(|| format!("{}: cannot open", path.display()))?;
    let mut edits = Vec::new();
    for (i, line) in std::io::BufReader::new(f).lines().enumerate() {
        let at = || format!("{}:{}", path.display(), i + 1);
        let line = line.with_context(|| format!("{}: cannot read", at()))?;
        if line.trim().is_empty() {
            continue;
        }
        let e: ScriptEdit = serde_json::from_str(&line).map_err(|e| anyhow::anyhow!("{}: {e}", at()))?;
        let rgba = e.color.map_or([255; 4], |[r, g, b]| [r, g, b, 255]);
        // JSON has no NaN or infinity, but a huge literal parses to infinity.
        let shape = match (e.sphere, e.box_, e.voxel, e.stamp) {
            (Some([x, y, z, r]), None, None, None) => Shape::Sphere { center: [x, y, z], radius: r },
            (None, Some([a, b, c, d, f, g]), None, None) => Shape::Box { min: [a, b, c], max: [d, f, g] },
            (None, None, Some(p), None) => Shape::Voxel(p),
            (None, None, None, Some(model)) => {
                let model = if model.is_relative() {
                    path.parent().unwrap_or(Path::new(".")).join(model)
                } else {
                    model
                };
                let Some(at_) = e.at else { bail!("{}: a stamp needs \"at\": [x,y,z]", at()) };
                Shape::Stamp { stamp: load_stamp(&model)?, at: at_ }
            }
            _ => bail!("{}: exactly one of \"sphere\", \"box\", \"voxel\", \"stamp\" expected", at()),
        };
        let edit = edit_of(e.op.into(), shape, rgba);
        edit.validate().map_err(|e| anyhow::anyhow!("{}: {e}", at()))?;
        edits.push(edit);
    }
    Ok(edits)
}

pub fn run(args: &EditArgs) -> anyhow::Result<()> {
    let t = Instant::now();
    let mut edits = command_line_edits(args)?;
    if let Some(s) = &args.script {
        edits.extend(script_edits(s)?);
    }
    if edits.is_empty() && !args.repack {
        bail!("no edits: give --sphere, --box, --voxel, --stamp or --script (or --repack)");
    }
    let tree = file::load(&args.file)?;
    let name = args.file.display();
    let leaves_before = tree.summary().leaves;
    let mut ed = EditedOctree::new(tree).with_context(|| format!("{name}"))?;
    let report: EditReport = ed.apply(&edits).with_context(|| format!("{name}: edit"))?;
    if args.incremental {
        ed.flush_incremental().with_context(|| format!("{name}: flush"))?;
    } else {
        ed.flush().with_context(|| format!("{name}: flush"))?;
    }
    let repacked = if args.repack {
        let r = ed.repack().with_context(|| format!("{name}: repack"))?;
        format!(", repacked {} → {} bytes", r.bytes_before, r.bytes_after)
    } else {
        String::new()
    };
    file::write(ed.base(), &args.output)?;
    let clipped = if report.clipped > 0 {
        format!(", {} voxels outside the cube clipped", report.clipped)
    } else {
        String::new()
    };
    outln!(
        "{}: {} edits ({} voxels{clipped}, {} bricks), {} → {} leaves{repacked}, written in {:.1} ms",
        args.output.display(),
        edits.len(),
        report.voxels,
        report.bricks,
        leaves_before,
        ed.base().summary().leaves,
        t.elapsed().as_secs_f64() * 1e3
    );
    Ok(())
}
