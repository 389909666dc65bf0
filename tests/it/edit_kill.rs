//! A kill at any moment of `esvo edit` leaves the output either as it was or complete:
//! the program is killed (SIGKILL, no handler runs) at delays spread over a whole run,
//! and the output must then be the old file byte for byte or the new one, valid.

#![cfg(feature = "cli")]

use crate::common::cli::{esvo, text};
use esvo::format::file;
use std::process::Stdio;
use std::time::{Duration, Instant};

#[test]
fn killed_edits_leave_the_old_file_or_the_new_one() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.esvo");
    let out = esvo().args(["build", "sphere", "--depth", "8", "-o"]).arg(&input).output().unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let tree = file::load(&input).unwrap();
    let (o, s) = (tree.cube.origin, tree.cube.size);
    let sphere = format!("{},{},{},{}", o[0] + s * 0.5, o[1] + s * 0.9, o[2] + s * 0.5, s * 0.3);
    let target = dir.path().join("out.esvo");
    let old = std::fs::read(&input).unwrap();
    let edit = |incremental: bool| {
        let mut c = esvo();
        c.arg("edit").arg(&input).arg("-o").arg(&target).args(["--sphere", &sphere, "--op", "carve"]);
        if incremental {
            c.arg("--incremental");
        }
        c.stdout(Stdio::null()).stderr(Stdio::null());
        c
    };
    // One uninterrupted run of each flush gives the new files and the time to spread over.
    let mut new = Vec::new();
    let mut longest = Duration::ZERO;
    for incremental in [false, true] {
        std::fs::write(&target, &old).unwrap();
        let t = Instant::now();
        assert!(edit(incremental).status().unwrap().success());
        longest = longest.max(t.elapsed());
        new.push(std::fs::read(&target).unwrap());
        file::load(&target).unwrap();
    }
    assert_ne!(new[0], old);
    let (mut kept, mut replaced) = (0, 0);
    let tries = 24;
    for i in 0..tries {
        let incremental = i % 2 == 1;
        std::fs::write(&target, &old).unwrap();
        let mut child = edit(incremental).spawn().unwrap();
        std::thread::sleep(longest.mul_f64(i as f64 / tries as f64 * 1.2));
        let _ = child.kill();
        child.wait().unwrap();
        let now = std::fs::read(&target).unwrap();
        if now == old {
            kept += 1;
        } else {
            assert_eq!(now, new[incremental as usize], "try {i}: neither the old file nor the new one");
            file::load(&target).unwrap();
            replaced += 1;
        }
    }
    // The spread reaches both ends: kills before the rename and runs that finished.
    assert!(kept > 0 && replaced > 0, "{kept} kept, {replaced} replaced");
    // A later write sweeps the temporary files the killed runs left.
    std::fs::write(&target, &old).unwrap();
    assert!(edit(false).status().unwrap().success());
    let left: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains("esvo-tmp"))
        .collect();
    assert!(left.is_empty(), "temporary files left: {left:?}");
}
