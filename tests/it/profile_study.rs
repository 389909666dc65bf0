//! A small study end to end on lavapipe (validation and synchronization validation on):
//! every binning mode gives each ray the same record as `none` through a permutation that
//! holds every ray once, the counters are consistent, and report.json validates against
//! docs/report.schema.json. The wide-warp simulator, run at the device's subgroup size on
//! the CPU twin's events, reproduces the GPU counters of every ray type and binning mode
//! exactly. Also the `esvo profile` command line.

// Runs the `esvo` program, built only with the `cli` feature.
#![cfg(feature = "cli")]

use crate::common::cli::esvo;
use crate::common::gpu as gpu_common;
use crate::common::render as render_common;

use esvo::constants::EVENT_ITERATION;
use esvo::profile::plots::{write_heatmaps, write_plots};
use esvo::profile::report::SceneSection;
use esvo::profile::{camera_set, ProfileOptions, Profiler, RayType, Report, EVENT_NAMES};
use esvo::render::binning::BinningMode;
use esvo::render::GpuScene;

fn schema_errors(report: &serde_json::Value) -> Vec<String> {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/report.schema.json"))
        .expect("schema");
    let schema: serde_json::Value = serde_json::from_str(&text).expect("schema JSON");
    let validator = jsonschema::validator_for(&schema).expect("valid schema");
    validator.iter_errors(report).map(|e| format!("{} at {}", e, e.instance_path)).collect()
}

#[test]
fn every_mode_keeps_every_hit_and_the_report_validates() {
    let ctx = gpu_common::context();
    let (octree, cam) = render_common::build_scene("default", 6);
    let scene = GpuScene::upload(&ctx, &octree).expect("upload");
    let opts = ProfileOptions {
        width: 72,
        height: 40,
        ray_types: RayType::ALL.to_vec(),
        modes: BinningMode::ALL.to_vec(),
        dir_res: 8,
        camera_set: "orbit:2".into(),
        cameras: camera_set("orbit:2", &cam).expect("cameras"),
        repetitions: 1,
        sun_dir: glam::Vec3::new(0.45, 0.8, 0.35).normalize(),
        seed: 1,
        lod_scale: 1.0,
        simulate_widths: vec![ctx.info().subgroup_size, 32, 64],
    };
    let profiler =
        Profiler::new(&ctx, &scene, &opts).expect("profiler").with_words(&octree.words).expect("words");
    let ms = profiler.run(&opts, &mut |_| {}).expect("study");
    assert_eq!(ms.len(), 2 * 4 * BinningMode::ALL.len());
    let w = ctx.info().subgroup_size;
    for m in &ms {
        let what = format!("camera {} {} {}", m.camera, m.ray_type, m.binning);
        assert!(m.permutation_ok, "{what}: permutation");
        if m.binning != BinningMode::None {
            assert_eq!(m.hits_match_none, Some(true), "{what}: hits differ from none");
        }
        // `fused` secondary rays: no key pass, gather or scatter back of their own.
        if m.binning == BinningMode::Fused && m.ray_type != RayType::Primary {
            assert_eq!((m.key_ms, m.gather_ms, m.unpermute_ms), (0.0, 0.0, 0.0), "{what}: stages");
        }
        assert!(m.rays > 0, "{what}: no rays");
        // Every live ray runs at least one iteration; lanes are the per-ray iteration sum.
        assert_eq!(m.counts.lanes[EVENT_ITERATION as usize], m.iterations, "{what}: lane total");
        let eff = m.counts.simd_efficiency(EVENT_ITERATION, w).expect("loop ran");
        assert!(eff > 0.0 && eff <= 1.0, "{what}: efficiency {eff}");
        // The simulation at the subgroup size is the GPU's count, event by event.
        assert_eq!(m.simulated.len(), 3, "{what}");
        let (sw, sim) = &m.simulated[0];
        assert_eq!(*sw, w);
        for (e, name) in EVENT_NAMES.iter().enumerate() {
            assert_eq!(
                (sim.lanes[e], sim.subgroups[e]),
                (m.counts.lanes[e], m.counts.subgroups[e]),
                "{what}: event {name} simulated at width {w} vs the GPU"
            );
        }
        // Wider warps wait for their slowest lane: the loop efficiency cannot rise.
        let at = |i: usize| m.simulated[i].1.simd_efficiency(EVENT_ITERATION, m.simulated[i].0).expect("ran");
        assert!(at(1) <= at(0) + 1e-12 && at(2) <= at(1) + 1e-12, "{what}: {} {} {}", at(0), at(1), at(2));
    }
    // Binning compacts the empty secondary rays and groups directions: the sort must not
    // lower the diffuse loop efficiency.
    let section =
        SceneSection { name: "default".into(), depth: 6, contours: false, words: octree.words.len() };
    let report = Report::new(ctx.info(), section, &opts, &ms, profiler.has_clock());
    let none = report.loop_simd(RayType::Diffuse, BinningMode::None).expect("none");
    let sort = report.loop_simd(RayType::Diffuse, BinningMode::Sort).expect("sort");
    assert!(sort >= none, "diffuse SIMD: sort {sort} < none {none}");
    let json: serde_json::Value = serde_json::from_str(&report.to_json().expect("json")).expect("parse");
    let errors = schema_errors(&json);
    assert!(errors.is_empty(), "schema: {errors:?}");
    let sim = &json["aggregate"][0]["simulated"];
    assert_eq!(sim.as_array().map(Vec::len), Some(3), "{sim}");
    assert_eq!(sim[1]["width"], 32);
    // A broken report must fail the schema (the test can fail).
    let mut broken = json.clone();
    broken["device"]["subgroup_size"] = serde_json::json!("eight");
    assert!(!schema_errors(&broken).is_empty());

    let dir = tempfile::tempdir().expect("tmp");
    report.write(dir.path()).expect("write");
    let csv = std::fs::read_to_string(dir.path().join("report.csv")).expect("csv");
    assert_eq!(csv.lines().count(), 1 + report.aggregate.len() + report.per_camera.len());
    let heat = write_heatmaps(dir.path(), opts.width, opts.height, &ms).expect("heatmaps");
    // One image per distinct result: binning reorders rays, not the ray of a pixel, so the
    // iteration heatmaps of a ray type repeat across modes and are written once.
    let index: Vec<serde_json::Value> = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("heatmaps.json")).expect("heatmaps.json"),
    )
    .expect("index");
    assert_eq!(index.len(), 2 * 4 * BinningMode::ALL.len(), "every measurement is listed");
    assert!(heat.len() < index.len() && heat.len() >= 2 * 4, "{} images", heat.len());
    let primary_iterations: Vec<&serde_json::Value> =
        index.iter().filter(|e| e["kind"] == "iterations" && e["ray_type"] == "primary").collect();
    assert!(primary_iterations.iter().skip(1).all(|e| e["same_as_earlier"] == true));
    for e in &index {
        let png = dir.path().join(e["image"].as_str().expect("image"));
        let img = image::open(&png).expect("png").to_rgb8();
        assert_eq!((img.width(), img.height()), (72, 40 + esvo::profile::plots::BAR_HEIGHT), "{png:?}");
        assert!(e["scale_max"].as_f64().is_some_and(|m| m > 0.0));
    }
    // The raw values beside each image are the measurement's own.
    let m = ms.iter().find(|m| m.heatmaps.is_some()).expect("a measurement with heatmaps");
    let name = format!("iterations_{}_{}.exr", m.ray_type, m.binning);
    let bytes = std::fs::read(dir.path().join(&name)).expect("raw exr");
    let (w, h, raw) = esvo::render::image_io::decode_exr_rgb(&bytes).expect("decode");
    assert_eq!((w, h), (72, 40));
    let want = &m.heatmaps.as_ref().expect("heatmaps").iterations;
    for (got, want) in raw.iter().zip(want) {
        match want {
            Some(v) => assert_eq!(got[0], *v as f32),
            None => assert!(got[0].is_nan()),
        }
    }
    let plots = write_plots(dir.path(), &report).expect("plots");
    if esvo::profile::plots::register_font() {
        assert_eq!(plots.len(), 3 + 2 * 4);
    }
    gpu_common::assert_clean(&ctx);
}

#[test]
fn cli_writes_a_valid_report_and_rejects_bad_options() {
    let dir = tempfile::tempdir().expect("tmp");
    let out = dir.path().join("study");
    let run = esvo()
        .args(["profile", "--scene", "default", "--depth", "5", "--size", "48x32", "--camera-set", "orbit:1"])
        .args(["--rays", "primary,diffuse", "--binning", "sort,tile", "--repetitions", "1"])
        .args(["--simulate-width", "8,32", "--out"])
        .arg(&out)
        .output()
        .expect("run esvo");
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).expect("report"))
            .expect("json");
    assert!(schema_errors(&json).is_empty());
    // `none` is always measured, first.
    assert_eq!(json["settings"]["binning"], serde_json::json!(["none", "sort", "tile"]));
    assert!(out.join("report.csv").is_file());
    let index: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("heatmaps.json")).expect("index"))
            .expect("json");
    let entry = index
        .as_array()
        .and_then(|a| {
            a.iter()
                .find(|e| e["kind"] == "iterations" && e["ray_type"] == "diffuse" && e["binning"] == "sort")
        })
        .expect("the diffuse/sort iteration heatmap is listed");
    assert!(out.join(entry["image"].as_str().expect("image")).is_file());
    assert!(out.join(entry["raw"].as_str().expect("raw")).is_file());
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(stdout.contains("W32 SIMD%"), "{stdout}");
    let sort = json["aggregate"]
        .as_array()
        .and_then(|rows| rows.iter().find(|r| r["ray_type"] == "diffuse" && r["binning"] == "sort"))
        .expect("diffuse sort row");
    assert!(sort["simulated"][1]["predicted_trace_speedup_vs_none"].as_f64().is_some_and(|v| v > 0.0));
    for bad in [
        ["--rays", "laser"],
        ["--binning", "diagonal"],
        ["--camera-set", "orbit:0"],
        ["--simulate-width", "0"],
        ["--simulate-width", "8,wide"],
    ] {
        let run = esvo()
            .args(["profile", "--scene", "default", "--depth", "4", "--size", "16x16"])
            .args(bad)
            .arg("--out")
            .arg(dir.path().join("bad"))
            .output()
            .expect("run esvo");
        assert!(!run.status.success(), "{bad:?} accepted");
        let err = String::from_utf8_lossy(&run.stderr);
        assert!(!err.contains("panicked"), "{err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
    }
}

/// `--subgroup-size`: the device's own range is accepted and recorded as the width in
/// effect; a width outside it, or not a power of two, is one clean error line.
#[test]
fn subgroup_sizes_inside_the_range_run_and_outside_it_fail_cleanly() {
    let ctx = gpu_common::context();
    let info = ctx.info().clone();
    assert!(info.min_subgroup_size <= info.subgroup_size && info.subgroup_size <= info.max_subgroup_size);
    for size in [info.min_subgroup_size, info.max_subgroup_size] {
        ctx.require_subgroup_size(Some(size)).expect("a width inside the range");
        assert_eq!(ctx.subgroup_size(), size);
        // Pipelines are created with the required width, validation clean.
        ctx.kernel(esvo::abi::Kernel::Trace).expect("pipeline at the required width");
    }
    for bad in [info.max_subgroup_size * 2, 3, 0] {
        assert!(ctx.require_subgroup_size(Some(bad)).is_err(), "width {bad} accepted");
    }
    ctx.require_subgroup_size(None).expect("back to the default");
    assert_eq!(ctx.subgroup_size(), info.subgroup_size);
    gpu_common::assert_clean(&ctx);

    let dir = tempfile::tempdir().expect("tmp");
    let out = dir.path().join("study");
    let sizes = format!("{},{}", info.min_subgroup_size, info.max_subgroup_size);
    let run = esvo()
        .args(["profile", "--scene", "default", "--depth", "4", "--size", "16x16", "--camera-set", "orbit:1"])
        .args(["--rays", "diffuse", "--binning", "fused", "--repetitions", "1", "--subgroup-size", &sizes])
        .arg("--out")
        .arg(&out)
        .output()
        .expect("run esvo");
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let swept: Vec<u32> = if info.min_subgroup_size == info.max_subgroup_size {
        let err = String::from_utf8_lossy(&run.stderr);
        assert!(err.contains("the sweep has one value"), "{err}");
        vec![info.min_subgroup_size]
    } else {
        vec![info.min_subgroup_size, info.max_subgroup_size]
    };
    for size in &swept {
        let folder = if swept.len() > 1 { out.join(format!("subgroup-{size}")) } else { out.clone() };
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(folder.join("report.json")).expect("report"))
                .expect("json");
        assert!(schema_errors(&json).is_empty(), "{:?}", schema_errors(&json));
        assert_eq!(json["device"]["subgroup_size"], *size);
        assert_eq!(json["device"]["subgroup_size_requested"], *size);
        assert_eq!(
            json["device"]["subgroup_size_range"],
            serde_json::json!([info.min_subgroup_size, info.max_subgroup_size])
        );
    }
    for bad in [format!("{}", info.max_subgroup_size * 2), "3".into(), "eight".into()] {
        let run = esvo()
            .args([
                "profile",
                "--scene",
                "default",
                "--depth",
                "4",
                "--size",
                "16x16",
                "--subgroup-size",
                &bad,
            ])
            .arg("--out")
            .arg(dir.path().join("bad"))
            .output()
            .expect("run esvo");
        assert!(!run.status.success(), "{bad} accepted");
        let err = String::from_utf8_lossy(&run.stderr);
        assert!(!err.contains("panicked"), "{err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
        assert!(err.contains("subgroup"), "{err}");
    }
}
