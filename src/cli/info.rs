//! `esvo info`: what an `.esvo` file holds, and whether it is a well-formed tree (a file
//! that is not is described as far as its container allows, and the command fails).

use esvo::format::file::{self, FileLayout, SECTION_REQUIRED};
use esvo::format::Octree;
use serde_json::{json, Value};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct InfoArgs {
    /// The .esvo file.
    pub file: PathBuf,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: &InfoArgs) -> anyhow::Result<()> {
    if esvo::dag::file::is_svdag(&args.file) {
        return dag_info(args);
    }
    let (octree, layout) = file::read_with_layout(&args.file)?;
    let checked = octree.validate();
    let mut report = report(&args.file, &octree, &layout);
    report["valid"] = json!(checked.is_ok());
    report["invalid"] = json!(checked.as_ref().err().map(|e| e.to_string()));
    if args.json {
        report["provenance"] = json!(esvo::provenance::Provenance::collect(None));
        outln!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_text(&report)?;
    }
    if let Err(e) = checked {
        anyhow::bail!("{}: invalid: {e}", args.file.display());
    }
    Ok(())
}

/// `s` with control characters (terminal escapes, line breaks) written as escapes, so that
/// strings from a file cannot drive the terminal.
fn printable(s: &str) -> String {
    s.chars().map(|c| if c.is_control() { c.escape_default().to_string() } else { c.to_string() }).collect()
}

/// The suggested camera, when the file came from a built-in scene.
fn camera(o: &Octree) -> Option<String> {
    use esvo::scene;
    let s = scene::by_name(&o.source, o.depth).ok()?;
    (s.cube() == o.cube).then(|| s.camera().to_spec())
}

/// The section table as `info --json` lists it.
fn sections_json(layout: &FileLayout) -> Vec<Value> {
    layout
        .sections
        .iter()
        .map(|x| {
            json!({
                "tag": String::from_utf8_lossy(&x.tag),
                "name": x.name,
                "offset": x.offset,
                "bytes": x.length,
                "crc32": format!("{:08x}", x.crc32),
                "required": x.flags & SECTION_REQUIRED != 0,
            })
        })
        .collect()
}

fn report(path: &std::path::Path, o: &Octree, layout: &FileLayout) -> Value {
    let s = &o.stats;
    let sections = sections_json(layout);
    let section_bytes: serde_json::Map<String, Value> =
        layout.sections.iter().map(|x| (x.name.replace(' ', "_"), json!(x.length))).collect();
    let build_options = serde_json::from_str::<Value>(&o.build_options).unwrap_or(json!(o.build_options));
    json!({
        "file": path.display().to_string(),
        "kind": "octree",
        "format_version": layout.version,
        "file_bytes": layout.file_size,
        "source": o.source,
        "depth": o.depth,
        "cube": { "origin": o.cube.origin, "size": o.cube.size },
        "attributes": o.attributes.mode(),
        "has_contours": o.has_contours,
        "root": o.root,
        "words": o.words.len(),
        "blocks": o.blocks.len(),
        "nodes": s.nodes,
        "nodes_before_sharing": (s.tree_nodes != 0).then_some(s.tree_nodes),
        "leaves": s.leaves,
        "far_pointers": s.far_pointers,
        "far_slots_unused": s.far_slots_unused,
        "pages": s.pages,
        "padding_dwords": s.padding_dwords,
        "contours": s.contours,
        "compact_records": o.attributes.compact_base().map(|(_, n)| n),
        "bytes": {
            "file": layout.file_size,
            "topology": s.topology_bytes,
            "attributes": s.attribute_bytes,
            "contours": s.contour_bytes,
            "sections": section_bytes,
        },
        "sections": sections,
        "camera": camera(o),
        "build_options": build_options,
    })
}

fn print_text(r: &Value) -> Result<(), super::StdoutError> {
    let g = |k: &str| r[k].to_string();
    let text = |v: &Value| printable(v.as_str().unwrap_or(""));
    outln!("file          {}", text(&r["file"]));
    outln!("format        version {}, {} bytes", g("format_version"), g("file_bytes"));
    match r["invalid"].as_str() {
        None => outln!("valid         yes"),
        Some(why) => outln!("valid         no: {}", printable(why)),
    }
    outln!("source        {}", text(&r["source"]));
    outln!("depth         {}", g("depth"));
    outln!("cube          origin {}, size {}", r["cube"]["origin"], r["cube"]["size"]);
    outln!("attributes    {}", text(&r["attributes"]));
    match r["nodes_before_sharing"].as_u64() {
        Some(before) => outln!("nodes         {} (ESVO-DAG: {before} before sharing subtrees)", g("nodes")),
        None => outln!("nodes         {}", g("nodes")),
    }
    outln!("leaves        {}", g("leaves"));
    outln!("far pointers  {} (+{} unused slots)", g("far_pointers"), g("far_slots_unused"));
    outln!("pages         {} ({} padding dwords)", g("pages"), g("padding_dwords"));
    outln!("blocks        {} ({} words, root at dword {})", g("blocks"), g("words"), g("root"));
    outln!("contours      {}", g("contours"));
    let b = &r["bytes"];
    outln!(
        "bytes         topology {}, attributes {}, contours {}",
        b["topology"],
        b["attributes"],
        b["contours"]
    );
    if let Some(secs) = r["sections"].as_array() {
        outln!("sections");
        for s in secs {
            outln!(
                "  {} {:<16} offset {:>12}  {:>12} bytes  crc {}",
                text(&s["tag"]),
                text(&s["name"]),
                s["offset"],
                s["bytes"],
                text(&s["crc32"])
            );
        }
    }
    if let Some(c) = r["camera"].as_str() {
        outln!("camera        {}", printable(c));
    }
    Ok(())
}

/// `esvo info` on an SVDAG file: the container, the nodes per level before and after
/// merging, and the sizes per voxel.
fn dag_info(args: &InfoArgs) -> anyhow::Result<()> {
    let f = esvo::dag::file::load_file(&args.file)?;
    let d = &f.dag;
    let s = esvo::dag::stats(d)?;
    let per_level: Vec<Value> = (0..d.depth as usize)
        .map(|l| {
            json!({
                "level": l,
                "before": s.tree_per_level[l],
                "after": s.unique_per_level.get(l),
            })
        })
        .collect();
    let sections = sections_json(&f.layout);
    let leaves = d.leaf_count.max(1) as f64;
    let report = json!({
        "provenance": esvo::provenance::Provenance::collect(None),
        "file": args.file.display().to_string(),
        "kind": "svdag",
        "format_version": f.layout.version,
        "file_bytes": f.layout.file_size,
        "valid": true,
        "source": f.source,
        "depth": d.depth,
        "cube": { "origin": d.cube.origin, "size": d.cube.size },
        "attributes": d.attributes.mode(),
        "root": d.root,
        "words": d.words.len(),
        "leaves": d.leaf_count,
        "nodes": s.unique_per_level.iter().sum::<u64>(),
        "nodes_before_merging": s.tree_per_level[..s.unique_per_level.len()].iter().sum::<u64>(),
        "levels": per_level,
        "bytes": {
            "file": f.layout.file_size,
            "nodes": s.dag_bytes,
            "attributes": s.attribute_bytes,
            "esvo_descriptors": s.esvo_descriptor_bytes,
            "leaves_2x2x2": s.bytes_2x2x2,
            "nodes_without_prefix_counts": s.bytes_without_prefix_counts,
        },
        "bits_per_leaf": s.bits_per_leaf(),
        "bytes_per_leaf": (s.dag_bytes + s.attribute_bytes) as f64 / leaves,
        "unique_2x2x2_masks": s.unique_2x2x2,
        "sections": sections,
    });
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    let g = |k: &str| report[k].to_string();
    outln!("file          {}", printable(&args.file.display().to_string()));
    outln!("format        version {}, {} bytes, SVDAG (spec §11)", g("format_version"), g("file_bytes"));
    outln!("valid         yes");
    outln!("source        {}", printable(&f.source));
    outln!("depth         {}", d.depth);
    outln!("cube          origin {:?}, size {}", d.cube.origin, d.cube.size);
    outln!("attributes    {}", printable(report["attributes"].as_str().unwrap_or("")));
    outln!("leaves        {}", d.leaf_count);
    outln!("nodes         {} ({} before merging)", g("nodes"), g("nodes_before_merging"));
    outln!("words         {} (root at word {})", d.words.len(), d.root);
    outln!(
        "bytes         nodes {} ({:.3} bits per leaf), attributes {}, {:.2} bytes per leaf in all",
        s.dag_bytes,
        s.bits_per_leaf(),
        s.attribute_bytes,
        report["bytes_per_leaf"].as_f64().unwrap_or(0.0)
    );
    outln!(
        "compared     ESVO descriptors {} bytes ({:.1}x the nodes); 2x2x2 leaves {} bytes ({} distinct masks)",
        s.esvo_descriptor_bytes,
        s.esvo_descriptor_bytes as f64 / s.dag_bytes.max(1) as f64,
        s.bytes_2x2x2,
        s.unique_2x2x2
    );
    outln!("levels        level       before        after");
    for l in 0..d.depth as usize {
        let after = s.unique_per_level.get(l).map_or("-".to_string(), |n| n.to_string());
        let kind = if l + 2 == d.depth as usize { " (bricks)" } else { "" };
        outln!("              {l:>5} {:>12} {:>12}{kind}", s.tree_per_level[l], after);
    }
    outln!("sections");
    for x in &f.layout.sections {
        outln!(
            "  {} {:<16} offset {:>12}  {:>12} bytes  crc {:08x}",
            printable(&String::from_utf8_lossy(&x.tag)),
            printable(&x.name),
            x.offset,
            x.length,
            x.crc32
        );
    }
    Ok(())
}
