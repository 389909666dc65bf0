//! File write/read throughput (run with `--ignored --nocapture`).

use esvo::format::{build, file, AttributeMode, BuildOptions};
use std::time::Instant;

#[test]
#[ignore = "measurement: cargo test --test file_measure -- --ignored --nocapture"]
fn file_throughput() {
    let depth: u32 = std::env::var("ESVO_MEASURE_DEPTH").ok().and_then(|v| v.parse().ok()).unwrap_or(11);
    let dir = tempfile::tempdir().expect("tempdir");
    for mode in [AttributeMode::Palette, AttributeMode::Compact] {
        let s = esvo::scene::by_name("default", depth).expect("scene");
        let opts = BuildOptions {
            attributes: mode,
            cube: s.cube(),
            source_name: "default".into(),
            ..Default::default()
        };
        let o = build(s.as_ref(), &opts).expect("build");
        let path = dir.path().join("m.esvo");
        let t = Instant::now();
        file::write(&o, &path).expect("write");
        let tw = t.elapsed().as_secs_f64();
        let bytes = std::fs::metadata(&path).expect("stat").len() as f64;
        let t = Instant::now();
        let back = file::read(&path).expect("read");
        let tr = t.elapsed().as_secs_f64();
        let raw = std::fs::read(&path).expect("bytes");
        let t = Instant::now();
        let mem = file::read_from_bytes(&raw).expect("decode");
        let tm = t.elapsed().as_secs_f64();
        assert_eq!(back, o);
        assert_eq!(mem, o);
        let mb = bytes / 1e6;
        println!(
            "default depth {depth} {mode:?}: {mb:.1} MB; write (incl. fsync) {tw:.3} s = {:.0} MB/s; read {tr:.3} s = {:.0} MB/s; read_from_bytes {tm:.3} s = {:.0} MB/s",
            mb / tw,
            mb / tr,
            mb / tm
        );
    }
}
