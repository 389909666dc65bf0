//! `esvo compare` end to end on small depths: every structure's rows, the agreement with
//! the ESVO reference inside the run, the three output files, refusals of bad arguments,
//! and the edits each in-place structure applies (checked voxel for voxel).
#![cfg(feature = "cli")]

use crate::common::cli::{assert_one_line_error, esvo, text};
use esvo::format::morton_decode;
use esvo::structures::compare::{apply_edits, random_edits};
use esvo::structures::grid::DEFAULT_MEMORY_LIMIT;
use esvo::structures::vdb::Vdb;
use esvo::structures::{Brickmap, DenseGrid, Traversal};
use serde_json::Value;

fn compare(dir: &std::path::Path, extra: &[&str]) -> Value {
    let out = esvo()
        .args([
            "compare", "default", "--depths", "5,6", "--size", "48x32", "--passes", "2", "--edits", "500",
            "-o",
        ])
        .arg(dir)
        .args(extra)
        .output()
        .expect("run esvo compare");
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    assert!(stdout.contains("structure") && stdout.contains("revelles"), "table: {stdout}");
    serde_json::from_slice(&std::fs::read(dir.join("compare.json")).expect("compare.json")).expect("json")
}

#[test]
fn compare_measures_every_structure_on_every_ray_type_and_agrees_with_esvo() {
    let dir = tempfile::tempdir().expect("temp dir");
    let report = compare(dir.path(), &[]);
    let rows = report["rows"].as_array().expect("rows");
    // 2 depths x 6 structures x 3 ray types, all built.
    assert_eq!(rows.len(), 2 * 6 * 3, "{rows:#?}");
    for r in rows {
        let what = format!("{} d{} {}", r["structure"], r["depth"], r["ray_type"]);
        assert_eq!(r["status"], "ok", "{what}");
        assert!(r["rays"].as_u64().unwrap() > 0, "{what}: no rays");
        assert!(r["identical_percent"].as_f64().unwrap() >= 99.9, "{what}: {r}");
        assert!(r["agreeing_percent"].as_f64().unwrap() == 100.0, "{what}: {r}");
        assert_eq!(r["cast_errors"], 0, "{what}");
        let simd8 = r["simd_efficiency_8"].as_f64().unwrap();
        let simd32 = r["simd_efficiency_32"].as_f64().unwrap();
        assert!(simd8 > 0.0 && simd8 <= 1.0 && simd32 <= simd8 + 1e-12, "{what}: wider groups idle more");
        assert!(r["mrays_per_s"]["median"].as_f64().unwrap() > 0.0, "{what}");
        assert_eq!(r["mrays_per_s"]["reps"], 2, "{what}");
        let kind = r["edit_kind"].as_str().unwrap();
        let in_place = ["grid", "brickmap", "vdb"].contains(&r["structure"].as_str().unwrap());
        assert_eq!(kind, if in_place { "in_place" } else { "rebuild" }, "{what}");
    }
    // The same rays for every structure: equal ray and hit counts per depth and ray type.
    for depth in [5, 6] {
        for t in ["primary", "shadow", "diffuse"] {
            let same: Vec<&Value> =
                rows.iter().filter(|r| r["depth"] == depth && r["ray_type"] == t).collect();
            assert_eq!(same.len(), 6);
            assert!(same.iter().all(|r| r["rays"] == same[0]["rays"] && r["hits"] == same[0]["hits"]), "{t}");
        }
    }
    // Memory: the dense grid is 2^(3d)/8 bytes; the octree words are shared by ESVO and Revelles.
    let row = |s: &str, d: u32| rows.iter().find(|r| r["structure"] == s && r["depth"] == d).expect("row");
    assert_eq!(row("grid", 6)["bytes"], (64u64 * 64 * 64) / 8);
    assert_eq!(row("esvo", 6)["bytes"], row("revelles", 6)["bytes"]);
    assert_eq!(row("esvo", 6)["voxels"], row("svdag", 6)["voxels"]);
    let csv = std::fs::read_to_string(dir.path().join("compare.csv")).expect("compare.csv");
    assert_eq!(csv.lines().count(), rows.len() + 1);
    assert!(csv.starts_with("input,depth,structure,"));
    let png = std::fs::read(dir.path().join("pareto.png")).expect("pareto.png");
    assert!(png.starts_with(b"\x89PNG"), "a PNG");
}

#[test]
fn a_structure_over_the_memory_limit_is_a_row_that_says_so() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = esvo()
        .args(["compare", "sphere", "--depths", "8", "--structures", "esvo,grid", "--rays", "primary"])
        .args(["--size", "16x16", "--passes", "1", "--edits", "10", "--memory-limit", "1", "-o"])
        .arg(dir.path())
        .output()
        .expect("run");
    assert!(out.status.success(), "{}", text(&out.stderr));
    let report: Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("compare.json")).expect("json")).expect("json");
    let rows = report["rows"].as_array().expect("rows");
    let grid = rows.iter().find(|r| r["structure"] == "grid").expect("grid row");
    assert_eq!(grid["status"], "too_large");
    assert!(grid["error"].as_str().unwrap().contains("over the limit"), "{grid}");
    assert_eq!(grid["ray_type"], Value::Null);
    assert!(rows.iter().any(|r| r["structure"] == "esvo" && r["status"] == "ok"));
    assert!(text(&out.stdout).contains("over the limit"));
}

#[test]
fn size_at_sets_one_depths_rays_and_a_case_over_its_limit_is_rows_that_say_so() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = esvo()
        .args(["compare", "sphere", "--depths", "6,5,9", "--structures", "esvo,grid", "--rays", "primary"])
        .args(["--size", "16x12", "--size-at", "6=8x6", "--passes", "1", "--edits", "10"])
        .args(["--case-memory-limit", "1", "-o"])
        .arg(dir.path())
        .output()
        .expect("run");
    assert!(out.status.success(), "{}", text(&out.stderr));
    let report: Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("compare.json")).expect("json")).expect("json");
    let settings = &report["settings"];
    assert_eq!(settings["depths"], serde_json::json!([5, 6, 9]), "ascending");
    assert_eq!(settings["size_at"], serde_json::json!([{ "depth": 6, "size": [8, 6] }]));
    assert_eq!(settings["case_memory_limit_bytes"], 1 << 20);
    let rows = report["rows"].as_array().expect("rows");
    let rays = |d: u32| -> Vec<u64> {
        rows.iter().filter(|r| r["depth"] == d).map(|r| r["rays"].as_u64().unwrap_or(0)).collect()
    };
    // Primary rays are the pixels the sphere's camera covers: at most the image size.
    assert!(rays(5).iter().all(|&n| n > 48 && n <= 16 * 12), "{:?}", rays(5));
    assert!(rays(6).iter().all(|&n| n > 0 && n <= 8 * 6), "{:?}", rays(6));
    // Depth 9, extrapolated from depths 5 and 6, needs far more than 1 MiB: one row per
    // structure, not built.
    let deep: Vec<&Value> = rows.iter().filter(|r| r["depth"] == 9).collect();
    assert_eq!(deep.len(), 2, "{deep:#?}");
    for r in deep {
        assert_eq!(r["status"], "too_large");
        assert!(r["error"].as_str().unwrap().contains("--case-memory-limit"), "{r}");
        assert!(r["voxels"].as_u64().unwrap() > 0 && r["bytes"].is_null(), "{r}");
    }
    let bad = [
        (vec!["--size-at", "6"], "expected DEPTH=WxH"),
        (vec!["--size-at", "7=8x6"], "not one of --depths"),
        (vec!["--size-at", "6=8x6", "--size-at", "6=4x4"], "given twice"),
        (vec!["--size-at", "6=0x6"], "--size"),
    ];
    for (args, needle) in bad {
        let out = esvo()
            .args(["compare", "sphere", "--depths", "5,6", "-o"])
            .arg(dir.path().join("bad"))
            .args(&args)
            .output()
            .expect("run");
        assert_one_line_error(&out, needle);
    }
    assert!(!dir.path().join("bad").exists(), "nothing written");
}

#[test]
fn compare_refuses_bad_arguments_in_one_line() {
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path().to_str().expect("utf-8");
    for (args, needle) in [
        (vec!["compare", "default", "--structures", "octree", "-o", d], "unknown structure"),
        (vec!["compare", "default", "--depths", "0", "-o", d], "out of range"),
        (vec!["compare", "default", "--rays", "laser", "-o", d], "laser"),
        (vec!["compare", "no-such-scene", "-o", d], "neither a built-in scene nor a file"),
        (vec!["compare", "default", "--size", "0x3", "-o", d], "--size"),
        (vec!["compare", "default", "--device", "tpu", "-o", d], "expected cpu or gpu"),
    ] {
        let out = esvo().args(&args).output().expect("run");
        assert_one_line_error(&out, needle);
    }
    assert!(std::fs::read_dir(dir.path()).expect("dir").next().is_none(), "nothing written");
}

#[test]
fn in_place_edits_leave_exactly_the_edited_voxels() {
    let scene = esvo::scene::by_name("default", 6).expect("scene");
    let mut voxels = Vec::new();
    scene
        .visit(&mut |v| {
            voxels.push(v);
            Ok(())
        })
        .expect("visit");
    let set = esvo::format::VoxelSet::new(6, voxels);
    let edits = random_edits(&set, 2000, 3);
    let edited = apply_edits(set.clone(), &edits);
    assert_ne!(edited.len(), set.len(), "the edits change the set");
    let cube = scene.cube();
    let mut grid = DenseGrid::build(&set, cube, DEFAULT_MEMORY_LIMIT).expect("grid");
    let mut map = Brickmap::build(&set, cube, DEFAULT_MEMORY_LIMIT).expect("brickmap");
    let mut vdb = Vdb::build(&set, cube, DEFAULT_MEMORY_LIMIT).expect("vdb");
    for e in &edits {
        grid.set(e.coords, e.on).expect("grid edit");
        map.set(e.coords, e.on).expect("brickmap edit");
        vdb.set(e.coords, e.on).expect("vdb edit");
    }
    let expected: std::collections::HashSet<[u32; 3]> =
        edited.voxels().iter().map(|v| morton_decode(v.morton)).collect();
    for z in 0..64 {
        for y in 0..64 {
            for x in 0..64 {
                let c = [x, y, z];
                let want = expected.contains(&c);
                assert_eq!(grid.occupied(c), want, "grid {c:?}");
                assert_eq!(map.occupied(c), want, "brickmap {c:?}");
                assert_eq!(vdb.occupied(c), want, "vdb {c:?}");
            }
        }
    }
    for m in [grid.memory(), map.memory(), vdb.memory()] {
        assert_eq!(m.voxels, edited.len() as u64);
    }
    assert!(grid.set([64, 0, 0], true).is_err() && map.set([0, 99, 0], false).is_err());
    assert!(vdb.set([0, 0, 64], true).is_err());
}

#[test]
fn compare_on_the_gpu_times_every_kernel_beside_the_cpu() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = esvo()
        .args(["compare", "sphere", "--depths", "6", "--rays", "primary,shadow"])
        .args(["--size", "32x24", "--passes", "2", "--edits", "20", "--device", "gpu", "-o"])
        .arg(dir.path())
        .output()
        .expect("run");
    assert!(out.status.success(), "{}", text(&out.stderr));
    let report: Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("compare.json")).expect("json")).expect("json");
    assert_eq!(report["device"], "gpu");
    assert_eq!(report["compare_version"], 2);
    assert_eq!(report["provenance"]["validation"], true);
    let rows = report["rows"].as_array().expect("rows");
    for structure in ["esvo", "revelles", "grid", "brickmap", "vdb", "svdag"] {
        let mine: Vec<&Value> = rows.iter().filter(|r| r["structure"] == structure).collect();
        assert_eq!(mine.len(), 2, "{structure}: one row per ray type");
        for r in mine {
            assert_eq!(r["status"], "ok", "{r}");
            assert!(r["gpu_error"].is_null(), "{r}");
            // CPU and GPU figures side by side, both judged.
            assert_eq!(r["mrays_per_s"]["reps"], 2, "{r}");
            assert_eq!(r["gpu_mrays_per_s"]["reps"], 2, "{r}");
            assert!(r["gpu_mrays_per_s"]["median"].as_f64().unwrap() > 0.0, "{r}");
            assert!(r["agreeing_percent"].as_f64().unwrap() >= 99.9, "{r}");
            assert!(r["gpu_agreeing_percent"].as_f64().unwrap() >= 99.9, "{r}");
            let stack = ["esvo", "revelles"].contains(&structure);
            assert_eq!(r["stack_writes_per_ray"].is_number(), stack, "{r}");
        }
    }
    let csv = std::fs::read_to_string(dir.path().join("compare.csv")).expect("csv");
    assert!(csv.lines().next().is_some_and(|h| h.contains("gpu_mrays_median")), "{csv}");
}
