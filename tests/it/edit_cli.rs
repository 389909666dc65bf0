//! `esvo edit`: brushes from the command line and from a script give the octree the
//! library's flush gives; bad input is one line and leaves the output untouched.

#![cfg(feature = "cli")]

use crate::common::cli::{assert_one_line_error, esvo, run, text};
use esvo::edit::{Edit, EditedOctree, Shape};
use esvo::format::{file, Attributes};
use std::path::Path;

fn build(path: &Path) {
    let out = esvo().args(["build", "sphere", "--depth", "6", "-o"]).arg(path).output().expect("build");
    assert!(out.status.success(), "{}", text(&out.stderr));
}

fn leaves(path: &Path) -> Vec<(u64, Option<esvo::format::StoredAttr>)> {
    file::load(path).unwrap().leaves().unwrap()
}

#[test]
fn command_line_and_script_edits_match_the_library() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.esvo");
    build(&input);
    let tree = file::load(&input).unwrap();
    let (o, s) = (tree.cube.origin, tree.cube.size);
    let c = [o[0] + s * 0.5, o[1] + s * 0.5, o[2] + s * 0.5];
    let r = s * 0.3;

    // Carve a sphere that reaches past the cube's face: it is clipped, and said so.
    let out = dir.path().join("carved.esvo");
    let sphere = format!("{},{},{},{}", c[0] + s * 0.4, c[1], c[2], r);
    let o1 = esvo()
        .arg("edit")
        .arg(&input)
        .arg("-o")
        .arg(&out)
        .args(["--sphere", &sphere, "--op", "carve"])
        .output()
        .unwrap();
    assert!(o1.status.success(), "{}", text(&o1.stderr));
    let line = text(&o1.stdout);
    assert!(line.contains("outside the cube clipped"), "{line}");
    let mut ed = EditedOctree::new(tree.clone()).unwrap();
    ed.apply(&[Edit::carve(Shape::Sphere { center: [c[0] + s * 0.4, c[1], c[2]], radius: r })]).unwrap();
    ed.flush().unwrap();
    let carved = leaves(&out);
    assert_eq!(carved, ed.base().leaves().unwrap(), "the CLI writes what the library flushes");
    assert!(carved.len() < tree.leaves().unwrap().len());
    assert!(run(&["validate", out.to_str().unwrap()]).status.success());

    // A script: fill a box with a colour, paint a sphere, carve a voxel.
    let script = dir.path().join("edits.jsonl");
    let lines = [
        format!(
            "{{\"op\":\"fill\",\"box\":[{},{},{},{},{},{}],\"color\":[200,10,20]}}",
            c[0],
            c[1],
            c[2],
            c[0] + r,
            c[1] + r,
            c[2] + r
        ),
        String::new(),
        format!("{{\"op\":\"paint\",\"sphere\":[{},{},{},{}],\"color\":[1,2,3]}}", c[0], c[1], c[2], r * 0.5),
        format!("{{\"op\":\"carve\",\"voxel\":[{},{},{}]}}", c[0], c[1], c[2]),
    ];
    std::fs::write(&script, lines.join("\n")).unwrap();
    let out2 = dir.path().join("scripted.esvo");
    let o2 =
        esvo().arg("edit").arg(&input).arg("-o").arg(&out2).arg("--script").arg(&script).output().unwrap();
    assert!(o2.status.success(), "{}", text(&o2.stderr));
    let mut ed = EditedOctree::new(tree).unwrap();
    let colour = |rgb: [u8; 3]| Attributes { rgba: [rgb[0], rgb[1], rgb[2], 255], ..Attributes::default() };
    ed.apply(&[
        Edit::fill(Shape::Box { min: c, max: [c[0] + r, c[1] + r, c[2] + r] }, colour([200, 10, 20])),
        Edit::paint(Shape::Sphere { center: c, radius: r * 0.5 }, [1, 2, 3, 255]),
        Edit::carve(Shape::Voxel(c)),
    ])
    .unwrap();
    ed.flush().unwrap();
    assert_eq!(leaves(&out2), ed.base().leaves().unwrap());

    // A stamp from another .esvo file, in place (output = input).
    let stamp = dir.path().join("stamp.esvo");
    let b = esvo().args(["build", "one-voxel", "--depth", "3", "-o"]).arg(&stamp).output().unwrap();
    assert!(b.status.success());
    let before = leaves(&out2).len();
    let arg = format!("{}@{},{},{}", stamp.display(), o[0], o[1], o[2]);
    let o3 = esvo().arg("edit").arg(&out2).arg("-o").arg(&out2).args(["--stamp", &arg]).output().unwrap();
    assert!(o3.status.success(), "{}", text(&o3.stderr));
    assert!(leaves(&out2).len() > before);
}

#[test]
fn bad_input_is_one_line_and_the_output_survives() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.esvo");
    build(&input);
    let original = std::fs::read(&input).unwrap();
    let edit = |extra: &[&str]| {
        let mut c = esvo();
        c.arg("edit").arg(&input).arg("-o").arg(&input).args(extra);
        c.output().unwrap()
    };
    assert_one_line_error(&edit(&["--sphere", "0,0,0,nan"]), "sphere radius is not a finite number");
    assert_one_line_error(&edit(&["--sphere", "0,0,0,-1"]), "sphere radius -1 is negative");
    assert_one_line_error(&edit(&["--sphere", "0,0,inf,1"]), "not a finite number");
    assert_one_line_error(&edit(&["--sphere", "0,0,1"]), "expected 4 comma-separated numbers");
    assert_one_line_error(&edit(&["--box", "1,1,1,0,2,2"]), "axis x");
    assert_one_line_error(&edit(&["--sphere", "0,0,0,1", "--color", "300,0,0"]), "--color");
    assert_one_line_error(&edit(&[]), "no edits");
    let bad_vox = dir.path().join("bad.vox");
    std::fs::write(&bad_vox, b"VOX \x96\x00\x00\x00garbage").unwrap();
    let line = assert_one_line_error(&edit(&["--stamp", &format!("{}@0,0,0", bad_vox.display())]), "bad.vox");
    assert!(!line.contains("panicked"));
    let bad_esvo = dir.path().join("bad.esvo");
    std::fs::write(&bad_esvo, b"not an octree").unwrap();
    assert_one_line_error(&edit(&["--stamp", &format!("{}@0,0,0", bad_esvo.display())]), "bad.esvo");
    let script = dir.path().join("s.jsonl");
    std::fs::write(
        &script,
        "{\"op\":\"carve\",\"sphere\":[0,0,0,1]}\n{\"op\":\"melt\",\"sphere\":[0,0,0,1]}\n",
    )
    .unwrap();
    assert_one_line_error(&edit(&["--script", script.to_str().unwrap()]), "s.jsonl:2");
    std::fs::write(&script, "{\"op\":\"carve\",\"sphere\":[0,0,0,1e99]}\n").unwrap();
    assert_one_line_error(&edit(&["--script", script.to_str().unwrap()]), "s.jsonl:1");
    assert_eq!(std::fs::read(&input).unwrap(), original, "a refused edit leaves the file as it was");

    // Outputs that cannot be written: one line, nothing left behind.
    let sphere = ["--sphere", "0,0,0,1"];
    for (out, needle) in [("/proc/esvo-edit.esvo", "/proc/esvo-edit.esvo"), ("/dev/full", "No space left")] {
        let o = esvo().arg("edit").arg(&input).args(["-o", out]).args(sphere).output().unwrap();
        assert_one_line_error(&o, needle);
    }
    let missing = dir.path().join("no/such/folder/out.esvo");
    let o = esvo().arg("edit").arg(&input).arg("-o").arg(&missing).args(sphere).output().unwrap();
    assert_one_line_error(&o, "does not exist");
    let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert!(names.iter().all(|n| !n.to_string_lossy().contains("esvo-tmp")), "{names:?}");
    assert_eq!(std::fs::read(&input).unwrap(), original);
}

#[test]
fn incremental_and_repack_flags() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.esvo");
    build(&input);
    let tree = file::load(&input).unwrap();
    let (o, s) = (tree.cube.origin, tree.cube.size);
    let sphere = format!("{},{},{},{}", o[0] + s * 0.5, o[1] + s * 0.8, o[2] + s * 0.5, s * 0.1);
    let full = dir.path().join("full.esvo");
    let inc = dir.path().join("inc.esvo");
    let packed = dir.path().join("packed.esvo");
    for (out, extra) in [(&full, None), (&inc, Some("--incremental"))] {
        let mut c = esvo();
        c.arg("edit").arg(&input).arg("-o").arg(out).args(["--sphere", &sphere, "--op", "carve"]);
        c.args(extra);
        let r = c.output().unwrap();
        assert!(r.status.success(), "{}", text(&r.stderr));
    }
    assert_eq!(leaves(&full), leaves(&inc), "same voxels either way");
    let r = esvo().arg("edit").arg(&inc).arg("-o").arg(&packed).arg("--repack").output().unwrap();
    assert!(r.status.success(), "{}", text(&r.stderr));
    assert!(text(&r.stdout).contains("repacked"), "{}", text(&r.stdout));
    assert_eq!(leaves(&packed), leaves(&inc));
    assert!(std::fs::metadata(&packed).unwrap().len() <= std::fs::metadata(&inc).unwrap().len());
    let r = esvo().arg("edit").arg(&inc).arg("-o").arg(&packed).output().unwrap();
    assert_one_line_error(&r, "no edits");
}
