//! The Python reader in `python/` against the library: esvo writes palette, compact,
//! multi-block and contoured files with the voxels its own walk finds, and
//! `python/tests/check_files.py` must find exactly those (coordinates, levels, stored
//! words, decoded attributes) and reject damaged copies with its own error type.
//!
//! Needs `python3` with NumPy (`scripts/setup` installs it). Without them the test says
//! why and passes, unless `ESVO_REQUIRE_PYTHON=1` (set by `scripts/test`) makes that a failure.

use esvo::format::{self, file, AttributeMode, BuildOptions, Octree, StoredAttr};
use serde_json::json;
use std::path::Path;
use std::process::Command;

fn python_with_numpy() -> bool {
    Command::new("python3").args(["-c", "import numpy"]).output().map(|o| o.status.success()).unwrap_or(false)
}

fn scene(name: &str, depth: u32, attributes: AttributeMode, block_dwords: Option<u32>) -> Octree {
    let s = esvo::scene::by_name(name, depth).expect("scene");
    let mut opts =
        BuildOptions { attributes, cube: s.cube(), source_name: name.into(), ..Default::default() };
    if let Some(b) = block_dwords {
        opts.block_dwords = b;
    }
    format::build(s.as_ref(), &opts).expect("build")
}

fn contoured() -> Octree {
    use esvo::voxelize::contours::ContourOptions;
    use esvo::voxelize::{self, Mesh, Tri};
    let y = |x: f32, z: f32| 0.5 + 0.3 * (x - 0.5) + 0.2 * (z - 0.5);
    let c = |x: f32, z: f32| [x, y(x, z), z];
    let (a, b, cc, d) = (c(-0.5, -0.5), c(1.5, -0.5), c(1.5, 1.5), c(-0.5, 1.5));
    let mesh = Mesh { tris: vec![Tri::flat([a, d, cc]), Tri::flat([a, cc, b])], ..Default::default() };
    let cube = format::Cube { origin: [0.0; 3], size: 1.0 };
    let opts = ContourOptions { depth: 7, ..Default::default() };
    voxelize::build_contours(&mesh, Path::new("plane"), cube, &opts, AttributeMode::Compact, None)
        .expect("contours")
}

fn expected(o: &Octree) -> serde_json::Value {
    let mut voxels = Vec::new();
    o.for_each_voxel(|v| {
        let stored = v.attr.map(|a| match a {
            StoredAttr::Palette { colour, normal } => (colour as u64) << 32 | normal as u64,
            StoredAttr::Compact(r) => u64::from_le_bytes([r[0], r[1], r[2], r[3], r[4], 0, 0, 0]),
            StoredAttr::Compact6(r) => u64::from_le_bytes([r[0], r[1], r[2], r[3], r[4], r[5], 0, 0]),
        });
        let d = v.attr.map(|a| a.decode()).unwrap_or_default();
        voxels.push(json!({
            "morton": v.morton, "level": v.level, "leaf": v.leaf, "node": v.node, "child": v.child,
            "stored": stored, "rgba": d.rgba, "normal": d.normal, "material": d.material,
        }));
    })
    .expect("walk");
    let mode = match o.attributes.mode() {
        AttributeMode::Palette => "palette",
        AttributeMode::Compact => "compact",
        AttributeMode::Compact6 => "compact6",
    };
    json!({ "depth": o.depth, "attributes": mode, "voxels": voxels })
}

#[test]
fn python_reader_finds_the_voxels_esvo_wrote() {
    if !python_with_numpy() {
        assert!(
            std::env::var_os("ESVO_REQUIRE_PYTHON").is_none(),
            "ESVO_REQUIRE_PYTHON is set but python3 with NumPy is not available"
        );
        eprintln!("skipped: python3 with NumPy is not available (scripts/setup installs it)");
        return;
    }
    let dir = tempfile::tempdir().expect("temp dir");
    let files = [
        ("sphere-palette", scene("sphere", 6, AttributeMode::Palette, None)),
        ("default-compact", scene("default", 6, AttributeMode::Compact, None)),
        ("default-compact6", scene("default", 6, AttributeMode::Compact6, None)),
        ("default-blocks", scene("default", 6, AttributeMode::Palette, Some(256))),
        ("plane-contours", contoured()),
    ];
    for (name, o) in &files {
        if *name == "default-blocks" {
            assert!(o.blocks.len() > 1, "the small block size gives several blocks");
        }
        file::write(o, &dir.path().join(format!("{name}.esvo"))).expect("write");
        let json = serde_json::to_vec(&expected(o)).expect("json");
        std::fs::write(dir.path().join(format!("{name}.expected.json")), json).expect("write expected");
    }
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("python/tests/check_files.py");
    let out = Command::new("python3").arg(&script).arg(dir.path()).output().expect("run python3");
    let text = String::from_utf8_lossy(&out.stdout);
    eprintln!("{text}{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "the Python reader disagrees with esvo:\n{text}");
    assert!(text.contains("5 files, 0 problems"), "{text}");
}
