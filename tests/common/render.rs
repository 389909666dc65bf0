//! Helpers shared by the render tests: scenes built in memory at small depths.

#![allow(dead_code)]

use esvo::format::{build, BuildOptions, Octree};

/// Test depth of each built-in scene: small enough for lavapipe and the CPU oracle.
pub fn test_depth(name: &str) -> u32 {
    match name {
        "default" => 7,
        "full-cube" | "checkerboard" => 4,
        "one-voxel" => 3,
        "far-pointers" => 7,
        _ => 6,
    }
}

pub fn build_scene(name: &str, depth: u32) -> (Octree, esvo::scene::Camera) {
    let scene = esvo::scene::by_name(name, depth).expect("scene");
    let options = BuildOptions { cube: scene.cube(), source_name: name.into(), ..Default::default() };
    let octree = build(scene.as_ref(), &options).expect("build");
    (octree, scene.camera())
}

/// Integer coordinates of up to `max` leaves of scene `name` (spread over the whole set).
pub fn sample_leaves(name: &str, depth: u32, max: usize) -> Vec<[u32; 3]> {
    let scene = esvo::scene::by_name(name, depth).expect("scene");
    let mut all = Vec::new();
    scene
        .visit(&mut |v| {
            all.push(esvo::format::morton_decode(v.morton));
            Ok(())
        })
        .expect("visit");
    let step = all.len().div_ceil(max).max(1);
    all.into_iter().step_by(step).collect()
}
