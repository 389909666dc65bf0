//! The colour and normal error of both compact records (5 bytes: YCoCg 8:6:6 + octahedral
//! 6+6; 6 bytes: YCoCg 8:8:8 + octahedral 8+8) on the leaves of real scenes: the figures
//! of docs/FORMAT.md, "Compact records: measured error". Run with `--nocapture` to see them.

use esvo::format::attrib::{
    decode_compact, decode_compact6, encode_compact, encode_compact6, COMPACT6_COLOUR_MAX_ERR,
    COMPACT6_NORMAL_MAX_ERR_DEG, COMPACT_COLOUR_MAX_ERR, COMPACT_NORMAL_MAX_ERR_DEG,
};
use esvo::format::{Attributes, VoxelSource};

/// Max and RMS of the colour error (per channel, 0..255 units) and of the normal error
/// (degrees) of one record over a scene's leaves.
#[derive(Debug, Default)]
struct Error {
    leaves: u64,
    colour_max: f64,
    colour_sq: f64,
    normals: u64,
    normal_max: f64,
    normal_sq: f64,
}

impl Error {
    fn add(&mut self, src: &Attributes, dec: &Attributes) {
        self.leaves += 1;
        for k in 0..3 {
            let e = (src.rgba[k] as f64 - dec.rgba[k] as f64).abs();
            self.colour_max = self.colour_max.max(e);
            self.colour_sq += e * e;
        }
        let n = src.normal.map(|v| v as f64);
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        if len > 1e-6 {
            let d = dec.normal.map(|v| v as f64);
            let cross = [n[1] * d[2] - n[2] * d[1], n[2] * d[0] - n[0] * d[2], n[0] * d[1] - n[1] * d[0]];
            let sin = cross.iter().map(|v| v * v).sum::<f64>().sqrt();
            let cos: f64 = (0..3).map(|k| n[k] * d[k]).sum();
            let deg = sin.atan2(cos).to_degrees();
            self.normals += 1;
            self.normal_max = self.normal_max.max(deg);
            self.normal_sq += deg * deg;
        }
    }
    fn colour_rms(&self) -> f64 {
        (self.colour_sq / (3 * self.leaves.max(1)) as f64).sqrt()
    }
    fn normal_rms(&self) -> f64 {
        (self.normal_sq / self.normals.max(1) as f64).sqrt()
    }
}

/// (5-byte, 6-byte) errors over every leaf of `source`.
fn measure(source: &dyn VoxelSource) -> (Error, Error) {
    let (mut five, mut six) = (Error::default(), Error::default());
    source
        .visit(&mut |v| {
            five.add(&v.attr, &decode_compact(encode_compact(&v.attr)));
            six.add(&v.attr, &decode_compact6(encode_compact6(&v.attr)));
            Ok(())
        })
        .expect("visit");
    (five, six)
}

fn report(name: &str, (five, six): &(Error, Error)) {
    for (record, e) in [("5-byte", five), ("6-byte", six)] {
        eprintln!(
            "| {name} | {record} | {} | {:.0} | {:.3} | {:.3} | {:.3} |",
            e.leaves,
            e.colour_max,
            e.colour_rms(),
            e.normal_max,
            e.normal_rms()
        );
    }
}

/// Both records stay within their whole-range bounds, and the 6-byte one is the finer.
fn check(name: &str, (five, six): &(Error, Error)) {
    assert!(five.leaves > 1000 && five.normals > 1000, "{name}: {five:?}");
    assert!(
        five.colour_max <= COMPACT_COLOUR_MAX_ERR as f64 && six.colour_max <= COMPACT6_COLOUR_MAX_ERR as f64
    );
    assert!(five.normal_max <= COMPACT_NORMAL_MAX_ERR_DEG as f64 + 1e-3, "{name}: {five:?}");
    assert!(six.normal_max <= COMPACT6_NORMAL_MAX_ERR_DEG as f64 + 1e-3, "{name}: {six:?}");
    assert!(six.colour_rms() <= five.colour_rms(), "{name}: colour RMS {six:?} vs {five:?}");
    assert!(six.normal_rms() < 0.5 * five.normal_rms(), "{name}: normal RMS {six:?} vs {five:?}");
}

#[test]
fn compact_records_error_on_the_default_scene_and_the_bunny() {
    eprintln!("| scene | record | leaves | colour max | colour RMS | normal max ° | normal RMS ° |");
    let scene = esvo::scene::by_name("default", 8).expect("default scene");
    let e = measure(scene.as_ref());
    report("default, depth 8", &e);
    check("default", &e);
    assert!(e.1.colour_rms() < e.0.colour_rms(), "the default scene is coloured: {e:?}");
    let Some(path) = crate::common::voxelize::asset("bunny.obj") else { return };
    let esvo::voxelize::Input::Mesh(mesh) = esvo::voxelize::load(&path).expect("bunny.obj") else {
        panic!("bunny.obj is a mesh")
    };
    let cube = esvo::voxelize::mesh_cube(&mesh, &path).expect("cube");
    let opts = esvo::voxelize::VoxelizeOptions { depth: 8, ..Default::default() };
    let source = esvo::voxelize::MeshVoxels::new(&mesh, cube, &opts);
    let e = measure(&source);
    report("bunny.obj, depth 8", &e);
    check("bunny", &e);
}
