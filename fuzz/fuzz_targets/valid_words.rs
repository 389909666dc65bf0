//! `cargo +nightly fuzz run valid_words`: mutations of the words of a valid tree, written
//! through the writer (checksums recomputed), so that the structural rules are what the
//! input tests. `validate` must never panic; what it accepts the CPU cast must trace
//! without an error, and it must read back equal. (Its stable twin, with the GPU trace
//! compared as well, is `random_mutations_are_rejected_or_traced_alike` in
//! tests/hostile_octree.rs.)
#![no_main]

use esvo::format::raycast::{cast_ray, CastOptions, Ray};
use esvo::format::{build, file, BuildOptions, Octree};
use libfuzzer_sys::fuzz_target;
use std::sync::OnceLock;

fn base() -> &'static Octree {
    static BASE: OnceLock<Octree> = OnceLock::new();
    BASE.get_or_init(|| {
        let s = esvo::scene::by_name("far-pointers", 5).expect("scene");
        let opts = BuildOptions { cube: s.cube(), block_dwords: 256, ..Default::default() };
        build(s.as_ref(), &opts).expect("build")
    })
}

fuzz_target!(|data: &[u8]| {
    let mut t = base().clone();
    let n = t.words.len();
    // Each 8 bytes: a word index and a value, applied as xor (bit 0 of the index clear)
    // or as a replacement.
    for chunk in data.chunks_exact(8) {
        let i = u32::from_le_bytes([chunk[0], chunk[1], chunk[2], chunk[3]]) as usize;
        let v = u32::from_le_bytes([chunk[4], chunk[5], chunk[6], chunk[7]]);
        let w = &mut t.words[(i >> 1) % n];
        *w = if i & 1 == 0 { *w ^ v } else { v };
    }
    let Ok(bytes) = file::to_bytes(&t) else { return };
    let Ok(loaded) = file::load_from_bytes(&bytes) else { return };
    assert_eq!(*loaded, t, "an accepted file reads back equal");
    let options = CastOptions { contours: loaded.has_contours, ..CastOptions::default() };
    for k in 0..64u32 {
        let a = k as f32 / 64.0;
        let o = [0.2 + 2.5 * a, 2.9 - 2.3 * a, 0.1 + a];
        let d = [1.5 - o[0] + 0.3 * a, 1.5 - o[1], 1.5 - o[2] - 0.2 * a];
        cast_ray(&loaded.words, loaded.root, &Ray::new(o, d), &options).expect("a valid tree casts");
    }
});
