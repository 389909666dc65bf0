//! `esvo render` and `esvo bench` as a user runs them: outputs, AOV files, JSON keys, and
//! one-line errors without partial output.

// Runs the `esvo` program, built only with the `cli` feature.
#![cfg(feature = "cli")]

use crate::common::cli::esvo;

#[test]
fn render_writes_png_and_aovs() {
    let dir = tempfile::tempdir().expect("tempdir");
    let png = dir.path().join("out.png");
    let depth = dir.path().join("depth.exr");
    let normal = dir.path().join("normal.exr");
    let iters = dir.path().join("iter.png");
    let out = esvo()
        .args(["render", "--scene", "sphere", "--depth", "5", "--size", "40x30", "-o"])
        .arg(&png)
        .arg("--aov")
        .arg(format!("depth={}", depth.display()))
        .arg("--aov")
        .arg(format!("normal={}", normal.display()))
        .arg("--aov")
        .arg(format!("iterations={}", iters.display()))
        .output()
        .expect("run esvo");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let img = image::open(&png).expect("png").to_rgba8();
    assert_eq!(img.dimensions(), (40, 30));
    assert_eq!(image::open(&iters).expect("iterations png").to_rgba8().dimensions(), (40, 30));
    let (w, h, d) =
        esvo::render::image_io::decode_exr_rgb(&std::fs::read(&depth).expect("exr")).expect("decode");
    assert_eq!((w, h), (40, 30));
    let hits = d.iter().filter(|p| p[0].is_finite()).count();
    assert!(hits > 50 && hits < 1200, "{hits} finite depths");
    assert!(d.iter().all(|p| p[0] == p[1] && p[1] == p[2]), "depth in every channel");
    assert!(d.iter().any(|p| p[0] == f32::INFINITY), "misses are +inf");
    // The sphere (radius 0.4 of the cube) is at least 0.5 cube edges from the default eye.
    let (_, _, n) =
        esvo::render::image_io::decode_exr_rgb(&std::fs::read(&normal).expect("exr")).expect("decode");
    for (p, q) in d.iter().zip(&n) {
        if p[0].is_finite() {
            let len = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt();
            assert!((len - 1.0).abs() < 1e-3, "normal length {len}");
        }
    }
}

#[test]
fn render_errors_are_one_line_and_leave_nothing() {
    let dir = tempfile::tempdir().expect("tempdir");
    let png = dir.path().join("x.png");
    for args in [
        vec!["render", "--scene", "nope"],
        vec!["render", "--scene", "sphere", "--size", "0x4"],
        vec!["render", "--scene", "sphere", "--camera", "eye=1,2"],
        vec!["render", "--scene", "sphere", "--camera-set", "spiral"],
        vec!["render", "--scene", "sphere", "--aov", "colour=a.png"],
        vec!["render", "/nonexistent/file.esvo"],
    ] {
        let out = esvo().args(&args).arg("-o").arg(&png).output().expect("run");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} succeeded");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
        assert!(err.starts_with("esvo: "), "{args:?}: {err}");
        assert!(!png.exists(), "{args:?} left {png:?}");
    }
}

#[test]
fn bench_json_has_every_figure() {
    let out = esvo()
        .args(["bench", "--scene", "sphere", "--depth", "5", "--size", "64x48", "--frames", "2", "--json"])
        .output()
        .expect("run");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert!(v["device"].as_str().is_some_and(|d| !d.is_empty()));
    assert!(v["subgroup_size"].as_u64().is_some_and(|s| s > 0));
    for ray in ["primary", "shadow", "ao"] {
        assert!(v["gpu"][ray]["mrays_per_s"].as_f64().is_some_and(|m| m > 0.0), "{ray}: {v}");
        assert!(v["gpu"][ray]["iterations_per_ray"].as_f64().is_some_and(|m| m > 0.0), "{ray}");
    }
    assert!(v["gpu"]["frame"]["gpu_ms"].as_f64().is_some_and(|m| m > 0.0));
    assert!(v["cpu_reference"]["single_thread_mrays_per_s"].as_f64().is_some_and(|m| m > 0.0));
    assert!(v["cpu_reference"]["all_threads_mrays_per_s"].as_f64().is_some_and(|m| m > 0.0));
    assert_eq!(v["gpu"]["primary"]["rays"].as_f64(), Some(64.0 * 48.0));
}
