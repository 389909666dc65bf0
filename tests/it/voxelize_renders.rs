//! CPU preview renders of voxelised real models (`voxelize::preview`, through the
//! reference ray cast). With `ESVO_WRITE_RENDERS=1` they are written to `docs/images/`
//! for the README; otherwise only checked (the model fills a good part of the frame and
//! shows more than one colour).

// Reads glTF/MagicaVoxel files: the loaders are behind the `voxelize` feature.
#![cfg(feature = "voxelize")]

use crate::common::voxelize as voxelize_common;

use esvo::format::AttributeMode;
use esvo::voxelize::{self, Input, VoxelizeOptions};

fn render(name: &str, depth: u32, out: &str, eye_dir: [f32; 3], dist: f32, size: (u32, u32)) {
    let Some(path) = voxelize_common::asset(name) else { return };
    let Input::Mesh(mesh) = voxelize::load(&path).unwrap() else { panic!() };
    let opts = VoxelizeOptions { depth, ..Default::default() };
    let tree = voxelize::build_mesh(&mesh, &path, &opts, AttributeMode::Palette, None).unwrap();
    let cube = tree.cube;
    let (lo, hi) = mesh.bounds().unwrap();
    let centre: [f32; 3] = std::array::from_fn(|a| (lo[a] + hi[a]) * 0.5);
    let radius = (0..3).map(|a| (hi[a] - lo[a]) * 0.5).fold(0.0f32, |m, v| m.max(v)) * 1.8;
    let len = eye_dir.iter().map(|v| v * v).sum::<f32>().sqrt();
    let eye: [f32; 3] = std::array::from_fn(|a| centre[a] + eye_dir[a] / len * radius * dist);
    let img = voxelize::preview::render(&tree, eye, centre, 40.0, size.0, size.1);
    let sky_row0 = img[..3].to_vec();
    let hit = img.chunks(3).filter(|p| *p != &sky_row0[..]).count();
    let distinct: std::collections::HashSet<&[u8]> = img.chunks(3).collect();
    assert!(hit * 10 > (size.0 * size.1) as usize, "{name}: model covers too little of the frame ({hit} px)");
    assert!(distinct.len() > 50, "{name}: flat image");
    assert!(cube.size > 0.0);
    if std::env::var("ESVO_WRITE_RENDERS").is_ok_and(|v| v == "1") {
        let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/images").join(out);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        image::save_buffer(&p, &img, size.0, size.1, image::ExtendedColorType::Rgb8).unwrap();
        eprintln!("wrote {}", p.display());
    }
}

#[test]
fn duck() {
    render("Duck.glb", 9, "voxelize-duck.png", [1.0, 0.6, 1.2], 2.3, (360, 270));
}

#[test]
fn engine() {
    render("2CylinderEngine.glb", 9, "voxelize-2cylinderengine.png", [1.0, 0.8, 1.3], 1.6, (360, 270));
}

#[test]
fn samurai_monastery() {
    render("samurai_monastry.obj", 10, "voxelize-samurai-monastery.png", [1.0, 0.9, 0.8], 1.3, (400, 260));
}
