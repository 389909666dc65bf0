//! Tests of the C API: the header is cbindgen's, the C example renders what `esvo render`
//! renders, and hostile arguments get a status and a message, never a crash.

mod c_example;
mod errors;
mod header;

use std::path::{Path, PathBuf};

/// The folder cargo put this test's libraries in (`target/debug`).
pub fn target_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // target/debug/deps/capi-HASH -> target/debug
    exe.parent().and_then(Path::parent).expect("target folder").to_path_buf()
}

/// The default scene at depth 6 as an `.esvo` file, built as `esvo build --scene default
/// --depth 6` builds it.
pub fn default_scene_file(dir: &Path) -> PathBuf {
    let source = esvo::scene::by_name("default", 6).expect("default scene");
    let options = esvo::format::BuildOptions {
        cube: source.cube(),
        source_name: "default".into(),
        ..Default::default()
    };
    let octree = esvo::format::build(source.as_ref(), &options).expect("build");
    let path = dir.join("default.esvo");
    esvo::format::file::write(&octree, &path).expect("write default.esvo");
    path
}

/// Largest difference of any channel of two RGBA8 images of one size.
pub fn max_difference(a: &[u8], b: &[u8]) -> u8 {
    assert_eq!(a.len(), b.len(), "image sizes differ");
    a.iter().zip(b).map(|(x, y)| x.abs_diff(*y)).max().unwrap_or(0)
}

pub fn read_png(path: &Path) -> (u32, u32, Vec<u8>) {
    let img = image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())).to_rgba8();
    (img.width(), img.height(), img.into_raw())
}
