//! Broken and hostile glTF input: a one-line error naming the file, or a documented skip
//! with a warning; never a panic.

// Reads glTF/MagicaVoxel files: the loaders are behind the `voxelize` feature.
#![cfg(feature = "voxelize")]

use crate::common::voxelize as voxelize_common;

use esvo::format::AttributeMode;
use esvo::voxelize::{self, Input, VoxelizeOptions};
use std::path::{Path, PathBuf};

fn gltf_files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| matches!(p.extension().and_then(|e| e.to_str()), Some("gltf" | "glb")))
        .collect();
    v.sort();
    v
}

/// Load and (when that works) build at a small depth; return the error text if any.
fn try_file(path: &Path) -> Result<usize, String> {
    let input = voxelize::load(path).map_err(|e| e.to_string())?;
    let Input::Mesh(mesh) = input else { unreachable!() };
    let opts = VoxelizeOptions { depth: 5, ..Default::default() };
    let n = mesh.tris.len();
    voxelize::build_mesh(&mesh, path, &opts, AttributeMode::Palette, None).map_err(|e| e.to_string())?;
    Ok(n)
}

#[test]
fn broken_assimp_test_models_never_panic() {
    let Some(root) = voxelize_common::asset("glTF2/broken") else { return };
    // wrongTypes/badExtension.gltf loads: a wrongly typed *unknown* extension is ignored.
    let expect_error =
        ["IndexOutOfRange", "MissingBin", "RecursiveNodes", "SchemaFailures", "TestNoRootNode"];
    let mut seen = 0;
    let mut errors = 0;
    for dir in [
        "BoxBadNormals-glTF-Binary",
        "BoxWithInfinites-glTF-Binary",
        "IndexOutOfRange",
        "IncorrectVertexArrays",
        "MissingBin",
        "RecursiveNodes",
        "SchemaFailures",
        "TestNoRootNode",
        "wrongTypes",
    ] {
        let files = gltf_files(&root.join(dir));
        assert!(!files.is_empty(), "{dir}: no glTF files");
        for f in files {
            seen += 1;
            let r = std::panic::catch_unwind(|| try_file(&f));
            let r = r.unwrap_or_else(|_| panic!("{}: panicked", f.display()));
            eprintln!("{dir}/{}: {r:?}", f.file_name().unwrap().to_string_lossy());
            match r {
                Err(msg) => {
                    errors += 1;
                    assert!(!msg.contains('\n'), "{msg}");
                    assert!(msg.contains(&f.display().to_string()), "error does not name the file: {msg}");
                }
                Ok(_) => assert!(
                    !expect_error.contains(&dir),
                    "{}: expected an error, the file loaded",
                    f.display()
                ),
            }
        }
    }
    assert!(seen >= 9);
    assert!(errors >= 9, "{errors} errors");
}

/// A one-triangle glTF with the given positions, indices and an embedded buffer.
fn write_gltf(
    dir: &Path,
    name: &str,
    positions: &[[f32; 3]],
    indices: Option<&[u32]>,
    extra: &str,
) -> PathBuf {
    let mut bin: Vec<u8> = positions.iter().flatten().flat_map(|v| v.to_le_bytes()).collect();
    let pos_len = bin.len();
    let idx_json = if indices.is_some() { r#","indices":1"# } else { "" };
    if let Some(idx) = indices {
        bin.extend(idx.iter().flat_map(|i| i.to_le_bytes()));
    }
    let b64 = base64_encode(&bin);
    let idx_acc = indices.map_or(String::new(), |idx| {
        format!(r#",{{"bufferView":1,"componentType":5125,"count":{},"type":"SCALAR"}}"#, idx.len())
    });
    let idx_view = indices.map_or(String::new(), |idx| {
        format!(r#",{{"buffer":0,"byteOffset":{pos_len},"byteLength":{}}}"#, idx.len() * 4)
    });
    let json = format!(
        r#"{{"asset":{{"version":"2.0"}},"scene":0,"scenes":[{{"nodes":[0]}}],"nodes":[{{"mesh":0{extra}}}],
"meshes":[{{"primitives":[{{"attributes":{{"POSITION":0}}{idx_json}}}]}}],
"buffers":[{{"byteLength":{},"uri":"data:application/octet-stream;base64,{b64}"}}],
"bufferViews":[{{"buffer":0,"byteOffset":0,"byteLength":{pos_len}}}{idx_view}],
"accessors":[{{"bufferView":0,"componentType":5126,"count":{},"type":"VEC3","min":[-1,-1,-1],"max":[1,1,1]}}{idx_acc}]}}"#,
        bin.len(),
        positions.len()
    );
    let p = dir.join(name);
    std::fs::write(&p, json).unwrap();
    p
}

fn base64_encode(data: &[u8]) -> String {
    const T: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::new();
    for c in data.chunks(3) {
        let b = [c[0], *c.get(1).unwrap_or(&0), *c.get(2).unwrap_or(&0)];
        let n = (b[0] as u32) << 16 | (b[1] as u32) << 8 | b[2] as u32;
        for i in 0..4 {
            if i <= c.len() {
                s.push(T[(n >> (18 - 6 * i) & 63) as usize] as char);
            } else {
                s.push('=');
            }
        }
    }
    s
}

#[test]
fn generated_hostile_files() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let ok = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
    // A valid one-triangle file (embedded data URI): loads and builds.
    let good = write_gltf(d, "good.gltf", &ok, Some(&[0, 1, 2]), "");
    assert_eq!(try_file(&good), Ok(1));
    // NaN and infinite positions: those triangles are skipped; nothing else left -> error.
    let nan = write_gltf(d, "nan.gltf", &[[f32::NAN, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], None, "");
    let e = try_file(&nan).unwrap_err();
    assert!(e.contains("nan.gltf") && e.contains("no triangles"), "{e}");
    let inf =
        write_gltf(d, "inf.gltf", &[[f32::INFINITY, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], None, "");
    assert!(try_file(&inf).unwrap_err().contains("inf.gltf"));
    // One NaN triangle beside a good one: skipped with a warning, the other builds.
    let mixed = write_gltf(
        d,
        "mixed.gltf",
        &[
            [0.0, f32::NAN, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
        ],
        None,
        "",
    );
    assert_eq!(try_file(&mixed), Ok(1));
    // An accessor reaching past its buffer view.
    let oob = write_gltf(d, "oob.gltf", &ok, None, "");
    let text = std::fs::read_to_string(&oob)
        .unwrap()
        .replace(r#""count":3,"type":"VEC3""#, r#""count":300,"type":"VEC3""#);
    std::fs::write(&oob, text).unwrap();
    let e = try_file(&oob).unwrap_err();
    assert!(e.contains("oob.gltf") && !e.contains('\n'), "{e}");
    // Index out of range.
    let oor = write_gltf(d, "oor.gltf", &ok, Some(&[0, 1, 7]), "");
    let e = try_file(&oor).unwrap_err();
    assert!(e.contains("oor.gltf") && e.contains("out of range"), "{e}");
    // A transform that overflows to infinity.
    let big = write_gltf(d, "big.gltf", &ok, None, r#","scale":[1e38,1e38,1e38],"translation":[3e38,0,0]"#);
    let e = try_file(&big).unwrap_err();
    assert!(e.contains("big.gltf"), "{e}");
    // Huge but finite coordinates still voxelise.
    let huge =
        write_gltf(d, "huge.gltf", &[[-1e30, 0.0, 0.0], [1e30, 0.0, 0.0], [0.0, 1e30, 1e-30]], None, "");
    assert_eq!(try_file(&huge), Ok(1));
    // Not a glTF at all.
    let junk = d.join("junk.glb");
    std::fs::write(&junk, b"glTF\x02\x00\x00\x00garbage").unwrap();
    let e = try_file(&junk).unwrap_err();
    assert!(e.contains("junk.glb") && !e.contains('\n'), "{e}");
    // Missing file.
    let e = try_file(&d.join("missing.glb")).unwrap_err();
    assert!(e.contains("missing.glb"), "{e}");
}
