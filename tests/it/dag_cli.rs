//! `esvo build --dag svdag`, `esvo info` and `esvo validate` on SVDAG files.

use std::process::{Command, Output};

fn esvo(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_esvo")).args(args).output().expect("run esvo")
}

fn one_line_error(out: &Output, needle: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "expected failure: {err}");
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(err.lines().count(), 1, "{err:?}");
    assert!(err.starts_with("esvo: ") && err.contains(needle), "{err:?} does not mention {needle:?}");
}

#[test]
fn build_info_validate_svdag() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sphere.esvo");
    let o = out.to_str().unwrap();
    let built = esvo(&["build", "sphere", "--depth", "7", "--dag", "svdag", "-o", o]);
    assert!(built.status.success(), "{}", String::from_utf8_lossy(&built.stderr));
    assert!(String::from_utf8_lossy(&built.stdout).contains("SVDAG depth 7"));

    let info = esvo(&["info", "--json", o]);
    assert!(info.status.success(), "{}", String::from_utf8_lossy(&info.stderr));
    let v: serde_json::Value = serde_json::from_slice(&info.stdout).unwrap();
    assert_eq!(v["kind"], "svdag");
    assert_eq!(v["depth"], 7);
    let d = esvo::dag::file::load(&out).unwrap();
    assert_eq!(v["leaves"], d.leaf_count);
    assert_eq!(v["words"], d.words.len());
    assert_eq!(v["levels"].as_array().unwrap().len(), 7);
    let s = esvo::dag::stats(&d).unwrap();
    assert_eq!(v["bits_per_leaf"].as_f64().unwrap(), s.bits_per_leaf());
    // The ESVO build of the same scene has as many descriptors as the tree had nodes.
    let e = dir.path().join("sphere-octree.esvo");
    assert!(esvo(&["build", "sphere", "--depth", "7", "-o", e.to_str().unwrap()]).status.success());
    let ev: serde_json::Value =
        serde_json::from_slice(&esvo(&["info", "--json", e.to_str().unwrap()]).stdout).unwrap();
    assert_eq!(ev["nodes"].as_u64().unwrap() * 8, v["bytes"]["esvo_descriptors"].as_u64().unwrap());

    let text = esvo(&["info", o]);
    assert!(text.status.success());
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(text.contains("SVDAG") && text.contains("before merging") && text.contains("(bricks)"), "{text}");
    let valid = esvo(&["validate", o]);
    assert!(valid.status.success());
    assert!(String::from_utf8_lossy(&valid.stdout).contains("valid SVDAG"));

    // A flipped bit in the node words: one line from both commands, naming the file.
    let mut bytes = std::fs::read(&out).unwrap();
    let f = esvo::dag::file::load_file(&out).unwrap();
    let nodes = f.layout.sections.iter().find(|s| &s.tag == b"DAGP").unwrap();
    bytes[nodes.offset as usize + 5] ^= 4;
    let bad = dir.path().join("bad.esvo");
    std::fs::write(&bad, &bytes).unwrap();
    let b = bad.to_str().unwrap();
    one_line_error(&esvo(&["info", b]), "bad.esvo: checksum mismatch in section 'dag prefix nodes'");
    one_line_error(&esvo(&["validate", b]), "bad.esvo: checksum mismatch in section 'dag prefix nodes'");
}

#[test]
fn dag_options_are_checked() {
    let dir = tempfile::tempdir().unwrap();
    let o = dir.path().join("x.esvo");
    let o = o.to_str().unwrap();
    one_line_error(
        &esvo(&["build", "sphere", "-o", o, "--dag", "esvo", "--block-dwords", "64"]),
        "--block-dwords applies to octrees, not to --dag esvo",
    );
    one_line_error(
        &esvo(&["build", "sphere", "-o", o, "--dag", "svdag", "--contours"]),
        "--contours cannot be combined with --dag svdag",
    );
    one_line_error(&esvo(&["build", "one-voxel", "--depth", "1", "-o", o, "--dag", "svdag"]), "depth 1");
    assert!(std::fs::read_dir(dir.path()).unwrap().next().is_none(), "left a file behind");
}
