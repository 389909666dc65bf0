//! `esvo build` and `esvo info` as users run them: outputs, JSON contract, one-line errors.

// Runs the `esvo` program, built only with the `cli` feature.
#![cfg(feature = "cli")]

use crate::common::cli::{assert_one_line_error, run as esvo};

use std::path::Path;

fn files_in(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .expect("ls")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into())
        .collect();
    v.sort();
    v
}

#[test]
fn build_then_info_json() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("x.esvo");
    let o = out.to_str().expect("utf-8 path");
    let b = esvo(&["build", "one-voxel", "-o", o, "--depth", "3"]);
    assert!(b.status.success(), "build failed: {}", String::from_utf8_lossy(&b.stderr));
    assert!(String::from_utf8_lossy(&b.stdout).contains("1 leaves"));
    assert!(out.is_file());

    let i = esvo(&["info", o, "--json"]);
    assert!(i.status.success(), "info failed: {}", String::from_utf8_lossy(&i.stderr));
    let v: serde_json::Value = serde_json::from_slice(&i.stdout).expect("info --json is JSON");
    assert_eq!(v["depth"], 3);
    assert_eq!(v["cube"]["origin"], serde_json::json!([0.0, 0.0, 0.0]));
    assert_eq!(v["cube"]["size"], 1.0);
    assert_eq!(v["leaves"], 1);
    assert_eq!(v["nodes"], 3);
    assert_eq!(v["far_pointers"], 0);
    assert_eq!(v["pages"], 1);
    assert_eq!(v["attributes"], "palette");
    assert!(v["bytes"]["sections"]["blocks"].as_u64().expect("blocks bytes") > 0);
    assert_eq!(v["file_bytes"].as_u64(), Some(std::fs::metadata(&out).expect("stat").len()));

    let t = esvo(&["info", o]);
    assert!(t.status.success());
    assert!(String::from_utf8_lossy(&t.stdout).contains("leaves        1"));
    assert_eq!(files_in(dir.path()), vec!["x.esvo"]);
}

#[test]
fn build_compact_default_scene() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("d.esvo");
    let o = out.to_str().expect("utf-8 path");
    let b = esvo(&[
        "build",
        "default",
        "-o",
        o,
        "--depth",
        "6",
        "--attributes",
        "compact",
        "--block-dwords",
        "4096",
    ]);
    assert!(b.status.success(), "build failed: {}", String::from_utf8_lossy(&b.stderr));
    let v: serde_json::Value = serde_json::from_slice(&esvo(&["info", "--json", o]).stdout).expect("json");
    assert_eq!(v["attributes"], "compact");
    assert_eq!(v["cube"]["size"], 20.0);
    assert!(v["compact_records"].as_u64().expect("records") > 0);
    assert!(v["camera"].as_str().expect("camera").starts_with("eye=1,7,15"));
}

#[test]
fn bad_inputs_give_one_line_errors_and_no_output() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("out.esvo");
    let o = out.to_str().expect("utf-8 path");

    assert_one_line_error(&esvo(&["build", "no-such-scene", "-o", o]), "unknown scene 'no-such-scene'");
    assert_one_line_error(&esvo(&["build", "one-voxel", "-o", o, "--depth", "0"]), "depth 0 is out of range");
    assert_one_line_error(
        &esvo(&["build", "one-voxel", "-o", o, "--depth", "99"]),
        "depth 99 is out of range",
    );
    assert_one_line_error(&esvo(&["build", "model.glb", "-o", o]), "model.glb: No such file");
    assert_one_line_error(
        &esvo(&["build", "one-voxel", "-o", o, "--contours"]),
        "scene 'one-voxel' has no triangle model",
    );
    assert_one_line_error(
        &esvo(&["build", "sphere", "-o", o, "--contours", "--contour-error", "0"]),
        "--contour-error 0 is out of range",
    );
    assert_one_line_error(
        &esvo(&["build", "sphere", "-o", o, "--contours", "--contour-error", "NaN"]),
        "--contour-error NaN is out of range",
    );
    assert_one_line_error(
        &esvo(&["build", "sphere", "-o", o, "--dag", "esvo", "--block-dwords", "64"]),
        "--block-dwords applies to octrees, not to --dag esvo",
    );
    assert_one_line_error(&esvo(&["build", "sphere", "-o", o, "--block-dwords", "1"]), "--block-dwords 1");
    let nowhere = dir.path().join("missing/dir/out.esvo");
    assert_one_line_error(&esvo(&["build", "sphere", "-o", nowhere.to_str().unwrap()]), "does not exist");
    assert!(files_in(dir.path()).is_empty(), "left behind: {:?}", files_in(dir.path()));

    let missing = dir.path().join("missing.esvo");
    assert_one_line_error(&esvo(&["info", missing.to_str().unwrap()]), "missing.esvo: cannot open");

    // A corrupt file: a good one with a flipped bit in the blocks.
    let good = dir.path().join("good.esvo");
    assert!(esvo(&["build", "sphere", "--depth", "4", "-o", good.to_str().unwrap()]).status.success());
    let mut bytes = std::fs::read(&good).expect("read");
    let n = bytes.len();
    bytes[n - 5] ^= 0x10;
    let bad = dir.path().join("bad.esvo");
    std::fs::write(&bad, &bytes).expect("write");
    assert_one_line_error(&esvo(&["info", bad.to_str().unwrap()]), "bad.esvo: checksum mismatch in section");
    std::fs::write(&bad, &bytes[..n / 2]).expect("write");
    assert_one_line_error(&esvo(&["info", bad.to_str().unwrap()]), "truncated");
    std::fs::write(&bad, b"").expect("write");
    assert_one_line_error(&esvo(&["info", bad.to_str().unwrap()]), "empty file");
}

/// Output to a device is written in place: renaming a temporary file over `/dev/null`
/// would replace the device node with a regular file.
#[cfg(unix)]
#[test]
fn output_to_dev_null_leaves_the_device_alone() {
    use std::os::unix::fs::FileTypeExt;
    let null = std::path::Path::new("/dev/null");
    if !std::fs::metadata(null).is_ok_and(|m| m.file_type().is_char_device()) {
        panic!("/dev/null is not a character device before the test: the machine needs `mknod -m 666 /dev/null c 1 3`");
    }
    for args in [
        vec!["build", "one-voxel", "-o", "/dev/null", "--depth", "2"],
        vec!["render", "--scene", "one-voxel", "--depth", "2", "-o", "/dev/null", "--size", "8x8"],
        vec!["doctor", "--out", "/dev/null", "--size", "8x8"],
    ] {
        let out = esvo(&args);
        assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
        let m = std::fs::metadata(null).expect("/dev/null");
        assert!(m.file_type().is_char_device(), "{args:?} replaced /dev/null");
    }
}

#[test]
fn build_with_contours_then_info() {
    let dir = tempfile::tempdir().expect("tempdir");
    let with = dir.path().join("c.esvo");
    let without = dir.path().join("p.esvo");
    let (c, p) = (with.to_str().expect("utf-8"), without.to_str().expect("utf-8"));
    let b = esvo(&["build", "sphere", "--depth", "6", "--contours", "-o", c]);
    assert!(b.status.success(), "build failed: {}", String::from_utf8_lossy(&b.stderr));
    assert!(String::from_utf8_lossy(&b.stdout).contains("with contours"));
    assert!(esvo(&["build", "sphere", "--depth", "6", "-o", p]).status.success());
    let info = |f: &str| -> serde_json::Value {
        serde_json::from_slice(&esvo(&["info", "--json", f]).stdout).expect("info --json is JSON")
    };
    let (vc, vp) = (info(c), info(p));
    assert_eq!(vc["has_contours"], true);
    assert_eq!(vp["has_contours"], false);
    let n = vc["contours"].as_u64().expect("contour count");
    assert!(n > 1000, "{n} contours");
    assert_eq!(vc["bytes"]["contours"].as_u64(), Some(4 * n));
    assert_eq!(vp["contours"], 0);
    let text = String::from_utf8_lossy(&esvo(&["info", c]).stdout).into_owned();
    assert!(text.contains(&format!("contours      {n}")), "{text}");
    // The tolerance is an option of the build: a coarse one stops refining earlier.
    let coarse = dir.path().join("coarse.esvo");
    let b = esvo(
        &["build", "sphere", "--depth", "8", "--contours", "--contour-error", "6", "-o"]
            .into_iter()
            .chain([coarse.to_str().expect("utf-8")])
            .collect::<Vec<_>>(),
    );
    assert!(b.status.success(), "{}", String::from_utf8_lossy(&b.stderr));
    let fine = dir.path().join("fine.esvo");
    let b = esvo(&["build", "sphere", "--depth", "8", "--contours", "-o", fine.to_str().expect("utf-8")]);
    assert!(b.status.success());
    let leaves = |f: &Path| info(f.to_str().expect("utf-8"))["leaves"].as_u64().expect("leaves");
    assert!(leaves(&coarse) * 2 < leaves(&fine), "{} vs {}", leaves(&coarse), leaves(&fine));
}
