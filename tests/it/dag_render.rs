//! Shaded frames of SVDAG scenes (`GpuScene::upload_dag`, the `dag_trace` kernel and the
//! `.dag` variants of beam, secondary and shade) against frames of the ESVO octree of the
//! same voxels: the primary hits are bit-identical (t, child, scale, iterations) and every
//! pixel whose hit is a leaf is within 2/255 per channel. Pixels hit above the leaves (LOD
//! cut-off) may differ: the octree shades them with filtered attributes, the DAG with the
//! voxel's first leaf; they are counted and must stay rare at these sizes. The DAG goes up
//! in the packed layout (spec §11.6); its frames equal those of the pointer layout exactly.

#![cfg(feature = "vulkan")]

use crate::common::dag as dag_common;
use crate::common::gpu as gpu_common;
use crate::common::render as render_common;

use esvo::format::{build, AttributeMode, BuildOptions};
use esvo::render::{DagLayout, FrameSettings, GpuScene, Renderer, ShadingMode};

#[test]
fn shaded_dag_frames_equal_the_octree_frames() {
    let ctx = gpu_common::context();
    let (w, h) = (192, 144);
    for (name, mode) in [("default", AttributeMode::Palette), ("sphere", AttributeMode::Compact)] {
        let depth = render_common::test_depth(name);
        let scene = esvo::scene::by_name(name, depth).expect("scene");
        let options = BuildOptions { cube: scene.cube(), attributes: mode, ..Default::default() };
        let octree = build(scene.as_ref(), &options).expect("build");
        let dag = dag_common::encode_source(scene.as_ref(), scene.cube(), mode);
        let esvo_scene = GpuScene::upload(&ctx, &octree).expect("upload octree");
        let dag_scene = GpuScene::upload_dag(&ctx, &dag).expect("upload DAG");
        assert!(dag_scene.is_dag() && !esvo_scene.is_dag());
        assert_eq!(dag_scene.dag_layout(), Some(DagLayout::Packed));
        let ptr_scene = GpuScene::upload_dag_as(&ctx, &dag, DagLayout::Pointers).expect("upload DAG");
        let mut esvo_r = Renderer::new(&ctx, &esvo_scene, w, h, 2).expect("renderer");
        let mut dag_r = Renderer::new(&ctx, &dag_scene, w, h, 2).expect("DAG renderer");
        let mut ptr_r = Renderer::new(&ctx, &ptr_scene, w, h, 2).expect("DAG renderer");
        assert!(
            esvo_r.render(&dag_scene, &FrameSettings::new(scene.camera())).is_err(),
            "flavours are checked"
        );
        assert!(
            dag_r.render(&ptr_scene, &FrameSettings::new(scene.camera())).is_err(),
            "layouts are checked"
        );
        for (shading, beam) in
            [(ShadingMode::Full, true), (ShadingMode::Albedo, false), (ShadingMode::Normal, true)]
        {
            let mut settings = FrameSettings::new(scene.camera());
            settings.shading = shading;
            settings.beam = beam;
            settings.lighting.ao_rays = 2;
            let a = esvo_r.render(&esvo_scene, &settings).expect("octree frame");
            let b = dag_r.render(&dag_scene, &settings).expect("DAG frame");
            let p = ptr_r.render(&ptr_scene, &settings).expect("pointer-layout DAG frame");
            assert!(b.rgba == p.rgba, "{name} {shading:?}: packed and pointer layouts shade alike");
            for (k, (hb, hp)) in b.hits.iter().zip(&p.hits).enumerate() {
                assert_eq!(
                    (hb.t.to_bits(), hb.node, hb.child, hb.scale, hb.iterations),
                    (hp.t.to_bits(), hp.node, hp.child, hp.scale, hp.iterations),
                    "{name} {shading:?}: packed and pointer hits of pixel {k}"
                );
            }
            let leaf_scale = 23 - depth;
            let (mut hits, mut lod, mut worst) = (0, 0, 0u8);
            for (k, (ha, hb)) in a.hits.iter().zip(&b.hits).enumerate() {
                assert_eq!(
                    (ha.t.to_bits(), ha.child, ha.scale, ha.iterations),
                    (hb.t.to_bits(), hb.child, hb.scale, hb.iterations),
                    "{name} {shading:?}: primary hit of pixel {k}"
                );
                if !ha.hit() {
                    continue;
                }
                hits += 1;
                if ha.scale != leaf_scale {
                    lod += 1;
                    continue;
                }
                let d = (0..3).map(|c| a.rgba[4 * k + c].abs_diff(b.rgba[4 * k + c])).max().unwrap_or(0);
                worst = worst.max(d);
                assert!(d <= 2, "{name} {shading:?}: pixel {k} differs by {d}/255");
            }
            // Misses show the same sky.
            for k in (0..(w * h) as usize).filter(|&k| !a.hits[k].hit()) {
                assert_eq!(a.rgba[4 * k..4 * k + 4], b.rgba[4 * k..4 * k + 4], "{name}: sky pixel {k}");
            }
            eprintln!(
                "{name} {shading:?} beam {beam}: {hits} hits, {lod} above the leaves, worst {worst}/255"
            );
            assert!(hits > 2000, "{name}: too few hits ({hits})");
            assert!(lod * 50 <= hits, "{name}: too many LOD hits ({lod} of {hits})");
        }
    }
    gpu_common::assert_clean(&ctx);
}

/// A DAG with a pointer bent to another level is refused at upload (`dag::validate`).
#[test]
fn upload_refuses_a_malformed_dag() {
    let ctx = gpu_common::context();
    let scene = esvo::scene::by_name("sphere", 5).expect("scene");
    let mut dag = dag_common::encode_source(scene.as_ref(), scene.cube(), AttributeMode::Palette);
    // The root's first child pointer aimed at the root itself: a cycle.
    dag.words[(dag.root + esvo::dag::INTERIOR_HEADER_WORDS) as usize] = dag.root;
    let err = GpuScene::upload_dag(&ctx, &dag).err().expect("refused");
    assert!(err.to_string().contains("invalid SVDAG"), "{err}");
    gpu_common::assert_clean(&ctx);
}

/// `esvo render`, `cast` and `bench` on an SVDAG file as on the octree file of the same
/// voxels; a corrupted DAG file is one line of error and no output.
#[cfg(feature = "cli")]
mod cli {
    use super::*;
    use std::process::Command;

    fn esvo() -> Command {
        let mut c = Command::new(env!("CARGO_BIN_EXE_esvo"));
        c.env("ESVO_VALIDATION", "1");
        c
    }

    fn run(args: &[&std::ffi::OsStr]) -> std::process::Output {
        let out = esvo().args(args).output().expect("run esvo");
        assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
        out
    }

    #[test]
    fn render_cast_and_bench_read_svdag_files() {
        let dir = tempfile::tempdir().expect("tempdir");
        let (octree_path, dag_path) = (dir.path().join("sphere.esvo"), dir.path().join("sphere-dag.esvo"));
        let scene = esvo::scene::by_name("sphere", 5).expect("scene");
        let options = BuildOptions { cube: scene.cube(), source_name: "sphere".into(), ..Default::default() };
        esvo::format::file::write(&build(scene.as_ref(), &options).expect("build"), &octree_path)
            .expect("write");
        let dag =
            esvo::dag::from_source(scene.as_ref(), scene.cube(), AttributeMode::Palette, None).expect("dag");
        esvo::dag::file::write_with_source(&dag, "sphere", &dag_path).expect("write DAG");
        assert!(esvo::dag::file::is_svdag(&dag_path) && !esvo::dag::file::is_svdag(&octree_path));

        let (a, b) = (dir.path().join("a.png"), dir.path().join("b.png"));
        for (file, png) in [(&octree_path, &a), (&dag_path, &b)] {
            run(&[
                "render".as_ref(),
                file.as_os_str(),
                "--size".as_ref(),
                "48x36".as_ref(),
                "-o".as_ref(),
                png.as_os_str(),
            ]);
        }
        let (a, b) = (image::open(&a).expect("png").to_rgba8(), image::open(&b).expect("png").to_rgba8());
        let worst = a.as_raw().iter().zip(b.as_raw()).map(|(x, y)| x.abs_diff(*y)).max().unwrap_or(0);
        assert!(worst <= 2, "DAG render differs from the octree render by {worst}/255");

        for device in [None, Some("gpu")] {
            let cast = |file: &std::path::Path| {
                let mut args: Vec<&std::ffi::OsStr> = vec!["cast".as_ref(), file.as_os_str()];
                args.extend(
                    ["--origin", "-1,0.45,0.52", "--dir", "1,0.02,0.01", "--json"].map(std::ffi::OsStr::new),
                );
                if let Some(d) = device {
                    args.extend(["--device", d].map(std::ffi::OsStr::new));
                }
                let out = run(&args);
                let mut v = serde_json::from_slice::<serde_json::Value>(&out.stdout).expect("json");
                // The provenance names the command line, which differs by the file.
                v.as_object_mut().map(|m| m.remove("provenance"));
                v
            };
            let (e, d) = (cast(&octree_path), cast(&dag_path));
            assert_eq!(e["hit"], true, "{e}");
            assert_eq!(e, d, "cast on {device:?}");
        }

        let out = run(&[
            "bench".as_ref(),
            dag_path.as_os_str(),
            "--size".as_ref(),
            "32x24".as_ref(),
            "--frames".as_ref(),
            "1".as_ref(),
            "--json".as_ref(),
        ]);
        let j: serde_json::Value = serde_json::from_slice(&out.stdout).expect("bench json");
        assert_eq!(j["kind"], "svdag");
        assert!(j["gpu"]["primary"]["mrays_per_s"].as_f64().is_some_and(|v| v > 0.0), "{j}");

        // A corrupted node section: one line naming the file, no image written.
        let mut bytes = std::fs::read(&dag_path).expect("read");
        let n = bytes.len();
        for b in &mut bytes[n / 2..n / 2 + 16] {
            *b ^= 0x5A;
        }
        let bad = dir.path().join("bad.esvo");
        std::fs::write(&bad, bytes).expect("write");
        let png = dir.path().join("bad.png");
        let out = esvo().arg("render").arg(&bad).arg("-o").arg(&png).output().expect("run");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && !png.exists(), "{err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
        assert!(err.contains("bad.esvo"), "{err}");
    }
}
