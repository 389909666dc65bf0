//! Camera sets and camera paths in `render`, `bench` and `profile`: numbered frames that
//! equal single renders from the same cameras, per-camera bench figures that add up to the
//! aggregate, and one-line errors naming the path file and line.
#![cfg(feature = "cli")]

use crate::common::cli::{assert_one_line_error, esvo, text};
use std::path::Path;

/// A camera whose orbit frame 0 is bit-exact (target + (eye - target) == eye).
const BASE: &str = "eye=2,1.5,2.5,target=0.5,0.5,0.5";

fn render(args: &[&str], out: &Path) -> std::process::Output {
    esvo()
        .args(["render", "--scene", "sphere", "--depth", "5", "--size", "40x30", "--ao-rays", "1"])
        .args(args)
        .arg("-o")
        .arg(out)
        .output()
        .expect("run esvo")
}

fn pixels(path: &Path) -> Vec<u8> {
    image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())).to_rgba8().into_raw()
}

#[test]
fn render_camera_set_writes_numbered_frames_equal_to_single_renders() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("orbit.png");
    let depth = format!("depth={}", dir.path().join("d.exr").display());
    let run = render(&["--camera", BASE, "--camera-set", "orbit:3", "--aov", &depth], &out);
    assert!(run.status.success(), "{}", text(&run.stderr));
    assert!(!out.exists(), "a set writes numbered frames only");
    let frames: Vec<Vec<u8>> =
        (0..3).map(|k| pixels(&dir.path().join(format!("orbit_{k:04}.png")))).collect();
    for k in 0..3 {
        assert!(dir.path().join(format!("d_{k:04}.exr")).is_file(), "depth AOV of frame {k}");
    }
    assert!(!dir.path().join("orbit_0003.png").exists());
    assert_ne!(frames[0], frames[1], "the orbit moves the camera");
    assert_ne!(frames[1], frames[2]);
    let single = dir.path().join("single.png");
    let run = render(&["--camera", BASE], &single);
    assert!(run.status.success(), "{}", text(&run.stderr));
    assert_eq!(pixels(&single), frames[0], "frame 0 of an orbit is the base camera");
    assert!(text(&run.stdout).contains("LOD"), "a single frame keeps its LOD line");
}

#[test]
fn render_camera_path_frames_equal_renders_of_the_same_specs() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("path.jsonl");
    std::fs::write(
        &path,
        "{\"eye\": [0.5, 0.8, -1.5], \"target\": [0.5, 0.5, 0.5]}\n\n\
         {\"eye\": [-1, 1, 2], \"target\": [0.5, 0.4, 0.5], \"up\": [0, 1, 0], \"fov\": 40}\n",
    )
    .expect("write path");
    let out = dir.path().join("walk.png");
    let run = render(&["--camera-path", path.to_str().expect("utf-8")], &out);
    assert!(run.status.success(), "{}", text(&run.stderr));
    assert!(text(&run.stdout).contains("2 frames"), "{}", text(&run.stdout));
    for (k, spec) in ["eye=0.5,0.8,-1.5,target=0.5,0.5,0.5", "eye=-1,1,2,target=0.5,0.4,0.5,up=0,1,0,fov=40"]
        .iter()
        .enumerate()
    {
        let single = dir.path().join(format!("single{k}.png"));
        let run = render(&["--camera", spec], &single);
        assert!(run.status.success(), "{}", text(&run.stderr));
        assert_eq!(pixels(&dir.path().join(format!("walk_{k:04}.png"))), pixels(&single), "frame {k}");
    }
}

#[test]
fn bad_camera_paths_are_one_line_errors_naming_the_line() {
    let dir = tempfile::tempdir().expect("tempdir");
    let good = "{\"eye\": [0, 0.5, -2], \"target\": [0.5, 0.5, 0.5]}";
    let out = dir.path().join("x.png");
    for (line3, needle) in [
        ("{\"eye\": [0, 0.5, -2]}", ":3: missing field `target`"),
        ("{\"eye\": [1, 1, 1], \"target\": [1, 1, 1]}", ":3: eye and target coincide"),
        ("{\"eye\": [0, 0, -2], \"target\": [0, 0, 0], \"fov\": 0}", ":3: fov 0"),
        ("{\"eye\": [0, 0, -2], \"target\": [0, 0, 0], \"roll\": 3}", ":3: unknown field `roll`"),
        ("not json", ":3: expected"),
    ] {
        let path = dir.path().join("bad.jsonl");
        std::fs::write(&path, format!("{good}\n{good}\n{line3}\n{good}\n")).expect("write");
        let p = path.to_str().expect("utf-8");
        for cmd in [
            vec!["render", "--scene", "sphere", "--depth", "4", "--camera-path", p, "-o", "x.png"],
            vec!["bench", "--scene", "sphere", "--depth", "4", "--camera-path", p],
            vec!["profile", "--scene", "sphere", "--depth", "4", "--camera-path", p, "--out", "study"],
        ] {
            let run = esvo().current_dir(dir.path()).args(&cmd).output().expect("run esvo");
            let line = assert_one_line_error(&run, needle);
            assert!(line.contains("bad.jsonl"), "{cmd:?}: {line}");
        }
        assert!(!out.exists() && !dir.path().join("study").exists(), "nothing is written");
    }
    for (args, needle) in [
        (vec!["--camera-path", "/nonexistent/path.jsonl"], "/nonexistent/path.jsonl"),
        (vec!["--camera-set", "spiral"], "camera set `spiral`"),
    ] {
        let run = esvo().current_dir(dir.path()).args(["render", "--scene", "sphere"]).args(&args).output();
        assert_one_line_error(&run.expect("run esvo"), needle);
    }
    let empty = dir.path().join("empty.jsonl");
    std::fs::write(&empty, "\n\n").expect("write");
    let run =
        esvo().args(["render", "--scene", "sphere", "--camera-path"]).arg(&empty).output().expect("run");
    assert_one_line_error(&run, "no camera");
}

#[test]
fn bench_camera_set_reports_each_camera_and_their_sum() {
    let run = esvo()
        .args([
            "bench",
            "--scene",
            "sphere",
            "--depth",
            "5",
            "--size",
            "32x24",
            "--frames",
            "2",
            "--ao-rays",
            "1",
        ])
        .args(["--camera", BASE, "--camera-set", "orbit:3", "--json"])
        .output()
        .expect("run esvo");
    assert!(run.status.success(), "{}", text(&run.stderr));
    let v: serde_json::Value = serde_json::from_slice(&run.stdout).expect("json");
    assert_eq!(v["bench_version"], 2);
    assert_eq!(v["camera_source"], "orbit:3");
    let cams = v["cameras"].as_array().expect("cameras");
    assert_eq!(cams.len(), 3);
    let f = |x: &serde_json::Value, p: &str| x.pointer(p).and_then(|v| v.as_f64()).expect(p);
    assert_eq!(cams[0]["camera"], v["camera"]);
    assert_eq!(f(&v, "/gpu/primary/rays"), 3.0 * 32.0 * 24.0);
    for p in ["/gpu/primary/rays", "/gpu/shadow/rays", "/gpu/ao/rays", "/cpu_reference/rays"] {
        let sum: f64 = cams.iter().map(|c| f(c, p)).sum();
        assert_eq!(f(&v, p), sum, "{p}: the aggregate is the sum over the cameras");
    }
    // Iterations per ray of the set: the ray-weighted mean of the cameras'.
    let (rays, iters) = cams.iter().fold((0.0, 0.0), |(r, i), c| {
        (
            r + f(c, "/cpu_reference/rays"),
            i + f(c, "/cpu_reference/rays") * f(c, "/cpu_reference/iterations_per_ray"),
        )
    });
    assert!((f(&v, "/cpu_reference/iterations_per_ray") - iters / rays).abs() < 1e-9);
    assert!(cams[1]["camera"] != cams[0]["camera"] && cams[2]["camera"] != cams[1]["camera"]);
    assert_eq!(cams[2]["index"], 2);
    let mut text_run = esvo();
    text_run.args(["bench", "--scene", "sphere", "--depth", "4", "--size", "16x16", "--frames", "1"]);
    let out = text_run.args(["--camera-set", "orbit:2"]).output().expect("run esvo");
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    assert!(stdout.contains("camera 1: primary") && stdout.contains("2 cameras (orbit:2)"), "{stdout}");
}

#[test]
fn profile_camera_path_measures_each_line() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("two.jsonl");
    std::fs::write(
        &path,
        "{\"eye\": [0.5, 0.8, -1.5], \"target\": [0.5, 0.5, 0.5]}\n{\"eye\": [2, 1, 0.5], \"target\": [0.5, 0.5, 0.5]}\n",
    )
    .expect("write");
    let out = dir.path().join("study");
    let run = esvo()
        .args(["profile", "--scene", "sphere", "--depth", "4", "--size", "16x16", "--rays", "primary"])
        .args(["--binning", "none", "--repetitions", "1", "--camera-path"])
        .arg(&path)
        .arg("--out")
        .arg(&out)
        .output()
        .expect("run esvo");
    assert!(run.status.success(), "{}", text(&run.stderr));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).expect("report"))
            .expect("json");
    assert_eq!(report["per_camera"].as_array().map(Vec::len), Some(2));
    let set = report["settings"]["camera_set"].as_str().expect("camera_set");
    assert!(set.starts_with("path:") && set.ends_with("two.jsonl"), "{set}");
    let both = esvo()
        .args(["profile", "--scene", "sphere", "--camera-set", "orbit:2", "--camera-path"])
        .arg(&path)
        .arg("--out")
        .arg(dir.path().join("x"))
        .output()
        .expect("run esvo");
    assert!(!both.status.success() && text(&both.stderr).contains("cannot be used with"));
}
