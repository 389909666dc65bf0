//! Contour study: memory and image error of builds with and without contours, against a
//! render of the same model built deeper without contours (ESVO's claim, measured).
//!
//! Models: `default` (the default scene as a triangle mesh, `Scene::mesh`, a fixed model
//! made at depth 10) and `bunny` (the fetched Stanford bunny, `scripts/fetch-assets`).
//! For each model and depth d in DEPTHS: a plain build (the mesh voxelizer) and a contour
//! build (`esvo build --contours`, default `--contour-error`), both palette attributes,
//! rendered on the CPU reference renderer with sun and shadows (no AO: its noise would
//! swamp the differences) at SIZE from the model's camera. Errors are measured against
//! two references at REF (default: the deepest depth + 2): the plain build and the
//! contour build there. A plain build's hits lie on the outside of its voxel shell, up to
//! a voxel in front of the true surface, so the plain reference is biased against any
//! build that puts hits on the surface; the contour reference puts them on slabs a small
//! fraction of a voxel around it.
//!
//! Metrics (per build, over all pixels of the frame):
//! - `bytes`: the octree's runtime buffer (descriptors, pages, attachments incl. contours);
//! - `rmse`: root-mean-square difference of the 8-bit sRGB images (all channels): the
//!   image error, colour and geometry together;
//! - `depth`: median |Δ depth| (distance from the eye) over pixels both frames hit, in
//!   reference voxels: how far the surface is off where it is the same surface;
//! - `mismatch`: share of pixels hit in one frame and missed in the other, or whose depths
//!   differ by more than 4 reference voxels (another surface: silhouettes, thin parts).
//!
//! Then, for every plain depth p, the shallowest contour depth whose `rmse` is no larger,
//! and the memory ratio of the two: the target is a contour build two levels shallower at
//! no more than half the memory.
//!
//! Usage: `cargo bench --bench contours [-- --models default,bunny --depths 6,7,8,9,10
//! --ref 12 --size 480x360 --json PATH]`.

use esvo::format::{self, AttributeMode, BuildOptions, Cube, Octree};
use esvo::render::cpu::render_cpu;
use esvo::render::{FrameSettings, RenderOutput};
use esvo::scene::{self, Camera};
use esvo::voxelize::{self, contours::ContourOptions, Mesh, MeshVoxels, VoxelizeOptions};
use serde_json::json;
use std::time::Instant;

/// Depth the default scene's mesh is made for (its thin features are one voxel there).
const DEFAULT_MODEL_DEPTH: u32 = 10;

struct Model {
    name: String,
    mesh: Mesh,
    cube: Cube,
    camera: Camera,
}

fn models(names: &[String]) -> Vec<Model> {
    let mut out = Vec::new();
    for name in names {
        match name.as_str() {
            "default" => {
                let s = scene::by_name("default", DEFAULT_MODEL_DEPTH).expect("the default scene");
                let mesh = s.mesh().expect("the default scene has a mesh");
                out.push(Model { name: name.clone(), mesh, cube: s.cube(), camera: s.camera() });
            }
            other => {
                let file = format!("{other}.glb");
                let Some(path) = voxelize::assets::path(&file) else {
                    println!("skipping {other}: {file} is not fetched (run scripts/fetch-assets)");
                    continue;
                };
                let voxelize::Input::Mesh(mesh) = voxelize::load(&path).expect("load the model") else {
                    panic!("{file} is not a mesh");
                };
                let cube = mesh.world_cube().expect("a non-empty mesh");
                out.push(Model { name: name.clone(), mesh, cube, camera: front_camera(cube) });
            }
        }
    }
    out
}

/// A camera in front of the model (+z), slightly raised, filling most of the frame.
fn front_camera(cube: Cube) -> Camera {
    let c = glam::Vec3::from(cube.origin) + glam::Vec3::splat(0.5 * cube.size);
    let s = cube.size;
    Camera { fov_deg: 45.0, ..Camera::new(c + glam::Vec3::new(0.35, 0.25, 1.25) * s, c) }
}

/// The two kinds of build compared.
const KINDS: [&str; 2] = ["plain", "contours"];

fn build(m: &Model, kind: &str, depth: u32) -> Octree {
    if kind == "plain" {
        plain(m, depth)
    } else {
        contoured(m, depth)
    }
}

fn plain(m: &Model, depth: u32) -> Octree {
    let opts = VoxelizeOptions { depth, structure_first: true, ..Default::default() };
    let source = MeshVoxels::new(&m.mesh, m.cube, &opts);
    let options = BuildOptions { attributes: AttributeMode::Palette, cube: m.cube, ..Default::default() };
    format::build(&source, &options).expect("plain build")
}

fn contoured(m: &Model, depth: u32) -> Octree {
    let opts = ContourOptions { depth, ..Default::default() };
    voxelize::build_contours(
        &m.mesh,
        std::path::Path::new(&m.name),
        m.cube,
        &opts,
        AttributeMode::Palette,
        None,
    )
    .expect("contour build")
}

fn render(o: &Octree, camera: Camera, w: u32, h: u32) -> RenderOutput {
    let mut settings = FrameSettings::new(camera);
    settings.lighting.ao_rays = 0;
    render_cpu(o, &settings, w, h).expect("render")
}

struct Errors {
    rmse: f64,
    depth: f64,
    mismatch: f64,
}

fn errors(a: &RenderOutput, r: &RenderOutput, voxel: f64) -> Errors {
    let n = a.depth.len();
    let se: f64 = a
        .rgba
        .chunks(4)
        .zip(r.rgba.chunks(4))
        .map(|(p, q)| (0..3).map(|k| (p[k] as f64 - q[k] as f64).powi(2)).sum::<f64>())
        .sum();
    let mut both = Vec::new();
    let mut differ = 0usize;
    for (&da, &dr) in a.depth.iter().zip(&r.depth) {
        match (da.is_finite(), dr.is_finite()) {
            (true, true) => {
                let d = (da as f64 - dr as f64).abs() / voxel;
                differ += (d > 4.0) as usize;
                both.push(d);
            }
            (false, false) => {}
            _ => differ += 1,
        }
    }
    both.sort_by(f64::total_cmp);
    Errors {
        rmse: (se / (3 * n) as f64).sqrt(),
        depth: both.get(both.len() / 2).copied().unwrap_or(0.0),
        mismatch: differ as f64 / n as f64,
    }
}

fn bytes(o: &Octree) -> u64 {
    4 * o.words.len() as u64
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let arg = |name: &str| args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).cloned();
    let names: Vec<String> =
        arg("--models").unwrap_or_else(|| "default,bunny".into()).split(',').map(String::from).collect();
    let depths: Vec<u32> = arg("--depths")
        .unwrap_or_else(|| "6,7,8,9,10".into())
        .split(',')
        .map(|d| d.parse().expect("--depths: comma-separated integers"))
        .collect();
    let deepest = depths.iter().copied().max().expect("at least one depth");
    let reference: u32 = arg("--ref").map(|d| d.parse().expect("--ref: an integer")).unwrap_or(deepest + 2);
    let (w, h) = arg("--size")
        .map(|s| {
            let (a, b) = s.split_once('x').expect("--size WxH");
            (a.parse().expect("width"), b.parse().expect("height"))
        })
        .unwrap_or((480u32, 360u32));
    let mut report = Vec::new();
    for m in models(&names) {
        println!(
            "\n## {} ({} triangles), references at depth {reference}, {w}x{h}",
            m.name,
            m.mesh.tris.len()
        );
        // Two references at the same depth: without contours (voxel shells: their hits
        // lie up to a voxel in front of the surface) and with contours (hits on slabs
        // around the surface).
        let voxel = m.cube.size as f64 / (1u64 << reference) as f64;
        let mut refs = Vec::new();
        for kind in KINDS {
            let t0 = Instant::now();
            let tree = build(&m, kind, reference);
            refs.push(render(&tree, m.camera, w, h));
            println!(
                "reference ({kind}): {} leaves, {:.1} MiB, built and rendered in {:.1} s",
                tree.stats.leaves,
                bytes(&tree) as f64 / (1 << 20) as f64,
                t0.elapsed().as_secs_f64()
            );
        }
        println!(
            "\n| depth | build | leaves | contours | MiB | build s | RMSE vs plain ref | vs contour ref \
             | median depth err vs plain ref (ref voxels) | vs contour ref | mismatch vs plain ref | vs contour ref |"
        );
        println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |");
        let mut rows = Vec::new();
        for &d in &depths {
            for kind in KINDS {
                let t = Instant::now();
                let o = build(&m, kind, d);
                let secs = t.elapsed().as_secs_f64();
                let img = render(&o, m.camera, w, h);
                let e: Vec<Errors> = refs.iter().map(|r| errors(&img, r, voxel)).collect();
                println!(
                    "| {d} | {kind} | {} | {} | {:.2} | {secs:.1} | {:.2} | {:.2} | {:.2} | {:.2} | {:.4} | {:.4} |",
                    o.stats.leaves,
                    o.stats.contours,
                    bytes(&o) as f64 / (1 << 20) as f64,
                    e[0].rmse,
                    e[1].rmse,
                    e[0].depth,
                    e[1].depth,
                    e[0].mismatch,
                    e[1].mismatch
                );
                let mut row = json!({
                    "depth": d, "kind": kind, "leaves": o.stats.leaves, "nodes": o.stats.nodes,
                    "contours": o.stats.contours, "bytes": bytes(&o), "build_s": secs,
                });
                for (r, e) in KINDS.iter().zip(&e) {
                    row[format!("vs_{r}")] =
                        json!({"rmse": e.rmse, "median_depth_error_voxels": e.depth, "mismatch": e.mismatch});
                }
                rows.push(row);
            }
        }
        // The shallowest contour build that matches each plain build's error, per
        // reference, by image error and by surface (depth) error.
        let get = |kind: &str, d: u32, key: &[&str]| {
            let row = rows.iter().find(|r| r["kind"] == kind && r["depth"] == d).expect("row");
            key.iter().fold(row, |v, k| &v[*k]).as_f64().expect("a number")
        };
        let mut matches = Vec::new();
        for r in KINDS {
            let vs = format!("vs_{r}");
            for key in ["rmse", "median_depth_error_voxels"] {
                println!("\nmatched by {key} against the {r} reference:\n");
                println!(
                    "| plain depth | contours at depth | memory ratio | target met (≤ depth − 2, ≤ 0.5) |"
                );
                println!("| --- | --- | --- | --- |");
                for &p in &depths {
                    let (pe, pb) = (get("plain", p, &[&vs, key]), get("plain", p, &["bytes"]));
                    let found =
                        depths.iter().copied().filter(|&c| get("contours", c, &[&vs, key]) <= pe).min();
                    match found {
                        Some(c) => {
                            let ratio = get("contours", c, &["bytes"]) / pb;
                            let met = c + 2 <= p && ratio <= 0.5;
                            println!("| {p} | {c} | {ratio:.3} | {} |", if met { "yes" } else { "no" });
                            matches.push(json!({"reference": r, "metric": key, "plain": p, "contours": c,
                                "memory_ratio": ratio, "target_met": met}));
                        }
                        None => {
                            println!("| {p} | none of {depths:?} | – | no |");
                            matches.push(json!({"reference": r, "metric": key, "plain": p, "contours": null,
                                "target_met": false}));
                        }
                    }
                }
            }
        }
        report.push(json!({
            "model": m.name, "triangles": m.mesh.tris.len(), "reference_depth": reference,
            "size": [w, h], "rows": rows, "matches": matches,
        }));
    }
    if let Some(path) = arg("--json") {
        std::fs::write(&path, serde_json::to_string_pretty(&report).expect("json"))
            .expect("write the report");
        println!("\nwrote {path}");
    }
}
