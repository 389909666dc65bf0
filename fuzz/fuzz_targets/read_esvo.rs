//! `cargo +nightly fuzz run read_esvo`: the `.esvo` reader must never panic, and whatever
//! it accepts must serialise again and read back equal.
#![no_main]

use esvo::format::file;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(octree) = file::read_from_bytes(data) {
        let bytes = file::to_bytes(&octree).expect("an accepted octree serialises");
        let again = file::read_from_bytes(&bytes).expect("a written file reads back");
        assert_eq!(again, octree);
    }
});
