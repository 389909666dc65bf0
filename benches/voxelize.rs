//! Voxeliser benchmark: triangles/s, voxels/s and peak memory per depth on real models.
//!
//! Each (model, depth) runs in a child process (this same executable, selected by the
//! `ESVO_VOXBENCH_CHILD` variable) so that its peak resident memory, read from `VmHwm` in
//! `/proc/self/status`, is its own; the heap peak comes from a counting allocator. A run reports: load time; one voxelisation pass with
//! attributes (triangles/s and voxels/s over that pass, both cores); the full build
//! (structure pass + attribute pass + ESVO builder) and its peak memory.
//!
//! Environment: `ESVO_VOXBENCH_DEPTHS` (default `8,10,11,12`, a run of about 3 minutes;
//! depth 8 is the 256³ grid of the trimesh comparison; depth 13 takes 3–5 minutes per model:
//! `ESVO_VOXBENCH_DEPTHS=13 ESVO_VOXBENCH_MODELS=samurai_monastry.obj`),
//! `ESVO_VOXBENCH_MODELS` (default the samurai monastery and 2CylinderEngine), `ESVO_VOXBENCH_FULL=0` to skip the full build. Models come from
//! `scripts/fetch-assets`; a missing one is skipped with a message (a failure under CI).
//! Results also go to `target/voxelize-bench.json` for `scripts/trimesh-compare`.

use esvo::format::{AttributeMode, VoxelSource};
use esvo::voxelize::{self, Input, MeshVoxels, VoxelizeOptions};
use std::path::Path;
use std::time::Instant;

#[path = "support/heap.rs"]
mod heap;

fn heap_peak_kib() -> u64 {
    heap::peak() / 1024
}

fn vm_hwm_kib() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHwm:"))
                .and_then(|l| l.split_whitespace().nth(1).and_then(|v| v.parse().ok()))
        })
        .unwrap_or(0)
}

fn child(spec: &str) {
    let (name, depth) = spec.rsplit_once(':').expect("NAME:DEPTH");
    let depth: u32 = depth.parse().expect("depth");
    let full = std::env::var("ESVO_VOXBENCH_FULL").map_or(true, |v| v != "0");
    let path = voxelize::assets::path(name).expect("asset");
    let t = Instant::now();
    let Ok(Input::Mesh(mesh)) = voxelize::load(&path) else { panic!("{name}: not a mesh") };
    let t_load = t.elapsed().as_secs_f64();
    let cube = mesh.world_cube().expect("non-empty");
    let opts = VoxelizeOptions { depth, ..Default::default() };
    let t = Instant::now();
    let src = MeshVoxels::new(&mesh, cube, &opts);
    let t_bin = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let mut voxels = 0u64;
    src.visit(&mut |_| {
        voxels += 1;
        Ok(())
    })
    .expect("visit");
    let t_vox = t.elapsed().as_secs_f64() + t_bin;
    let hwm_vox = vm_hwm_kib();
    let heap_vox = heap_peak_kib();
    let (mut t_build, mut leaves, mut nodes) = (0.0, 0u64, 0u64);
    if full {
        let t = Instant::now();
        let tree = voxelize::build_mesh(&mesh, &path, &opts, AttributeMode::Compact, None).expect("build");
        t_build = t.elapsed().as_secs_f64();
        leaves = tree.stats.leaves;
        nodes = tree.stats.nodes;
    }
    println!(
        "{{\"model\":\"{name}\",\"depth\":{depth},\"triangles\":{},\"voxels\":{voxels},\"chunks\":{},\"bin_entries\":{},\
\"load_s\":{t_load:.3},\"voxelize_s\":{t_vox:.3},\"build_s\":{t_build:.3},\"leaves\":{leaves},\"nodes\":{nodes},\
\"peak_voxelize_kib\":{hwm_vox},\"peak_kib\":{},\"heap_peak_voxelize_kib\":{heap_vox},\"heap_peak_kib\":{}}}",
        mesh.tris.len(),
        src.chunk_count(),
        src.bin_entries(),
        vm_hwm_kib(),
        heap_peak_kib()
    );
}

fn main() {
    if let Ok(spec) = std::env::var("ESVO_VOXBENCH_CHILD") {
        child(&spec);
        return;
    }
    if std::env::args().any(|a| a == "--list") {
        return;
    }
    // `cargo bench` passes `--bench`; under `cargo test --all-targets` run a smoke test only.
    if !std::env::args().any(|a| a == "--bench") && std::env::var("ESVO_VOXBENCH_DEPTHS").is_err() {
        if voxelize::assets::path("Duck.glb").is_some() {
            child("Duck.glb:6");
        } else {
            println!("voxelize bench (test mode): Duck.glb not fetched, nothing to run");
        }
        return;
    }
    let depths: Vec<u32> = std::env::var("ESVO_VOXBENCH_DEPTHS")
        .unwrap_or_else(|_| "8,10,11,12".into())
        .split(',')
        .filter_map(|d| d.trim().parse().ok())
        .collect();
    let models = std::env::var("ESVO_VOXBENCH_MODELS")
        .unwrap_or_else(|_| "samurai_monastry.obj,2CylinderEngine.glb".into());
    let exe = std::env::current_exe().expect("own path");
    let mut results = Vec::new();
    println!(
        "{:<22} {:>5} {:>9} {:>12} {:>9} {:>10} {:>11} {:>9} {:>9} {:>9} {:>10}",
        "model",
        "depth",
        "tris",
        "voxels",
        "vox s",
        "Mtri/s",
        "Mvox/s",
        "build s",
        "heap MiB",
        "vox heap",
        "VmHwm MiB"
    );
    for name in models.split(',') {
        if voxelize::assets::path(name).is_none() {
            let msg =
                format!("{name}: not found under {:?}; run scripts/fetch-assets", voxelize::assets::dir());
            if voxelize::assets::required() {
                panic!("{msg}");
            }
            println!("SKIPPED {msg}");
            continue;
        }
        for &d in &depths {
            let out = std::process::Command::new(&exe)
                .env("ESVO_VOXBENCH_CHILD", format!("{name}:{d}"))
                .output()
                .expect("spawn child");
            let line = String::from_utf8_lossy(&out.stdout);
            let Some(json) = line.lines().find(|l| l.starts_with('{')) else {
                println!("{name} depth {d}: child failed: {}", String::from_utf8_lossy(&out.stderr));
                continue;
            };
            let v: serde_json::Value = serde_json::from_str(json).expect("child JSON");
            let f = |k: &str| v[k].as_f64().unwrap_or(0.0);
            println!(
                "{:<22} {:>5} {:>9} {:>12} {:>9.2} {:>10.2} {:>11.2} {:>9.2} {:>9.0} {:>9.0} {:>10.0}",
                name,
                d,
                f("triangles"),
                f("voxels"),
                f("voxelize_s"),
                f("triangles") / f("voxelize_s") / 1e6,
                f("voxels") / f("voxelize_s") / 1e6,
                f("build_s"),
                f("heap_peak_kib") / 1024.0,
                f("heap_peak_voxelize_kib") / 1024.0,
                f("peak_kib") / 1024.0
            );
            results.push(v);
        }
    }
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("target");
    let _ = std::fs::write(
        dir.join("voxelize-bench.json"),
        serde_json::to_string_pretty(&results).unwrap_or_default(),
    );
}
